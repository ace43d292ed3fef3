//! Optimal control layer (MODEL.md 8): direct collocation of the running
//! problem, initial guesses, the W continuation and the IPOPT adapter.
//!
//! * [`solver`] — our NLP trait and the IPOPT adapter (options, result record).
//! * [`layout`] — decision-vector layout and trajectories.
//! * [`collocation`] — the discretised problem of MODEL.md 8.2–8.7.
//! * [`tracking`] — tracked signals and tracking data (MODEL.md 8.4).
//! * [`guess`] — standing problem and running guess (MODEL.md 8.9).
//! * [`hessian`] — exact Hessian of the Lagrangian of the collocation problem.
//! * [`multistart`] — the seeded perturbations of a chain's start (issue 18).
//! * [`blas`] — MUMPS's one-right-hand-side products without OpenBLAS's packing.
//! * [`ordering`] — MUMPS's SCOTCH orderings, computed once per graph and reused.
//! * [`numenv`] — the loaded BLAS/LAPACK/MUMPS/IPOPT libraries, BLAS on one thread.
//! * [`profile`] — where a study's solver time went (issue 15).
//! * [`continuation`] — the W continuation with its warm-start, retry and polish
//!   policy (MODEL.md 8.9–8.10), storage-agnostic.
//!
//! The API is single-threaded per solve; MUMPS is not thread-safe, so parallel
//! solves must run in separate processes.

#[cfg(target_arch = "x86_64")]
pub mod blas;
pub mod collocation;
pub mod continuation;
pub mod guess;
pub mod hessian;
pub mod hessian_shift;
pub mod layout;
pub mod multistart;
pub mod mumps;
pub mod mumps_calls;
pub mod numenv;
pub mod ordering;
pub mod profile;
pub mod sensitivity;
pub mod solver;
pub mod tracking;

pub use continuation::{polish_options, warm_start_options};

use collocation::{Bounds, Collocation, ObjectiveTerms, ProblemSpec, Symmetry, gait_bounds};
use guess::GRF_Y_OUTPUTS;
use layout::Trajectory;
use solver::{Multipliers, SolveReport, SolverOptions};
use tracking::TrackingData;

use crate::metabolics::measures::{peak_vertical_grf, stance_counts};
use crate::model::ImplicitDynamics;

/// Initial point of a running solve: a trajectory and, for warm starts, the
/// multipliers of the previous solve.
#[derive(Debug, Clone)]
pub struct InitialGuess {
    pub trajectory: Trajectory,
    pub multipliers: Option<Multipliers>,
}

impl InitialGuess {
    pub fn cold(trajectory: Trajectory) -> Self {
        Self { trajectory, multipliers: None }
    }
}

/// Result of one running solve.
#[derive(Debug, Clone)]
pub struct RunningSolution {
    /// Solver record (status, iterations, times, J, constraint violation, x*, multipliers).
    pub report: SolveReport,
    /// x_i, u_i at nodes 0…N and T.
    pub trajectory: Trajectory,
    /// W E_eff, E_eff, E_trk, w_reg E_reg at the solution.
    pub terms: ObjectiveTerms,
    /// Dynamics outputs at nodes 0…N−1 (for the gait model: GRF_x_r, GRF_y_r, GRF_x_l, GRF_y_l in BW).
    pub outputs: Vec<Vec<f64>>,
    /// max |periodicity residual| (MODEL.md 8.5).
    pub periodicity_residual: f64,
    pub spec: ProblemSpec,
}

impl RunningSolution {
    /// Warm start for the next solve of a continuation.
    pub fn as_guess(&self) -> InitialGuess {
        InitialGuess { trajectory: self.trajectory.clone(), multipliers: Some(self.report.multipliers.clone()) }
    }
}

