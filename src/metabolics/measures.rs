//! Measures of one solved half gait cycle (P Sec. 2.2.4, MODEL.md 6.8, 10.1–10.3,
//! 10.7): gait descriptors (duty factor, flight, stride length, peak vertical GRF),
//! the midsole energy loss and the energy measures E_mus, E_mech, E_met. Each is
//! implemented once here; the solve checks (`ocp::check_solution`) and the
//! `metabolics` stage both call these functions.

use super::{MuscleMeasures, NodeMuscles, cycle_measures};
use crate::contact::energy::{dissipation_j, loop_area_trapezoid_j};
use crate::model::MuscleParams;
use crate::model::params::{NCONTACT, NU, NX, X_ACT, X_LCE};
use anyhow::{Result, ensure};
use serde::{Deserialize, Serialize};

/// Vertical GRF threshold for stance (MODEL.md 10.7 [PROPOSAL]): 0.05 BW. One value
/// for the solve checks and the metabolics stage, so their duty factors agree
/// (it is not a study setting for that reason).
pub const STANCE_THRESHOLD_BW: f64 = 0.05;

/// Stance and flight node counts of a half cycle (MODEL.md 10.7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StanceCounts {
    /// Nodes evaluated.
    pub nodes: usize,
    /// Nodes with the right foot's vertical GRF above the threshold.
    pub right: usize,
    /// Nodes with the left foot's vertical GRF above the threshold.
    pub left: usize,
    /// Nodes with both feet at or below the threshold.
    pub flight: usize,
}

impl StanceCounts {
    /// Duty factor DF = (n_R + n_L)/(2N): the stance time of one foot over its
    /// stride time, the half cycle plus its mirror (MODEL.md 10.7).
    pub fn duty_factor(&self) -> f64 {
        (self.right + self.left) as f64 / (2.0 * self.nodes.max(1) as f64)
    }
}

/// Count stance and flight nodes from the vertical GRF of the right and left foot
/// at the nodes 0…N−1 of the half cycle; `threshold` is in the unit of the forces
/// (BW for the solver's outputs, N for the stored outputs). MODEL.md 10.7.
pub fn stance_counts(grf_y_r: &[f64], grf_y_l: &[f64], threshold: f64) -> StanceCounts {
    assert_eq!(grf_y_r.len(), grf_y_l.len(), "one vertical GRF per foot and node");
    let mut c = StanceCounts { nodes: grf_y_r.len(), right: 0, left: 0, flight: 0 };
    for (&r, &l) in grf_y_r.iter().zip(grf_y_l) {
        c.right += usize::from(r > threshold);
        c.left += usize::from(l > threshold);
        c.flight += usize::from(r <= threshold && l <= threshold);
    }
    c
}

/// Peak vertical GRF of either foot over the given nodes (same unit as the input;
/// −∞ for no nodes). P Fig. 7 reports it in BW.
pub fn peak_vertical_grf(grf_y_r: &[f64], grf_y_l: &[f64]) -> f64 {
    grf_y_r.iter().chain(grf_y_l).copied().fold(f64::NEG_INFINITY, f64::max)
}

/// Stride length 2 v T [m]: the simulated half cycle of duration T is one step.
pub fn stride_length(speed: f64, duration: f64) -> f64 {
    2.0 * speed * duration
}

/// Midsole energy loss of one foot's contact points over the half cycle [J]
/// (MODEL.md 6.8): the dissipation form Σ β δ δ̇² h and, as a cross-check, the
/// trapezoid loop area of F_y over δ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyLoss {
    pub dissipation_j: f64,
    pub trapezoid_j: f64,
}

/// Deformation series of one contact point at nodes 0…N, as the model outputs
/// them (d in m, ḋ in m/s, F_y in N), with the point's Eq. 1 damping β [N s/mm²].
#[derive(Debug, Clone, Copy)]
pub struct ContactSeries<'a> {
    pub beta: f64,
    pub d: &'a [f64],
    pub d_dot: &'a [f64],
    pub fy: &'a [f64],
}

