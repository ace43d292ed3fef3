//! Export of one solved problem to OpenSim (issue 16): the runner's model as an
//! `.osim` file, the motion of a full stride, the ground reaction forces as
//! external loads, excitations and activations, and midsole's own joint moments
//! for comparison with OpenSim's inverse dynamics.
//!
//! Conventions (MODEL.md 3): the OpenSim model is the planar 7-segment skeleton of
//! MODEL.md 4.1 with x forward, y up and all rotations about +z; body frames have
//! their origin at the proximal joint, as in midsole. The nine coordinates keep
//! midsole's names and signs, which are OpenSim's (`knee_angle_*` negative in
//! flexion, `ankle_angle_*` positive in dorsiflexion, `pelvis_tilt` positive when
//! the trunk leans backward). Muscles and passive joint moments are left out: the
//! joint moments OpenSim's inverse dynamics returns are then the net moments
//! τ = τ_muscle + τ_passive of MODEL.md 4.5.
//!
//! Every function here is pure (model parameters and a solution in, file contents
//! out); `app::export_opensim` finds the solve item and writes the folder.

use crate::model::params::{COORD_NAMES, MUSCLE_NAMES, NQ, NU, NX, X_ACT, X_QDOT};
use crate::model::symmetry::{CONTROL_MIRROR, STATE_MIRROR, TRANSLATED_STATE};
use crate::model::{Model, ModelParams, NJOINT};
use crate::ocp::collocation::gait_bounds;
use anyhow::{Result, ensure};
use std::fmt::Write as _;

/// Files of an export folder.
pub const MODEL_FILE: &str = "model.osim";
pub const MOTION_FILE: &str = "motion.mot";
pub const STATES_FILE: &str = "states.sto";
pub const ACCELERATIONS_FILE: &str = "accelerations.sto";
pub const GRF_FILE: &str = "grf.mot";
pub const EXTERNAL_LOADS_FILE: &str = "external_loads.xml";
pub const EXCITATIONS_FILE: &str = "excitations.sto";
pub const ACTIVATIONS_FILE: &str = "activations.sto";
pub const MOMENTS_FILE: &str = "joint_moments.sto";
pub const README_FILE: &str = "README.txt";

/// A full stride (right heel strike to the next right heel strike) at nodes
/// 0…2N, rebuilt from the simulated half cycle with the left/right mirror
/// (MODEL.md 3.7, 8.5), with the state derivatives the collocation imposes.
#[derive(Debug, Clone, PartialEq)]
pub struct Stride {
    /// Node spacing h = T/N [s].
    pub h: f64,
    pub x: Vec<[f64; NX]>,
    pub u: Vec<[f64; NU]>,
    /// Backward differences ẋ_i = (x_i − x_{i−1})/h (MODEL.md 8.2, 10.8); node 0
    /// differences against its periodic predecessor x_{2N−1} moved back by one
    /// stride length. On the simulated half these are exactly the ẋ with which
    /// the solve stage's `outputs` were evaluated.
    pub xdot: Vec<[f64; NX]>,
}

impl Stride {
    /// Node i < N+1 is node i of the half cycle; node N + k (k = 1…N) is
    /// Π_x x_k + vT e_x with controls Π_u u_k (the periodicity condition of
    /// MODEL.md 8.5 carried on for the second half).
    pub fn from_half_cycle(duration: f64, speed: f64, x: &[[f64; NX]], u: &[[f64; NU]]) -> Result<Stride> {
        ensure!(
            x.len() >= 2 && x.len() == u.len(),
            "a half cycle needs ≥ 2 nodes of x and u ({} / {})",
            x.len(),
            u.len()
        );
        ensure!(duration > 0.0, "half-cycle duration {duration} s is not positive");
        let n = x.len() - 1;
        let h = duration / n as f64;
        let shift = speed * duration;
        let mut xs: Vec<[f64; NX]> = x.to_vec();
        let mut us: Vec<[f64; NU]> = u.to_vec();
        for k in 1..=n {
            let mut m: [f64; NX] = std::array::from_fn(|j| x[k][STATE_MIRROR[j]]);
            m[TRANSLATED_STATE] += shift;
            xs.push(m);
            us.push(std::array::from_fn(|j| u[k][CONTROL_MIRROR[j]]));
        }
        let xdot = (0..xs.len())
            .map(|i| {
                let prev = if i == 0 {
                    let mut p = xs[2 * n - 1];
                    p[TRANSLATED_STATE] -= 2.0 * shift;
                    p
                } else {
                    xs[i - 1]
                };
                std::array::from_fn(|k| (xs[i][k] - prev[k]) / h)
            })
            .collect();
        Ok(Stride { h, x: xs, u: us, xdot })
    }

