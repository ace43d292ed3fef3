//! Tracking data preparation (MODEL.md 8.4): convention check, mirrored periodic
//! resampling of mean and variance to the N collocation nodes, variance floor.
//!
//! Conventions. The shared-data tracking files (and the figshare derivation of
//! [`super::fukuchi::half_cycle_from_figshare`]) are already in the model's
//! conventions (MODEL.md 3.2; data README 2.4): angles in rad with hip flexion,
//! knee extension (flexion negative) and ankle dorsiflexion positive, GRF in body
//! weights with x forward and y up. No mapping is applied; [`check_conventions`]
//! verifies this with coarse physiological bounds so that data in degrees, with a
//! flipped knee sign or GRF in N fail loudly instead of being tracked.

use super::fukuchi::{HalfCycleData, N_HALF_SAMPLES, SignalKind, TRACKING_VARIABLES};
use serde::{Deserialize, Serialize};

/// Default number of collocation intervals (MODEL.md 8.2, [PAPER] N = 100).
pub const DEFAULT_NODES: usize = 100;
/// Fewest collocation nodes a study may ask for: the half cycle must resolve the
/// stance phase (about a third of it at running speeds) with several nodes, and
/// below ten the trapezoidal defects no longer describe a running stride.
pub const MIN_NODES: usize = 10;

/// σ²_min of the variance floor for angles, (2°)² in rad² (MODEL.md 8.4 step 2).
pub fn angle_var_min() -> f64 {
    2f64.to_radians().powi(2)
}
/// σ²_min of the variance floor for GRF [BW²] (MODEL.md 8.4 step 2).
pub const GRF_VAR_MIN: f64 = 0.0004;

#[derive(Debug, thiserror::Error)]
pub enum TrackingError {
    #[error("subject {subject}: {msg}")]
    Invalid { subject: u32, msg: String },
    #[error("subject {subject}: convention check failed: {msg}")]
    Convention { subject: u32, msg: String },
}

/// One row of the prepared tracking table (long format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingRow {
    /// Collocation node i = 0..N−1.
    pub node: usize,
    /// Phase i/N of the half cycle.
    pub phase: f64,
    pub variable: String,
    /// Mean [rad or BW].
    pub mean: f64,
    /// Floored variance [rad² or BW²] (MODEL.md 8.4 step 2).
    pub var: f64,
}

/// Prepared tracking data of one subject: rows grouped by variable in
/// [`TRACKING_VARIABLES`] order, nodes ascending within a variable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingTable {
    pub subject: u32,
    pub n_nodes: usize,
    pub rows: Vec<TrackingRow>,
}

impl TrackingTable {
    /// Means and variances of one variable over the nodes.
    pub fn series(&self, variable: &str) -> Option<(Vec<f64>, Vec<f64>)> {
        let r: Vec<&TrackingRow> = self.rows.iter().filter(|r| r.variable == variable).collect();
        if r.is_empty() {
            return None;
        }
        Some((r.iter().map(|r| r.mean).collect(), r.iter().map(|r| r.var).collect()))
    }
}

/// Mirror partner of a tracked variable (`_r` ↔ `_l`), MODEL.md 3.7.
pub fn mirror_partner(variable: &str) -> Option<String> {
    if let Some(b) = variable.strip_suffix("_r") {
        Some(format!("{b}_l"))
    } else {
        variable.strip_suffix("_l").map(|b| format!("{b}_r"))
    }
}

/// Mirrored periodic linear interpolation (MODEL.md 8.4 step 1, [PROPOSAL]).
///
/// `x` holds n samples at phases k/n of the half cycle, `partner` its mirror signal.
/// Under the half-cycle symmetry the signal continues after its last sample with the
/// partner's first sample (right leg over the second half = left leg over the first
/// half, data README 2.3), so the value at phase p ∈ [0, 1) is interpolated linearly
/// between samples ⌊pn⌋ and ⌊pn⌋+1, the latter being `partner[0]` past the end.
/// Writes `out.len()` = N values at phases i/N. No extrapolation occurs.
pub fn resample_mirrored(x: &[f64], partner: &[f64], out: &mut [f64]) {
    let n = x.len();
    let nn = out.len();
    for (i, o) in out.iter_mut().enumerate() {
        // position i·n/N in samples, split exactly into integer part and fraction
        let k = i * n / nn;
        let f = (i * n % nn) as f64 / nn as f64;
        let next = if k + 1 < n { x[k + 1] } else { partner[0] };
        *o = if f == 0.0 { x[k] } else { x[k] * (1.0 - f) + next * f };
    }
}

