//! Stage `statistics`: paired comparisons of every compared material with the
//! study's reference per W (P Eqs. 7–9, one-tailed paired t-tests; the paper's
//! pair is SOFT vs CONTROL), the per-muscle table (P Tab. 3), groups by tracked
//! subject and foot-strike pattern. The statistics are `crate::stats`; this file
//! reads the metabolics tables, calls them and writes the result tables.

use super::StudyConfig;
use super::metabolics::{MeasuresRow, MuscleRow};
use super::solve::record::StartRow;
use crate::ingest::recording::Material;
use crate::model::params::{MUSCLE_NAMES, NMUS_LEG};
use crate::pipeline::{RunCtx, Stage, Table};
use crate::stats::multistart::{
    Candidate, MultistartRow, SpreadRow, StartObservation, best_objective, cohort_changes, start_spreads,
};
use crate::stats::paired::{Arm, Observation, compare_materials, compare_paired, group_summaries, pair_by_runner};
use crate::stats::results::{DeltaRow, GroupRow, Measure, MuscleTableRow, TestRow, deltas_table};
use anyhow::{Result, anyhow};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// `[statistics]` (MODEL.md 10.4–10.5).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StatisticsSection {
    /// Significance level of the one-tailed tests.
    pub alpha: f64,
}

impl Default for StatisticsSection {
    fn default() -> Self {
        StatisticsSection { alpha: 0.05 }
    }
}

impl StatisticsSection {
    /// Range: `alpha` in (0, 1).
    pub fn validate(&self) -> Result<(), super::Invalid> {
        super::open_unit("alpha", self.alpha)
    }
}

/// The value of a compared measure in a measures row.
fn compared_value(row: &MeasuresRow, m: Measure) -> f64 {
    match m {
        Measure::EMus => row.e_mus,
        Measure::EMech => row.e_mech_w,
        Measure::EMet => row.e_met_j_per_kg_m,
        Measure::EnergyLoss => row.energy_loss_j,
        Measure::PeakKneeMoment => row.peak_knee_extension_moment_nm,
    }
}

/// Per-muscle quantities of P Tab. 3 (values of the `quantity` column).
pub const MUSCLE_QUANTITIES: [&str; 3] = ["mean_activation", "e_mech_w", "e_met_j_per_kg_m"];

fn muscle_quantity(row: &MuscleRow, q: usize) -> f64 {
    [row.mean_activation, row.e_mech_w, row.e_met_j_per_kg_m][q]
}

/// The arms of one comparison: `material` against `reference`.
#[derive(Debug, Clone, Copy)]
struct Comparison<'a> {
    material: &'a Material,
    reference: &'a Material,
}

impl Comparison<'_> {
    fn arm_of(&self, m: &Material) -> Option<Arm> {
        Arm::of(m, self.material, self.reference)
    }
}

/// Deltas and tests of every W and compared measure of one comparison.
fn paired_tables(
    cmp: Comparison<'_>,
    measures: &[MeasuresRow],
    strike: &BTreeMap<String, String>,
    alpha: f64,
) -> (Vec<DeltaRow>, Vec<TestRow>) {
    let obs: Vec<Observation<'_>> = measures
        .iter()
        .map(|m| Observation { runner: &m.runner, w: m.w, arm: cmp.arm_of(&m.material), valid: m.success })
        .collect();
    let (mut deltas, mut tests) = (Vec::new(), Vec::new());
    for at in pair_by_runner(&obs) {
        let first = deltas.len();
        for p in &at.pairs {
            deltas.push(DeltaRow {
                material: cmp.material.clone(),
                reference: cmp.reference.clone(),
                runner: p.runner.clone(),
                subject: measures[p.material].subject,
                foot_strike_right: strike.get(&p.runner).cloned().unwrap_or_default(),
                w: at.w,
                delta_pct: [f64::NAN; Measure::ALL.len()],
            });
        }
        for m in Measure::ALL {
            let mat: Vec<f64> = at.pairs.iter().map(|p| compared_value(&measures[p.material], m)).collect();
            let refr: Vec<f64> = at.pairs.iter().map(|p| compared_value(&measures[p.reference], m)).collect();
            let c = compare_paired(&mat, &refr);
            for (row, d) in deltas[first..].iter_mut().zip(&c.delta_pct) {
                row.delta_pct[m.index()] = *d;
            }
            let p_lower = c.test.map_or(f64::NAN, |t| t.p_less);
            tests.push(TestRow {
                material: cmp.material.clone(),
                reference: cmp.reference.clone(),
                w: at.w,
                measure: m,
                n_pairs: at.pairs.len() as i64,
                n_excluded: at.excluded as i64,
                mean_delta_pct: c.delta.mean,
                sd_delta_pct: c.delta.sd,
                t: c.test.map_or(f64::NAN, |t| t.t),
                df: c.test.map_or(f64::NAN, |t| t.df),
                p_lower,
                p_higher: c.test.map_or(f64::NAN, |t| t.p_greater),
                n_lower: c.n_lower as i64,
                mean_material: c.material.mean,
                mean_reference: c.reference.mean,
                significant: p_lower < alpha,
            });
        }
    }
    (deltas, tests)
}

