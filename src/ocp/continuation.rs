//! The W continuation of the running problem and the policy around each of its
//! solves (MODEL.md 8.9–8.10):
//!
//! * the generic solution of a subject: a standing solution, a running guess from
//!   it and the tracked angles, solved cold at the first W (MODEL.md 8.9);
//! * each W of a chain warm-started (primal and dual values) from the previous
//!   successful solution, the first from the generic solution (MODEL.md 8.9 (c)); a
//!   chain of any other material than the generic solution's starts each W from that
//!   material's solution of the runner at the same W instead, the shared start, so that
//!   every material of a runner is solved along one path (MODEL.md 8.9 (d), solve
//!   versions 13 and 14: [`ChainCache::shared_start`], [`shared_start_material`]), after
//!   the first W moved by the material's difference at the previous W (version 15:
//!   [`material_step_start`]);
//! * one cold limited-memory retry of a failed or flagged solve from the same
//!   primal point (MODEL.md 8.9: "Optimal Solution Found is not enough");
//! * the exact-Hessian polish of an accepted solution (MODEL.md 8.10: "converge
//!   tightly before computing costs").
//!
//! Nothing here knows about storage: the caller's [`ChainCache`] says which
//! solutions already exist, stores new ones and turns a stored solution back
//! into a warm start, so a resumed chain continues exactly as an uninterrupted one.

use super::collocation::Bounds;
use super::collocation::{ProblemSpec, gait_bounds};
use super::guess::{
    RunningGuessOptions, StandingHooks, StandingOptions, StandingSolution, running_guess, solve_standing,
};
use super::layout::Trajectory;
use super::solver::{HessianMode, MuStrategy, SolveReport, SolverOptions, Status};
use super::tracking::TrackingData;
use super::{InitialGuess, RunningSolution, SolutionCheck, check_solution, solve_running};
use crate::model::{ImplicitDynamics, Model};
use anyhow::Result;

/// Iteration budget of the retry of a valid but flagged solution: it is already a
/// local optimum, the retry only looks for a neighbouring one.
pub const FLAG_RETRY_MAX_ITER: i32 = 1000;

/// Options for a warm-started solve of the continuation (MODEL.md 8.9 (c)):
/// start from the previous multipliers (`warm_start_init_point`), a small
/// initial barrier parameter and small bound push/fraction so that IPOPT does
/// not move the previous solution away from its bounds (which can make it hop
/// to a neighbouring minimum, MODEL.md 8.9). A warm start takes its push from
/// IPOPT's `warm_start_*` options, not from `bound_push`/`bound_frac` (until solve
/// version 7 the 1e-6 here had no effect and IPOPT pushed by its default 1e-3).
pub fn warm_start_options(base: &SolverOptions) -> SolverOptions {
    SolverOptions {
        warm_start: true,
        mu_init: Some(1e-4),
        bound_push: 1e-6,
        bound_frac: 1e-6,
        warm_start_push: Some(1e-6),
        ..base.clone()
    }
}

/// The options of a chain's solves (its start and the start's exact finish, the warm W
/// steps, the polishes, the retries: [`ContinuationOptions::base`]) from those of the
/// subject's generic solution: each step from one solve of the factored primal-dual
/// system, without IPOPT's residual check and iterative refinement, two MUMPS solves per
/// iteration instead of about five (issue 15, solve version 11; README, *Session 26*).
/// The generic solution keeps the refinement: far from any optimum it guards the
/// steps, and every chain of the subject starts from that one solution. Unrefined, subject
/// 3's ended in a higher minimum (J 1.2037 → 1.2275) and all 80 of its chain problems
/// moved, for 4 % of the solver time. A solve to tol 1e-10 that stops short is repeated
/// with the refinement (`solve_tight`).
///
/// Since solve version 12 the chain's solves also keep the Hessian shift from one
/// primal-dual matrix to the next ([`super::hessian_shift`]): a third of the warm W steps'
/// factorizations had been refused for their inertia (README, *Session 27*). The generic
/// solution keeps IPOPT's inertia correction, for the reason above.
pub fn chain_solver(generic: &SolverOptions) -> SolverOptions {
    SolverOptions { fast_step_computation: true, keep_hessian_shift: true, ..generic.clone() }
}

/// Options of the exact-Hessian polish of a converged solution (MODEL.md 8.10:
/// "converge tightly before computing costs"): warm start, monotone μ with
/// μ_init = bound_push = bound_frac = 1e-9, tol 1e-10. It takes 6–8 iterations
/// and does not move J measurably, but removes the 0.3–0.8 % scatter of
/// solutions stopped at tol 5e-4 (MODEL.md 8.9).
pub fn polish_options(base: &SolverOptions) -> SolverOptions {
    SolverOptions {
        hessian: HessianMode::Exact,
        tol: POLISH_TOL,
        mu_strategy: MuStrategy::Monotone,
        mu_init: Some(1e-9),
        bound_push: 1e-9,
        bound_frac: 1e-9,
        warm_start: true,
        warm_start_push: Some(1e-9),
        max_iter: 200,
        ..base.clone()
    }
}

/// Tolerance of the polish (MODEL.md 8.10), also that of a chain start's
/// exact-Hessian finish ([`ContinuationOptions::start_handover`]).
pub const POLISH_TOL: f64 = 1e-10;

