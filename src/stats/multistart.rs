//! Local minima over the starts of a multi-start study (issue 18, MODEL.md 8.9):
//! which solution of each problem is the study's answer, and how far the paired
//! effect moves with the starting point.
//!
//! * **Best J.** Of the K solutions of one (runner, material, W) the study keeps
//!   the valid one with the lowest objective J (a tie keeps the lower start); a
//!   problem without a valid start keeps start 1, which the pairing then excludes.
//! * **Paired effect per start.** Start s gives ΔE_met,s = (E_material,s /
//!   E_reference,s − 1)·100 % (P Eqs. 7–9) when both materials' solutions of that
//!   start are valid; over those starts the min, max, range and sample SD.
//! * **Distinct minima.** The valid J values of one material sorted and split
//!   where neighbours differ by more than `rel_tol`·|J| (the study uses the solver
//!   tolerance `[solve] tol` as this relative threshold): a count of the minima found.
//! * **Robust sign.** A runner's effect keeps its sign when it has at least two
//!   paired starts and all their ΔE_met,s are < 0, or all > 0.

use super::paired::{Arm, PairedComparison, compare_paired};
use super::relative_change_percent;
use crate::ingest::recording::Material;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One solution of a multi-start study, as the selection sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate<K> {
    /// The problem it solves (e.g. runner, material, W).
    pub problem: K,
    pub start: u32,
    /// Passed the solution checks (MODEL.md 8.9).
    pub valid: bool,
    /// J at the solution.
    pub objective: f64,
}

/// Per problem, the index of its best-J candidate (module doc): the valid one
/// with the lowest J, ties to the lower start; without a valid one the lowest start.
pub fn best_objective<K: Ord + Clone>(candidates: &[Candidate<K>]) -> BTreeMap<K, usize> {
    let mut best: BTreeMap<K, usize> = BTreeMap::new();
    // Valid before invalid; among valid ones the lower J; then the lower start.
    let order = |a: &Candidate<K>, b: &Candidate<K>| {
        let j = if a.valid && b.valid { a.objective.total_cmp(&b.objective) } else { std::cmp::Ordering::Equal };
        b.valid.cmp(&a.valid).then(j).then(a.start.cmp(&b.start))
    };
    for (i, c) in candidates.iter().enumerate() {
        match best.get(&c.problem) {
            Some(&j) if order(c, &candidates[j]).is_ge() => {}
            _ => {
                best.insert(c.problem.clone(), i);
            }
        }
    }
    best
}

/// Number of distinct values among `objectives` (module doc): sorted, a new
/// minimum wherever a value exceeds its predecessor by more than `rel_tol`·|value|.
pub fn distinct_minima(objectives: &[f64], rel_tol: f64) -> usize {
    let mut j: Vec<f64> = objectives.iter().copied().filter(|x| x.is_finite()).collect();
    j.sort_by(f64::total_cmp);
    j.windows(2).filter(|w| w[1] - w[0] > rel_tol * w[1].abs().max(w[0].abs())).count() + usize::from(!j.is_empty())
}

/// One solution of one runner and W with its arm in a comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartObservation<'a> {
    pub runner: &'a str,
    pub w: f64,
    pub arm: Arm,
    pub start: u32,
    pub valid: bool,
    pub objective: f64,
    /// E_met of the solution [J/(kg m)].
    pub e_met: f64,
}

/// A runner's effect over the starts at one W.
#[derive(Debug, Clone, PartialEq)]
pub struct StartSpread {
    pub runner: String,
    pub w: f64,
    /// ΔE_met,s of every start with a valid pair, by start.
    pub delta_pct: Vec<(u32, f64)>,
    pub min_pct: f64,
    pub max_pct: f64,
    /// Sample SD over the paired starts (NaN below two).
    pub sd_pct: f64,
    pub distinct_material: usize,
    pub distinct_reference: usize,
    /// Module doc: ≥ 2 paired starts, all of one sign.
    pub sign_robust: bool,
    /// E_met of (material, reference) at start 1, when both are valid.
    pub start1: Option<(f64, f64)>,
    /// E_met of each material's best-J solution, when both are valid, and their starts.
    pub best: Option<(f64, f64)>,
    pub best_starts: (u32, u32),
}

impl StartSpread {
    /// max − min of ΔE_met,s.
    pub fn range_pct(&self) -> f64 {
        self.max_pct - self.min_pct
    }
    /// ΔE_met of a pair of E_met values (NaN when absent).
    pub fn delta_of(pair: Option<(f64, f64)>) -> f64 {
        pair.map_or(f64::NAN, |(m, r)| relative_change_percent(m, r))
    }
    /// At least two paired starts whose ΔE_met differ in sign.
    pub fn sign_changes(&self) -> bool {
        self.delta_pct.len() >= 2 && !self.sign_robust
    }
}