    pub fn n_nodes(&self) -> usize {
        self.x.len()
    }

    /// Time of node i [s].
    pub fn time(&self, i: usize) -> f64 {
        i as f64 * self.h
    }

    /// Generalised coordinates of node i.
    pub fn q(&self, i: usize) -> [f64; NQ] {
        std::array::from_fn(|k| self.x[i][k])
    }

    /// Generalised speeds of node i (the state q̇, which the equations of motion use).
    pub fn qdot(&self, i: usize) -> [f64; NQ] {
        std::array::from_fn(|k| self.x[i][X_QDOT + k])
    }

    /// Generalised accelerations of node i: the backward difference of the state q̇.
    pub fn qddot(&self, i: usize) -> [f64; NQ] {
        std::array::from_fn(|k| self.xdot[i][X_QDOT + k])
    }
}

/// What the export says about its origin (written into the file headers).
#[derive(Debug, Clone)]
pub struct ExportInfo {
    /// Model name, e.g. `S001-M00_SOFT_W100`.
    pub name: String,
    /// One line per fact: runner, material, W, item key, ….
    pub description: Vec<String>,
}

/// One file of the export folder.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportFile {
    pub name: &'static str,
    pub contents: String,
}

/// An OpenSim joint of the exported model: its child body, the parent body
/// (`None` = ground) and where the joint sits in the parent body's frame.
struct JointSpec {
    name: &'static str,
    parent: Option<&'static str>,
    child: &'static str,
    /// Offset of the joint in the parent frame [m].
    offset: [f64; 2],
}

/// Coordinates of each joint, as indices into q (PlanarJoint order: rz, tx, ty).
const JOINT_COORDS: [&[usize]; 7] = [&[2, 0, 1], &[3], &[4], &[5], &[6], &[7], &[8]];

/// Body names, in midsole's segment order per side.
const BODIES: [&str; 7] = ["hat", "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l"];

fn joints(p: &ModelParams) -> [JointSpec; 7] {
    let (lt, ls) = (p.thigh.length, p.shank.length);
    let leg = |s: &'static [&'static str; 6]| {
        [
            JointSpec { name: s[0], parent: Some("hat"), child: s[1], offset: [0.0, 0.0] },
            JointSpec { name: s[2], parent: Some(s[1]), child: s[3], offset: [0.0, -lt] },
            JointSpec { name: s[4], parent: Some(s[3]), child: s[5], offset: [0.0, -ls] },
        ]
    };
    let [h_r, k_r, a_r] = leg(&["hip_r", "thigh_r", "knee_r", "shank_r", "ankle_r", "foot_r"]);
    let [h_l, k_l, a_l] = leg(&["hip_l", "thigh_l", "knee_l", "shank_l", "ankle_l", "foot_l"]);
    [JointSpec { name: "ground_pelvis", parent: None, child: "hat", offset: [0.0, 0.0] }, h_r, k_r, a_r, h_l, k_l, a_l]
}

/// The joint that owns coordinate k, and its state path prefix `/jointset/<joint>/<coordinate>`.
fn coordinate_path(k: usize) -> String {
    let j = JOINT_COORDS.iter().position(|c| c.contains(&k)).expect("every coordinate has a joint");
    let names = ["ground_pelvis", "hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l"];
    format!("/jointset/{}/{}", names[j], COORD_NAMES[k])
}

/// Coordinates 0 and 1 are translations [m]; the others rotations [rad].
fn is_translation(k: usize) -> bool {
    k < 2
}

/// Shortest text that reads back to the same f64.
fn num(v: f64) -> String {
    format!("{v:?}")
}

fn vec3(v: [f64; 3]) -> String {
    format!("{} {} {}", num(v[0]), num(v[1]), num(v[2]))
}

