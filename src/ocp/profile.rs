//! The solver profile of a set of solved items (issue 15): where the wall time of
//! the solves went, by kind of problem (a subject's generic solution, a chain's
//! first W from it, a warm-started further W) and by component (our callbacks,
//! MUMPS as timed by IPOPT, the rest of IPOPT), with the polish apart, and by the
//! effort weight W of the chains' problems (which W a study's time goes to).

use super::continuation::{ItemProfile, PhaseTime};

/// The kind of a solved problem, by its place in the continuation (MODEL.md 8.9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
pub enum ProblemKind {
    /// A subject's generic solution (standing → running guess → first W).
    Generic,
    /// A chain's first W, from the subject's generic solution.
    ChainStart,
    /// A further W, warm-started from the previous W of the same chain.
    Warm,
}

impl ProblemKind {
    pub fn label(self) -> &'static str {
        match self {
            Self::Generic => "generic solutions",
            Self::ChainStart => "chain starts (first W)",
            Self::Warm => "warm W steps",
        }
    }
}

/// Totals of one kind of problem.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct KindTotals {
    pub problems: usize,
    /// The solves before the polish (first attempts, retries, continuation steps).
    pub solve: PhaseTime,
    pub polish: PhaseTime,
    /// Of `solve`, the cold retries ([`ItemProfile::retry`]).
    pub retry: PhaseTime,
}

/// Totals of the chains' problems at one effort weight W (chain starts and warm
/// steps alike).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WeightTotals {
    pub w: f64,
    #[serde(flatten)]
    pub totals: KindTotals,
}

/// The profile: totals per kind of problem, and of the chains' problems per W.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SolverProfile {
    pub kinds: std::collections::BTreeMap<ProblemKind, KindTotals>,
    /// In ascending W.
    pub by_weight: Vec<WeightTotals>,
}

impl KindTotals {
    fn add(&mut self, p: &ItemProfile) {
        self.problems += 1;
        self.solve = self.solve.plus(&p.solve);
        self.polish = self.polish.plus(&p.polish);
        self.retry = self.retry.plus(&p.retry);
    }
}

impl SolverProfile {
    /// A problem that is not part of a chain's W sequence (a subject's generic solution).
    pub fn add(&mut self, kind: ProblemKind, p: &ItemProfile) {
        self.kinds.entry(kind).or_default().add(p);
    }

    /// A chain's problem at effort weight `w`.
    pub fn add_chain_item(&mut self, kind: ProblemKind, w: f64, p: &ItemProfile) {
        self.add(kind, p);
        // kept in ascending W: the first entry not below w, or a new one there
        let i = self.by_weight.partition_point(|t| t.w < w);
        if self.by_weight.get(i).is_none_or(|t| t.w != w) {
            self.by_weight.insert(i, WeightTotals { w, totals: KindTotals::default() });
        }
        self.by_weight[i].totals.add(p);
    }

    /// Every solve of every kind, polish included.
    pub fn total(&self) -> PhaseTime {
        self.kinds.values().fold(PhaseTime::default(), |a, t| a.plus(&t.solve).plus(&t.polish))
    }