/// The valid observation of start `s` in `list`.
fn valid_at<'a>(list: &[&StartObservation<'a>], s: u32) -> Option<StartObservation<'a>> {
    list.iter().find(|o| o.start == s && o.valid).map(|o| **o)
}

/// The best-J observation of `list` (one runner, W and arm), if it is valid.
fn best_of<'a>(list: &[&StartObservation<'a>]) -> Option<StartObservation<'a>> {
    let c: Vec<Candidate<()>> = list
        .iter()
        .map(|o| Candidate { problem: (), start: o.start, valid: o.valid, objective: o.objective })
        .collect();
    best_objective(&c).get(&()).map(|&i| *list[i]).filter(|o| o.valid)
}

/// Per (W, runner) the spread of the paired effect over the starts, the minima
/// counts and the start-1 and best-J pairs (module doc). Ordered by W, runner.
pub fn start_spreads(obs: &[StartObservation<'_>], rel_tol: f64) -> Vec<StartSpread> {
    let mut cells: BTreeMap<(u64, &str), Vec<&StartObservation<'_>>> = BTreeMap::new();
    for o in obs {
        cells.entry((o.w.to_bits(), o.runner)).or_default().push(o);
    }
    let mut cells: Vec<_> = cells.into_iter().collect();
    cells.sort_by(|a, b| f64::from_bits(a.0.0).total_cmp(&f64::from_bits(b.0.0)).then(a.0.1.cmp(b.0.1)));
    cells
        .into_iter()
        .map(|((wb, runner), v)| {
            let of = |arm: Arm| -> Vec<&StartObservation<'_>> { v.iter().copied().filter(|o| o.arm == arm).collect() };
            let (mat, refr) = (of(Arm::Material), of(Arm::Reference));
            let at = valid_at;
            let mut starts: Vec<u32> = mat.iter().map(|o| o.start).collect();
            starts.sort_unstable();
            starts.dedup();
            let delta_pct: Vec<(u32, f64)> = starts
                .iter()
                .filter_map(|&s| Some((s, relative_change_percent(at(&mat, s)?.e_met, at(&refr, s)?.e_met))))
                .collect();
            let d: Vec<f64> = delta_pct.iter().map(|x| x.1).collect();
            let (bm, br) = (best_of(&mat), best_of(&refr));
            let distinct = |list: &[&StartObservation<'_>]| {
                distinct_minima(&list.iter().filter(|o| o.valid).map(|o| o.objective).collect::<Vec<_>>(), rel_tol)
            };
            StartSpread {
                runner: runner.to_string(),
                w: f64::from_bits(wb),
                min_pct: d.iter().copied().fold(f64::NAN, f64::min),
                max_pct: d.iter().copied().fold(f64::NAN, f64::max),
                sd_pct: super::summary(&d).sd,
                distinct_material: distinct(&mat),
                distinct_reference: distinct(&refr),
                sign_robust: d.len() >= 2 && (d.iter().all(|x| *x < 0.0) || d.iter().all(|x| *x > 0.0)),
                start1: at(&mat, 1).zip(at(&refr, 1)).map(|(m, r)| (m.e_met, r.e_met)),
                best: bm.zip(br).map(|(m, r)| (m.e_met, r.e_met)),
                best_starts: (bm.map_or(0, |o| o.start), br.map_or(0, |o| o.start)),
                delta_pct,
            }
        })
        .collect()
}

/// The cohort at one W with start 1 only and with the best-J pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct CohortChange {
    pub w: f64,
    /// Runners with at least two paired starts, and those with a robust sign.
    pub n_compared: usize,
    pub n_robust: usize,
    /// Median and largest range (max − min) of ΔE_met over starts, over those runners.
    pub median_range_pct: f64,
    pub worst_range_pct: f64,
    pub start1: PairedComparison,
    pub best: PairedComparison,
}