/// Variance floor of MODEL.md 8.4 step 2 ([TOOLBOX] `correctVariance`), in place:
/// σ̄² = mean of `var`; if σ̄² < 0.1 σ²_min then σ̄² = σ²_min; every value below
/// 0.1 σ̄² is raised to 0.1 σ̄². Returns the number of raised values.
pub fn floor_variance(var: &mut [f64], var_min: f64) -> usize {
    let mut mean = var.iter().sum::<f64>() / var.len() as f64;
    if mean < 0.1 * var_min {
        mean = var_min;
    }
    let floor = 0.1 * mean;
    let mut raised = 0;
    for v in var.iter_mut() {
        if *v < floor {
            *v = floor;
            raised += 1;
        }
    }
    raised
}

/// Resample a half-cycle data set to `n_nodes` nodes (mirrored interpolation) and floor
/// the variances afterwards (MODEL.md 8.4 steps 1-2). The input must hold the ten
/// [`TRACKING_VARIABLES`] with equal sample counts.
pub fn prepare(data: &HalfCycleData, n_nodes: usize) -> Result<TrackingTable, TrackingError> {
    let invalid = |msg: String| TrackingError::Invalid { subject: data.subject, msg };
    if n_nodes == 0 {
        return Err(invalid("number of nodes must be positive".into()));
    }
    let mut rows = Vec::with_capacity(n_nodes * TRACKING_VARIABLES.len());
    let mut mean = vec![0.0; n_nodes];
    let mut var = vec![0.0; n_nodes];
    for name in TRACKING_VARIABLES {
        let s = data.signal(name).ok_or_else(|| invalid(format!("variable `{name}` missing")))?;
        let pname = mirror_partner(name).unwrap_or_default();
        let p = data.signal(&pname).ok_or_else(|| invalid(format!("mirror partner `{pname}` of `{name}` missing")))?;
        let n = s.mean.len();
        if n < 2 || s.var.len() != n || p.mean.len() != n || p.var.len() != n {
            return Err(invalid(format!("`{name}`/`{pname}`: inconsistent sample counts")));
        }
        resample_mirrored(&s.mean, &p.mean, &mut mean);
        resample_mirrored(&s.var, &p.var, &mut var);
        let var_min = match s.kind {
            SignalKind::Angle => angle_var_min(),
            SignalKind::Grf => GRF_VAR_MIN,
        };
        floor_variance(&mut var, var_min);
        for i in 0..n_nodes {
            rows.push(TrackingRow {
                node: i,
                phase: i as f64 / n_nodes as f64,
                variable: name.to_string(),
                mean: mean[i],
                var: var[i],
            });
        }
    }
    Ok(TrackingTable { subject: data.subject, n_nodes, rows })
}

/// Figures of the convention check (data README 2.3-2.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConventionReport {
    /// Peak right vertical GRF [BW] and its phase (fraction of the half cycle).
    pub grf_y_r_peak: f64,
    pub grf_y_r_peak_phase: f64,
    /// Right-foot contact (GRF_y_r > 0.001 BW, README 2.3): length in samples of the
    /// first contact run of the half cycle.
    pub contact_samples: usize,
    /// Largest |GRF| of the left foot over the half cycle [BW].
    pub grf_l_max_abs: f64,
    /// Largest knee angle (either side) [rad]; flexion is negative.
    pub knee_max: f64,
    /// Smallest knee angle (either side) [rad].
    pub knee_min: f64,
    /// Right hip angle at right heel strike [rad].
    pub hip_r_at_hs: f64,
    /// Right horizontal GRF, mean over the first 20 % of contact (braking: negative) [BW].
    pub grf_x_r_early: f64,
    /// Largest |angle| of any angle signal [rad].
    pub angle_max_abs: f64,
}