/// Solver settings of a continuation (MODEL.md 8.9–8.10).
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuationOptions {
    /// Cold solves: the generic solution and the retries.
    pub base: SolverOptions,
    /// Hessian of the warm starts from the previous W of the same chain.
    pub hessian: HessianMode,
    /// Hessian of a chain's first solve, from the subject's generic solution.
    pub start_hessian: HessianMode,
    /// Iteration limit of the exact-Hessian warm starts: one that does not converge
    /// in tens of iterations is cut short and retried cold instead.
    pub warm_max_iter: i32,
    /// Polish every accepted solution (MODEL.md 8.10).
    pub polish: bool,
    /// L-BFGS iterations of a chain start (`start_hessian` limited-memory) before it
    /// hands over to exact-Hessian iterations from wherever it got, warm-started
    /// and run to the polish tolerance ([`Self::finish`]); `None` runs L-BFGS to
    /// convergence. Issue 15: L-BFGS gets near a runner's minimum in about a hundred
    /// iterations and then crawls (300–550 iterations in all), while exact Newton
    /// steps from the generic solution itself stall (README, Levers tried). On
    /// subject 1's randomized runners M02–M09, 100 L-BFGS + 42–119 exact iterations
    /// reached the same minima in 110 s instead of 164 s (polish included); over the
    /// default study the chain starts took ×0.70 the time.
    pub start_handover: Option<i32>,
}

impl ContinuationOptions {
    /// Options of the warm-started continuation steps (W_k from W_{k−1}).
    pub fn warm(&self) -> SolverOptions {
        self.warm_with(self.hessian)
    }
    /// Options of a chain's first solve (from the generic solution); an L-BFGS
    /// start stops after [`Self::start_handover`] iterations, if set.
    pub fn start(&self) -> SolverOptions {
        let o = self.warm_with(self.start_hessian);
        match self.start_handover {
            Some(k) if self.start_hessian == HessianMode::LimitedMemory => {
                SolverOptions { max_iter: k.min(o.max_iter), ..o }
            }
            _ => o,
        }
    }
    fn warm_with(&self, hessian: HessianMode) -> SolverOptions {
        let max_iter =
            if hessian == HessianMode::Exact { self.warm_max_iter.min(self.base.max_iter) } else { self.base.max_iter };
        warm_start_options(&SolverOptions { hessian, max_iter, ..self.base.clone() })
    }
    /// Options of the exact-Hessian finish of a chain start cut short after
    /// [`Self::start_handover`] L-BFGS iterations: a warm step ([`Self::warm`]) to
    /// the polish tolerance, since stopping it at `tol` would leave the polish
    /// most of the work (measured: up to 118 polish iterations after it).
    pub fn finish(&self) -> SolverOptions {
        SolverOptions { tol: POLISH_TOL, ..self.warm() }
    }
    /// Options of the cold retry; a valid (only flagged) first attempt gets a
    /// bounded budget ([`FLAG_RETRY_MAX_ITER`]).
    pub fn retry(&self, first_valid: bool) -> SolverOptions {
        if first_valid {
            SolverOptions { max_iter: self.base.max_iter.min(FLAG_RETRY_MAX_ITER), ..self.base.clone() }
        } else {
            self.base.clone()
        }
    }
}

/// What the retry choice looks at in one attempt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// No disqualifying issue ([`SolutionCheck::passed`]).
    pub valid: bool,
    /// No plausibility flag.
    pub unflagged: bool,
    /// J at the solution.
    pub objective: f64,
}

/// Whether the retry `b` replaces the first attempt `a` (MODEL.md 8.9): a valid
/// solution beats an invalid one, an unflagged one a flagged one; otherwise the
/// lower objective wins and a tie keeps the first attempt.
pub fn prefer_retry(a: Verdict, b: Verdict) -> bool {
    let rank = |v: Verdict| (u8::from(v.valid) << 1) | u8::from(v.unflagged);
    match rank(b).cmp(&rank(a)) {
        std::cmp::Ordering::Greater => true,
        std::cmp::Ordering::Less => false,
        std::cmp::Ordering::Equal => b.objective < a.objective,
    }
}

/// One solve and its checks (MODEL.md 8.9).
struct Attempt {
    solution: RunningSolution,
    check: SolutionCheck,
}

impl Attempt {
    fn new(solution: RunningSolution) -> Self {
        let check = check_solution(&solution, &gait_bounds());
        Attempt { solution, check }
    }
    fn verdict(&self) -> Verdict {
        Verdict {
            valid: self.check.passed(),
            unflagged: self.check.flags.is_empty(),
            objective: self.solution.terms.total(),
        }
    }
    /// Status and every issue and flag, for the notes of the other attempt.
    fn summary(&self) -> String {
        format!(
            "{} {:?}",
            self.solution.report.status_str(),
            self.check.issues.iter().chain(&self.check.flags).collect::<Vec<_>>()
        )
    }
}

/// Where the solver time of one phase of an item went: the sum over its solves
/// (issue 15's profile). Wall seconds throughout.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PhaseTime {
    pub solves: usize,
    pub iterations: usize,
    pub wall_s: f64,
    pub cpu_s: f64,
    /// In our callbacks (objective, gradient, constraints, Jacobian, Hessian).
    pub callbacks_s: f64,
    /// Of which in the exact Hessian of the Lagrangian.
    pub hessian_s: f64,
    /// In IPOPT's primal-dual system solves (MUMPS and refinement), when timed.
    pub linear_system_s: f64,
    /// Of which MUMPS's analysis and its back-solves.
    pub symbolic_s: f64,
    pub back_solve_s: f64,
    /// MUMPS's numeric factorizations (IPOPT's refused ones with the wrong inertia
    /// included) and its one-right-hand-side solves, when counted
    /// ([`super::mumps_calls`]; zero in records made before they were).
    #[serde(default)]
    pub factorizations: u64,
    #[serde(default)]
    pub back_solves: u64,
    /// Of the factorizations, the matrices first tried with a kept Hessian shift
    /// ([`super::hessian_shift`]; zero in records made before solve version 12).
    #[serde(default)]
    pub kept_shifts: u64,
}

