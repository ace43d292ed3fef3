//! A small general NLP interface and its adapter to IPOPT (MODEL.md 8.8, 8.10).
//!
//! Problems implement [`Nlp`]: bounds, an initial point, objective and gradient,
//! constraints with a sparse Jacobian (structure computed once, values filled
//! without allocation) and optionally a sparse lower-triangle Hessian of the
//! Lagrangian. [`solve`] runs IPOPT (through the `ipopt` crate) with
//! [`SolverOptions`] and returns a [`SolveReport`].
//!
//! MUMPS, IPOPT's linear solver here, is not thread-safe: never run two solves
//! concurrently in one process.

use std::cell::RefCell;
use std::sync::Mutex;
use std::time::Instant;

use ipopt::{BasicProblem, ConstrainedProblem, Index, Ipopt, Number, SolveStatus};

/// A nonlinear program  min f(x)  s.t.  g_L ≤ g(x) ≤ g_U,  x_L ≤ x ≤ x_U.
///
/// Evaluation methods take `&mut self` so that implementations can keep scratch
/// buffers (allocated once at construction) and avoid allocation per call.
pub trait Nlp {
    /// Number of variables n.
    fn num_variables(&self) -> usize;
    /// Number of constraints m.
    fn num_constraints(&self) -> usize;
    /// Variable bounds (length n each); use ±1e20 or larger for "none".
    fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64]);
    /// Constraint bounds (length m each); equal bounds make an equality.
    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]);
    /// Initial point (length n).
    fn initial_point(&self, x: &mut [f64]);
    /// Objective f(x).
    fn objective(&mut self, x: &[f64]) -> f64;
    /// Objective gradient ∇f(x) (dense, length n).
    fn gradient(&mut self, x: &[f64], grad: &mut [f64]);
    /// Constraint values g(x) (length m).
    fn constraints(&mut self, x: &[f64], g: &mut [f64]);
    /// Structural non-zeros (row, column) of ∂g/∂x, in the order of [`Nlp::jacobian_values`].
    /// Each pair at most once.
    fn jacobian_structure(&self) -> &[(usize, usize)];
    /// Values of ∂g/∂x at x in [`Nlp::jacobian_structure`] order.
    fn jacobian_values(&mut self, x: &[f64], vals: &mut [f64]);
    /// Structural non-zeros (row ≥ column) of the Hessian of the Lagrangian, or `None`
    /// when only the limited-memory approximation is available.
    fn hessian_structure(&self) -> Option<&[(usize, usize)]> {
        None
    }
    /// σ ∇²f + Σ λ_k ∇²g_k in [`Nlp::hessian_structure`] order. Returns false if not available.
    fn hessian_values(&mut self, _x: &[f64], _obj_factor: f64, _lambda: &[f64], _vals: &mut [f64]) -> bool {
        false
    }
    /// Optional variable scaling factors (IPOPT `nlp_scaling_method user-scaling`).
    fn variable_scaling(&self, _s: &mut [f64]) -> bool {
        false
    }
    /// Optional constraint scaling factors (IPOPT `nlp_scaling_method user-scaling`).
    fn constraint_scaling(&self, _s: &mut [f64]) -> bool {
        false
    }
    /// Objective scaling factor (IPOPT `nlp_scaling_method user-scaling`).
    fn objective_scaling(&self) -> f64 {
        1.0
    }
}

/// Hessian choice for IPOPT's `hessian_approximation`. Serialized as in the
/// study file and the solve item keys: "exact", "limited-memory".
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HessianMode {
    /// Exact Hessian of the Lagrangian from [`Nlp::hessian_values`].
    Exact,
    /// Limited-memory quasi-Newton (L-BFGS) approximation, the toolbox default (MODEL.md 8.10).
    LimitedMemory,
}

/// Scaling of the primal-dual (KKT) matrix inside MUMPS, IPOPT's `mumps_scaling`
/// (ICNTL(8)) and `mumps_permuting_scaling` (ICNTL(6)). Serialized as in the study
/// file and the solve item keys: "automatic", "none".
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KktScaling {
    /// MUMPS's own choice (ICNTL(6) = 7, ICNTL(8) = 77), IPOPT's default.
    Automatic,
    /// No MUMPS scaling (ICNTL(6) = ICNTL(8) = 0). Issue 15: on one warm W = 100 solve
    /// of RBDS001 SOFT (N = 100, exact Hessian) 57 instead of 77 iterations at less
    /// time per iteration, but over the default study 5 % more solver time than
    /// `Automatic` (the L-BFGS chain starts about 18 % dearer per iteration), so it is
    /// an option, not the default.
    None,
}

/// IPOPT's barrier-parameter update (`mu_strategy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MuStrategy {
    /// Fiacco–McCormick: μ decreases only once the barrier problem is solved to
    /// its tolerance (IPOPT's default); the polish uses it from a tiny μ.
    Monotone,
    /// μ chosen afresh each iteration by the oracle (the toolbox's choice, MODEL.md 8.10).
    Adaptive,
}

