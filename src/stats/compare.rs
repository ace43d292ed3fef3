//! Agreement of several runs of the same problems (`midsole compare`, README
//! "Comparing runs"): does a new code version, solver setting or machine give the
//! answer of another run, once local minima are taken into account (MODEL.md 8.9)?
//!
//! The runs are read as the starts of one multi-start study ([`super::multistart`]):
//! run k is start k. Per W:
//! * **Each run's effect.** The mean and SD of ΔE_met = (E_material / E_reference
//!   − 1)·100 % (P Eqs. 7–9) over the runner's valid pairs of that run.
//! * **The best-known minima.** The same over the pairs of every problem's
//!   best-known solution: the valid one with the lowest J that any run reached
//!   ([`super::multistart::best_objective`]). Two runs can differ by more than
//!   they differ from the optimum: a run whose problems sit in higher minima is
//!   farther from the best-known effect, however close it is to another run.
//! * **Problems at the best-known minimum.** Per run, the valid solutions whose
//!   J is within `rel_tol`·|J| of the best-known one.
//!
//! And every runner × W pair whose ΔE_met in a later run differs from run 1's by
//! more than a threshold, with both materials' relative change in J (negative: the
//! later run reached a lower minimum).

use super::multistart::{Candidate, StartObservation, best_objective, cohort_changes, start_spreads};
use super::paired::Arm;
use super::{Summary, relative_change_percent, summary};
use serde::Serialize;
use std::collections::BTreeMap;

/// One W of a [`RunAgreement`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WAgreement {
    pub w: f64,
    /// ΔE_met [%] of each run over its valid pairs, in run order.
    pub runs: Vec<Summary>,
    /// ΔE_met [%] over the pairs of the best-known solutions.
    pub best: Summary,
    /// Problems (runner × arm) at this W that some run solved validly.
    pub problems: usize,
    /// Per run, how many of them it solved to the best-known minimum.
    pub at_best: Vec<usize>,
}

/// A runner × W pair whose ΔE_met differs between run 1 and a later run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MovedPair {
    /// The later run (2, 3, …).
    pub run: u32,
    pub runner: String,
    pub w: f64,
    /// ΔE_met [%] in run 1 and in `run`.
    pub first_pct: f64,
    pub run_pct: f64,
    /// Relative change of J from run 1 to `run` [%], material and reference.
    pub material_j_change_pct: f64,
    pub reference_j_change_pct: f64,
}

impl MovedPair {
    /// ΔE_met in `run` minus ΔE_met in run 1 [percentage points].
    pub fn change_pp(&self) -> f64 {
        self.run_pct - self.first_pct
    }
}

/// How several runs of the same problems agree (module doc).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunAgreement {
    pub n_runs: u32,
    /// Ascending W.
    pub per_w: Vec<WAgreement>,
    /// By run, then the largest |change| first.
    pub moved: Vec<MovedPair>,
}

/// A problem of the runs: runner, arm (true: the material), W's bits.
type Problem<'a> = (&'a str, bool, u64);

fn problem<'a>(o: &StartObservation<'a>) -> Problem<'a> {
    (o.runner, o.arm == Arm::Material, o.w.to_bits())
}