impl PhaseTime {
    /// Add one solve's report.
    pub fn add(&mut self, r: &SolveReport) {
        self.solves += 1;
        self.iterations += r.iterations;
        self.wall_s += r.wall_time;
        self.cpu_s += r.cpu_time;
        self.callbacks_s += r.callbacks.total();
        self.hessian_s += r.callbacks.hessian.seconds;
        if let Some(t) = &r.ipopt_timing {
            self.linear_system_s += t.linear_system;
            self.symbolic_s += t.symbolic;
            self.back_solve_s += t.back_solve;
        }
        if let Some(c) = r.mumps_calls {
            self.factorizations += c.factorizations;
            self.back_solves += c.solves;
        }
        self.kept_shifts += r.kept_shifts;
    }
}

/// An item's solver time by phase: the solves that produced the accepted solution
/// and those that did not (first attempts, retries, contact-continuation steps),
/// and the polish (accepted or not).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ItemProfile {
    pub solve: PhaseTime,
    pub polish: PhaseTime,
    /// Of `solve`, the cold retry of a failed or flagged first attempt, whether it
    /// was kept or not (issue 15: in the default study the W = 1000 retries were a
    /// seventh of all iterations). Zero in records made before it was kept.
    #[serde(default)]
    pub retry: PhaseTime,
}

impl PhaseTime {
    /// The sum of two phases.
    pub fn plus(&self, o: &PhaseTime) -> PhaseTime {
        PhaseTime {
            solves: self.solves + o.solves,
            iterations: self.iterations + o.iterations,
            wall_s: self.wall_s + o.wall_s,
            cpu_s: self.cpu_s + o.cpu_s,
            callbacks_s: self.callbacks_s + o.callbacks_s,
            hessian_s: self.hessian_s + o.hessian_s,
            linear_system_s: self.linear_system_s + o.linear_system_s,
            symbolic_s: self.symbolic_s + o.symbolic_s,
            back_solve_s: self.back_solve_s + o.back_solve_s,
            factorizations: self.factorizations + o.factorizations,
            back_solves: self.back_solves + o.back_solves,
            kept_shifts: self.kept_shifts + o.kept_shifts,
        }
    }
}

impl ItemProfile {
    fn plus(&self, o: &ItemProfile) -> ItemProfile {
        ItemProfile {
            solve: self.solve.plus(&o.solve),
            polish: self.polish.plus(&o.polish),
            retry: self.retry.plus(&o.retry),
        }
    }
}

/// Iterations and status of an item's polish solve.
#[derive(Debug, Clone, PartialEq)]
pub struct PolishSummary {
    pub iterations: usize,
    pub status: String,
}

/// The accepted result of one item of a chain (or of a generic solution).
#[derive(Debug, Clone)]
pub struct ItemOutcome {
    /// The solution to keep: the accepted attempt, polished when the polish passed.
    pub solution: RunningSolution,
    /// Checks of `solution`.
    pub check: SolutionCheck,
    /// IPOPT status and iterations of the accepted attempt (before any polish).
    pub status: String,
    pub iterations: usize,
    /// The accepted attempt passed every disqualifying check.
    pub valid: bool,
    /// Failed checks of the accepted attempt, then notes on the other attempt
    /// ("first attempt: …", "retry (cold) not better: …", "polish rejected: …").
    pub issues: Vec<String>,
    /// 1, or 2 after a retry.
    pub attempts: usize,
    /// What the accepted attempt started from.
    pub started_from: String,
    /// Wall and CPU time of every attempt and of an accepted polish [s].
    pub wall_s: f64,
    pub cpu_s: f64,
    /// The polish, when one ran (accepted or not).
    pub polish: Option<PolishSummary>,
    /// Every solve's time, by phase.
    pub profile: ItemProfile,
}

impl ItemOutcome {
    fn from_attempt(a: Attempt, attempts: usize, started_from: String) -> Self {
        let r = &a.solution.report;
        let mut profile = ItemProfile::default();
        profile.solve.add(r);
        ItemOutcome {
            profile,
            status: r.status_str().to_string(),
            iterations: r.iterations,
            wall_s: r.wall_time,
            cpu_s: r.cpu_time,
            valid: a.check.passed(),
            issues: a.check.issues.clone(),
            attempts,
            started_from,
            polish: None,
            solution: a.solution,
            check: a.check,
        }
    }
    /// The outcome of a single solve (no retry, no polish).
    pub fn single(solution: RunningSolution, started_from: &str) -> Self {
        Self::from_attempt(Attempt::new(solution), 1, started_from.to_string())
    }
    /// This outcome after `failed`, the invalid outcome of the same item from the
    /// shared start `from`: noted, its time added.
    fn after_failed_start(mut self, from: &str, failed: ItemOutcome) -> Self {
        self.issues.insert(0, format!("start from {from} ended invalid: {} {:?}", failed.status, failed.issues));
        (self.wall_s, self.cpu_s) = (self.wall_s + failed.wall_s, self.cpu_s + failed.cpu_s);
        self.profile = failed.profile.plus(&self.profile);
        self
    }
}