impl MuStrategy {
    /// IPOPT's name of the strategy.
    pub fn ipopt_name(self) -> &'static str {
        match self {
            MuStrategy::Monotone => "monotone",
            MuStrategy::Adaptive => "adaptive",
        }
    }
}

/// How IPOPT solves the primal-dual system when the Hessian is the L-BFGS
/// approximation B = σI + low-rank (`limited_memory_aug_solver`). Exact-Hessian
/// solves do not use it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LowRankSystem {
    /// IPOPT's default: factor the matrix with B₀ = σI and apply the low-rank part by
    /// the Sherman–Morrison–Woodbury formula. With history m that is 2m further
    /// back-solves, one right-hand side at a time, whenever the matrix changes
    /// (issue 15: 14 back-solves per factorization at m = 6, 3.3–4.4 ms each at N = 100,
    /// so twice the factorizations' time).
    ShermanMorrison,
    /// The low-rank vectors as extra rows and columns of the factored matrix
    /// ("extended"): a somewhat dearer factorization, no further back-solves. Issue 15,
    /// subject 1's default runner (N = 100): the generic solution 72.9 → 38.9 s, the
    /// CONTROL W = 1 chain start 307 it, 25.6 s → 295 it, 17.6 s (83 → 60 ms per
    /// iteration), the same optimum (|ΔJ/J| < 1e-13).
    Extended,
}

/// Value of a free-form IPOPT option.
#[derive(Debug, Clone, PartialEq)]
pub enum OptionValue {
    Num(f64),
    Int(i32),
    Str(String),
}

/// IPOPT options used by the project. Defaults are the toolbox's (MODEL.md 8.10).
#[derive(Debug, Clone, PartialEq)]
pub struct SolverOptions {
    pub tol: f64,
    pub constr_viol_tol: f64,
    pub compl_inf_tol: f64,
    pub acceptable_tol: f64,
    pub max_iter: i32,
    pub hessian: HessianMode,
    pub mu_strategy: MuStrategy,
    /// Initial barrier parameter; `None` keeps IPOPT's default (0.1).
    pub mu_init: Option<f64>,
    pub bound_push: f64,
    pub bound_frac: f64,
    pub print_level: i32,
    /// Use [`Nlp::variable_scaling`]/[`Nlp::constraint_scaling`] (`user-scaling`)
    /// instead of IPOPT's default gradient-based scaling.
    pub user_scaling: bool,
    /// Start from the supplied multipliers (`warm_start_init_point yes`).
    pub warm_start: bool,
    /// With `warm_start`: how close to their bounds IPOPT may leave the starting point,
    /// its slacks and its bound multipliers (`warm_start_bound_push`, `_bound_frac`,
    /// `_slack_bound_push`, `_slack_bound_frac`, `_mult_bound_push`, all set to this
    /// value). A warm start ignores `bound_push`/`bound_frac`; `None` keeps IPOPT's
    /// warm-start defaults (1e-3).
    pub warm_start_push: Option<f64>,
    /// MUMPS's scaling of the primal-dual matrix.
    pub kkt_scaling: KktScaling,
    /// The primal-dual system of the L-BFGS solves.
    pub low_rank_system: LowRankSystem,
    /// Take each search direction from one solve of the factored primal-dual system,
    /// without IPOPT's residual check and iterative refinement
    /// (`fast_step_computation yes`). IPOPT otherwise computes the residual of every
    /// solve and refines at least once (`min_refinement_steps` 1), so an iteration made
    /// about five MUMPS solves instead of two (issue 15; README, *Session 26*). The
    /// line search and the convergence test still see the true residuals of the NLP,
    /// so a converged solution meets the same tolerances; what is lost is IPOPT's
    /// reaction to an inaccurate solve (more refinement, a higher pivot tolerance).
    pub fast_step_computation: bool,
    /// Start a primal-dual matrix after a shifted one from the kept Hessian shift
    /// rather than unshifted ([`super::hessian_shift`]): fewer factorizations refused
    /// for their inertia. Needs the process's IPOPT calls to reach midsole's
    /// `ConsiderNewSystem` (`build.rs`); a solve that asks for it otherwise fails.
    pub keep_hessian_shift: bool,
    /// Any further options, passed verbatim after the ones above.
    pub extra: Vec<(String, OptionValue)>,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            tol: 2e-4,
            constr_viol_tol: 1e-3,
            compl_inf_tol: 1e-3,
            acceptable_tol: 1e-6,
            max_iter: 4000,
            hessian: HessianMode::LimitedMemory,
            mu_strategy: MuStrategy::Adaptive,
            mu_init: None,
            bound_push: 1e-3,
            bound_frac: 1e-3,
            print_level: 0,
            user_scaling: false,
            warm_start: false,
            warm_start_push: None,
            kkt_scaling: KktScaling::Automatic,
            low_rank_system: LowRankSystem::Extended,
            fast_step_computation: false,
            keep_hessian_shift: false,
            extra: Vec::new(),
        }
    }
}