/// Solve one running problem of the gait model (MODEL.md 8) with the default
/// bounds (MODEL.md 8.6) and mirror symmetry (MODEL.md 3.7).
pub fn solve_running<D: ImplicitDynamics>(
    dynamics: &D,
    tracking: &TrackingData,
    spec: &ProblemSpec,
    options: &SolverOptions,
    guess: &InitialGuess,
) -> anyhow::Result<RunningSolution> {
    solve_running_with(dynamics, tracking, spec, &gait_bounds(), &Symmetry::gait(), options, guess)
}

/// [`solve_running`] with explicit bounds and symmetry (any dynamics).
pub fn solve_running_with<D: ImplicitDynamics>(
    dynamics: &D,
    tracking: &TrackingData,
    spec: &ProblemSpec,
    bounds: &Bounds,
    symmetry: &Symmetry,
    options: &SolverOptions,
    guess: &InitialGuess,
) -> anyhow::Result<RunningSolution> {
    let mut nlp = Collocation::new(dynamics, tracking, spec.clone(), bounds.clone(), symmetry.clone())?;
    let layout = nlp.layout();
    let tr = if guess.trajectory.n_intervals() == spec.n_intervals {
        guess.trajectory.clone()
    } else {
        guess.trajectory.resample(spec.n_intervals)
    };
    let z0 = tr.pack(&layout);
    // Multipliers only fit the same problem size.
    let warm = guess.multipliers.as_ref().filter(|m| m.z_l.len() == z0.len());
    let report = solver::solve(&mut nlp, &z0, warm, options)?;
    let terms = nlp.objective_terms(&report.x);
    let periodicity_residual = nlp.periodicity_residual(&report.x);
    let trajectory = Trajectory::unpack(&layout, &report.x);
    let mut outputs = Vec::with_capacity(spec.n_intervals);
    for xi in trajectory.x.iter().take(spec.n_intervals) {
        let mut y = vec![0.0; dynamics.n_outputs()];
        dynamics.outputs_at(xi, &mut y, None);
        outputs.push(y);
    }
    Ok(RunningSolution { report, trajectory, terms, outputs, periodicity_residual, spec: spec.clone() })
}

/// Vertical GRF threshold for stance (MODEL.md 10.7 [PROPOSAL]): 0.05 BW, defined
/// with the gait measures in [`crate::metabolics::measures`].
pub use crate::metabolics::measures::STANCE_THRESHOLD_BW;

/// Outcome of [`check_solution`] (MODEL.md 8.9, "Optimal Solution Found is not enough").
#[derive(Debug, Clone, PartialEq)]
pub struct SolutionCheck {
    /// Nodes (of 0…N−1) with both feet below the stance threshold.
    pub flight_nodes: usize,
    /// Duty factor (n_R + n_L)/(2N) (MODEL.md 10.7).
    pub duty_factor: f64,
    /// Peak vertical GRF of either foot [BW].
    pub peak_grf_y: f64,
    /// Plausibility flags that do not disqualify a solution (see [`check_solution`]).
    pub flags: Vec<String>,
    /// Distance of T from its nearer bound [s].
    pub t_margin: f64,
    /// Human-readable reasons for failure; empty when the solution passes.
    pub issues: Vec<String>,
}

impl SolutionCheck {
    /// No disqualifying issue (flags allowed).
    pub fn passed(&self) -> bool {
        self.issues.is_empty()
    }
    /// No issue and no flag.
    pub fn clean(&self) -> bool {
        self.issues.is_empty() && self.flags.is_empty()
    }
}

/// Upper end of the sane objective range at effort weight `w`: 10 + W/2.
///
/// W·E_eff ≤ W (excitations in [0, 1]) and the running solutions measured here have
/// W·E_eff ≤ 0.13 W and E_trk ≤ 23 (mean squared z-score; RBDS002 tracks less
/// closely than RBDS001: J = 1.5–1.8, 3.1–4.2, 13–21, 85–150 at W = 1, 10, 100,
/// 1000 against 0.81, 1.58, 7.0, 46 for RBDS001, MODEL.md 8.11). A first bound of
/// 2 + W/10, calibrated on RBDS001 alone, rejected those valid gaits.
pub fn j_upper(w: f64) -> f64 {
    10.0 + 0.5 * w
}