/// Where a chain's next solve starts.
#[derive(Debug, Clone)]
pub struct ChainStart {
    pub guess: InitialGuess,
    /// The start is the subject's generic solution (first solve of a chain), not
    /// the previous W of the same chain; it gets [`ContinuationOptions::start`].
    pub generic: bool,
    /// What it is, recorded as `started_from`.
    pub description: String,
    /// The primal point of the cold retry when it is not `guess`'s: the shared start's
    /// own solution when `guess` is that solution moved by [`material_step_start`].
    pub retry_from: Option<Trajectory>,
}

/// The problem solved along a chain, without its W.
pub struct ChainProblem<'a, D: ImplicitDynamics> {
    pub dynamics: &'a D,
    pub tracking: &'a TrackingData,
    /// N, v and w_reg; the effort weight is set per item.
    pub spec: ProblemSpec,
}

/// Solve one item of a chain from `start` (MODEL.md 8.9–8.10): a warm start, one
/// cold retry if the solution fails a check or is flagged (keeping the better of
/// the two, [`prefer_retry`]), then the polish of a valid solution, which replaces
/// it only if it passes the same checks.
pub fn solve_item<D: ImplicitDynamics>(
    problem: &ChainProblem<'_, D>,
    w: f64,
    options: &ContinuationOptions,
    start: &ChainStart,
) -> Result<ItemOutcome> {
    let (dynamics, tracking) = (problem.dynamics, problem.tracking);
    let spec = ProblemSpec { effort_weight: w, ..problem.spec.clone() };
    let opts = if start.generic { options.start() } else { options.warm() };
    let mut first_sol = solve_running(dynamics, tracking, &spec, &opts, &start.guess)?;
    let mut description = start.description.clone();
    // A chain start cut short by the handover continues with exact-Hessian steps;
    // its L-BFGS part (and an unrefined finish given up, `solve_tight`) counts towards
    // the item's time and the first attempt's iterations.
    let mut handover: Vec<SolveReport> = Vec::new();
    if start.generic
        && opts.hessian == HessianMode::LimitedMemory
        && options.start_handover.is_some()
        && first_sol.report.status == Status::MaximumIterationsExceeded
    {
        let (exact, given_up) = solve_tight(dynamics, tracking, &spec, &options.finish(), &first_sol.as_guess())?;
        description = format!("{description}, {} L-BFGS iterations then exact", first_sol.report.iterations);
        handover.push(std::mem::replace(&mut first_sol, exact).report);
        handover.extend(given_up);
    }
    let first = Attempt::new(first_sol);
    let mut out = if first.check.clean() {
        ItemOutcome::from_attempt(first, 1, description)
    } else {
        // The alternative start: the same primal point (or the solution a predicted one
        // was made from), without multipliers.
        let alt = InitialGuess::cold(start.retry_from.clone().unwrap_or_else(|| start.guess.trajectory.clone()));
        let retry_opts = options.retry(first.check.passed());
        let second = Attempt::new(solve_running(dynamics, tracking, &spec, &retry_opts, &alt)?);
        // The item's times are those of both attempts.
        let wall = first.solution.report.wall_time + second.solution.report.wall_time;
        let cpu = first.solution.report.cpu_time + second.solution.report.cpu_time;
        let mut both = PhaseTime::default();
        both.add(&first.solution.report);
        both.add(&second.solution.report);
        let mut retry = PhaseTime::default();
        retry.add(&second.solution.report);
        let mut o = if prefer_retry(first.verdict(), second.verdict()) {
            let note = format!("first attempt ({description}): {}", first.summary());
            let mut o = ItemOutcome::from_attempt(second, 2, format!("retry (cold) of {}", start.description));
            o.issues.insert(0, note);
            o
        } else {
            let note = format!("retry (cold) not better: {} J = {:.6}", second.summary(), second.verdict().objective);
            let mut o = ItemOutcome::from_attempt(first, 2, description);
            o.iterations += handover.iter().map(|r| r.iterations).sum::<usize>();
            o.issues.push(note);
            o
        };
        (o.wall_s, o.cpu_s) = (wall, cpu);
        // Both attempts' times, whichever was kept.
        o.profile.solve = both;
        o.profile.retry = retry;
        o
    };
    for r in &handover {
        if out.attempts == 1 {
            out.iterations += r.iterations;
        }
        out.wall_s += r.wall_time;
        out.cpu_s += r.cpu_time;
        out.profile.solve.add(r);
    }
    if options.polish && out.valid {
        out = polish(dynamics, tracking, &spec, &options.base, out)?;
    }
    Ok(out)
}

/// A solve to the polish tolerance (the polish, a chain start's exact finish). Steps
/// without IPOPT's refinement (`fast_step_computation`) can be too inaccurate to reach
/// tol 1e-10: such a solve that stops short of it (any status but Solve_Succeeded) is
/// repeated from the same start with the refinement, and the repeat is kept. In the
/// default study that was 4 of 240 polishes, which without it ended at IPOPT's
/// acceptable level and were rejected, and one chain start's finish, whose item then
/// went to its cold retry and a higher minimum (issue 15, session 26). Returns the solution and
/// the report of the attempt given up, whose time the item keeps.
fn solve_tight<D: ImplicitDynamics>(
    dynamics: &D,
    tracking: &TrackingData,
    spec: &ProblemSpec,
    opts: &SolverOptions,
    guess: &InitialGuess,
) -> Result<(RunningSolution, Option<SolveReport>)> {
    let (sol, given_up) = refined_if_short(
        opts,
        |s: &RunningSolution| s.report.status,
        |o| solve_running(dynamics, tracking, spec, o, guess),
    )?;
    Ok((sol, given_up.map(|s| s.report)))
}