/// IPOPT's return status (mirrors `ipopt::SolveStatus`, with the C++ status names).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    SolveSucceeded,
    SolvedToAcceptableLevel,
    FeasiblePointFound,
    InfeasibleProblemDetected,
    SearchDirectionBecomesTooSmall,
    DivergingIterates,
    UserRequestedStop,
    MaximumIterationsExceeded,
    MaximumCpuTimeExceeded,
    RestorationFailed,
    ErrorInStepComputation,
    InvalidOption,
    NotEnoughDegreesOfFreedom,
    InvalidProblemDefinition,
    InvalidNumberDetected,
    UnrecoverableException,
    NonIpoptExceptionThrown,
    InsufficientMemory,
    InternalError,
    UnknownError,
}

impl Status {
    fn from_ipopt(s: SolveStatus) -> Self {
        use SolveStatus as S;
        match s {
            S::SolveSucceeded => Self::SolveSucceeded,
            S::SolvedToAcceptableLevel => Self::SolvedToAcceptableLevel,
            S::FeasiblePointFound => Self::FeasiblePointFound,
            S::InfeasibleProblemDetected => Self::InfeasibleProblemDetected,
            S::SearchDirectionBecomesTooSmall => Self::SearchDirectionBecomesTooSmall,
            S::DivergingIterates => Self::DivergingIterates,
            S::UserRequestedStop => Self::UserRequestedStop,
            S::MaximumIterationsExceeded => Self::MaximumIterationsExceeded,
            S::MaximumCpuTimeExceeded => Self::MaximumCpuTimeExceeded,
            S::RestorationFailed => Self::RestorationFailed,
            S::ErrorInStepComputation => Self::ErrorInStepComputation,
            S::InvalidOption => Self::InvalidOption,
            S::NotEnoughDegreesOfFreedom => Self::NotEnoughDegreesOfFreedom,
            S::InvalidProblemDefinition => Self::InvalidProblemDefinition,
            S::InvalidNumberDetected => Self::InvalidNumberDetected,
            S::UnrecoverableException => Self::UnrecoverableException,
            S::NonIpoptExceptionThrown => Self::NonIpoptExceptionThrown,
            S::InsufficientMemory => Self::InsufficientMemory,
            S::InternalError => Self::InternalError,
            S::UnknownError => Self::UnknownError,
        }
    }

