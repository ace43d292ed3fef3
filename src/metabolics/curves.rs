//! The gait-cycle curves behind P Fig. 7: right-leg variables over a full gait
//! cycle of the right leg, built from the simulated half cycle and its mirror.

use crate::ingest::recording::Material;
use serde::{Deserialize, Serialize};

/// Variables of the Fig. 7 curves (stem of the `<stem>_r` / `<stem>_l` columns in
/// the solve item's `outputs` or `solution` table) and their labels.
pub const CURVES: [(&str, &str); 16] = [
    ("grf_x", "GRF x [BW]"),
    ("grf_y", "GRF y [BW]"),
    ("hip_flexion", "hip angle [deg]"),
    ("knee_angle", "knee angle [deg]"),
    ("ankle_angle", "ankle angle [deg]"),
    ("moment_hip", "hip moment [N m]"),
    ("moment_knee", "knee moment [N m]"),
    ("moment_ankle", "ankle moment [N m]"),
    ("u_Iliopsoas", "iliopsoas excitation"),
    ("u_Glutei", "glutei excitation"),
    ("u_Hamstrings", "hamstrings excitation"),
    ("u_Rectus", "rectus femoris excitation"),
    ("u_Vasti", "vasti excitation"),
    ("u_Gastroc", "gastrocnemius excitation"),
    ("u_Soleus", "soleus excitation"),
    ("u_TibialisAnt", "tibialis anterior excitation"),
];

/// Labels of the Fig. 7 curve variables, by variable.
pub fn curve_labels() -> std::collections::BTreeMap<&'static str, &'static str> {
    CURVES.iter().copied().collect()
}

/// Where a curve variable comes from and how it is scaled for Fig. 7.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CurveSource {
    /// Model outputs (GRF in N shown in BW, moments in N m as is).
    Outputs,
    /// Solution states (angles in rad shown in degrees) or excitations.
    Solution,
}

/// Source of a variable and the factor applied (1/BW for GRF, 180/π for angles).
pub fn curve_source(var: &str, body_weight: f64) -> (CurveSource, f64) {
    match var {
        "grf_x" | "grf_y" => (CurveSource::Outputs, 1.0 / body_weight),
        "hip_flexion" | "knee_angle" | "ankle_angle" => (CurveSource::Solution, 180.0 / std::f64::consts::PI),
        v if v.starts_with("moment_") => (CurveSource::Outputs, 1.0),
        _ => (CurveSource::Solution, 1.0),
    }
}

/// A right-leg curve over a full gait cycle (2N points): the right side over the
/// simulated half cycle (nodes 0…N−1), then the left side, which by the mirror
/// symmetry (MODEL.md 3.7) is the right leg's second half.
pub fn gait_cycle_curve(right: &[f64], left: &[f64], n: usize, scale: f64) -> Vec<f64> {
    right[..n].iter().chain(&left[..n]).map(|x| x * scale).collect()
}

/// One sample of a curve (a row of the metabolics `curves.parquet`, long format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub runner: String,
    pub material: Material,
    pub w: f64,
    pub variable: String,
    /// 0…2N−1 over the right leg's gait cycle.
    pub sample: i64,
    pub value: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_is_right_then_left() {
        assert_eq!(gait_cycle_curve(&[1.0, 2.0, 9.0], &[3.0, 4.0, 9.0], 2, 2.0), vec![2.0, 4.0, 6.0, 8.0]);
        assert_eq!(curve_source("moment_knee", 700.0), (CurveSource::Outputs, 1.0));
        assert_eq!(curve_labels().len(), CURVES.len());
    }

    #[test]
    fn curves_round_trip() {
        crate::pipeline::table::assert_round_trip(&[CurveRow {
            runner: "r".into(),
            material: Material::soft(),
            w: 100.0,
            variable: "grf_y".into(),
            sample: 3,
            value: 2.5,
        }]);
    }
}