/// A table in OpenSim's Storage format (`.mot`/`.sto`): header, `endheader`,
/// then a tab-separated `time` column and the data columns.
fn storage(name: &str, in_degrees: bool, columns: &[String], times: &[f64], rows: &[Vec<f64>]) -> String {
    let mut s = format!(
        "{name}\nversion=1\nnRows={}\nnColumns={}\ninDegrees={}\nendheader\ntime",
        rows.len(),
        columns.len() + 1,
        if in_degrees { "yes" } else { "no" }
    );
    for c in columns {
        s.push('\t');
        s.push_str(c);
    }
    s.push('\n');
    for (t, r) in times.iter().zip(rows) {
        s.push_str(&num(*t));
        for v in r {
            s.push('\t');
            s.push_str(&num(*v));
        }
        s.push('\n');
    }
    s
}

fn times(st: &Stride) -> Vec<f64> {
    (0..st.n_nodes()).map(|i| st.time(i)).collect()
}

/// Escape text for an XML comment or element.
fn xml_text(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace("--", "- -")
}

/// Display-only shapes so that OpenSim's viewer shows the stick figure: an
/// ellipsoid for the HAT (hip to shoulder), a cylinder along each leg segment and
/// one from heel to ball under each foot. They carry no mass.
fn display_geometry(p: &ModelParams, body: &str) -> String {
    let (shape, centre, angle) = match body {
        "hat" => {
            let l = p.hat.length;
            (
                format!(
                    "<Ellipsoid name=\"{body}_shape\">\n                  <radii>{}</radii>\n                </Ellipsoid>",
                    vec3([0.1, 0.5 * l, 0.1])
                ),
                [0.0, 0.5 * l],
                0.0,
            )
        }
        b if b.starts_with("foot") => {
            let (heel, ball) = (p.contact.heel, p.contact.ball);
            let half = 0.5 * (ball[0] - heel[0]);
            let y = 0.5 * (heel[1] + ball[1]) + 0.02;
            // the cylinder's axis is its frame's y axis: turn it to lie along the foot
            (cylinder(body, 0.02, half), [0.5 * (heel[0] + ball[0]), y], std::f64::consts::FRAC_PI_2)
        }
        b => {
            let l = if b.starts_with("thigh") { p.thigh.length } else { p.shank.length };
            (cylinder(body, 0.03, 0.5 * l), [0.0, -0.5 * l], 0.0)
        }
    };
    format!(
        "          <components>\n            <PhysicalOffsetFrame name=\"{body}_display\">\n              <attached_geometry>\n                {shape}\n              </attached_geometry>\n              <socket_parent>..</socket_parent>\n              <translation>{}</translation>\n              <orientation>{}</orientation>\n            </PhysicalOffsetFrame>\n          </components>\n",
        vec3([centre[0], centre[1], 0.0]),
        vec3([0.0, 0.0, angle])
    )
}

fn cylinder(body: &str, radius: f64, half_height: f64) -> String {
    format!(
        "<Cylinder name=\"{body}_shape\">\n                  <radius>{}</radius>\n                  <half_height>{}</half_height>\n                </Cylinder>",
        num(radius),
        num(half_height)
    )
}