    /// IPOPT's `ApplicationReturnStatus` name, e.g. "Solve_Succeeded".
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::SolveSucceeded => "Solve_Succeeded",
            Self::SolvedToAcceptableLevel => "Solved_To_Acceptable_Level",
            Self::FeasiblePointFound => "Feasible_Point_Found",
            Self::InfeasibleProblemDetected => "Infeasible_Problem_Detected",
            Self::SearchDirectionBecomesTooSmall => "Search_Direction_Becomes_Too_Small",
            Self::DivergingIterates => "Diverging_Iterates",
            Self::UserRequestedStop => "User_Requested_Stop",
            Self::MaximumIterationsExceeded => "Maximum_Iterations_Exceeded",
            Self::MaximumCpuTimeExceeded => "Maximum_CpuTime_Exceeded",
            Self::RestorationFailed => "Restoration_Failed",
            Self::ErrorInStepComputation => "Error_In_Step_Computation",
            Self::InvalidOption => "Invalid_Option",
            Self::NotEnoughDegreesOfFreedom => "Not_Enough_Degrees_Of_Freedom",
            Self::InvalidProblemDefinition => "Invalid_Problem_Definition",
            Self::InvalidNumberDetected => "Invalid_Number_Detected",
            Self::UnrecoverableException => "Unrecoverable_Exception",
            Self::NonIpoptExceptionThrown => "NonIpopt_Exception_Thrown",
            Self::InsufficientMemory => "Insufficient_Memory",
            Self::InternalError => "Internal_Error",
            Self::UnknownError => "Unknown_Error",
        }
    }

    /// Converged to the requested (not only the acceptable) tolerance.
    pub fn is_success(&self) -> bool {
        matches!(self, Self::SolveSucceeded)
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Multipliers for a warm start (IPOPT `warm_start_init_point`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Multipliers {
    /// Constraint multipliers λ (length m).
    pub lambda: Vec<f64>,
    /// Lower-bound multipliers z_L (length n).
    pub z_l: Vec<f64>,
    /// Upper-bound multipliers z_U (length n).
    pub z_u: Vec<f64>,
}

/// Result record of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    pub status: Status,
    /// Number of IPOPT iterations (incl. restoration), counted by the intermediate callback.
    pub iterations: usize,
    /// Wall-clock time of the solve [s].
    pub wall_time: f64,
    /// CPU time of the whole process during the solve [s].
    pub cpu_time: f64,
    /// Final objective f(x*).
    pub objective: f64,
    /// max over constraints of the violation of g_L ≤ g(x*) ≤ g_U, computed by us.
    pub constraint_violation: f64,
    /// max over variables of the violation of x_L ≤ x* ≤ x_U.
    pub bound_violation: f64,
    /// Final primal point x*.
    pub x: Vec<f64>,
    /// Final multipliers (for warm starts).
    pub multipliers: Multipliers,
    /// Time spent in our callbacks (the rest of `wall_time` is IPOPT and its linear solver).
    pub callbacks: CallbackTimes,
    /// IPOPT's own timing statistics of the solve, when they could be read.
    pub ipopt_timing: Option<IpoptTiming>,
    /// MUMPS's numeric factorizations and solves during the solve, when the process
    /// counts them ([`super::mumps_calls`]).
    pub mumps_calls: Option<super::mumps_calls::MumpsCalls>,
    /// Primal-dual matrices first tried with a kept Hessian shift
    /// ([`SolverOptions::keep_hessian_shift`]; 0 without it).
    pub kept_shifts: u64,
}

/// The wall-clock buckets of IPOPT's timing statistics (`print_timing_statistics`)
/// that split a solve between the linear solver (MUMPS) and the rest [s].
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct IpoptTiming {
    /// The whole algorithm (`OverallAlgorithm`).
    pub overall: f64,
    /// Primal-dual system solves (`PDSystemSolverTotal`): MUMPS's symbolic and numeric
    /// factorizations and back-solves plus IPOPT's residuals and refinement.
    pub linear_system: f64,
    /// MUMPS's analysis (`LinearSystemSymbolicFactorization`).
    pub symbolic: f64,
    /// MUMPS's back-solves (`LinearSystemBackSolve`).
    pub back_solve: f64,
    /// Our callbacks as IPOPT timed them (`Function Evaluations`).
    pub function_evaluations: f64,
}

impl IpoptTiming {
    /// Parse the "Timing Statistics" block of an IPOPT output file: lines
    /// `Name....: cpu (sys: s wall: w)`; the wall values are kept. `None` if the
    /// block or one of the buckets is missing.
    pub fn parse(text: &str) -> Option<Self> {
        let block = &text[text.find("Timing Statistics:")?..];
        let wall = |name: &str| -> Option<f64> {
            // "Name....:" (the dots tell "Objective function" from "Objective function gradient").
            let line =
                block.lines().find(|l| l.trim_start().strip_prefix(name).is_some_and(|rest| rest.starts_with('.')))?;
            let w = &line[line.rfind("wall:")? + 5..];
            w.trim().trim_end_matches(')').trim().parse().ok()
        };
        Some(IpoptTiming {
            overall: wall("OverallAlgorithm")?,
            linear_system: wall("PDSystemSolverTotal")?,
            symbolic: wall("LinearSystemSymbolicFactorization")?,
            back_solve: wall("LinearSystemBackSolve")?,
            function_evaluations: wall("Function Evaluations")?,
        })
    }

    /// MUMPS's numeric factorizations and IPOPT's work around the solves: the
    /// linear-system time less analysis and back-solves (IPOPT 3.11 does not time
    /// MUMPS's numeric factorization on its own).
    pub fn factorization_and_refinement(&self) -> f64 {
        (self.linear_system - self.symbolic - self.back_solve).max(0.0)
    }
}

/// A temporary file for IPOPT's output of one solve (its timing statistics), removed
/// when dropped.
struct IpoptOutputFile(std::path::PathBuf);

impl IpoptOutputFile {
    fn new() -> Self {
        static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        IpoptOutputFile(std::env::temp_dir().join(format!("midsole-ipopt-{}-{k}.out", std::process::id())))
    }
}

impl Drop for IpoptOutputFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Calls of and wall time [s] in each of our NLP callbacks during one solve: the
/// profile's split between model evaluation and IPOPT + MUMPS (issue 15).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct CallbackTimes {
    pub objective: CallbackTime,
    pub gradient: CallbackTime,
    pub constraints: CallbackTime,
    pub jacobian: CallbackTime,
    pub hessian: CallbackTime,
}

/// Calls and total wall time [s] of one callback.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct CallbackTime {
    pub calls: u64,
    pub seconds: f64,
}

impl CallbackTime {
    fn time<R>(&mut self, f: impl FnOnce() -> R) -> R {
        let t0 = Instant::now();
        let r = f();
        self.seconds += t0.elapsed().as_secs_f64();
        self.calls += 1;
        r
    }
}

impl CallbackTimes {
    /// Total seconds in all callbacks.
    pub fn total(&self) -> f64 {
        self.objective.seconds
            + self.gradient.seconds
            + self.constraints.seconds
            + self.jacobian.seconds
            + self.hessian.seconds
    }
}

impl SolveReport {
    /// The status name, e.g. "Solve_Succeeded".
    pub fn status_str(&self) -> &'static str {
        self.status.as_str()
    }
}

/// CPU time of this process (user + system, all threads) in seconds.
pub fn process_cpu_time() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec into the valid pointer we pass.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + 1e-9 * ts.tv_nsec as f64
}