/// Verify that a half-cycle data set follows the model conventions (MODEL.md 3.2, 8.4;
/// data README 2.4). Coarse bounds, chosen to catch unit and sign errors, not to judge
/// the running pattern: angles within ±π (not degrees); knee never hyperextended by more
/// than 0.35 rad (flexion negative); hip flexed (> 0) at right heel strike; peak vertical
/// GRF 1.2–5 BW (not N, not N/kg) during the first 70 % of the half cycle; left GRF
/// ≈ 0 (< 0.05 BW, the left foot is in the air); horizontal GRF negative (braking) early
/// in contact (x forward).
pub fn check_conventions(data: &HalfCycleData) -> Result<ConventionReport, TrackingError> {
    let fail = |msg: String| TrackingError::Convention { subject: data.subject, msg };
    let get = |n: &str| data.signal(n).ok_or_else(|| fail(format!("variable `{n}` missing")));
    let gy = &get("GRF_y_r")?.mean;
    let gx = &get("GRF_x_r")?.mean;
    let n = gy.len();
    let (k_peak, &peak) =
        gy.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).ok_or_else(|| fail("GRF_y_r empty".into()))?;
    // contact: the run of samples above 0.001 BW (README 2.3) starting at or just after heel strike
    let first = gy.iter().position(|&v| v > 0.001).unwrap_or(0);
    let contact_samples = gy[first..].iter().take_while(|&&v| v > 0.001).count();
    let early = (contact_samples / 5).max(1).min(n - first);
    let grf_x_r_early = gx[first..first + early].iter().sum::<f64>() / early as f64;
    let grf_l_max_abs = get("GRF_x_l")?.mean.iter().chain(&get("GRF_y_l")?.mean).fold(0.0f64, |m, v| m.max(v.abs()));
    let knees: Vec<f64> = get("knee_angle_r")?.mean.iter().chain(&get("knee_angle_l")?.mean).copied().collect();
    let knee_max = knees.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let knee_min = knees.iter().copied().fold(f64::INFINITY, f64::min);
    let hip_r_at_hs = get("hip_flexion_r")?.mean[0];
    let mut angle_max_abs = 0.0f64;
    for s in data.signals.iter().filter(|s| s.kind == SignalKind::Angle) {
        angle_max_abs = s.mean.iter().fold(angle_max_abs, |m, v| m.max(v.abs()));
    }
    let r = ConventionReport {
        grf_y_r_peak: peak,
        grf_y_r_peak_phase: k_peak as f64 / n as f64,
        contact_samples,
        grf_l_max_abs,
        knee_max,
        knee_min,
        hip_r_at_hs,
        grf_x_r_early,
        angle_max_abs,
    };
    if n != N_HALF_SAMPLES {
        return Err(fail(format!("{n} samples per signal, expected {N_HALF_SAMPLES}")));
    }
    if r.angle_max_abs > std::f64::consts::PI {
        return Err(fail(format!("angle magnitude {:.3} > π: angles not in rad?", r.angle_max_abs)));
    }
    if r.knee_max > 0.35 || r.knee_min > -0.3 {
        return Err(fail(format!(
            "knee angle range [{:.3}, {:.3}] rad: knee flexion must be negative",
            r.knee_min, r.knee_max
        )));
    }
    if r.hip_r_at_hs <= 0.0 {
        return Err(fail(format!("right hip {:.3} rad at heel strike: hip flexion must be positive", r.hip_r_at_hs)));
    }
    if !(1.2..=5.0).contains(&r.grf_y_r_peak) || r.grf_y_r_peak_phase > 0.7 {
        return Err(fail(format!(
            "peak vertical GRF {:.3} BW at phase {:.2}: expected 1.2-5 BW during stance (GRF in BW?)",
            r.grf_y_r_peak, r.grf_y_r_peak_phase
        )));
    }
    if r.grf_l_max_abs > 0.05 {
        return Err(fail(format!(
            "left GRF up to {:.3} BW in the half cycle; the left foot must be in the air",
            r.grf_l_max_abs
        )));
    }
    if r.grf_x_r_early >= 0.0 {
        return Err(fail(format!(
            "horizontal GRF {:.4} BW early in contact: braking must be negative (x forward)",
            r.grf_x_r_early
        )));
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirrored_interpolation_wraps_to_partner() {
        let x = [0.0, 1.0, 2.0, 3.0];
        let p = [10.0, 11.0, 12.0, 13.0];
        let mut out = [0.0; 8];
        resample_mirrored(&x, &p, &mut out);
        assert_eq!(out, [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 6.5]);
    }

    #[test]
    fn floor_rule() {
        // mean 2.525e-5 < 0.1 * 4e-4 → mean := 4e-4, floor 4e-5
        let mut v = vec![1e-6, 2e-5, 3e-5, 5e-5];
        let raised = floor_variance(&mut v, 4e-4);
        assert_eq!(raised, 3);
        assert_eq!(v, vec![4e-5, 4e-5, 4e-5, 5e-5]);
        // mean 4.775e-5 ≥ 4e-5 is kept → floor 4.775e-6
        let mut v = vec![1e-6, 1e-4, 4e-5, 5e-5];
        assert_eq!(floor_variance(&mut v, 4e-4), 1);
        assert!((v[0] - 4.775e-6).abs() < 1e-20 && v[1..] == [1e-4, 4e-5, 5e-5]);
        // mean 1.0 → floor 0.1
        let mut v = vec![0.05, 1.95, 1.0];
        floor_variance(&mut v, 4e-4);
        assert_eq!(v, vec![0.1, 1.95, 1.0]);
    }
}
