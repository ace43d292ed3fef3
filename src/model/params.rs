//! Model parameters: the default parameter file (`data/model/gait2d_paper.toml`),
//! Winter scaling to a runner's height and mass (MODEL.md 4.1) and the per-runner,
//! per-material instantiation.

use crate::contact::Eq1Params;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Number of generalised coordinates (MODEL.md 3.2).
pub const NQ: usize = 9;
/// Number of states x = [q, q̇, L̃, a] (P Eq. 2).
pub const NX: usize = 50;
/// Number of muscles / controls.
pub const NU: usize = 16;
/// Muscles per leg.
pub const NMUS_LEG: usize = 8;
/// Joints with moments: hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l.
pub const NJOINT: usize = 6;
/// Contact points: heel_r, ball_r, heel_l, ball_l.
pub const NCONTACT: usize = 4;

/// Offsets of the state blocks in x = [q, q̇, L̃, a] (MODEL.md 3.4): x[X_Q + k] = q_k,
/// x[X_QDOT + k] = q̇_k, x[X_LCE + m] = L̃_CE of muscle m, x[X_ACT + m] = a_m
/// (muscles in [`MUSCLE_NAMES`] order, right leg first).
pub const X_Q: usize = 0;
pub const X_QDOT: usize = NQ;
pub const X_LCE: usize = 2 * NQ;
pub const X_ACT: usize = 2 * NQ + NU;
const _: () = assert!(X_ACT + NU == NX);

pub const COORD_NAMES: [&str; NQ] = [
    "pelvis_tx",
    "pelvis_ty",
    "pelvis_tilt",
    "hip_flexion_r",
    "knee_angle_r",
    "ankle_angle_r",
    "hip_flexion_l",
    "knee_angle_l",
    "ankle_angle_l",
];
pub const MUSCLE_NAMES: [&str; NU] = [
    "Iliopsoas_r",
    "Glutei_r",
    "Hamstrings_r",
    "Rectus_r",
    "Vasti_r",
    "Gastroc_r",
    "Soleus_r",
    "TibialisAnt_r",
    "Iliopsoas_l",
    "Glutei_l",
    "Hamstrings_l",
    "Rectus_l",
    "Vasti_l",
    "Gastroc_l",
    "Soleus_l",
    "TibialisAnt_l",
];
pub const JOINT_NAMES: [&str; NJOINT] = ["hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l"];
pub const CONTACT_NAMES: [&str; NCONTACT] = ["heel_r", "ball_r", "heel_l", "ball_l"];

/// Names of the 50 states in MODEL.md 3.4 order.
pub fn state_names() -> Vec<String> {
    let mut v: Vec<String> = COORD_NAMES.iter().map(|s| s.to_string()).collect();
    v.extend(COORD_NAMES.iter().map(|s| format!("{s}_u")));
    v.extend(MUSCLE_NAMES.iter().map(|s| format!("{s}_Lce")));
    v.extend(MUSCLE_NAMES.iter().map(|s| format!("{s}_a")));
    v
}

/// Hill-type muscle parameters of one muscle (MODEL.md 5.6). Units as MODEL.md 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuscleParams {
    pub name: String,
    /// Maximal isometric force [N].
    pub f_max: f64,
    /// Optimal CE length [m].
    pub l_opt: f64,
    /// Width of the force-length Gaussian [L_opt].
    pub width: f64,
    /// PEE slack length [L_opt].
    pub l_pee_slack: f64,
    /// SEE slack length [m].
    pub l_see_slack: f64,
    /// Muscle-tendon length at zero joint angles [m].
    pub l0: f64,
    /// Moment arms at hip, knee, ankle of the muscle's own leg [m].
    pub arms: [f64; 3],
    /// Fast-twitch fibre fraction.
    pub ft: f64,
    /// PEE stiffness [F_max / L_opt²].
    pub k_pee: f64,
    /// SEE strain at F_max.
    pub u_max: f64,
    /// Maximal shortening velocity [L_opt/s].
    pub v_max: f64,
    /// Activation time constant [s].
    pub t_act: f64,
    /// Deactivation time constant [s].
    pub t_deact: f64,
    /// Maximal eccentric force [F_max].
    pub g_max: f64,
    /// Hill constant [F_max].
    pub a_rel: f64,
}