/// Bridges our `&mut self` [`Nlp`] to the `&self` callbacks of the `ipopt` crate.
struct Adapter<'a, P: Nlp> {
    nlp: RefCell<&'a mut P>,
    n: usize,
    m: usize,
    nnz_jac: usize,
    nnz_hess: usize,
    exact_hessian: bool,
    x0: &'a [f64],
    warm: Option<&'a Multipliers>,
    iterations: usize,
    times: RefCell<CallbackTimes>,
}

fn to_index(v: usize) -> Index {
    v as Index
}

impl<P: Nlp> BasicProblem for Adapter<'_, P> {
    fn num_variables(&self) -> usize {
        self.n
    }
    fn bounds(&self, x_l: &mut [Number], x_u: &mut [Number]) -> bool {
        self.nlp.borrow().bounds(x_l, x_u);
        true
    }
    fn initial_point(&self, x: &mut [Number]) -> bool {
        x.copy_from_slice(self.x0);
        true
    }
    fn initial_bounds_multipliers(&self, z_l: &mut [Number], z_u: &mut [Number]) -> bool {
        match self.warm {
            Some(w) if w.z_l.len() == z_l.len() && w.z_u.len() == z_u.len() => {
                z_l.copy_from_slice(&w.z_l);
                z_u.copy_from_slice(&w.z_u);
            }
            _ => {
                z_l.fill(0.0);
                z_u.fill(0.0);
            }
        }
        true
    }
    fn objective(&self, x: &[Number], _new_x: bool, obj: &mut Number) -> bool {
        *obj = self.times.borrow_mut().objective.time(|| self.nlp.borrow_mut().objective(x));
        obj.is_finite()
    }
    fn objective_grad(&self, x: &[Number], _new_x: bool, grad_f: &mut [Number]) -> bool {
        self.times.borrow_mut().gradient.time(|| self.nlp.borrow_mut().gradient(x, grad_f));
        true
    }
    fn variable_scaling(&self, s: &mut [Number]) -> bool {
        self.nlp.borrow().variable_scaling(s)
    }
    fn objective_scaling(&self) -> f64 {
        self.nlp.borrow().objective_scaling()
    }
}

impl<P: Nlp> ConstrainedProblem for Adapter<'_, P> {
    fn num_constraints(&self) -> usize {
        self.m
    }
    fn num_constraint_jacobian_non_zeros(&self) -> usize {
        self.nnz_jac
    }
    fn constraint(&self, x: &[Number], _new_x: bool, g: &mut [Number]) -> bool {
        self.times.borrow_mut().constraints.time(|| self.nlp.borrow_mut().constraints(x, g));
        g.iter().all(|v| v.is_finite())
    }
    fn constraint_bounds(&self, g_l: &mut [Number], g_u: &mut [Number]) -> bool {
        self.nlp.borrow().constraint_bounds(g_l, g_u);
        true
    }
    fn initial_constraint_multipliers(&self, lambda: &mut [Number]) -> bool {
        match self.warm {
            Some(w) if w.lambda.len() == lambda.len() => lambda.copy_from_slice(&w.lambda),
            _ => lambda.fill(0.0),
        }
        true
    }
    fn constraint_jacobian_indices(&self, rows: &mut [Index], cols: &mut [Index]) -> bool {
        let nlp = self.nlp.borrow();
        for (k, &(r, c)) in nlp.jacobian_structure().iter().enumerate() {
            rows[k] = to_index(r);
            cols[k] = to_index(c);
        }
        true
    }
    fn constraint_jacobian_values(&self, x: &[Number], _new_x: bool, vals: &mut [Number]) -> bool {
        self.times.borrow_mut().jacobian.time(|| self.nlp.borrow_mut().jacobian_values(x, vals));
        true
    }
    fn num_hessian_non_zeros(&self) -> usize {
        self.nnz_hess
    }
    fn hessian_indices(&self, rows: &mut [Index], cols: &mut [Index]) -> bool {
        if !self.exact_hessian {
            return false;
        }
        let nlp = self.nlp.borrow();
        let Some(s) = nlp.hessian_structure() else { return false };
        for (k, &(r, c)) in s.iter().enumerate() {
            rows[k] = to_index(r);
            cols[k] = to_index(c);
        }
        true
    }
    fn hessian_values(
        &self,
        x: &[Number],
        _new_x: bool,
        obj_factor: Number,
        lambda: &[Number],
        vals: &mut [Number],
    ) -> bool {
        self.exact_hessian
            && self
                .times
                .borrow_mut()
                .hessian
                .time(|| self.nlp.borrow_mut().hessian_values(x, obj_factor, lambda, vals))
    }
    fn constraint_scaling(&self, s: &mut [Number]) -> bool {
        self.nlp.borrow().constraint_scaling(s)
    }
}

fn count_iteration<P: Nlp>(a: &mut Adapter<'_, P>, d: ipopt::IntermediateCallbackData) -> bool {
    // iter_count is IPOPT's own counter (restoration iterations included); keep the largest.
    a.iterations = a.iterations.max(d.iter_count.max(0) as usize);
    true
}