/// The `.osim` model of MODEL.md 4.1 (this runner's segment lengths, masses, CoM
/// positions and inertias), the nine coordinates with the ranges of MODEL.md 4.5
/// and 8.6, and the contact points of MODEL.md 6.1 as markers. `default_q` is
/// the pose the model opens in (the first node of the motion).
pub fn model_osim(p: &ModelParams, info: &ExportInfo, default_q: &[f64; NQ]) -> String {
    let bounds = gait_bounds();
    let range = |k: usize| -> (f64, f64) {
        match k {
            // the joint ranges of the model's own passive limits (MODEL.md 4.5)
            3..=8 => (p.joints[(k - 3) % 3].min, p.joints[(k - 3) % 3].max),
            // the collocation's bounds on the pelvis (MODEL.md 8.6); a stride
            // (2vT ≈ 2.5 m) stays inside the pelvis_tx range
            _ => (bounds.x_lower[k], bounds.x_upper[k]),
        }
    };
    let segment = |b: &str| match b {
        "hat" => p.hat,
        s if s.starts_with("thigh") => p.thigh,
        s if s.starts_with("shank") => p.shank,
        _ => p.foot,
    };
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n");
    let _ = writeln!(
        s,
        "<!-- Exported by midsole {}: planar 7-segment, 9-DoF gait model (MODEL.md 3-4, Dorschky et al. 2019).\n     {}\n     Muscles (16 Hill-type muscles) and the passive joint moments of MODEL.md 4.5 are left out,\n     so OpenSim's inverse dynamics returns the net joint moments (muscle + passive) that midsole's\n     muscles produced. The contact model (P Eqs. 1, 4, 5) is left out as well: its forces are in\n     the external loads. Out-of-plane moments of inertia do not act in this planar model; they are\n     set equal to Izz so that every inertia tensor is physically valid. -->",
        env!("CARGO_PKG_VERSION"),
        info.description.iter().map(|l| xml_text(l)).collect::<Vec<_>>().join("\n     ")
    );
    let _ = writeln!(s, "  <Model name=\"{}\">", xml_text(&info.name));
    let _ = writeln!(
        s,
        "    <credits>midsole export; model after the gait2d toolbox (van den Bogert et al. 2011) as used by Dorschky et al. (2019). Muscles are left out.</credits>"
    );
    let _ = writeln!(
        s,
        "    <publications>Dorschky E, et al. (2019) Optimal control simulation predicts effects of midsole materials on energy cost of running.</publications>"
    );
    s += "    <length_units>meters</length_units>\n    <force_units>N</force_units>\n";
    let _ = writeln!(s, "    <gravity>{}</gravity>", vec3([0.0, -p.gravity, 0.0]));
    s += "    <Ground name=\"ground\" />\n    <BodySet name=\"bodyset\">\n      <objects>\n";
    for b in BODIES {
        let g = segment(b);
        let _ = writeln!(
            s,
            "        <Body name=\"{b}\">\n{}          <mass>{}</mass>\n          <mass_center>{}</mass_center>\n          <inertia>{} 0 0 0</inertia>\n        </Body>",
            display_geometry(p, b),
            num(g.mass),
            vec3([g.com[0], g.com[1], 0.0]),
            vec3([g.inertia; 3])
        );
    }
    s += "      </objects>\n      <groups />\n    </BodySet>\n    <JointSet name=\"jointset\">\n      <objects>\n";
    for (j, coords) in joints(p).iter().zip(JOINT_COORDS) {
        let kind = if coords.len() == 3 { "PlanarJoint" } else { "PinJoint" };
        let parent_frame = format!("{}_offset", j.parent.unwrap_or("ground"));
        let child_frame = format!("{}_offset", j.child);
        let _ = writeln!(
            s,
            "        <{kind} name=\"{}\">\n          <socket_parent_frame>{parent_frame}</socket_parent_frame>\n          <socket_child_frame>{child_frame}</socket_child_frame>\n          <coordinates>",
            j.name
        );
        for &k in coords {
            let (lo, hi) = range(k);
            let _ = writeln!(
                s,
                "            <Coordinate name=\"{}\">\n              <default_value>{}</default_value>\n              <range>{} {}</range>\n              <clamped>false</clamped>\n              <locked>false</locked>\n            </Coordinate>",
                COORD_NAMES[k],
                num(default_q[k]),
                num(lo),
                num(hi)
            );
        }
        let parent_path = j.parent.map(|b| format!("/bodyset/{b}")).unwrap_or_else(|| "/ground".into());
        let _ = writeln!(
            s,
            "          </coordinates>\n          <frames>\n            <PhysicalOffsetFrame name=\"{parent_frame}\">\n              <socket_parent>{parent_path}</socket_parent>\n              <translation>{}</translation>\n              <orientation>0 0 0</orientation>\n            </PhysicalOffsetFrame>\n            <PhysicalOffsetFrame name=\"{child_frame}\">\n              <socket_parent>/bodyset/{}</socket_parent>\n              <translation>0 0 0</translation>\n              <orientation>0 0 0</orientation>\n            </PhysicalOffsetFrame>\n          </frames>\n        </{kind}>",
            vec3([j.offset[0], j.offset[1], 0.0]),
            j.child
        );
    }
    s += "      </objects>\n      <groups />\n    </JointSet>\n";
    s += "    <ForceSet name=\"forceset\">\n      <objects />\n      <groups />\n    </ForceSet>\n";
    s += "    <MarkerSet name=\"markerset\">\n      <objects>\n";
    for (side, foot) in [("r", "foot_r"), ("l", "foot_l")] {
        for (point, rho) in [("heel", p.contact.heel), ("ball", p.contact.ball)] {
            let _ = writeln!(
                s,
                "        <Marker name=\"{point}_{side}\">\n          <socket_parent_frame>/bodyset/{foot}</socket_parent_frame>\n          <location>{}</location>\n          <fixed>true</fixed>\n        </Marker>",
                vec3([rho[0], rho[1], 0.0])
            );
        }
    }
    s += "      </objects>\n      <groups />\n    </MarkerSet>\n  </Model>\n</OpenSimDocument>\n";
    s
}