impl MuscleParams {
    /// SEE stiffness k_SEE = 1/(u_max² L_SEE,slack²) [F_max/m²] (MODEL.md 5.2).
    pub fn k_see(&self) -> f64 {
        1.0 / (self.u_max * self.u_max * self.l_see_slack * self.l_see_slack)
    }
    /// c1 = 1/T_act − 1/T_deact [1/s] (MODEL.md 5.4).
    pub fn c1(&self) -> f64 {
        1.0 / self.t_act - 1.0 / self.t_deact
    }
    /// c2 = 1/T_deact [1/s].
    pub fn c2(&self) -> f64 {
        1.0 / self.t_deact
    }
    /// c3 = V_max A_rel (G_max − 1)/(A_rel + 1) [L_opt/s] (MODEL.md 5.2).
    pub fn c3(&self) -> f64 {
        self.v_max * self.a_rel * (self.g_max - 1.0) / (self.a_rel + 1.0)
    }
    /// Muscle mass (F_max/σ) ρ L_opt [kg], σ = 250 kPa, ρ = 1059.7 kg/m³ (MODEL.md 10.3).
    pub fn mass(&self) -> f64 {
        self.f_max / 250e3 * 1059.7 * self.l_opt
    }
}

/// Rigid segment: mass [kg], inertia about CoM [kg m²], CoM in segment frame [m], length [m].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SegmentParams {
    pub mass: f64,
    pub inertia: f64,
    pub com: [f64; 2],
    pub length: f64,
}

/// Passive joint moment parameters (MODEL.md 4.5), angles in rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointParams {
    pub min: f64,
    pub max: f64,
    pub k2: f64,
    pub d: f64,
    pub b: f64,
    pub k1: f64,
    pub phi0: f64,
}

/// Contact configuration shared by all four points (MODEL.md 6.1-6.5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactParams {
    /// Heel point in the foot frame [m].
    pub heel: [f64; 2],
    /// Ball point in the foot frame [m].
    pub ball: [f64; 2],
    pub y0: f64,
    pub v0: f64,
    pub friction: f64,
    /// Eq. 1 parameters of the rearfoot (heel points).
    pub rf: Eq1Params,
    /// Eq. 1 parameters of the forefoot (ball points).
    pub ff: Eq1Params,
}

/// All parameters of one model instance (one runner, one material).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelParams {
    pub height: f64,
    pub body_mass: f64,
    pub gravity: f64,
    pub air_drag: f64,
    pub hat: SegmentParams,
    pub thigh: SegmentParams,
    pub shank: SegmentParams,
    pub foot: SegmentParams,
    /// hip, knee, ankle (identical for both sides).
    pub joints: [JointParams; 3],
    /// Right-leg muscles in MODEL.md 3.5 order; left muscles are identical.
    pub muscles: Vec<MuscleParams>,
    pub contact: ContactParams,
}