/// Per W (ascending) the summary of [`start_spreads`]' rows.
pub fn cohort_changes(spreads: &[StartSpread]) -> Vec<CohortChange> {
    let mut ws: Vec<f64> = spreads.iter().map(|s| s.w).collect();
    ws.sort_by(f64::total_cmp);
    ws.dedup();
    ws.into_iter()
        .map(|w| {
            let at: Vec<&StartSpread> = spreads.iter().filter(|s| s.w == w).collect();
            let compared: Vec<&&StartSpread> = at.iter().filter(|s| s.delta_pct.len() >= 2).collect();
            let mut ranges: Vec<f64> = compared.iter().map(|s| s.range_pct()).collect();
            ranges.sort_by(f64::total_cmp);
            let median = match ranges.len() {
                0 => f64::NAN,
                n if n % 2 == 1 => ranges[n / 2],
                n => 0.5 * (ranges[n / 2 - 1] + ranges[n / 2]),
            };
            let cmp = |pick: fn(&StartSpread) -> Option<(f64, f64)>| {
                let (m, r): (Vec<f64>, Vec<f64>) = at.iter().filter_map(|s| pick(s)).unzip();
                compare_paired(&m, &r)
            };
            CohortChange {
                w,
                n_compared: compared.len(),
                n_robust: compared.iter().filter(|s| s.sign_robust).count(),
                median_range_pct: median,
                worst_range_pct: ranges.last().copied().unwrap_or(f64::NAN),
                start1: cmp(|s| s.start1),
                best: cmp(|s| s.best),
            }
        })
        .collect()
}

/// A row of the statistics stage's `start_spread.parquet`: one runner and W of one
/// comparison ([`StartSpread`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpreadRow {
    pub material: Material,
    pub reference: Material,
    pub runner: String,
    pub w: f64,
    pub n_starts: i64,
    pub delta_min_pct: f64,
    pub delta_max_pct: f64,
    pub delta_range_pct: f64,
    pub delta_sd_pct: f64,
    pub distinct_minima_material: i64,
    pub distinct_minima_reference: i64,
    pub sign_robust: bool,
    pub delta_start1_pct: f64,
    pub delta_best_pct: f64,
    pub best_start_material: i64,
    pub best_start_reference: i64,
}

impl SpreadRow {
    pub fn new(material: &Material, reference: &Material, s: &StartSpread) -> Self {
        SpreadRow {
            material: material.clone(),
            reference: reference.clone(),
            runner: s.runner.clone(),
            w: s.w,
            n_starts: s.delta_pct.len() as i64,
            delta_min_pct: s.min_pct,
            delta_max_pct: s.max_pct,
            delta_range_pct: s.range_pct(),
            delta_sd_pct: s.sd_pct,
            distinct_minima_material: s.distinct_material as i64,
            distinct_minima_reference: s.distinct_reference as i64,
            sign_robust: s.sign_robust,
            delta_start1_pct: StartSpread::delta_of(s.start1),
            delta_best_pct: StartSpread::delta_of(s.best),
            best_start_material: i64::from(s.best_starts.0),
            best_start_reference: i64::from(s.best_starts.1),
        }
    }
}

/// A row of `multistart.parquet`: one W of one comparison ([`CohortChange`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultistartRow {
    pub material: Material,
    pub reference: Material,
    pub w: f64,
    pub starts: i64,
    pub n_compared: i64,
    pub n_robust: i64,
    pub share_robust: f64,
    pub median_range_pct: f64,
    pub worst_range_pct: f64,
    pub start1_n: i64,
    pub start1_mean_pct: f64,
    pub start1_sd_pct: f64,
    pub start1_p_lower: f64,
    pub best_n: i64,
    pub best_mean_pct: f64,
    pub best_sd_pct: f64,
    pub best_p_lower: f64,
}