/// The coordinates over the stride, rotations in degrees (`inDegrees=yes`).
pub fn motion_mot(st: &Stride, info: &ExportInfo) -> String {
    let cols: Vec<String> = COORD_NAMES.iter().map(|c| c.to_string()).collect();
    let rows: Vec<Vec<f64>> = (0..st.n_nodes())
        .map(|i| (0..NQ).map(|k| if is_translation(k) { st.x[i][k] } else { st.x[i][k].to_degrees() }).collect())
        .collect();
    storage(&info.name, true, &cols, &times(st), &rows)
}

/// OpenSim state table: coordinate values and the state speeds q̇ (rad, rad/s).
pub fn states_sto(st: &Stride, info: &ExportInfo) -> String {
    let mut cols: Vec<String> = (0..NQ).map(|k| format!("{}/value", coordinate_path(k))).collect();
    cols.extend((0..NQ).map(|k| format!("{}/speed", coordinate_path(k))));
    let rows: Vec<Vec<f64>> = (0..st.n_nodes()).map(|i| [st.q(i), st.qdot(i)].concat()).collect();
    storage(&format!("{}_states", info.name), false, &cols, &times(st), &rows)
}

/// The collocation's generalised accelerations (backward differences of q̇) [m/s², rad/s²].
pub fn accelerations_sto(st: &Stride, info: &ExportInfo) -> String {
    let cols: Vec<String> = COORD_NAMES.iter().map(|c| c.to_string()).collect();
    let rows: Vec<Vec<f64>> = (0..st.n_nodes()).map(|i| st.qddot(i).to_vec()).collect();
    storage(&format!("{}_accelerations", info.name), false, &cols, &times(st), &rows)
}

/// The ground reaction wrench of one foot: force, point of application on the
/// ground (y = 0) and free moment, all in the ground frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootLoad {
    pub force: [f64; 2],
    pub point: [f64; 2],
    /// Moment about +z that, with the force at `point`, equals the two contact
    /// forces at their points [N m].
    pub torque: f64,
}

/// The wrench of the two contact forces of a foot (MODEL.md 6.7) as one force
/// at a point on the ground plus a torque: the point is the centre of pressure
/// Σ x_c F_y,c / Σ F_y,c while both vertical forces are positive (it then lies
/// between heel and ball), else the midpoint of the two points; the torque
/// Σ (p_c − P) × F_c makes the wrench exact either way.
pub fn foot_load(points: [[f64; 2]; 2], forces: [[f64; 2]; 2]) -> FootLoad {
    let fy = forces[0][1] + forces[1][1];
    let px = if forces[0][1] > 0.0 && forces[1][1] > 0.0 {
        (points[0][0] * forces[0][1] + points[1][0] * forces[1][1]) / fy
    } else {
        0.5 * (points[0][0] + points[1][0])
    };
    let point = [px, 0.0];
    let torque =
        (0..2).map(|c| (points[c][0] - point[0]) * forces[c][1] - (points[c][1] - point[1]) * forces[c][0]).sum();
    FootLoad { force: [forces[0][0] + forces[1][0], fy], point, torque }
}

/// Right and left foot loads of every node, from the model's contact forces at the
/// node's q and state q̇ (the forces the equations of motion used).
pub fn foot_loads(model: &Model, st: &Stride) -> Vec<[FootLoad; 2]> {
    (0..st.n_nodes())
        .map(|i| {
            let c = model.contacts(&st.q(i), &st.qdot(i));
            std::array::from_fn(|s| foot_load([c[2 * s].p, c[2 * s + 1].p], [c[2 * s].f, c[2 * s + 1].f]))
        })
        .collect()
}

const SIDES: [&str; 2] = ["r", "l"];