// ---- the parameter file ----------------------------------------------------

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct SegFile {
    mass: f64,
    length: f64,
    #[serde(default)]
    com_y: f64,
    #[serde(default)]
    com_x_half_length_minus: Option<f64>,
    #[serde(default)]
    com_y_abs: Option<f64>,
    gyration: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct SegmentsFile {
    hat: SegFile,
    thigh: SegFile,
    shank: SegFile,
    foot: SegFile,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct JointFile {
    min: f64,
    max: f64,
    k2: f64,
    d: f64,
    b: f64,
    k1: f64,
    phi0: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct JointsFile {
    hip: JointFile,
    knee: JointFile,
    ankle: JointFile,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct CommonFile {
    k_pee: f64,
    u_max: f64,
    v_max: f64,
    t_act: f64,
    t_deact: f64,
    g_max: f64,
    a_rel: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct MuscleFile {
    name: String,
    f_max: f64,
    l_opt: f64,
    width: f64,
    l_pee_slack: f64,
    l_see_slack: f64,
    l0: f64,
    arms: [f64; 3],
    ft: f64,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct PointFile {
    x_frac: f64,
    y: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct ContactFile {
    heel: PointFile,
    ball: PointFile,
    y0: f64,
    v0: f64,
    friction: f64,
}

/// The default parameter file, before scaling to a body size.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ModelDefaults {
    gravity: f64,
    air_drag: f64,
    segments: SegmentsFile,
    joints: JointsFile,
    muscle_common: CommonFile,
    muscles: Vec<MuscleFile>,
    contact: ContactFile,
}

/// Path of the default parameter file inside the repository.
pub const DEFAULT_PARAM_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/model/gait2d_paper.toml");

impl ModelDefaults {
    /// Parse a parameter file; errors name the file and the TOML line.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read model parameter file {}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let d: ModelDefaults = toml::from_str(text)?;
        anyhow::ensure!(d.muscles.len() == NMUS_LEG, "expected {NMUS_LEG} muscles, found {}", d.muscles.len());
        Ok(d)
    }

    /// The defaults shipped in `data/model/gait2d_paper.toml`.
    pub fn builtin() -> Self {
        Self::parse(include_str!("../../data/model/gait2d_paper.toml")).expect("built-in model parameter file is valid")
    }

    /// Default right-leg muscle parameters (not scaled with body size, MODEL.md 4.1).
    pub fn muscles(&self) -> Vec<MuscleParams> {
        let c = &self.muscle_common;
        self.muscles
            .iter()
            .map(|m| MuscleParams {
                name: m.name.clone(),
                f_max: m.f_max,
                l_opt: m.l_opt,
                width: m.width,
                l_pee_slack: m.l_pee_slack,
                l_see_slack: m.l_see_slack,
                l0: m.l0,
                arms: m.arms,
                ft: m.ft,
                k_pee: c.k_pee,
                u_max: c.u_max,
                v_max: c.v_max,
                t_act: c.t_act,
                t_deact: c.t_deact,
                g_max: c.g_max,
                a_rel: c.a_rel,
            })
            .collect()
    }

    /// Winter-scaled segments for height `h` [m] and mass `m` [kg] (MODEL.md 4.1).
    pub fn segments(&self, h: f64, m: f64) -> [SegmentParams; 4] {
        let s = &self.segments;
        let seg = |f: &SegFile| {
            let mass = f.mass * m;
            let length = f.length * h;
            let com = match (f.com_x_half_length_minus, f.com_y_abs) {
                (Some(off), Some(y)) => [0.5 * length - off, y],
                _ => [0.0, f.com_y * length],
            };
            SegmentParams { mass, inertia: mass * (f.gyration * length).powi(2), com, length }
        };
        [seg(&s.hat), seg(&s.thigh), seg(&s.shank), seg(&s.foot)]
    }

    /// Passive joint parameters with angles converted to rad.
    pub fn joints(&self) -> [JointParams; 3] {
        let conv = |j: &JointFile| JointParams {
            min: j.min.to_radians(),
            max: j.max.to_radians(),
            k2: j.k2,
            d: j.d.to_radians(),
            b: j.b,
            k1: j.k1,
            phi0: j.phi0.to_radians(),
        };
        [conv(&self.joints.hip), conv(&self.joints.knee), conv(&self.joints.ankle)]
    }

    /// A complete model for a runner of height `h`, mass `m`, with the given muscles
    /// (defaults or a randomized set from the cohort stage) and material (RF, FF).
    pub fn instantiate(&self, h: f64, m: f64, muscles: Vec<MuscleParams>, rf: Eq1Params, ff: Eq1Params) -> ModelParams {
        let [hat, thigh, shank, foot] = self.segments(h, m);
        let c = &self.contact;
        ModelParams {
            height: h,
            body_mass: m,
            gravity: self.gravity,
            air_drag: self.air_drag,
            hat,
            thigh,
            shank,
            foot,
            joints: self.joints(),
            muscles,
            contact: ContactParams {
                heel: [c.heel.x_frac * foot.length, c.heel.y],
                ball: [c.ball.x_frac * foot.length, c.ball.y],
                y0: c.y0,
                v0: c.v0,
                friction: c.friction,
                rf,
                ff,
            },
        }
    }

    /// Default muscles and the (RF, FF) contact parameters `contact`.
    pub fn default_model(&self, h: f64, m: f64, contact: (Eq1Params, Eq1Params)) -> ModelParams {
        self.instantiate(h, m, self.muscles(), contact.0, contact.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MODEL.md 4.2 check table (1.80 m, 75 kg).
    #[test]
    fn default_segment_table() {
        let d = ModelDefaults::builtin();
        let [hat, thigh, shank, foot] = d.segments(1.80, 75.0);
        let close = |a: f64, b: f64, tol: f64| assert!((a - b).abs() < tol, "{a} vs {b}");
        close(hat.mass, 50.85, 1e-9);
        close(hat.inertia, 3.177718, 1e-6);
        close(hat.com[1], 0.315504, 1e-6);
        close(thigh.inertia, 0.152175, 1e-6);
        close(thigh.com[1], -0.190953, 1e-6);
        close(shank.mass, 3.4875, 1e-9);
        close(shank.inertia, 0.062365, 1e-6);
        close(shank.com[1], -0.191732, 1e-6);
        close(foot.inertia, 0.018367, 1e-6);
        close(foot.com[0], 0.0768, 1e-9);
        close(foot.com[1], -0.0351, 1e-12);
        close(foot.length, 0.2736, 1e-12);
        close(hat.mass + 2.0 * (thigh.mass + shank.mass + foot.mass), 75.0, 1e-9);
    }

    /// MODEL.md 5.6 derived k_SEE and muscle masses.
    #[test]
    fn derived_muscle_constants() {
        let m = ModelDefaults::builtin().muscles();
        let k = [19837.3, 16227.8, 3585.6, 2525.2, 8043.6, 2267.6, 6663.9, 3980.5];
        let mass = [0.6485, 2.5433, 1.3225, 0.4120, 2.7595, 0.6994, 0.9325, 0.8690];
        for i in 0..8 {
            assert!((m[i].k_see() - k[i]).abs() < 0.1, "{}", m[i].name);
            assert!((m[i].mass() - mass[i]).abs() < 1e-4, "{}", m[i].name);
        }
        assert!((m[0].c1() - 66.6667).abs() < 1e-3 && (m[0].c3() - 1.2).abs() < 1e-12);
    }
}