/// [`solve_tight`]'s rule over any solve: `solve` with `opts`, and once more with the
/// refinement if the steps were unrefined and the status is not Solve_Succeeded.
/// Returns the kept result and the one given up.
fn refined_if_short<T>(
    opts: &SolverOptions,
    status: impl Fn(&T) -> Status,
    mut solve: impl FnMut(&SolverOptions) -> Result<T>,
) -> Result<(T, Option<T>)> {
    let first = solve(opts)?;
    if !opts.fast_step_computation || status(&first) == Status::SolveSucceeded {
        return Ok((first, None));
    }
    let again = solve(&SolverOptions { fast_step_computation: false, ..opts.clone() })?;
    Ok((again, Some(first)))
}

/// Exact-Hessian polish of an accepted solution (MODEL.md 8.10). The polished
/// solution replaces the original only if it passes the same checks; the outcome
/// keeps the main solve's status and iterations and notes the polish.
fn polish<D: ImplicitDynamics>(
    dynamics: &D,
    tracking: &TrackingData,
    spec: &ProblemSpec,
    base: &SolverOptions,
    mut out: ItemOutcome,
) -> Result<ItemOutcome> {
    let (p, given_up) = solve_tight(dynamics, tracking, spec, &polish_options(base), &out.solution.as_guess())?;
    if let Some(r) = &given_up {
        out.profile.polish.add(r);
        out.wall_s += r.wall_time;
        out.cpu_s += r.cpu_time;
    }
    let chk = check_solution(&p, &gait_bounds());
    out.profile.polish.add(&p.report);
    out.polish = Some(PolishSummary { iterations: p.report.iterations, status: p.report.status_str().to_string() });
    if chk.passed() {
        out.wall_s += p.report.wall_time;
        out.cpu_s += p.report.cpu_time;
        out.solution = p;
        out.check = chk;
    } else {
        out.issues.push(format!("polish rejected: {} {:?}", p.report.status_str(), chk.issues));
    }
    Ok(out)
}

/// Continuation in the contact parameters (for materials far from the generic
/// solution's, e.g. much stiffer or much softer than the paper's): when a chain's
/// first solve from the generic solution fails, start again from the reference
/// material's solution at the same W and move the Eq. 1 parameters from the
/// reference's to the material's, p(λ) = p_ref + λ (p − p_ref), λ = 0 → 1, each
/// step a warm start from the last (MODEL.md 8.9 (c) applied to the contact law
/// instead of W). A failed step is halved, down to `min_step`.
pub struct ContactContinuation<'a, D: ImplicitDynamics> {
    /// The problem's dynamics at λ (λ = 1 is the chain's own).
    pub dynamics_at: &'a dyn Fn(f64) -> Result<D>,
    /// First step in λ.
    pub step: f64,
    /// Smallest step before giving up.
    pub min_step: f64,
}

impl<D: ImplicitDynamics> ContactContinuation<'_, D> {
    /// Solve item `w` from the reference solution `start` along λ, then as a normal
    /// warm-started item at λ = 1 (with retry and polish). `failed` is the outcome
    /// from the generic solution, kept (with a note) if the continuation fails too.
    pub fn solve(
        &self,
        problem: &ChainProblem<'_, D>,
        w: f64,
        options: &ContinuationOptions,
        start: &ChainStart,
        failed: ItemOutcome,
    ) -> Result<ItemOutcome> {
        let spec = ProblemSpec { effort_weight: w, ..problem.spec.clone() };
        let warm = options.warm();
        let (mut lam, mut step, mut steps) = (0.0_f64, self.step, 0usize);
        let mut guess = start.guess.clone();
        let (mut wall, mut cpu) = (failed.wall_s, failed.cpu_s);
        let mut steps_time = failed.profile;
        while lam < 1.0 {
            let next = (lam + step).min(1.0);
            let d = (self.dynamics_at)(next)?;
            let sol = solve_running(&d, problem.tracking, &spec, &warm, &guess)?;
            (wall, cpu) = (wall + sol.report.wall_time, cpu + sol.report.cpu_time);
            steps_time.solve.add(&sol.report);
            steps += 1;
            if check_solution(&sol, &gait_bounds()).passed() {
                lam = next;
                guess = sol.as_guess();
            } else if step / 2.0 >= self.min_step {
                step /= 2.0;
            } else {
                let mut out = failed;
                out.issues.push(format!(
                    "contact continuation from {} failed at λ = {next:.4} after {steps} solves ({})",
                    start.description,
                    sol.report.status_str()
                ));
                (out.wall_s, out.cpu_s) = (wall, cpu);
                out.profile = steps_time;
                return Ok(out);
            }
        }
        let description = format!("contact continuation ({steps} solves) from {}", start.description);
        let last = ChainStart { guess, generic: false, description, retry_from: None };
        let mut out = solve_item(problem, w, options, &last)?;
        if !out.valid {
            let mut f = failed;
            f.issues.push(format!("contact continuation from {} ended invalid: {}", start.description, out.status));
            (f.wall_s, f.cpu_s) = (wall + out.wall_s, cpu + out.cpu_s);
            f.profile = steps_time.plus(&out.profile);
            return Ok(f);
        }
        out.issues.insert(
            0,
            format!("generic start failed: {} {:?}; solved by contact continuation", failed.status, failed.issues),
        );
        (out.wall_s, out.cpu_s) = (out.wall_s + wall, out.cpu_s + cpu);
        out.profile = steps_time.plus(&out.profile);
        Ok(out)
    }
}

