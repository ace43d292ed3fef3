//! Schema of one solved optimal control problem as stored by the `solve` stage
//! (one item artifact per runner × material × W) and read by `metabolics`:
//!
//! * `solution.parquet` — node, t, the 50 states (MODEL.md 3.4 names) and the
//!   16 excitations `u_<muscle>` at nodes 0…N;
//! * `outputs.parquet` — model outputs at nodes 0…N (GRF, CoP, joint moments,
//!   muscle forces, CE velocity and power, deformation and its rate), evaluated
//!   with the backward difference ẋ_i = (x_i − x_{i−1})/h that the collocation
//!   imposes (node 0 uses its periodic predecessor Π_x x_{N−1} − vT e_x);
//! * `record.json` — [`SolveRecord`].

use crate::contact::Eq1Params;
use crate::model::params::{MUSCLE_NAMES, NU, NX, state_names};
use crate::pipeline::Table;
use anyhow::{Result, ensure};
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

/// A trajectory at nodes 0…N.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub duration: f64,
    pub x: Vec<[f64; NX]>,
    pub u: Vec<[f64; NU]>,
}

impl Solution {
    pub fn n_intervals(&self) -> usize {
        self.x.len() - 1
    }
    pub fn h(&self) -> f64 {
        self.duration / self.n_intervals() as f64
    }
}

/// Column names of the excitations.
pub fn control_names() -> Vec<String> {
    MUSCLE_NAMES.iter().map(|m| format!("u_{m}")).collect()
}

/// `solution.parquet`.
pub fn solution_table(sol: &Solution) -> Table {
    let n = sol.x.len();
    let h = sol.h();
    let mut t = Table::new()
        .with("node", (0..n as i64).collect::<Vec<_>>())
        .with("t", (0..n).map(|i| i as f64 * h).collect::<Vec<_>>());
    for (k, name) in state_names().iter().enumerate() {
        t.push(name, sol.x.iter().map(|x| x[k]).collect::<Vec<_>>());
    }
    for (k, name) in control_names().iter().enumerate() {
        t.push(name, sol.u.iter().map(|u| u[k]).collect::<Vec<_>>());
    }
    t.with_meta("duration_s", format!("{:?}", sol.duration))
        .with_meta("units", "MODEL.md 3.4: m, rad, m/s, rad/s, L_opt, -; controls -")
}

/// Read `solution.parquet`.
pub fn read_solution(t: &Table) -> Result<Solution> {
    let n = t.n_rows();
    ensure!(n >= 2, "solution table has {n} nodes");
    // T is stored exactly in the metadata; the last time stamp is (N)·h.
    let duration = match t.meta.get("duration_s") {
        Some(s) => s.parse::<f64>().map_err(|e| anyhow::anyhow!("bad duration_s metadata `{s}`: {e}"))?,
        None => t.f64("t")?[n - 1],
    };
    let mut x = vec![[0.0; NX]; n];
    for (k, name) in state_names().iter().enumerate() {
        for (i, v) in t.f64(name)?.iter().enumerate() {
            x[i][k] = *v;
        }
    }
    let mut u = vec![[0.0; NU]; n];
    for (k, name) in control_names().iter().enumerate() {
        for (i, v) in t.f64(name)?.iter().enumerate() {
            u[i][k] = *v;
        }
    }
    Ok(Solution { duration, x, u })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solution_round_trip() {
        let n = 5;
        let sol = Solution {
            duration: 0.3141,
            x: (0..=n).map(|i| std::array::from_fn(|k| (i * 100 + k) as f64 * 0.01)).collect(),
            u: (0..=n).map(|i| std::array::from_fn(|k| (i + k) as f64 * 0.001)).collect(),
        };
        let t = solution_table(&sol);
        assert_eq!(t.names().len(), 2 + NX + NU);
        let back = read_solution(&t).unwrap();
        assert_eq!(back.x, sol.x);
        assert_eq!(back.u, sol.u);
        assert!((back.duration - sol.duration).abs() < 1e-15);
    }
}
