//! Schema of one solved optimal control problem as stored by the `solve` stage
//! (one item artifact per runner × material × W) and read by `metabolics`:
//!
//! * `solution.parquet` — node, t, the 50 states (MODEL.md 3.4 names) and the
//!   16 excitations `u_<muscle>` at nodes 0…N ([`Solution`]);
//! * `outputs.parquet` — model outputs at nodes 0…N (GRF, CoP, joint moments,
//!   muscle forces, CE velocity and power, deformation and its rate), evaluated
//!   with the backward difference ẋ_i = (x_i − x_{i−1})/h that the collocation
//!   imposes (node 0 uses its periodic predecessor Π_x x_{N−1} − vT e_x)
//!   ([`ItemOutputs`]);
//! * `record.json` — `SolveRecord`.

use crate::metabolics::measures::OutputSeries;
use crate::model::Model;
use crate::model::dynamics::Outputs;
use crate::model::params::{CONTACT_NAMES, JOINT_NAMES, MUSCLE_NAMES, NCONTACT, NJOINT, NU, NX, state_names};
use crate::model::symmetry::{STATE_MIRROR, TRANSLATED_STATE};
use crate::ocp::layout::Trajectory;
use crate::pipeline::Table;
use anyhow::{Result, ensure};

/// A trajectory at nodes 0…N.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub duration: f64,
    pub x: Vec<[f64; NX]>,
    pub u: Vec<[f64; NU]>,
}

impl Solution {
    /// The stored form of a trajectory (nodes 0…N, NX states and NU controls each).
    pub fn from_trajectory(tr: &Trajectory) -> Self {
        Solution {
            duration: tr.duration,
            x: tr.x.iter().map(|x| std::array::from_fn(|k| x[k])).collect(),
            u: tr.u.iter().map(|u| std::array::from_fn(|k| u[k])).collect(),
        }
    }
    /// The trajectory of the stored form (for a warm start or the NLP's decision vector).
    pub fn to_trajectory(&self) -> Trajectory {
        Trajectory {
            x: self.x.iter().map(|x| x.to_vec()).collect(),
            u: self.u.iter().map(|u| u.to_vec()).collect(),
            duration: self.duration,
        }
    }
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

/// Quantities per contact point, in column order: `<q>_<point>`.
pub const CONTACT_SERIES: [&str; 5] = ["fx", "fy", "d", "d_dot", "yc"];
/// Quantities per foot (r, l), in column order: `<q>_<side>`.
pub const FOOT_SERIES: [&str; 3] = ["grf_x", "grf_y", "cop_x"];
/// Quantities per joint, in column order: `<q>_<joint>`.
pub const JOINT_SERIES: [&str; 3] = ["moment", "moment_muscle", "moment_passive"];
/// Quantities per muscle, in column order: `<q>_<muscle>`.
pub const MUSCLE_SERIES: [&str; 4] = ["f_see", "f_ce", "v_ce", "p_ce"];
/// Foot suffixes.
pub const FOOT_SIDES: [&str; 2] = ["r", "l"];

/// `outputs.parquet` as a column struct: per node 0…N, the series of every
/// contact point, foot, joint and muscle, indexed `[entity][quantity]` in the
/// order of the `*_SERIES` lists and the model's name lists. Columns are
/// `node`, then per group, entity and quantity `<quantity>_<entity>`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ItemOutputs {
    pub node: Vec<i64>,
    /// [F_x, F_y, d, ḋ, y_c] per contact point (N, m, m/s, m).
    pub contact: [[Vec<f64>; 5]; NCONTACT],
    /// [GRF_x, GRF_y, CoP_x] per foot (N, m).
    pub feet: [[Vec<f64>; 3]; 2],
    /// [τ, τ_muscle, τ_passive] per joint (N m).
    pub joints: [[Vec<f64>; 3]; NJOINT],
    /// [F_SEE, F_CE, v_CE, P_CE] per muscle (N, m/s, W).
    pub muscles: [[Vec<f64>; 4]; NU],
}

fn group_names<const Q: usize>(quantities: [&str; Q], entities: &[&str]) -> Vec<String> {
    entities.iter().flat_map(|e| quantities.iter().map(move |q| format!("{q}_{e}"))).collect()
}

impl ItemOutputs {
    /// Column names after `node`, in the order of [`Self::series`].
    pub fn series_names() -> Vec<String> {
        [
            group_names(CONTACT_SERIES, &CONTACT_NAMES),
            group_names(FOOT_SERIES, &FOOT_SIDES),
            group_names(JOINT_SERIES, &JOINT_NAMES),
            group_names(MUSCLE_SERIES, &MUSCLE_NAMES),
        ]
        .concat()
    }

    /// Every series in column order.
    fn series(&self) -> impl Iterator<Item = &Vec<f64>> {
        let c = self.contact.iter().flatten();
        c.chain(self.feet.iter().flatten()).chain(self.joints.iter().flatten()).chain(self.muscles.iter().flatten())
    }

    fn series_mut(&mut self) -> impl Iterator<Item = &mut Vec<f64>> {
        let c = self.contact.iter_mut().flatten();
        c.chain(self.feet.iter_mut().flatten())
            .chain(self.joints.iter_mut().flatten())
            .chain(self.muscles.iter_mut().flatten())
    }