/// Storage of a chain's solutions, supplied by the caller of [`run_chain`].
pub trait ChainCache {
    /// A stored solution (e.g. an artifact).
    type Item;
    /// Item `k` if it already exists (or was solved elsewhere on request).
    fn find(&self, k: usize) -> Result<Option<Self::Item>>;
    /// Run `solve` for item `k` here and store its outcome.
    fn solve_and_store(&self, k: usize, solve: &dyn Fn() -> Result<ItemOutcome>) -> Result<Self::Item>;
    /// The warm start a stored item gives the next W, or `None` when it is not a
    /// valid solution (the chain then continues from the previous start).
    fn next_start(&self, k: usize, item: &Self::Item) -> Result<Option<ChainStart>>;
    /// The start of a [`ContactContinuation`] for item `k` (one that would start
    /// from the generic solution): the reference material's valid solution at the
    /// same W, if there is one (`None` for the reference's own chain).
    fn contact_start(&self, _k: usize) -> Result<Option<ChainStart>> {
        Ok(None)
    }
    /// The start of item `k` before the chain's own: the valid solution of item `k` (the
    /// same W) of the same runner at the generic solution's material, for a chain of
    /// another material (`None` for that material's own chain, or when it failed). From
    /// there the item's problem differs by the material alone, so one warm step replaces
    /// the chain's own W step (×10 in W), and at the first W the L-BFGS journey from the
    /// generic model to the runner (MODEL.md 8.9 (d): every material of the runner is
    /// solved along the same path; issue 15, solve versions 13 and 14).
    fn shared_start(&self, _k: usize) -> Result<Option<ChainStart>> {
        Ok(None)
    }
}

/// The material whose chain's solution of the same runner, start and W begins each item
/// of the chain of `material` ([`ChainCache::shared_start`]): the generic solution's
/// material `guess`, when the study solves it (`materials`) and `material` is another
/// one. The chain of `guess` itself pays the journey from the generic model to the
/// runner and the steps in W once; every other material starts each W from its solution
/// there, so each differs from that path by the material alone (MODEL.md 8.9 (d); issue
/// 15, solve versions 13 and 14). `None`: the chain follows its own path from the
/// generic solution.
pub fn shared_start_material<'a, M: PartialEq>(material: &M, guess: &'a M, materials: &[M]) -> Option<&'a M> {
    (material != guess && materials.contains(guess)).then_some(guess)
}

/// The start of a shared-start item after the chain's first W (solve version 15): the
/// shared chain's solution at this W moved by the material's difference one W before,
///
/// z₀(m, W_k) = z*(s, W_k) + [z*(m, W_{k−1}) − z*(s, W_{k−1})]
///
/// with s the generic solution's material and m this chain's, states, controls and T
/// clamped to `bounds`; the multipliers are those of z*(s, W_k) (moving the constraint
/// multipliers by their difference too cost 0.9 % more iterations over the three
/// subjects' one-runner studies, README, *Session 30*). A secant
/// predictor across materials: what the material changed at W_{k−1} (the feet's
/// deformation under the other contact law, the GRF, the gait's adjustment to them) it
/// changes much the same way at W_k, so the warm step starts near the material's
/// solution instead of having to find that change again. From z*(s, W_k) itself the
/// first iterates pay for it: at that point CONTROL's dynamics are violated by about
/// 0.2 and J is 3.6 times its optimum (S002-M00, W = 10), and the steps are short for
/// the first few iterations. Each subject's one-runner study, the iterations of every
/// solve and polish: −3.8 % / −4.2 % / −5.5 % (README, *Session 30*). The item
/// differs from its start still by the material alone at W_k in the sense of MODEL.md
/// 8.9 (d): the move is the same material's, along the same path, and the cold retry of a
/// flagged first attempt starts from z*(s, W_k) itself ([`ChainStart::retry_from`]).
pub fn material_step_start(
    shared: &InitialGuess,
    shared_prev: &Trajectory,
    own_prev: &Trajectory,
    bounds: &Bounds,
) -> InitialGuess {
    let (t, sp, op) = (&shared.trajectory, shared_prev, own_prev);
    let moved = |v: &[f64], a: &[f64], b: &[f64], lo: &[f64], hi: &[f64]| -> Vec<f64> {
        (0..v.len()).map(|j| (v[j] + (b[j] - a[j])).clamp(lo[j], hi[j])).collect()
    };
    let trajectory = Trajectory {
        x: (0..t.x.len()).map(|i| moved(&t.x[i], &sp.x[i], &op.x[i], &bounds.x_lower, &bounds.x_upper)).collect(),
        u: (0..t.u.len()).map(|i| moved(&t.u[i], &sp.u[i], &op.u[i], &bounds.u_lower, &bounds.u_upper)).collect(),
        duration: (t.duration + (op.duration - sp.duration)).clamp(bounds.t_lower, bounds.t_upper),
    };
    InitialGuess { trajectory, multipliers: shared.multipliers.clone() }
}

/// The shared start `shared` of an item moved by [`material_step_start`], with the shared
/// chain's and the chain's own valid solutions one W before; recorded as "shared + own −
/// shared one W before", the cold retry from `shared`'s own point.
fn moved_shared_start(shared: ChainStart, shared_prev: &ChainStart, own_prev: &ChainStart) -> ChainStart {
    let guess =
        material_step_start(&shared.guess, &shared_prev.guess.trajectory, &own_prev.guess.trajectory, &gait_bounds());
    ChainStart {
        description: format!("{} + {} − {}", shared.description, own_prev.description, shared_prev.description),
        retry_from: Some(shared.guess.trajectory),
        guess,
        generic: false,
    }
}