/// External-loads data (`.mot`): per foot `ground_force_<s>_v{x,y,z}`,
/// `ground_force_<s>_p{x,y,z}` and `ground_torque_<s>_{x,y,z}` [N, m, N m].
pub fn grf_mot(loads: &[[FootLoad; 2]], st: &Stride, info: &ExportInfo) -> String {
    let mut cols = Vec::new();
    for s in SIDES {
        cols.extend(["vx", "vy", "vz"].map(|c| format!("ground_force_{s}_{c}")));
        cols.extend(["px", "py", "pz"].map(|c| format!("ground_force_{s}_{c}")));
    }
    for s in SIDES {
        cols.extend(["x", "y", "z"].map(|c| format!("ground_torque_{s}_{c}")));
    }
    let rows: Vec<Vec<f64>> = loads
        .iter()
        .map(|l| {
            let mut r = Vec::with_capacity(18);
            for f in l {
                r.extend([f.force[0], f.force[1], 0.0, f.point[0], f.point[1], 0.0]);
            }
            for f in l {
                r.extend([0.0, 0.0, f.torque]);
            }
            r
        })
        .collect();
    storage(&format!("{}_grf", info.name), false, &cols, &times(st), &rows)
}

/// The ExternalLoads file: one ExternalForce per foot, applied to the foot,
/// force and point in ground, data from [`GRF_FILE`].
pub fn external_loads_xml(info: &ExportInfo) -> String {
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n<OpenSimDocument Version=\"40000\">\n");
    let _ = writeln!(
        s,
        "<!-- Ground reaction forces of {}: the sum of the two contact forces of each foot (MODEL.md 6.7),\n     as one force at a point on the ground plus a free torque that together equal them exactly. -->",
        xml_text(&info.name)
    );
    s += "  <ExternalLoads name=\"external_loads\">\n    <objects>\n";
    for (side, label) in [("r", "right"), ("l", "left")] {
        let _ = writeln!(
            s,
            "      <ExternalForce name=\"grf_{label}\">\n        <applied_to_body>foot_{side}</applied_to_body>\n        <force_expressed_in_body>ground</force_expressed_in_body>\n        <point_expressed_in_body>ground</point_expressed_in_body>\n        <force_identifier>ground_force_{side}_v</force_identifier>\n        <point_identifier>ground_force_{side}_p</point_identifier>\n        <torque_identifier>ground_torque_{side}_</torque_identifier>\n      </ExternalForce>"
        );
    }
    let _ = writeln!(
        s,
        "    </objects>\n    <groups />\n    <datafile>{GRF_FILE}</datafile>\n  </ExternalLoads>\n</OpenSimDocument>"
    );
    s
}

/// Excitations u or (with `activations`) activations a of the 16 muscles.
fn muscle_sto(st: &Stride, info: &ExportInfo, activations: bool) -> String {
    let cols: Vec<String> = MUSCLE_NAMES.iter().map(|m| m.to_string()).collect();
    let rows: Vec<Vec<f64>> = (0..st.n_nodes())
        .map(|i| if activations { st.x[i][X_ACT..X_ACT + NU].to_vec() } else { st.u[i].to_vec() })
        .collect();
    let what = if activations { "activations" } else { "excitations" };
    storage(&format!("{}_{what}", info.name), false, &cols, &times(st), &rows)
}

/// OpenSim's inverse-dynamics column name of the moment at coordinate k (3…8).
pub fn moment_column(k: usize) -> String {
    format!("{}_moment", COORD_NAMES[k])
}

/// midsole's net joint moments τ = τ_muscle + τ_passive (MODEL.md 4.5) at every
/// node, evaluated as the solve stage's outputs are (node state, backward difference).
pub fn joint_moments(model: &Model, st: &Stride) -> Vec<[f64; NJOINT]> {
    (0..st.n_nodes()).map(|i| model.outputs(&st.x[i], &st.xdot[i], &st.u[i]).joint_moments).collect()
}

fn moments_sto(moments: &[[f64; NJOINT]], st: &Stride, info: &ExportInfo) -> String {
    let cols: Vec<String> = (3..NQ).map(moment_column).collect();
    let rows: Vec<Vec<f64>> = moments.iter().map(|m| m.to_vec()).collect();
    storage(&format!("{}_midsole_joint_moments", info.name), false, &cols, &times(st), &rows)
}