/// Error before IPOPT could start (bad problem definition or option).
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    #[error("IPOPT problem creation failed: {0}")]
    Create(String),
    #[error("IPOPT rejected option {name} = {value}")]
    Option { name: String, value: String },
    #[error("initial point has length {got}, the problem has {expected} variables")]
    InitialPoint { got: usize, expected: usize },
    #[error("exact Hessian requested but the problem provides none")]
    NoHessian,
    #[error(
        "keep_hessian_shift requested, but IPOPT's calls of ConsiderNewSystem do not reach midsole's in this \
         process (build.rs exports it from the binary, the benchmarks and the tests)"
    )]
    HessianShiftUnbound,
}

/// Serialises solves within one process: MUMPS keeps global state and crashes when two
/// factorisations run concurrently (observed: SIGSEGV in `DMUMPS_LOAD_INIT`).
static SOLVE_LOCK: Mutex<()> = Mutex::new(());

/// The lock of every MUMPS call in the process: IPOPT's solves and the KKT
/// factorisations of `ocp::mumps`.
pub(crate) fn mumps_lock() -> std::sync::MutexGuard<'static, ()> {
    SOLVE_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Environment variable that sets the number of threads of SCOTCH 7.
pub const ORDERING_THREADS_ENV: &str = "SCOTCH_PTHREAD_NUMBER";

/// Make MUMPS's fill-reducing ordering deterministic: pin SCOTCH to one thread.
///
/// MUMPS (IPOPT's linear solver here) picks SCOTCH for the KKT ordering
/// (`mumps_pivot_order` 7 = automatic; the Debian build has no METIS). SCOTCH 7 is
/// multithreaded, and its orderings then depend on thread timing: measured on one
/// L-BFGS running solve (RBDS001, randomized runner, N = 100), repeated runs of the
/// same binary on the same input took 353–445 iterations and ended at J = 0.89824 ±
/// 1e-3; with one SCOTCH thread every run took the same iterations to the same bits
/// (as did the AMD/PORD/QAMD orderings, at 1.3–2× the time per iteration). The
/// caller's own setting of the variable wins. Called by [`solve`] and at the start
/// of the binary, before any thread exists, so that worker processes inherit it.
pub fn pin_ordering_threads() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os(ORDERING_THREADS_ENV).is_none() {
            // SAFETY: set once; in the binary before any other thread runs. In library
            // use the only readers are SCOTCH's calls made under SOLVE_LOCK.
            unsafe { std::env::set_var(ORDERING_THREADS_ENV, "1") };
        }
    });
}