/// P Tab. 3: per muscle, quantity and W, both materials over the validly paired
/// runners and the two one-tailed tests. Rows ordered by W, muscle, quantity.
fn muscle_table(cmp: Comparison<'_>, muscles: &[MuscleRow], deltas: &[DeltaRow]) -> Vec<MuscleTableRow> {
    let ok_pair: BTreeSet<(u64, &str)> = deltas.iter().map(|d| (d.w.to_bits(), d.runner.as_str())).collect();
    let order: BTreeMap<&str, usize> =
        MUSCLE_NAMES[..NMUS_LEG].iter().enumerate().map(|(i, n)| (n.trim_end_matches("_r"), i)).collect();
    type Samples = Vec<(String, f64)>;
    let mut cells: BTreeMap<(u64, usize), (Samples, Samples)> = BTreeMap::new();
    for q in 0..MUSCLE_QUANTITIES.len() {
        for r in muscles.iter().filter(|r| ok_pair.contains(&(r.w.to_bits(), r.runner.as_str()))) {
            let k = *order.get(r.muscle.as_str()).unwrap_or(&99) * MUSCLE_QUANTITIES.len() + q;
            let e = cells.entry((r.w.to_bits(), k)).or_default();
            let v = (r.runner.clone(), muscle_quantity(r, q));
            match cmp.arm_of(&r.material) {
                Some(Arm::Material) => e.0.push(v),
                Some(Arm::Reference) => e.1.push(v),
                None => {}
            }
        }
    }
    cells
        .into_iter()
        .map(|((wb, k), (s, c))| {
            let m = compare_materials(s, c);
            let nq = MUSCLE_QUANTITIES.len();
            MuscleTableRow {
                material: cmp.material.clone(),
                reference: cmp.reference.clone(),
                w: f64::from_bits(wb),
                muscle: MUSCLE_NAMES[(k / nq).min(NMUS_LEG - 1)].trim_end_matches("_r").to_string(),
                quantity: MUSCLE_QUANTITIES[k % nq].to_string(),
                material_mean: m.material.mean,
                material_sd: m.material.sd,
                reference_mean: m.reference.mean,
                reference_sd: m.reference.sd,
                p_material_lower: m.test.map_or(f64::NAN, |t| t.p_less),
                p_reference_lower: m.test.map_or(f64::NAN, |t| t.p_greater),
            }
        })
        .collect()
}

/// ΔE_met by tracked subject and by foot-strike pattern, per W (the deltas of
/// one comparison).
fn group_table(cmp: Comparison<'_>, deltas: &[DeltaRow]) -> Vec<GroupRow> {
    let keyed = deltas.iter().flat_map(|d| {
        let de = d.delta_pct[Measure::EMet.index()];
        [
            ((d.w.to_bits(), "subject".to_string(), format!("S{:03}", d.subject)), de),
            ((d.w.to_bits(), "foot_strike".to_string(), d.foot_strike_right.clone()), de),
        ]
    });
    group_summaries(keyed)
        .into_iter()
        .map(|((wb, by, group), g)| GroupRow {
            material: cmp.material.clone(),
            w: f64::from_bits(wb),
            group_by: by,
            group,
            n: g.summary.n as i64,
            mean_delta_e_met_pct: g.summary.mean,
            sd_delta_e_met_pct: g.summary.sd,
            n_lower: g.n_negative as i64,
        })
        .collect()
}

/// What a multi-start study (`[solve] starts` > 1, issue 18) adds: the best-J
/// measures rows (the study's answer, one per runner, material and W), the
/// per-runner spreads over the starts and the per-W summaries of every comparison.
struct MultistartTables {
    best: Vec<MeasuresRow>,
    spreads: Vec<SpreadRow>,
    summary: Vec<MultistartRow>,
}