/// The W continuation of one chain (MODEL.md 8.9 (c)): item k solves W =
/// `weights[k]` from the cache's [`ChainCache::shared_start`] of item k if it has
/// one (after the first W moved by [`material_step_start`] when this chain's item k − 1
/// and the shared start of item k − 1 are valid solutions), else (or when that ends
/// invalid) from `start` for the first item and from the last valid solution for each
/// further one. Items found in `cache` are reused,
/// so a resumed chain continues from the same stored primal and dual values. When
/// the first item fails from the generic solution and `contact` is given, it is
/// solved again by [`ContactContinuation`] from the cache's
/// [`ChainCache::contact_start`].
pub fn run_chain<D: ImplicitDynamics, C: ChainCache>(
    problem: &ChainProblem<'_, D>,
    weights: &[f64],
    options: &ContinuationOptions,
    start: ChainStart,
    cache: &C,
    contact: Option<&ContactContinuation<'_, D>>,
) -> Result<Vec<C::Item>> {
    let mut start = start;
    // Whether `start` is the valid solution of the previous item.
    let mut start_is_previous = false;
    let mut out = Vec::with_capacity(weights.len());
    for (k, &w) in weights.iter().enumerate() {
        let solve = || -> Result<ItemOutcome> {
            // The shared start first; an invalid outcome from it is kept for the notes.
            let mut tried = None;
            if let Some(from) = cache.shared_start(k)? {
                let from = match k.checked_sub(1).filter(|_| start_is_previous) {
                    Some(j) => match cache.shared_start(j)? {
                        Some(shared_prev) => moved_shared_start(from, &shared_prev, &start),
                        None => from,
                    },
                    None => from,
                };
                let o = solve_item(problem, w, options, &from)?;
                if o.valid {
                    return Ok(o);
                }
                tried = Some((from.description, o));
            }
            let o = solve_item(problem, w, options, &start)?;
            let o = if o.valid || !start.generic {
                o
            } else {
                match (contact, cache.contact_start(k)?) {
                    (Some(c), Some(from)) => c.solve(problem, w, options, &from, o)?,
                    _ => o,
                }
            };
            Ok(match tried {
                Some((from, failed)) => o.after_failed_start(&from, failed),
                None => o,
            })
        };
        let item = match cache.find(k)? {
            Some(item) => item,
            None => cache.solve_and_store(k, &solve)?,
        };
        start_is_previous = match cache.next_start(k, &item)? {
            Some(next) => {
                start = next;
                true
            }
            None => false,
        };
        out.push(item);
    }
    Ok(out)
}

/// A subject's generic solution (MODEL.md 8.9 proposal): a flat-footed standing
/// solution of `model`, a running guess of duration `guess.duration` from it and
/// the tracked angles, solved cold with `solver` at `spec`.
pub struct GenericSolution {
    pub standing: StandingSolution,
    pub outcome: ItemOutcome,
}

