//! `record.json` of a solve item ([`SolveRecord`]); the item's tables are in
//! [`super::solve::item`] (re-exported here for existing callers).

pub use super::solve::item::{ItemOutputs, Solution, control_names, read_solution, solution_table};
use crate::contact::Eq1Params;
use serde::{Deserialize, Serialize};

/// Everything recorded about one solve (also one row of the solves table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveRecord {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub material: String,
    pub w: f64,
    pub n_intervals: usize,
    /// IPOPT status, e.g. "Solve_Succeeded".
    pub status: String,
    /// IPOPT success and all disqualifying checks of MODEL.md 8.9 passed.
    pub success: bool,
    pub iterations: usize,
    /// Wall and CPU time of the whole item: every attempt and the polish.
    pub wall_s: f64,
    pub cpu_s: f64,
    pub objective: f64,
    /// W · E_eff.
    pub effort_term: f64,
    /// E_eff (mean cubed excitation).
    pub effort: f64,
    pub tracking_term: f64,
    /// w_reg · E_reg.
    pub reg_term: f64,
    pub constraint_violation: f64,
    pub periodicity_residual: f64,
    /// Half-cycle duration T [s].
    pub duration: f64,
    pub speed: f64,
    pub duty_factor: f64,
    pub flight_nodes: usize,
    pub peak_grf_y_bw: f64,
    /// Failed checks of the accepted solution, then notes on the other attempt
    /// ("first attempt: …", "retry (cold) not better: …", "polish rejected: …");
    /// `success` alone says whether the solution is used.
    pub check_issues: Vec<String>,
    /// Plausibility flags that do not disqualify the solution (peak GRF band; see
    /// `ocp::check_solution`). Flagged solutions are kept and counted in the report.
    #[serde(default)]
    pub check_flags: Vec<String>,
    /// Number of attempts (1, or 2 after a retry from the alternative guess).
    pub attempts: usize,
    /// Iterations and status of the exact-Hessian polish (0 and "" when not polished).
    #[serde(default)]
    pub polish_iterations: usize,
    #[serde(default)]
    pub polish_status: String,
    /// What the accepted attempt started from (item key or guess description).
    pub started_from: String,
    pub height: f64,
    pub body_mass: f64,
    /// Eq. 1 parameters used at the heel (RF) and ball (FF) points.
    pub contact_rf: Eq1Params,
    pub contact_ff: Eq1Params,
}
