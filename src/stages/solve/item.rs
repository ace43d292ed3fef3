//! Tables of one solve item. `outputs.parquet` (model outputs at nodes 0…N) is
//! written here; `solution.parquet` is in [`crate::stages::solution`].

use crate::model::Model;
use crate::model::params::{CONTACT_NAMES, JOINT_NAMES, MUSCLE_NAMES, NX};
use crate::model::symmetry::{STATE_MIRROR, TRANSLATED_STATE};
use crate::pipeline::Table;
use crate::stages::solution::Solution;

/// `outputs.parquet`: model outputs at every node with the backward differences
/// of the collocation (node 0: periodic predecessor Π_x x_{N−1} − vT e_x).
pub fn outputs_table(model: &Model, sol: &Solution, speed: f64) -> Table {
    let n = sol.n_intervals();
    let h = sol.h();
    let outs: Vec<_> = (0..=n)
        .map(|i| {
            let prev: [f64; NX] = if i == 0 {
                let mut p: [f64; NX] = std::array::from_fn(|k| sol.x[n - 1][STATE_MIRROR[k]]);
                p[TRANSLATED_STATE] -= speed * sol.duration;
                p
            } else {
                sol.x[i - 1]
            };
            let xdot: [f64; NX] = std::array::from_fn(|k| (sol.x[i][k] - prev[k]) / h);
            model.outputs(&sol.x[i], &xdot, &sol.u[i])
        })
        .collect();
    let mut t = Table::new().with("node", (0..=n as i64).collect::<Vec<_>>());
    let col = |f: &dyn Fn(&crate::model::dynamics::Outputs) -> f64| outs.iter().map(f).collect::<Vec<f64>>();
    for (c, name) in CONTACT_NAMES.iter().enumerate() {
        t.push(&format!("fx_{name}"), col(&|o| o.grf_points[c][0]));
        t.push(&format!("fy_{name}"), col(&|o| o.grf_points[c][1]));
        t.push(&format!("d_{name}"), col(&|o| o.d[c]));
        t.push(&format!("d_dot_{name}"), col(&|o| o.d_dot[c]));
        t.push(&format!("yc_{name}"), col(&|o| o.y_c[c]));
    }
    for (f, side) in ["r", "l"].iter().enumerate() {
        t.push(&format!("grf_x_{side}"), col(&|o| o.grf_feet[f][0]));
        t.push(&format!("grf_y_{side}"), col(&|o| o.grf_feet[f][1]));
        t.push(&format!("cop_x_{side}"), col(&|o| o.cop_x[f]));
    }
    for (j, name) in JOINT_NAMES.iter().enumerate() {
        t.push(&format!("moment_{name}"), col(&|o| o.joint_moments[j]));
        t.push(&format!("moment_muscle_{name}"), col(&|o| o.joint_moments_muscle[j]));
        t.push(&format!("moment_passive_{name}"), col(&|o| o.joint_moments_passive[j]));
    }
    for (m, name) in MUSCLE_NAMES.iter().enumerate() {
        t.push(&format!("f_see_{name}"), col(&|o| o.f_see[m]));
        t.push(&format!("f_ce_{name}"), col(&|o| o.f_ce[m]));
        t.push(&format!("v_ce_{name}"), col(&|o| o.v_ce[m]));
        t.push(&format!("p_ce_{name}"), col(&|o| o.p_ce[m]));
    }
    t.with_meta("units", "N, m, m/s, N m, W; node 0 uses the periodic predecessor for ẋ")
}