/// Solve `nlp` with IPOPT from `x0`, optionally warm-starting the multipliers.
///
/// Solves in one process are serialised by a global lock (MUMPS is not thread-safe);
/// run parallel solves in separate processes.
pub fn solve<P: Nlp>(
    nlp: &mut P,
    x0: &[f64],
    warm: Option<&Multipliers>,
    opts: &SolverOptions,
) -> Result<SolveReport, SolverError> {
    let n = nlp.num_variables();
    let m = nlp.num_constraints();
    if x0.len() != n {
        return Err(SolverError::InitialPoint { got: x0.len(), expected: n });
    }
    let exact = opts.hessian == HessianMode::Exact;
    let nnz_hess = match (exact, nlp.hessian_structure()) {
        (true, Some(s)) => s.len(),
        (true, None) => return Err(SolverError::NoHessian),
        (false, _) => 0,
    };
    let nnz_jac = nlp.jacobian_structure().len();
    let adapter = Adapter {
        nlp: RefCell::new(&mut *nlp),
        n,
        m,
        nnz_jac,
        nnz_hess,
        exact_hessian: exact,
        x0,
        warm,
        iterations: 0,
        times: RefCell::new(CallbackTimes::default()),
    };
    let _guard = mumps_lock();
    pin_ordering_threads();
    super::numenv::limit_blas_threads();
    let mut ip = Ipopt::new(adapter).map_err(|e| SolverError::Create(format!("{e:?}")))?;
    let mut set = |name: &str, v: OptionValue| -> Result<(), SolverError> {
        let ok = match &v {
            OptionValue::Num(x) => ip.set_option(name, *x).is_some(),
            OptionValue::Int(i) => ip.set_option(name, *i).is_some(),
            OptionValue::Str(s) => ip.set_option(name, s.as_str()).is_some(),
        };
        if ok { Ok(()) } else { Err(SolverError::Option { name: name.into(), value: format!("{v:?}") }) }
    };
    use OptionValue::{Int, Num, Str};
    set("tol", Num(opts.tol))?;
    set("constr_viol_tol", Num(opts.constr_viol_tol))?;
    set("compl_inf_tol", Num(opts.compl_inf_tol))?;
    set("acceptable_tol", Num(opts.acceptable_tol))?;
    set("max_iter", Int(opts.max_iter))?;
    let hess = if exact { "exact" } else { "limited-memory" };
    set("hessian_approximation", Str(hess.into()))?;
    if !exact {
        let system = match opts.low_rank_system {
            LowRankSystem::ShermanMorrison => "sherman-morrison",
            LowRankSystem::Extended => "extended",
        };
        set("limited_memory_aug_solver", Str(system.into()))?;
    }
    set("mu_strategy", Str(opts.mu_strategy.ipopt_name().into()))?;
    if let Some(mu) = opts.mu_init {
        set("mu_init", Num(mu))?;
    }
    set("bound_push", Num(opts.bound_push))?;
    set("bound_frac", Num(opts.bound_frac))?;
    set("print_level", Int(opts.print_level))?;
    set("sb", Str("yes".into()))?; // suppress IPOPT's banner
    // Without this IPOPT reads the options of a file `ipopt.opt` in the working
    // directory, if there is one, and a stray file would change the solutions under
    // the same content keys. A solve depends on its options and the code alone.
    set("option_file_name", Str(String::new()))?;
    if opts.user_scaling {
        set("nlp_scaling_method", Str("user-scaling".into()))?;
    }
    if opts.warm_start && warm.is_some() {
        set("warm_start_init_point", Str("yes".into()))?;
        if let Some(p) = opts.warm_start_push {
            for name in [
                "warm_start_bound_push",
                "warm_start_bound_frac",
                "warm_start_slack_bound_push",
                "warm_start_slack_bound_frac",
                "warm_start_mult_bound_push",
            ] {
                set(name, Num(p))?;
            }
        }
    }
    if opts.fast_step_computation {
        set("fast_step_computation", Str("yes".into()))?;
    }
    if opts.kkt_scaling == KktScaling::None {
        set("mumps_scaling", Int(0))?;
        set("mumps_permuting_scaling", Int(0))?;
    }
    // IPOPT's timing statistics go to a file of their own (the terminal stays quiet at
    // print_level 0); read after the solve for the profile. Level 3 holds the summary only.
    let output = IpoptOutputFile::new();
    if let Some(path) = output.0.to_str() {
        set("output_file", Str(path.into()))?;
        set("file_print_level", Int(3))?;
        set("print_timing_statistics", Str("yes".into()))?;
    }
    for (name, v) in &opts.extra {
        set(name, v.clone())?;
    }
    ip.set_intermediate_callback(Some(count_iteration::<P>));

    // Every solve orders its KKT matrix as a fresh process would: SCOTCH's random
    // state otherwise carries over from the solves before it in the process, and a
    // warm W = 100 step then took 56–75 iterations depending on what ran before
    // (measured on RBDS001 SOFT, the same inputs).
    super::mumps::reset_ordering_random_state();
    if opts.keep_hessian_shift && !super::hessian_shift::bound() {
        return Err(SolverError::HessianShiftUnbound);
    }
    let keeping = super::hessian_shift::Keeping::new(opts.keep_hessian_shift);
    let calls0 = super::mumps_calls::counted();
    let wall0 = Instant::now();
    let cpu0 = process_cpu_time();
    let res = ip.solve();
    let wall_time = wall0.elapsed().as_secs_f64();
    let cpu_time = process_cpu_time() - cpu0;
    let mumps_calls = calls0.zip(super::mumps_calls::counted()).map(|(before, after)| after.since(before));
    let kept_shifts = keeping.kept();
    drop(keeping);
    let status = Status::from_ipopt(res.status);
    let sol = res.solver_data.solution;
    let x = sol.primal_variables.to_vec();
    let multipliers = Multipliers {
        lambda: sol.constraint_multipliers.to_vec(),
        z_l: sol.lower_bound_multipliers.to_vec(),
        z_u: sol.upper_bound_multipliers.to_vec(),
    };
    let iterations = res.solver_data.problem.iterations;
    let callbacks = *res.solver_data.problem.times.borrow();
    drop(ip); // closes the output file
    let ipopt_timing = std::fs::read_to_string(&output.0).ok().as_deref().and_then(IpoptTiming::parse);

    let (objective, constraint_violation, bound_violation) = evaluate_at(nlp, &x);
    Ok(SolveReport {
        status,
        iterations,
        wall_time,
        cpu_time,
        objective,
        constraint_violation,
        bound_violation,
        x,
        multipliers,
        callbacks,
        ipopt_timing,
        mumps_calls,
        kept_shifts,
    })
}

/// f(x), the max constraint violation and the max bound violation at x, computed from
/// our own evaluation of g(x) (not IPOPT's scaled measure).
pub fn evaluate_at<P: Nlp>(nlp: &mut P, x: &[f64]) -> (f64, f64, f64) {
    let n = nlp.num_variables();
    let m = nlp.num_constraints();
    let mut g = vec![0.0; m];
    let (mut gl, mut gu) = (vec![0.0; m], vec![0.0; m]);
    let (mut xl, mut xu) = (vec![0.0; n], vec![0.0; n]);
    nlp.constraints(x, &mut g);
    nlp.constraint_bounds(&mut gl, &mut gu);
    nlp.bounds(&mut xl, &mut xu);
    let viol = |v: f64, l: f64, u: f64| (l - v).max(v - u).max(0.0);
    let cv = g.iter().zip(gl.iter().zip(&gu)).map(|(&v, (&l, &u))| viol(v, l, u)).fold(0.0, f64::max);
    let bv = x.iter().zip(xl.iter().zip(&xu)).map(|(&v, (&l, &u))| viol(v, l, u)).fold(0.0, f64::max);
    (nlp.objective(x), cv, bv)
}