    /// The profile as a text table: per kind, problems, solves, iterations and wall
    /// time with its share of all solver time (and CPU time: on a loaded machine wall
    /// time includes waiting for a core), then the split of all solver time by
    /// component.
    pub fn render(&self) -> String {
        let all = self.total();
        let share = |s: f64| if all.wall_s > 0.0 { 100.0 * s / all.wall_s } else { 0.0 };
        let mut out = format!(
            "{:<24} {:>8} {:>7} {:>10} {:>9} {:>6} {:>9} {:>9}\n",
            "problems", "count", "solves", "iterations", "wall s", "share", "ms/iter", "cpu s"
        );
        let line = |label: &str, count: usize, p: &PhaseTime| {
            let per = if p.iterations > 0 { 1e3 * p.wall_s / p.iterations as f64 } else { 0.0 };
            format!(
                "{label:<24} {count:>8} {:>7} {:>10} {:>9.1} {:>5.1}% {per:>9.1} {:>9.1}\n",
                p.solves,
                p.iterations,
                p.wall_s,
                share(p.wall_s),
                p.cpu_s
            )
        };
        for (k, t) in &self.kinds {
            out += &line(k.label(), t.problems, &t.solve);
            if t.retry.solves > 0 {
                // a part of the line above, not added to the total again
                out += &line("  of which retries", t.retry.solves, &t.retry);
            }
            out += &line("  their polish", t.problems, &t.polish);
        }
        let n: usize = self.kinds.values().map(|t| t.problems).sum();
        out += &line("all", n, &all);
        if !self.by_weight.is_empty() {
            // the chains' problems again, by W: what each effort weight of the design costs
            out += "\nchains' problems by W (each with its polish and retries)\n";
            for t in &self.by_weight {
                let k = &t.totals;
                let with_polish = k.solve.plus(&k.polish);
                out += &line(&format!("W = {}", t.w), k.problems, &with_polish);
                if k.retry.solves > 0 {
                    out += &line("  of which retries", k.retry.solves, &k.retry);
                }
            }
        }
        let fact = (all.linear_system_s - all.symbolic_s - all.back_solve_s).max(0.0);
        let ipopt_rest = (all.wall_s - all.callbacks_s - all.linear_system_s).max(0.0);
        out += &format!(
            "\nAll solver time {:.1} s: our callbacks {:.1} s ({:.1} %; Hessian {:.1} s, {:.1} %), \
             IPOPT's linear-system solves {:.1} s ({:.1} %: MUMPS analysis {:.1} s, back-solves {:.1} s, \
             numeric factorizations and refinement {:.1} s), the rest of IPOPT {:.1} s ({:.1} %).\n",
            all.wall_s,
            all.callbacks_s,
            share(all.callbacks_s),
            all.hessian_s,
            share(all.hessian_s),
            all.linear_system_s,
            share(all.linear_system_s),
            all.symbolic_s,
            all.back_solve_s,
            fact,
            ipopt_rest,
            share(ipopt_rest),
        );
        if all.factorizations > 0 {
            out += &self.render_mumps_calls(&all);
        }
        out
    }