fn multistart_tables(config: &StudyConfig, met: &crate::pipeline::Artifact) -> Result<MultistartTables> {
    let starts: Vec<StartRow> = met.table("starts")?.rows()?;
    let all: Vec<MeasuresRow> = met.table("start_measures")?.rows()?;
    let start_of: BTreeMap<&str, u32> = starts.iter().map(|r| (r.item_key.as_str(), r.start as u32)).collect();
    let start = |m: &MeasuresRow| -> Result<u32> {
        start_of
            .get(m.item_key.as_str())
            .copied()
            .ok_or_else(|| anyhow!("item {} is not in the starts table", m.item_key))
    };
    let mut candidates = Vec::with_capacity(all.len());
    for m in &all {
        let problem = (m.runner.clone(), m.material.clone(), m.w.to_bits());
        candidates.push(Candidate { problem, start: start(m)?, valid: m.success, objective: m.objective });
    }
    let best = best_objective(&candidates).values().map(|&i| all[i].clone()).collect();
    let (mut spreads, mut summary) = (Vec::new(), Vec::new());
    let reference = &config.solve.reference;
    for material in config.solve.materials.iter().filter(|m| *m != reference) {
        let cmp = Comparison { material, reference };
        let mut obs = Vec::new();
        for (m, c) in all.iter().zip(&candidates) {
            if let Some(arm) = cmp.arm_of(&m.material) {
                obs.push(StartObservation {
                    runner: &m.runner,
                    w: m.w,
                    arm,
                    start: c.start,
                    valid: m.success,
                    objective: m.objective,
                    e_met: m.e_met_j_per_kg_m,
                });
            }
        }
        // Distinct minima: J differing by more than the solver tolerance (relative).
        let s = start_spreads(&obs, config.solve.tol);
        summary
            .extend(cohort_changes(&s).iter().map(|c| MultistartRow::new(material, reference, config.solve.starts, c)));
        spreads.extend(s.iter().map(|x| SpreadRow::new(material, reference, x)));
    }
    Ok(MultistartTables { best, spreads, summary })
}

/// Stage `statistics`.
pub struct Statistics;

impl Stage<StudyConfig> for Statistics {
    fn name(&self) -> &'static str {
        "statistics"
    }
    fn version(&self) -> &'static str {
        "2"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["cohort", "metabolics"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &StudyConfig) -> Result<()> {
        let cfg = &config.statistics;
        let strike: BTreeMap<String, String> = super::cohort::runners(ctx.input("cohort")?)?
            .into_iter()
            .map(|r| (r.runner, r.foot_strike_right))
            .collect();
        let met = ctx.input("metabolics")?;
        let mut measures: Vec<MeasuresRow> = met.table("measures")?.rows()?;
        // With several starts the comparisons use each problem's best-J solution
        // (the per-muscle table keeps start 1's muscles of the pairs compared).
        let multistart = (config.solve.starts > 1).then(|| multistart_tables(config, met)).transpose()?;
        if let Some(m) = &multistart {
            measures = m.best.clone();
        }
        let muscles: Vec<MuscleRow> = met.table("muscles")?.rows()?;
        let reference = &config.solve.reference;
        let (mut deltas, mut tests, mut muscle_rows, mut groups) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        // Every compared material against the reference, in the study's order.
        for material in config.solve.materials.iter().filter(|m| *m != reference) {
            let cmp = Comparison { material, reference };
            let (d, t) = paired_tables(cmp, &measures, &strike, cfg.alpha);
            muscle_rows.extend(muscle_table(cmp, &muscles, &d));
            groups.extend(group_table(cmp, &d));
            deltas.extend(d);
            tests.extend(t);
        }
        ctx.out.write_table("deltas", &deltas_table(&deltas))?;
        let t = Table::from_rows(&tests)?
            .with_meta("test", "one-tailed paired t-test, D = material - reference, p = F_t(df)(t) (MODEL.md 10.5)")
            .with_meta("alpha", format!("{:?}", cfg.alpha));
        ctx.out.write_table("tests", &t)?;
        let t =
            Table::from_rows(&muscle_rows)?.with_meta("test", "two one-tailed paired t-tests (MODEL.md 10.5 proposal)");
        ctx.out.write_table("muscle_table", &t)?;
        ctx.out.write_table("groups", &Table::from_rows(&groups)?)?;
        if let Some(m) = multistart {
            let t = Table::from_rows(&m.spreads)?.with_meta(
                "distinct_minima",
                format!("J differing by more than tol = {:?} relative", config.solve.tol),
            );
            ctx.out.write_table("start_spread", &t)?;
            ctx.out.write_table("multistart", &Table::from_rows(&m.summary)?)?;
        }
        Ok(())
    }
}