/// Result of [`check_derivatives`]: largest errors of the analytic derivatives
/// against central finite differences, measured as |a − fd| / max(1, |fd|).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DerivativeCheck {
    pub gradient_error: f64,
    pub gradient_worst: usize,
    pub jacobian_error: f64,
    /// (row, column) of the worst Jacobian entry.
    pub jacobian_worst: (usize, usize),
    /// Largest |fd| at an entry outside the declared structure (should be ~0).
    pub missing_structure: f64,
}

/// Compare [`Nlp::gradient`] and [`Nlp::jacobian_values`] with central differences
/// of step `step` at `x` (column by column; costs 2n evaluations of f and g).
pub fn check_derivatives<P: Nlp>(nlp: &mut P, x: &[f64], step: f64) -> DerivativeCheck {
    let n = nlp.num_variables();
    let m = nlp.num_constraints();
    let mut grad = vec![0.0; n];
    nlp.gradient(x, &mut grad);
    let structure = nlp.jacobian_structure().to_vec();
    let mut vals = vec![0.0; structure.len()];
    nlp.jacobian_values(x, &mut vals);
    let mut by_col: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (&(r, c), &v) in structure.iter().zip(&vals) {
        by_col[c].push((r, v));
    }
    let err = |a: f64, fd: f64| (a - fd).abs() / fd.abs().max(1.0);
    let mut out = DerivativeCheck {
        gradient_error: 0.0,
        gradient_worst: 0,
        jacobian_error: 0.0,
        jacobian_worst: (0, 0),
        missing_structure: 0.0,
    };
    let mut xp = x.to_vec();
    let (mut gp, mut gm) = (vec![0.0; m], vec![0.0; m]);
    let mut dense_col = vec![f64::NAN; m];
    for j in 0..n {
        xp[j] = x[j] + step;
        let fp = nlp.objective(&xp);
        nlp.constraints(&xp, &mut gp);
        xp[j] = x[j] - step;
        let fm = nlp.objective(&xp);
        nlp.constraints(&xp, &mut gm);
        xp[j] = x[j];
        let e = err(grad[j], (fp - fm) / (2.0 * step));
        if e > out.gradient_error {
            out.gradient_error = e;
            out.gradient_worst = j;
        }
        for &(r, v) in &by_col[j] {
            dense_col[r] = v;
        }
        for r in 0..m {
            let fd = (gp[r] - gm[r]) / (2.0 * step);
            if dense_col[r].is_nan() {
                out.missing_structure = out.missing_structure.max(fd.abs());
            } else {
                let e = err(dense_col[r], fd);
                if e > out.jacobian_error {
                    out.jacobian_error = e;
                    out.jacobian_worst = (r, j);
                }
            }
        }
        for &(r, _) in &by_col[j] {
            dense_col[r] = f64::NAN;
        }
    }
    out
}

#[cfg(test)]
mod timing_tests {
    use super::IpoptTiming;

    #[test]
    fn timing_statistics_are_read_by_bucket_name() {
        // The layout of IPOPT 3.11's block (values from a real W = 100 solve).
        let text = "EXIT: Optimal\n\nTiming Statistics:\n\n\
OverallAlgorithm....................:      6.977 (sys:      0.423 wall:      8.331)\n\
 UpdateHessian......................:      1.508 (sys:      0.000 wall:      1.715)\n\
PDSystemSolverTotal.................:      5.193 (sys:      0.420 wall:      6.308)\n\
 LinearSystemSymbolicFactorization..:      0.223 (sys:      0.008 wall:      0.236)\n\
 LinearSystemBackSolve..............:      1.648 (sys:      0.009 wall:      1.835)\n\
Function Evaluations................:      1.624 (sys:      0.000 wall:      1.839)\n\
 Objective function.................:      0.004 (sys:      0.000 wall:      0.004)\n\
 Objective function gradient........:      0.035 (sys:      0.000 wall:      0.039)\n";
        let t = IpoptTiming::parse(text).unwrap();
        assert_eq!(t.overall, 8.331);
        assert_eq!(t.linear_system, 6.308);
        assert_eq!(t.symbolic, 0.236);
        assert_eq!(t.back_solve, 1.835);
        assert_eq!(t.function_evaluations, 1.839);
        assert!((t.factorization_and_refinement() - (6.308 - 0.236 - 1.835)).abs() < 1e-12);
        assert_eq!(IpoptTiming::parse("no statistics"), None);
        assert_eq!(IpoptTiming::parse(&text.replace("PDSystemSolverTotal", "Other")), None);
    }
}