impl MultistartRow {
    pub fn new(material: &Material, reference: &Material, starts: u32, c: &CohortChange) -> Self {
        let p = |x: &PairedComparison| x.test.map_or(f64::NAN, |t| t.p_less);
        MultistartRow {
            material: material.clone(),
            reference: reference.clone(),
            w: c.w,
            starts: i64::from(starts),
            n_compared: c.n_compared as i64,
            n_robust: c.n_robust as i64,
            share_robust: if c.n_compared > 0 { c.n_robust as f64 / c.n_compared as f64 } else { f64::NAN },
            median_range_pct: c.median_range_pct,
            worst_range_pct: c.worst_range_pct,
            start1_n: c.start1.delta_pct.len() as i64,
            start1_mean_pct: c.start1.delta.mean,
            start1_sd_pct: c.start1.delta.sd,
            start1_p_lower: p(&c.start1),
            best_n: c.best.delta_pct.len() as i64,
            best_mean_pct: c.best.delta.mean,
            best_sd_pct: c.best.delta.sd,
            best_p_lower: p(&c.best),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    fn cand(problem: &'static str, start: u32, valid: bool, objective: f64) -> Candidate<&'static str> {
        Candidate { problem, start, valid, objective }
    }

    #[test]
    fn best_j_is_the_lowest_valid_objective_per_material() {
        let c = [
            cand("soft", 1, true, 7.02),
            cand("control", 1, true, 7.10),
            cand("soft", 2, true, 6.98),
            cand("control", 2, false, 6.50), // invalid: never chosen over a valid one
            cand("soft", 3, true, 7.30),
            cand("control", 3, true, 7.05),
            cand("other", 2, false, 1.0),
            cand("other", 1, false, 2.0),
            cand("tie", 2, true, 5.0),
            cand("tie", 1, true, 5.0),
        ];
        let b = best_objective(&c);
        assert_eq!(b["soft"], 2, "soft: start 2 has the lowest J");
        assert_eq!(b["control"], 5, "control: start 3 is the lowest valid J");
        assert_eq!(c[b["other"]].start, 1, "no valid start: start 1");
        assert_eq!(c[b["tie"]].start, 1, "a tie keeps the lower start");
        // The order of the candidates does not matter.
        let mut rev = c.to_vec();
        rev.reverse();
        let br = best_objective(&rev);
        for k in ["soft", "control", "other", "tie"] {
            assert_eq!(rev[br[k]], c[b[k]], "{k}");
        }
    }

    #[test]
    fn distinct_minima_split_where_j_differs_by_more_than_the_tolerance() {
        assert_eq!(distinct_minima(&[], 5e-4), 0);
        assert_eq!(distinct_minima(&[7.0, 7.0001, 6.9999], 5e-4), 1);
        assert_eq!(distinct_minima(&[7.0, 7.1, 7.0001, 7.2], 5e-4), 3);
        assert_eq!(distinct_minima(&[7.0, 7.1, f64::NAN], 1e-2), 2);
    }

    fn o(runner: &str, w: f64, arm: Arm, start: u32, valid: bool, objective: f64, e_met: f64) -> StartObservation<'_> {
        StartObservation { runner, w, arm, start, valid, objective, e_met }
    }

    #[test]
    #[rustfmt::skip] // one start of both arms per line
    fn spreads_pair_by_start_and_take_each_materials_best_j() {
        use Arm::{Material as M, Reference as R};
        let obs = [
            // runner a: starts 1-3, sign changes at start 3; best J: material start 2, reference start 1
            o("a", 100.0, M, 1, true, 7.0, 3.96), o("a", 100.0, R, 1, true, 7.1, 4.0),
            o("a", 100.0, M, 2, true, 6.9, 3.92), o("a", 100.0, R, 2, true, 7.2, 4.0),
            o("a", 100.0, M, 3, true, 7.3, 4.04), o("a", 100.0, R, 3, true, 7.3, 4.0),
            // runner b: the reference of start 2 failed, so start 2 is not paired
            o("b", 100.0, M, 1, true, 7.0, 3.9), o("b", 100.0, R, 1, true, 7.0, 4.0),
            o("b", 100.0, M, 2, true, 7.0, 3.8), o("b", 100.0, R, 2, false, 6.0, 3.0),
            o("b", 100.0, M, 3, true, 7.0, 3.95), o("b", 100.0, R, 3, true, 7.0, 4.0),
        ];
        let s = start_spreads(&obs, 5e-4);
        assert_eq!(s.len(), 2);
        let (a, b) = (&s[0], &s[1]);
        assert_eq!(a.delta_pct.iter().map(|d| d.0).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert!((a.min_pct + 2.0).abs() < 1e-9 && (a.max_pct - 1.0).abs() < 1e-9);
        assert!(!a.sign_robust && a.sign_changes());
        assert_eq!((a.distinct_material, a.distinct_reference), (3, 3));
        assert_eq!(a.best, Some((3.92, 4.0)));
        assert_eq!(a.best_starts, (2, 1));
        assert_eq!(b.delta_pct.iter().map(|d| d.0).collect::<Vec<_>>(), vec![1, 3]);
        assert!(b.sign_robust);
        assert_eq!(b.distinct_material, 1);
        let c = cohort_changes(&s);
        assert_eq!((c.len(), c[0].n_compared, c[0].n_robust), (1, 2, 1));
        assert_eq!(c[0].start1.delta_pct.len(), 2);
        assert!((c[0].worst_range_pct - 3.0).abs() < 1e-9);
        assert_eq!(c[0].best.delta_pct[0], relative_change_percent(3.92, 4.0));
        let (m, r) = (Material::soft(), Material::control());
        assert_round_trip(&s.iter().map(|x| SpreadRow::new(&m, &r, x)).collect::<Vec<_>>());
        assert_round_trip(&[MultistartRow::new(&m, &r, 3, &c[0])]);
    }
}
