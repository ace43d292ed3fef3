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

use crate::model::params::{MUSCLE_NAMES, NU, NX, state_names};
use crate::pipeline::Table;
use anyhow::{Result, ensure};

/// Moved to the solve stage; re-exported for the readers of `record.json`.
pub use super::solve::record::SolveRecord;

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