    /// Append the model outputs of one node.
    fn push(&mut self, node: i64, o: &Outputs) {
        self.node.push(node);
        for (c, s) in self.contact.iter_mut().enumerate() {
            let v = [o.grf_points[c][0], o.grf_points[c][1], o.d[c], o.d_dot[c], o.y_c[c]];
            s.iter_mut().zip(v).for_each(|(s, v)| s.push(v));
        }
        for (f, s) in self.feet.iter_mut().enumerate() {
            let v = [o.grf_feet[f][0], o.grf_feet[f][1], o.cop_x[f]];
            s.iter_mut().zip(v).for_each(|(s, v)| s.push(v));
        }
        for (j, s) in self.joints.iter_mut().enumerate() {
            let v = [o.joint_moments[j], o.joint_moments_muscle[j], o.joint_moments_passive[j]];
            s.iter_mut().zip(v).for_each(|(s, v)| s.push(v));
        }
        for (m, s) in self.muscles.iter_mut().enumerate() {
            let v = [o.f_see[m], o.f_ce[m], o.v_ce[m], o.p_ce[m]];
            s.iter_mut().zip(v).for_each(|(s, v)| s.push(v));
        }
    }

    /// Model outputs of `sol` at nodes 0…N with the collocation's backward
    /// differences; node 0 differences against the periodic predecessor (the
    /// mirrored node N−1 moved back by vT).
    pub fn compute(model: &Model, sol: &Solution, speed: f64) -> ItemOutputs {
        let n = sol.n_intervals();
        let h = sol.h();
        let mut out = ItemOutputs::default();
        for i in 0..=n {
            let prev: [f64; NX] = if i == 0 {
                let mut p: [f64; NX] = std::array::from_fn(|k| sol.x[n - 1][STATE_MIRROR[k]]);
                p[TRANSLATED_STATE] -= speed * sol.duration;
                p
            } else {
                sol.x[i - 1]
            };
            let xdot: [f64; NX] = std::array::from_fn(|k| (sol.x[i][k] - prev[k]) / h);
            out.push(i as i64, &model.outputs(&sol.x[i], &xdot, &sol.u[i]));
        }
        out
    }

    /// Write `outputs.parquet`.
    pub fn to_table(&self) -> Table {
        let mut t = Table::new().with("node", self.node.clone());
        for (name, s) in Self::series_names().iter().zip(self.series()) {
            t.push(name, s.clone());
        }
        t.with_meta("units", "N, m, m/s, N m, W; node 0 uses the periodic predecessor for ẋ")
    }

    /// Read `outputs.parquet`.
    pub fn from_table(t: &Table) -> Result<ItemOutputs> {
        let mut out = ItemOutputs { node: t.i64("node")?.to_vec(), ..ItemOutputs::default() };
        let n = out.node.len();
        for (name, s) in Self::series_names().iter().zip(out.series_mut()) {
            let v = t.f64(name).map_err(|e| anyhow::anyhow!("outputs table: {e:#}"))?;
            ensure!(v.len() == n, "outputs column `{name}` has {} rows, not {n}", v.len());
            *s = v.to_vec();
        }
        Ok(out)
    }

    /// Number of nodes (N + 1).
    pub fn n_nodes(&self) -> usize {
        self.node.len()
    }

    /// Vertical GRF of a foot (0 right, 1 left) [N].
    pub fn grf_y(&self, foot: usize) -> &[f64] {
        &self.feet[foot][1]
    }

    /// The series the solution measures use (MODEL.md 6.8, 10).
    pub fn measure_series(&self) -> OutputSeries<'_> {
        let knee_r = JOINT_NAMES.iter().position(|j| *j == "knee_r").expect("knee_r is a joint");
        OutputSeries {
            f_ce: std::array::from_fn(|m| self.muscles[m][1].as_slice()),
            fy: std::array::from_fn(|c| self.contact[c][1].as_slice()),
            d: std::array::from_fn(|c| self.contact[c][2].as_slice()),
            d_dot: std::array::from_fn(|c| self.contact[c][3].as_slice()),
            grf_y: [self.grf_y(0), self.grf_y(1)],
            moment_knee_r: &self.joints[knee_r][0],
        }
    }
}

/// `outputs.parquet` of a solution (kept as the solve stage's entry point).
pub fn outputs_table(model: &Model, sol: &Solution, speed: f64) -> Table {
    ItemOutputs::compute(model, sol, speed).to_table()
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

    /// The column layout of today's outputs.parquet, and write → Parquet → read.
    #[test]
    fn outputs_round_trip() {
        let names = ItemOutputs::series_names();
        assert_eq!(names.len(), 5 * NCONTACT + 3 * 2 + 3 * NJOINT + 4 * NU);
        assert_eq!(&names[..6], ["fx_heel_r", "fy_heel_r", "d_heel_r", "d_dot_heel_r", "yc_heel_r", "fx_ball_r"]);
        assert_eq!(names[20..23], ["grf_x_r", "grf_y_r", "cop_x_r"]);
        assert_eq!(names[26..29], ["moment_hip_r", "moment_muscle_hip_r", "moment_passive_hip_r"]);
        assert_eq!(names[44..48], ["f_see_Iliopsoas_r", "f_ce_Iliopsoas_r", "v_ce_Iliopsoas_r", "p_ce_Iliopsoas_r"]);
        let mut o = ItemOutputs { node: vec![0, 1, 2], ..ItemOutputs::default() };
        for (k, s) in o.series_mut().enumerate() {
            *s = vec![k as f64, 0.5 * k as f64, -1.0];
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("o.parquet");
        std::fs::write(&p, o.to_table().to_parquet_bytes().unwrap()).unwrap();
        let back = ItemOutputs::from_table(&Table::read_parquet(&p).unwrap()).unwrap();
        assert_eq!(back, o);
        assert_eq!(back.grf_y(1), &[24.0, 12.0, -1.0]);
    }
}