/// Solve a subject's [`GenericSolution`].
pub fn generic_solution(
    model: &Model,
    tracking: &TrackingData,
    spec: &ProblemSpec,
    solver: &SolverOptions,
    guess: &RunningGuessOptions,
) -> Result<GenericSolution> {
    let low = |x: &[f64]| model.lowest_contact_height(x);
    let flat = |x: &[f64], u: &[f64]| model.is_flat_footed(x, u);
    let hooks = StandingHooks { lowest_contact: Some(&low), accept: Some(&flat) };
    let standing = solve_standing(model, &StandingOptions::default(), &hooks)?;
    let g = running_guess(model, &standing.x, &standing.u, tracking, spec, guess);
    let sol = solve_running(model, tracking, spec, solver, &InitialGuess::cold(g))?;
    Ok(GenericSolution { standing, outcome: ItemOutcome::single(sol, "standing + tracked angles") })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ocp::solver::Multipliers;

    fn v(valid: bool, flagged: bool, objective: f64) -> Verdict {
        Verdict { valid, unflagged: !flagged, objective }
    }

    #[test]
    fn a_material_step_starts_from_the_shared_solution_moved_by_the_materials_last_difference() {
        let traj = |x: [[f64; 2]; 2], u: [f64; 2], duration: f64| Trajectory {
            x: x.iter().map(|r| r.to_vec()).collect(),
            u: u.iter().map(|&c| vec![c]).collect(),
            duration,
        };
        let guess = |t: Trajectory, lambda: f64| InitialGuess {
            trajectory: t,
            multipliers: Some(Multipliers { lambda: vec![lambda], z_l: vec![0.5; 5], z_u: vec![0.25; 5] }),
        };
        let bounds = Bounds {
            x_lower: vec![-1.0, 0.0],
            x_upper: vec![1.0, 10.0],
            u_lower: vec![0.0],
            u_upper: vec![1.0],
            t_lower: 0.2,
            t_upper: 2.0,
            node0_fixed: vec![],
        };
        let shared = guess(traj([[0.1, 2.0], [0.9, 3.0]], [0.5, 0.02], 0.35), 7.0);
        let shared_prev = guess(traj([[0.0, 1.0], [0.5, 2.0]], [0.4, 0.10], 0.34), 1.0);
        let own_prev = guess(traj([[0.2, 1.5], [0.8, 2.5]], [0.3, 0.00], 0.33), 2.0);
        let z = material_step_start(&shared, &shared_prev.trajectory, &own_prev.trajectory, &bounds);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        // z*(s, W_k) + z*(m, W_k−1) − z*(s, W_k−1), entry by entry ...
        assert!(close(z.trajectory.x[0][0], 0.3) && close(z.trajectory.x[0][1], 2.5), "{:?}", z.trajectory.x);
        assert!(close(z.trajectory.x[1][1], 3.5));
        assert!(close(z.trajectory.u[0][0], 0.4));
        assert!(close(z.trajectory.duration, 0.34));
        // ... clamped to the bounds: 0.9 + 0.3 > 1 and 0.02 − 0.1 < 0.
        assert_eq!(z.trajectory.x[1][0], 1.0);
        assert_eq!(z.trajectory.u[1][0], 0.0);
        // The multipliers are the shared solution's own.
        assert_eq!(z.multipliers, shared.multipliers);
    }

    #[test]
    fn only_another_material_of_the_study_starts_from_the_generic_materials_solution() {
        let (soft, control, foam) = ("soft", "control", "foam");
        assert_eq!(shared_start_material(&control, &soft, &[soft, control]), Some(&soft));
        assert_eq!(shared_start_material(&foam, &soft, &[control, soft, foam]), Some(&soft));
        assert_eq!(shared_start_material(&soft, &soft, &[soft, control]), None, "its own chain");
        assert_eq!(shared_start_material(&control, &soft, &[control, foam]), None, "not in the study");
    }

    #[test]
    fn an_unrefined_solve_short_of_its_tolerance_is_repeated_with_the_refinement() {
        let fast = SolverOptions { fast_step_computation: true, ..SolverOptions::default() };
        let refined = SolverOptions::default();
        // (fast_step_computation of each call, the statuses returned in turn)
        let run = |opts: &SolverOptions, statuses: &[Status]| {
            let mut calls = Vec::new();
            let (kept, given_up) = refined_if_short(
                opts,
                |s: &(usize, Status)| s.1,
                |o| {
                    calls.push(o.fast_step_computation);
                    Ok((calls.len(), statuses[calls.len() - 1]))
                },
            )
            .unwrap();
            (calls, kept.0, given_up.map(|g| g.0))
        };
        use Status::*;
        assert_eq!(run(&fast, &[SolveSucceeded]), (vec![true], 1, None));
        assert_eq!(run(&fast, &[SolvedToAcceptableLevel, SolvedToAcceptableLevel]), (vec![true, false], 2, Some(1)));
        assert_eq!(run(&fast, &[MaximumIterationsExceeded, SolveSucceeded]), (vec![true, false], 2, Some(1)));
        // Refined solves are what they were before unrefined steps existed: no repeat.
        assert_eq!(run(&refined, &[SolvedToAcceptableLevel]), (vec![false], 1, None));
    }

    #[test]
    fn retry_is_preferred_by_validity_then_flags_then_objective() {
        // valid beats invalid whatever the objective
        assert!(prefer_retry(v(false, false, 1.0), v(true, true, 9.0)));
        assert!(!prefer_retry(v(true, true, 9.0), v(false, false, 1.0)));
        // unflagged beats flagged
        assert!(prefer_retry(v(true, true, 1.0), v(true, false, 2.0)));
        assert!(!prefer_retry(v(true, false, 2.0), v(true, true, 1.0)));
        // same class: the lower objective; a tie keeps the first attempt
        assert!(prefer_retry(v(true, true, 2.0), v(true, true, 1.0)));
        assert!(!prefer_retry(v(true, true, 1.0), v(true, true, 2.0)));
        assert!(!prefer_retry(v(true, true, 1.0), v(true, true, 1.0)));
        assert!(prefer_retry(v(false, false, 2.0), v(false, false, 1.0)));
    }

    fn options() -> ContinuationOptions {
        ContinuationOptions {
            base: SolverOptions { tol: 5e-4, max_iter: 5000, ..SolverOptions::default() },
            hessian: HessianMode::Exact,
            start_hessian: HessianMode::LimitedMemory,
            warm_max_iter: 300,
            polish: true,
            start_handover: Some(100),
        }
    }

    #[test]
    fn chain_start_is_a_limited_memory_warm_start_and_exact_warm_starts_are_cut_short() {
        let o = options();
        let start = o.start();
        assert_eq!(start.hessian, HessianMode::LimitedMemory);
        assert!(start.warm_start);
        assert_eq!(start.max_iter, 100);
        let through = ContinuationOptions { start_handover: None, ..o.clone() };
        assert_eq!(through.start().max_iter, 5000);
        let warm = o.warm();
        assert_eq!(warm.hessian, HessianMode::Exact);
        assert!(warm.warm_start);
        assert_eq!(warm.max_iter, 300);
        assert_eq!(o.retry(true).max_iter, FLAG_RETRY_MAX_ITER);
        // The handover's exact finish: a warm exact step to the polish tolerance.
        let finish = o.finish();
        assert_eq!(finish.hessian, HessianMode::Exact);
        assert!(finish.warm_start);
        assert_eq!(finish.max_iter, 300);
        assert_eq!(finish.tol, POLISH_TOL);
        assert_eq!(finish.warm_start_push, Some(1e-6));
        assert_eq!(o.retry(false), o.base);
    }

    #[test]
    fn warm_starts_and_the_polish_set_ipopts_warm_start_push() {
        // IPOPT's warm start ignores bound_push/bound_frac: the small pushes must
        // reach its warm_start_* options, the cold solves keep IPOPT's defaults.
        let o = options();
        assert_eq!(o.warm().warm_start_push, Some(1e-6));
        assert_eq!(o.start().warm_start_push, Some(1e-6));
        assert_eq!(polish_options(&o.base).warm_start_push, Some(1e-9));
        assert_eq!(o.base.warm_start_push, None);
        assert_eq!(o.retry(false).warm_start_push, None);
    }
}