/// [`EnergyLoss`] summed over `points` in order (MODEL.md 6.8), `h` the node step [s].
/// Deformations are converted to mm (the unit of the Eq. 1 parameters).
pub fn midsole_energy_loss(points: &[ContactSeries<'_>], h: f64) -> EnergyLoss {
    let mut loss = EnergyLoss { dissipation_j: 0.0, trapezoid_j: 0.0 };
    for p in points {
        let delta: Vec<f64> = p.d.iter().map(|d| 1000.0 * d).collect();
        let rate: Vec<f64> = p.d_dot.iter().map(|d| 1000.0 * d).collect();
        loss.dissipation_j += dissipation_j(p.beta, &delta, &rate, h);
        loss.trapezoid_j += loop_area_trapezoid_j(&delta, p.fy);
    }
    loss
}

/// Everything [`measure_solution`] needs of one solve besides the trajectory.
#[derive(Debug, Clone, Copy)]
pub struct SolveConditions {
    /// Body mass M [kg].
    pub body_mass: f64,
    /// Running speed v [m/s].
    pub speed: f64,
    /// Eq. 1 damping β of the heel (RF) and ball (FF) points [N s/mm²].
    pub beta_heel: f64,
    pub beta_ball: f64,
}

/// Settings of the measures (`[metabolics]`).
#[derive(Debug, Clone, Copy)]
pub struct MeasureOptions {
    /// Basal rate b added to E_met [W/kg] (MODEL.md 10.3).
    pub basal_w_per_kg: f64,
}

/// The model outputs a measure needs, each at nodes 0…N (evaluated with the
/// collocation's backward differences; forces in N, moments in N m).
#[derive(Debug, Clone, Copy)]
pub struct OutputSeries<'a> {
    /// CE force per muscle (MODEL.md 3.5 order).
    pub f_ce: [&'a [f64]; NU],
    /// Per contact point (heel_r, ball_r, heel_l, ball_l): F_y, d, ḋ.
    pub fy: [&'a [f64]; NCONTACT],
    pub d: [&'a [f64]; NCONTACT],
    pub d_dot: [&'a [f64]; NCONTACT],
    /// Vertical GRF of the right and left foot.
    pub grf_y: [&'a [f64]; 2],
    /// Right knee moment.
    pub moment_knee_r: &'a [f64],
}

/// Measures of one solved half cycle (one row of `measures.parquet` with the
/// solve's identity).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveMeasures {
    pub e_mus: f64,
    /// W (all 16 muscles).
    pub e_mech: f64,
    pub e_mech_per_kg: f64,
    /// J/(kg m), with the basal rate.
    pub e_met: f64,
    pub e_met_no_basal: f64,
    /// Midsole energy loss of the right foot, dissipation form [J] (MODEL.md 6.8).
    pub energy_loss_j: f64,
    /// Cross-check: trapezoid loop area of F_y over δ [J].
    pub energy_loss_trapezoid_j: f64,
    pub duty_factor: f64,
    /// 2 v T [m].
    pub stride_length: f64,
    pub peak_grf_y_bw: f64,
    /// Peak right knee extension moment [N m].
    pub peak_knee_extension_moment: f64,
    /// Minimum vertical force of any contact point [N] (adhesive damping, MODEL.md 6.4).
    pub min_fy: f64,
}

/// Measures of a half cycle with trajectory `x`, `u` at nodes 0…N and duration T.
/// The muscle quantities pair x_{i+1} with (x_{i+1} − x_i)/h (MODEL.md 10.2, proposal,
/// the pairing that satisfies the collocated dynamics), E_mus uses u_0…u_{N−1}
/// (MODEL.md 8.3), the gait descriptors the nodes 0…N−1 (MODEL.md 10.7).
pub struct HalfCycle<'a> {
    pub duration: f64,
    pub x: &'a [[f64; NX]],
    pub u: &'a [[f64; NU]],
}

/// All measures of one solution plus the per-muscle values (P Tab. 3).
pub fn measure_solution(
    cycle: &HalfCycle<'_>,
    out: &OutputSeries<'_>,
    muscles: &[MuscleParams],
    cond: &SolveConditions,
    opt: &MeasureOptions,
) -> Result<(SolveMeasures, Vec<MuscleMeasures>)> {
    ensure!(cycle.x.len() >= 2 && cycle.u.len() == cycle.x.len(), "trajectory has {} nodes", cycle.x.len());
    let n = cycle.x.len() - 1;
    ensure!(out.moment_knee_r.len() == n + 1, "outputs have {} rows for {} nodes", out.moment_knee_r.len(), n + 1);
    let h = cycle.duration / n as f64;
    let (x, u) = (cycle.x, cycle.u);
    let nodes: Vec<NodeMuscles> = (1..=n)
        .map(|i| NodeMuscles {
            u: u[i],
            a: std::array::from_fn(|m| x[i][X_ACT + m]),
            lce: std::array::from_fn(|m| x[i][X_LCE + m]),
            lce_dot: std::array::from_fn(|m| (x[i][X_LCE + m] - x[i - 1][X_LCE + m]) / h),
            f_ce: std::array::from_fn(|m| out.f_ce[m][i]),
        })
        .collect();
    let c = cycle_measures(muscles, cond.body_mass, cond.speed, &nodes, &u[..n], opt.basal_w_per_kg);
    // Energy loss of the right foot's two contact points (MODEL.md 6.8).
    let right_foot = [(0, cond.beta_heel), (1, cond.beta_ball)].map(|(p, beta)| ContactSeries {
        beta,
        d: &out.d[p][..=n],
        d_dot: &out.d_dot[p][..=n],
        fy: &out.fy[p][..=n],
    });
    let loss = midsole_energy_loss(&right_foot, h);
    let min_fy = out.fy.iter().map(|v| v.iter().copied().fold(f64::INFINITY, f64::min)).fold(f64::INFINITY, f64::min);
    let bw = cond.body_mass * 9.81;
    let [gr, gl] = out.grf_y;
    let stance = stance_counts(&gr[..n], &gl[..n], STANCE_THRESHOLD_BW * bw);
    let m = SolveMeasures {
        e_mus: c.e_mus,
        e_mech: c.e_mech,
        e_mech_per_kg: c.e_mech_per_kg,
        e_met: c.e_met,
        e_met_no_basal: c.e_met_no_basal,
        energy_loss_j: loss.dissipation_j,
        energy_loss_trapezoid_j: loss.trapezoid_j,
        duty_factor: stance.duty_factor(),
        stride_length: stride_length(cond.speed, cycle.duration),
        peak_grf_y_bw: peak_vertical_grf(&gr[..n], &gl[..n]) / bw,
        peak_knee_extension_moment: out.moment_knee_r[..n].iter().copied().fold(f64::NEG_INFINITY, f64::max),
        min_fy,
    };
    Ok((m, c.muscles))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stance_counts_and_duty_factor() {
        // 4 nodes: right stance at 0, 1; left at 3; node 2 is flight.
        let r = [0.9, 0.2, 0.05, 0.0];
        let l = [0.0, 0.0, 0.01, 1.4];
        let c = stance_counts(&r, &l, STANCE_THRESHOLD_BW);
        assert_eq!(c, StanceCounts { nodes: 4, right: 2, left: 1, flight: 1 });
        assert_eq!(c.duty_factor(), 3.0 / 8.0);
        // The same forces in N with the threshold in N give the same counts.
        let bw = 70.0 * 9.81;
        let (rn, ln): (Vec<f64>, Vec<f64>) = r.iter().zip(&l).map(|(a, b)| (a * bw, b * bw)).unzip();
        assert_eq!(stance_counts(&rn, &ln, STANCE_THRESHOLD_BW * bw).duty_factor(), c.duty_factor());
        assert_eq!(peak_vertical_grf(&r, &l), 1.4);
        assert_eq!(stance_counts(&[], &[], 0.05).duty_factor(), 0.0);
    }

    #[test]
    fn stride_is_two_steps() {
        assert_eq!(stride_length(3.5, 0.35), 2.0 * 3.5 * 0.35);
    }
}