fn readme(info: &ExportInfo, st: &Stride) -> String {
    let mut s = format!("OpenSim export of {}\n\n", info.name);
    for l in &info.description {
        let _ = writeln!(s, "  {l}");
    }
    let _ = write!(
        s,
        "\nA full stride from right heel strike, {} nodes, h = {} s, rebuilt from the simulated half cycle by the\n\
         left/right mirror (MODEL.md 3.7). Units SI; rotations in degrees in {MOTION_FILE} only.\n\n\
         {MODEL_FILE:<18} planar 7-segment model, 9 coordinates, contact points as markers; no muscles\n\
         {MOTION_FILE:<18} coordinates (Coordinates file of the Inverse Dynamics tool)\n\
         {STATES_FILE:<18} coordinate values and speeds as OpenSim states (rad, rad/s)\n\
         {ACCELERATIONS_FILE:<18} the collocation's accelerations: backward differences of the speeds\n\
         {GRF_FILE:<18} ground reaction force, point and free torque per foot\n\
         {EXTERNAL_LOADS_FILE:<18} ExternalLoads for {GRF_FILE} (applied to foot_r, foot_l)\n\
         {EXCITATIONS_FILE:<18} neural excitations u of the 16 muscles\n\
         {ACTIVATIONS_FILE:<18} activations a of the 16 muscles\n\
         {MOMENTS_FILE:<18} midsole's net joint moments (muscle + passive) at the nodes, for comparison\n",
        st.n_nodes(),
        num(st.h)
    );
    s
}

/// Every file of the export folder of one solution of the model `params`.
pub fn export_files(params: &ModelParams, stride: &Stride, info: &ExportInfo) -> Result<Vec<ExportFile>> {
    // The external loads carry the contact forces only.
    ensure!(params.air_drag == 0.0, "the OpenSim export has no air drag (c_d = {} ≠ 0)", params.air_drag);
    let model = Model::new(params.clone());
    let loads = foot_loads(&model, stride);
    let moments = joint_moments(&model, stride);
    Ok(vec![
        ExportFile { name: MODEL_FILE, contents: model_osim(params, info, &stride.q(0)) },
        ExportFile { name: MOTION_FILE, contents: motion_mot(stride, info) },
        ExportFile { name: STATES_FILE, contents: states_sto(stride, info) },
        ExportFile { name: ACCELERATIONS_FILE, contents: accelerations_sto(stride, info) },
        ExportFile { name: GRF_FILE, contents: grf_mot(&loads, stride, info) },
        ExportFile { name: EXTERNAL_LOADS_FILE, contents: external_loads_xml(info) },
        ExportFile { name: EXCITATIONS_FILE, contents: muscle_sto(stride, info, false) },
        ExportFile { name: ACTIVATIONS_FILE, contents: muscle_sto(stride, info, true) },
        ExportFile { name: MOMENTS_FILE, contents: moments_sto(&moments, stride, info) },
        ExportFile { name: README_FILE, contents: readme(info, stride) },
    ])
}