/// Sanity checks of a gait solution (MODEL.md 8.9): solver success, T away from
/// its bounds (more than 1 % of the range), a flight phase and DF < 0.5 with the
/// 0.05 BW threshold (MODEL.md 10.7), and J in a sane range for its W. These are
/// `issues`: a solution with any of them is not a running solution of the problem
/// and is excluded downstream.
///
/// A peak vertical GRF outside 2–3.5 BW is a `flag` instead: MODEL.md asks for
/// "about" 2–3.5 BW, the band is a plausibility range of human running, not a
/// property of the optimum. Measured: at W = 1000 (effort-dominated, tracking
/// nearly off) converged CONTROL solutions with flight and the usual duty factor
/// peak at 3.57–3.60 BW; excluding them would drop exactly the runners whose
/// stiffer shoe gives higher impact forces and bias ΔE_met at that W. So a
/// flagged solution is retried once like a failed one, kept if the retry does not
/// clear the flag, and reported as flagged.
///
/// The J range 0 < J < [`j_upper`] catches gross failures such as MODEL.md 8.9's
/// J = 1771 at W = 1 (standing-like, no flight); the other checks judge the gait.
pub fn check_solution(sol: &RunningSolution, bounds: &Bounds) -> SolutionCheck {
    let mut issues = Vec::new();
    if !sol.report.status.is_success() {
        issues.push(format!("solver status {}", sol.report.status_str()));
    }
    let t = sol.trajectory.duration;
    let t_margin = (t - bounds.t_lower).min(bounds.t_upper - t);
    if t_margin < 0.01 * (bounds.t_upper - bounds.t_lower) {
        issues.push(format!("T = {t:.4} s at its bound"));
    }
    // The solver's outputs are the vertical GRF in BW at nodes 0…N−1; the same
    // measures as the metabolics stage (MODEL.md 10.7).
    let grf_r: Vec<f64> = sol.outputs.iter().map(|y| y[GRF_Y_OUTPUTS[0]]).collect();
    let grf_l: Vec<f64> = sol.outputs.iter().map(|y| y[GRF_Y_OUTPUTS[1]]).collect();
    let stance = stance_counts(&grf_r, &grf_l, STANCE_THRESHOLD_BW);
    let flight = stance.flight;
    let duty_factor = stance.duty_factor();
    let peak = peak_vertical_grf(&grf_r, &grf_l);
    if flight == 0 {
        issues.push("no flight phase".into());
    }
    if duty_factor >= 0.5 {
        issues.push(format!("duty factor {duty_factor:.3} ≥ 0.5"));
    }
    let mut flags = Vec::new();
    if !(2.0..=3.5).contains(&peak) {
        flags.push(format!("peak vertical GRF {peak:.3} BW outside 2–3.5"));
    }
    let j = sol.terms.total();
    let w = sol.terms.effort_weight;
    if !(j > 0.0 && j < j_upper(w)) {
        issues.push(format!("J = {j:.4} outside (0, {:.1}) for W = {w}", j_upper(w)));
    }
    if sol.periodicity_residual > 1e-6 {
        issues.push(format!("periodicity residual {:.2e}", sol.periodicity_residual));
    }
    SolutionCheck { flight_nodes: flight, duty_factor, peak_grf_y: peak, t_margin, issues, flags }
}

#[cfg(test)]
mod tests {
    use super::j_upper;

    #[test]
    fn objective_range_admits_every_measured_subject_and_rejects_the_known_failure() {
        // (W, largest J of a valid running solution measured on RBDS001–003)
        for (w, j) in [(1.0, 1.77), (10.0, 4.25), (100.0, 21.2), (1000.0, 150.2)] {
            assert!(j < j_upper(w), "W = {w}: J = {j} rejected");
        }
        // MODEL.md 8.9: an exact-Hessian run "succeeded" at J = 1771 for W = 1.
        assert!(1771.0 > j_upper(1.0));
    }
}