/// Compare the runs' solutions `obs` (`start` = run number, 1-based; module doc).
/// `rel_tol`: J within `rel_tol`·|J| counts as the same minimum; `moved_pp`: the
/// ΔE_met change [pp] above which a pair is listed as moved.
pub fn compare_runs(obs: &[StartObservation<'_>], rel_tol: f64, moved_pp: f64) -> RunAgreement {
    let n_runs = obs.iter().map(|o| o.start).max().unwrap_or(0);
    let spreads = start_spreads(obs, rel_tol);
    let cohort = cohort_changes(&spreads);
    // The best-known valid J of every problem: the multi-start study's selection.
    let candidates: Vec<Candidate<Problem<'_>>> = obs
        .iter()
        .map(|o| Candidate { problem: problem(o), start: o.start, valid: o.valid, objective: o.objective })
        .collect();
    let best_j: BTreeMap<Problem<'_>, f64> = best_objective(&candidates)
        .into_iter()
        .filter(|&(_, i)| candidates[i].valid)
        .map(|(p, i)| (p, candidates[i].objective))
        .collect();
    let per_w = cohort
        .iter()
        .map(|c| {
            let at_w = |o: &&StartObservation<'_>| o.w == c.w;
            let runs = (1..=n_runs)
                .map(|k| {
                    let d: Vec<f64> = spreads
                        .iter()
                        .filter(|s| s.w == c.w)
                        .filter_map(|s| s.delta_pct.iter().find(|(run, _)| *run == k).map(|x| x.1))
                        .collect();
                    summary(&d)
                })
                .collect();
            let at_best = (1..=n_runs)
                .map(|k| {
                    obs.iter()
                        .filter(at_w)
                        .filter(|o| o.start == k && o.valid)
                        .filter(|o| (o.objective - best_j[&problem(o)]).abs() <= rel_tol * o.objective.abs())
                        .count()
                })
                .collect();
            WAgreement {
                w: c.w,
                runs,
                best: c.best.delta,
                problems: best_j.keys().filter(|p| p.2 == c.w.to_bits()).count(),
                at_best,
            }
        })
        .collect();
    // J of every valid solution, to show how far a moved pair's minima moved.
    let j_of: BTreeMap<(Problem<'_>, u32), f64> =
        obs.iter().filter(|o| o.valid).map(|o| ((problem(o), o.start), o.objective)).collect();
    let change = |runner: &str, material: bool, w: f64, k: u32| -> f64 {
        let p = (runner, material, w.to_bits());
        match (j_of.get(&(p, 1)), j_of.get(&(p, k))) {
            (Some(first), Some(run)) => relative_change_percent(*run, *first),
            _ => f64::NAN,
        }
    };
    let mut moved = Vec::new();
    for s in &spreads {
        let Some(&(_, first)) = s.delta_pct.iter().find(|(run, _)| *run == 1) else { continue };
        for &(k, d) in s.delta_pct.iter().filter(|(run, _)| *run > 1) {
            if (d - first).abs() > moved_pp {
                moved.push(MovedPair {
                    run: k,
                    runner: s.runner.clone(),
                    w: s.w,
                    first_pct: first,
                    run_pct: d,
                    material_j_change_pct: change(&s.runner, true, s.w, k),
                    reference_j_change_pct: change(&s.runner, false, s.w, k),
                });
            }
        }
    }
    moved.sort_by(|a, b| a.run.cmp(&b.run).then(b.change_pp().abs().total_cmp(&a.change_pp().abs())));
    RunAgreement { n_runs, per_w, moved }
}

impl RunAgreement {
    /// The text `midsole compare` prints; `labels[k]` names run k + 1.
    pub fn render(&self, labels: &[String], material: &str, reference: &str, rel_tol: f64, moved_pp: f64) -> String {
        let mut s = String::new();
        for (k, l) in labels.iter().enumerate() {
            s += &format!("run {}: {l}\n", k + 1);
        }
        s += &format!(
            "\nΔE_met ({material} vs {reference}) [%], mean ± SD over the runners (pairs); the best-known minima: \
             every problem's valid solution with the lowest J of all runs\n"
        );
        let head: Vec<String> = (1..=self.n_runs).map(|k| format!("run {k}")).collect();
        s += &format!("| W | {} | best-known minima |\n", head.join(" | "));
        s += &format!("|---|{}---|\n", "---|".repeat(self.n_runs as usize));
        let cell = |x: &Summary| format!("{:.3} ± {:.3} ({})", x.mean, x.sd, x.n);
        for w in &self.per_w {
            let runs: Vec<String> = w.runs.iter().map(cell).collect();
            s += &format!("| {} | {} | {} |\n", w.w, runs.join(" | "), cell(&w.best));
        }
        s += "\nEach run's mean minus the best-known minima's mean [pp]\n";
        s += &format!("| W | {} |\n|---|{}\n", head.join(" | "), "---|".repeat(self.n_runs as usize));
        for w in &self.per_w {
            let d: Vec<String> = w.runs.iter().map(|x| format!("{:+.3}", x.mean - w.best.mean)).collect();
            s += &format!("| {} | {} |\n", w.w, d.join(" | "));
        }
        s += &format!("\nProblems solved to the best-known minimum (J within {rel_tol:e} relative)\n");
        s += &format!("| W | problems | {} |\n|---|---|{}\n", head.join(" | "), "---|".repeat(self.n_runs as usize));
        for w in &self.per_w {
            let a: Vec<String> = w.at_best.iter().map(|n| n.to_string()).collect();
            s += &format!("| {} | {} | {} |\n", w.w, w.problems, a.join(" | "));
        }
        s += &format!(
            "\nRunner × W pairs whose ΔE_met differs from run 1's by more than {moved_pp} pp: {} \
             (J change: negative means a lower minimum than run 1's)\n",
            self.moved.len()
        );
        if !self.moved.is_empty() {
            s += &format!(
                "| run | runner, W | run 1 | run | change | {material} J | {reference} J |\n|---|---|---|---|---|---|---|\n"
            );
            for m in &self.moved {
                s += &format!(
                    "| {} | {}, W = {} | {:.3} % | {:.3} % | {:+.3} pp | {:+.4} % | {:+.4} % |\n",
                    m.run,
                    m.runner,
                    m.w,
                    m.first_pct,
                    m.run_pct,
                    m.change_pp(),
                    m.material_j_change_pct,
                    m.reference_j_change_pct
                );
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(run: u32, runner: &'static str, arm: Arm, objective: f64, e_met: f64) -> StartObservation<'static> {
        StartObservation { runner, w: 10.0, arm, start: run, valid: true, objective, e_met }
    }

    /// Two runs of two runners: run 2 finds a lower reference minimum for runner B
    /// (its ΔE_met changes), runner A is the same in both.
    fn two_runs() -> Vec<StartObservation<'static>> {
        vec![
            o(1, "A", Arm::Material, 1.0, 3.96),
            o(1, "A", Arm::Reference, 1.1, 4.0),
            o(2, "A", Arm::Material, 1.0, 3.96),
            o(2, "A", Arm::Reference, 1.1, 4.0),
            o(1, "B", Arm::Material, 2.0, 3.9),
            o(1, "B", Arm::Reference, 2.2, 4.1),
            o(2, "B", Arm::Material, 2.0, 3.9),
            o(2, "B", Arm::Reference, 2.1, 3.95),
        ]
    }

    #[test]
    fn the_best_known_minima_take_the_lower_j_of_each_problem() {
        let a = compare_runs(&two_runs(), 1e-9, 0.005);
        assert_eq!(a.n_runs, 2);
        let w = &a.per_w[0];
        let (da, db1, db2) =
            ((3.96f64 / 4.0 - 1.0) * 100.0, (3.9f64 / 4.1 - 1.0) * 100.0, (3.9f64 / 3.95 - 1.0) * 100.0);
        assert!((w.runs[0].mean - 0.5 * (da + db1)).abs() < 1e-12);
        assert!((w.runs[1].mean - 0.5 * (da + db2)).abs() < 1e-12);
        // B's reference is best in run 2 (J 2.1 < 2.2): the best-known mean is run 2's.
        assert!((w.best.mean - w.runs[1].mean).abs() < 1e-12);
        assert_eq!(w.problems, 4);
        assert_eq!(w.at_best, vec![3, 4]);
        assert_eq!(a.moved.len(), 1);
        let m = &a.moved[0];
        assert_eq!((m.run, m.runner.as_str()), (2, "B"));
        assert!((m.change_pp() - (db2 - db1)).abs() < 1e-12);
        assert_eq!(m.material_j_change_pct, 0.0);
        assert!((m.reference_j_change_pct - (2.1 / 2.2 - 1.0) * 100.0).abs() < 1e-12);
    }

    #[test]
    fn an_invalid_solution_is_never_the_best_known_one() {
        let mut obs = two_runs();
        // Run 2's lower reference J of runner B failed its checks.
        obs[7].valid = false;
        let a = compare_runs(&obs, 1e-9, 0.005);
        let w = &a.per_w[0];
        assert!((w.best.mean - w.runs[0].mean).abs() < 1e-12);
        assert_eq!(w.runs[1].n, 1);
        assert_eq!(w.at_best, vec![4, 3]);
        assert!(a.moved.is_empty());
    }

    #[test]
    fn a_tolerance_counts_nearby_minima_as_the_same() {
        let mut obs = two_runs();
        obs[7].objective = 2.2 * (1.0 - 1e-7);
        let a = compare_runs(&obs, 1e-6, 0.005);
        assert_eq!(a.per_w[0].at_best, vec![4, 4]);
        let a = compare_runs(&obs, 1e-8, 0.005);
        assert_eq!(a.per_w[0].at_best, vec![3, 4]);
    }
}