    /// MUMPS's factorizations and solves per iteration, by kind of problem and over
    /// `all` solves: more than one factorization per iteration are IPOPT's inertia
    /// corrections (a factorization with the wrong inertia, then one with a Hessian shift);
    /// and how many of the matrices were first tried with a kept shift
    /// ([`super::hessian_shift`]).
    fn render_mumps_calls(&self, all: &PhaseTime) -> String {
        let ratio = |a: u64, b: f64| if b > 0.0 { a as f64 / b } else { 0.0 };
        let line = |label: &str, p: &PhaseTime| {
            let it = p.iterations as f64;
            format!(
                "{label:<24} {:>10} {:>14.2} {:>10} {:>12.2} {:>15.1} {:>12}\n",
                p.factorizations,
                ratio(p.factorizations, it),
                p.back_solves,
                ratio(p.back_solves, it),
                ratio(p.back_solves, p.factorizations as f64),
                p.kept_shifts,
            )
        };
        let mut out = format!(
            "\nMUMPS calls (records made before they were counted add none)\n{:<24} {:>10} {:>14} {:>10} {:>12} {:>15} {:>12}\n",
            "problems", "factorize", "per iteration", "solves", "per iteration", "per factorize", "kept shifts"
        );
        for (k, t) in &self.kinds {
            out += &line(k.label(), &t.solve);
            out += &line("  their polish", &t.polish);
        }
        out += &line("all", all);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phase(wall: f64, it: usize) -> PhaseTime {
        PhaseTime {
            solves: 1,
            iterations: it,
            wall_s: wall,
            cpu_s: wall,
            callbacks_s: 0.2 * wall,
            hessian_s: 0.1 * wall,
            linear_system_s: 0.6 * wall,
            symbolic_s: 0.05 * wall,
            back_solve_s: 0.1 * wall,
            // 1.5 factorizations and 6 solves per iteration
            factorizations: 3 * it as u64 / 2,
            back_solves: 6 * it as u64,
            // a fifth of the factorizations first tried with a kept shift
            kept_shifts: 3 * it as u64 / 10,
        }
    }

    #[test]
    fn totals_add_up_by_kind_and_overall() {
        let mut p = SolverProfile::default();
        let none = PhaseTime::default();
        p.add(ProblemKind::Generic, &ItemProfile { solve: phase(2.0, 100), polish: none, retry: none });
        let start = ItemProfile { solve: phase(20.0, 400), polish: phase(1.0, 10), retry: none };
        p.add_chain_item(ProblemKind::ChainStart, 1.0, &start);
        p.add_chain_item(
            ProblemKind::Warm,
            100.0,
            &ItemProfile { solve: phase(5.0, 60), polish: phase(1.0, 8), retry: none },
        );
        // an item with a retry: its solve phase holds both attempts, the retry a part of it
        let both = phase(3.0, 50).plus(&phase(4.0, 30));
        p.add_chain_item(ProblemKind::Warm, 10.0, &ItemProfile { solve: both, polish: none, retry: phase(4.0, 30) });
        let w = p.kinds[&ProblemKind::Warm];
        assert_eq!((w.problems, w.solve.solves, w.solve.iterations, w.polish.iterations), (2, 3, 140, 8));
        assert_eq!((w.retry.solves, w.retry.iterations), (1, 30));
        // the retries are inside the solves: not counted twice
        let all = p.total();
        assert!((all.wall_s - 36.0).abs() < 1e-12);
        assert_eq!(all.iterations, 658);
        // by W: the chains' problems only (not the generic solution), in ascending W,
        // each with its polish
        let ws: Vec<(f64, usize, usize, usize)> = p
            .by_weight
            .iter()
            .map(|t| {
                (t.w, t.totals.problems, t.totals.solve.iterations + t.totals.polish.iterations, t.totals.retry.solves)
            })
            .collect();
        assert_eq!(ws, [(1.0, 1, 410, 0), (10.0, 1, 80, 1), (100.0, 1, 68, 0)]);
        let text = p.render();
        assert!(text.contains("chain starts (first W)") && text.contains("warm W steps"), "{text}");
        assert!(text.contains("All solver time 36.0 s"), "{text}");
        let retries = text.lines().find(|l| l.starts_with("  of which retries")).expect("a retry line");
        assert!(retries.contains(" 30 ") && retries.contains("4.0"), "{retries}");
        // no retry line for a kind or W without retries: the warm kind's and W = 10's
        assert_eq!(text.matches("of which retries").count(), 2, "{text}");
        let w100 = text.lines().find(|l| l.starts_with("W = 100 ")).expect("a W = 100 line");
        assert!(w100.contains(" 68 ") && w100.contains("6.0"), "{w100}");
        // MUMPS's calls: the warm steps' 140 iterations took 210 factorizations and 840
        // solves, 1.50 and 6.00 per iteration, 4.0 solves per factorization; 42 of the
        // factorizations were tried with a kept shift first.
        let calls = text.split("MUMPS calls").nth(1).expect("a MUMPS section");
        let warm = calls.lines().find(|l| l.starts_with("warm W steps")).expect("a warm line");
        let cells: Vec<&str> = warm["warm W steps".len()..].split_whitespace().collect();
        assert_eq!(cells, ["210", "1.50", "840", "6.00", "4.0", "42"], "{warm}");
        // without counts (records made before they were), no section
        let mut old = SolverProfile::default();
        let uncounted = PhaseTime { factorizations: 0, back_solves: 0, ..phase(2.0, 100) };
        old.add(ProblemKind::Generic, &ItemProfile { solve: uncounted, polish: none, retry: none });
        assert!(!old.render().contains("MUMPS calls"), "{}", old.render());
    }
}