/// Write the files into `dir` (created if needed).
pub fn write_files(dir: &std::path::Path, files: &[ExportFile]) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    for f in files {
        let p = dir.join(f.name);
        std::fs::write(&p, &f.contents).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelDefaults;

    fn half_cycle(n: usize) -> (Vec<[f64; NX]>, Vec<[f64; NU]>) {
        let x = (0..=n)
            .map(|i| std::array::from_fn(|k| 0.01 * (i * 7 + k) as f64 + if k == 1 { 1.0 } else { 0.0 }))
            .collect();
        let u = (0..=n).map(|i| std::array::from_fn(|k| 0.001 * (i + 3 * k) as f64)).collect();
        (x, u)
    }

    #[test]
    fn stride_mirrors_the_second_half_and_differences_backward() {
        let n = 4;
        let (x, u) = half_cycle(n);
        let (t, v) = (0.4, 3.5);
        let st = Stride::from_half_cycle(t, v, &x, &u).unwrap();
        assert_eq!(st.n_nodes(), 2 * n + 1);
        assert_eq!(st.x[..=n], x[..]);
        // node N + 1 is the mirrored node 1, moved forward by vT
        assert_eq!(st.x[n + 1][4], x[1][7]);
        assert_eq!(st.x[n + 1][7], x[1][4]);
        assert_eq!(st.x[n + 1][X_ACT], x[1][X_ACT + 8]);
        assert!((st.x[n + 1][0] - (x[1][0] + v * t)).abs() < 1e-15);
        assert_eq!(st.u[n + 2][0], u[2][8]);
        // backward differences, node 0 against x_{2N−1} moved back by a stride
        let h = t / n as f64;
        assert!((st.xdot[3][5] - (x[3][5] - x[2][5]) / h).abs() < 1e-12);
        let mut prev = st.x[2 * n - 1];
        prev[0] -= 2.0 * v * t;
        assert!((st.xdot[0][0] - (x[0][0] - prev[0]) / h).abs() < 1e-12);
        assert!((st.xdot[0][6] - (x[0][6] - x[n - 1][3]) / h).abs() < 1e-12);
        assert!(Stride::from_half_cycle(t, v, &x[..1], &u[..1]).is_err());
    }

    #[test]
    fn foot_load_equals_the_two_point_forces() {
        let pts = [[0.1, -0.004], [0.3, 0.002]];
        for f in [[[-50.0, 400.0], [20.0, 900.0]], [[1.0, -3.0], [0.5, 2.0]]] {
            let l = foot_load(pts, f);
            assert_eq!(l.force, [f[0][0] + f[1][0], f[0][1] + f[1][1]]);
            assert_eq!(l.point[1], 0.0);
            // the same moment about any point, e.g. the origin
            let m_pts: f64 = (0..2).map(|c| pts[c][0] * f[c][1] - pts[c][1] * f[c][0]).sum();
            let m_load = l.point[0] * l.force[1] - l.point[1] * l.force[0] + l.torque;
            assert!((m_pts - m_load).abs() < 1e-12, "{m_pts} vs {m_load}");
            assert!(l.point[0] >= 0.1 && l.point[0] <= 0.3);
        }
    }

    #[test]
    fn files_name_every_coordinate_muscle_and_foot() {
        let p = ModelDefaults::builtin().default_model(1.8, 75.0, crate::contact::law::paper_tab2("soft").unwrap());
        let (x, u) = half_cycle(3);
        let st = Stride::from_half_cycle(0.35, 3.5, &x, &u).unwrap();
        let info = ExportInfo { name: "test".into(), description: vec!["runner <x>".into()] };
        let files = export_files(&p, &st, &info).unwrap();
        let get = |n: &str| &files.iter().find(|f| f.name == n).unwrap().contents;
        let osim = get(MODEL_FILE);
        for c in COORD_NAMES {
            assert!(osim.contains(&format!("<Coordinate name=\"{c}\">")), "{c}");
        }
        assert_eq!(osim.matches("<Body name=").count(), 7);
        assert_eq!(osim.matches("<Marker name=").count(), 4);
        assert!(osim.contains("left out") && osim.contains("runner &lt;x&gt;"));
        assert!(osim.contains(&format!("<mass>{}</mass>", num(p.hat.mass))));
        let mot = get(MOTION_FILE);
        assert!(mot.contains("inDegrees=yes\nendheader\ntime\tpelvis_tx\tpelvis_ty\tpelvis_tilt\thip_flexion_r"));
        assert!(mot.contains("nRows=7\nnColumns=10"));
        // rotations in degrees, translations in m
        let row1: Vec<f64> = mot.lines().nth(7).unwrap().split('\t').map(|v| v.parse().unwrap()).collect();
        assert_eq!(row1[1], x[0][0]);
        assert_eq!(row1[4], x[0][3].to_degrees());
        assert!(get(STATES_FILE).contains("/jointset/knee_r/knee_angle_r/speed"));
        assert!(get(STATES_FILE).contains("/jointset/ground_pelvis/pelvis_tilt/value"));
        let grf = get(GRF_FILE);
        assert!(grf.contains("ground_force_r_vx\tground_force_r_vy\tground_force_r_vz\tground_force_r_px"));
        assert!(grf.contains("ground_torque_l_z\n"));
        assert!(get(EXTERNAL_LOADS_FILE).contains("<datafile>grf.mot</datafile>"));
        assert!(get(EXCITATIONS_FILE).contains("\tTibialisAnt_l\n"));
        assert!(get(MOMENTS_FILE).contains("time\thip_flexion_r_moment"));
        let mut drag = p.clone();
        drag.air_drag = 0.2;
        assert!(export_files(&drag, &st, &info).is_err());
    }
}
