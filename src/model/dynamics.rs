//! The assembled implicit model f(x, ẋ, u) = 0 (P Eq. 3, MODEL.md 7): 50 residual
//! rows with their exact sparse Jacobians, the auxiliary outputs the optimal
//! control layer tracks, and the named outputs of one evaluation.
//!
//! Rows (MODEL.md 7): 0–8 q̇ − ẋ_q; 9–17 r_EoM/100 with q̈ = ẋ_{9..17} (MODEL.md 4.4,
//! sign of r_EoM as defined there); 18–33 contraction residuals g_m (MODEL.md 5.3);
//! 34–49 activation residuals (MODEL.md 5.4).
//!
//! Jacobian: the multibody rows are differentiated by forward-mode dual numbers
//! seeded in (q, q̇) (18 directions; ∂/∂q̈ is the mass matrix, computed directly);
//! muscles, passive moments and activation have analytic partials. The values are
//! first written into small dense per-block buffers and then gathered into the
//! pattern order through an index table built once in [`Model::new`].

use super::dual::{Dual, Real};
use super::hessian::{HessianInputs, HessianTables};
use super::layout::{EOM_SCALE, N_OUTPUTS, coord_leg};
use super::multibody::{ContactState, Effects, Multibody};
use super::muscle::MuscleEval;
use super::params::{
    CONTACT_NAMES, JOINT_NAMES, ModelParams, MuscleParams, NCONTACT, NJOINT, NMUS_LEG, NQ, NU, NX, X_ACT, X_LCE, X_QDOT,
};
use super::{DynHessianPattern, DynJacobian, DynPattern, ImplicitDynamics, OutputHessian};
use serde_json::json;

type D18 = Dual<18>;

// Offsets of the dense value buffers (see the module documentation).
/// ∂f/∂x: EoM rows × (q, q̇).
const BX_EOM: usize = 0;
/// ∂f/∂x: EoM rows × L̃ (16).
const BX_EOM_L: usize = BX_EOM + NQ * 2 * NQ;
/// ∂f/∂x: contraction rows × (θ_hip, θ_knee, θ_ankle, L̃, a).
const BX_MUS: usize = BX_EOM_L + NQ * NU;
/// ∂f/∂x: activation rows × a.
const BX_ACT: usize = BX_MUS + 5 * NU;
/// ∂f/∂x: rows 0–8 × q̇ (value 1).
const BX_KIN: usize = BX_ACT + NU;
const NBX: usize = BX_KIN + NQ;
/// ∂f/∂ẋ: EoM rows × q̈ (M/100).
const BXD_EOM: usize = 0;
/// ∂f/∂ẋ: rows 0–8 × ẋ_q (value −1).
const BXD_KIN: usize = BXD_EOM + NQ * NQ;
/// ∂f/∂ẋ: contraction rows × L̃̇.
const BXD_MUS: usize = BXD_KIN + NQ;
/// ∂f/∂ẋ: activation rows × ȧ (value 1).
const BXD_ACT: usize = BXD_MUS + NU;
const NBXD: usize = BXD_ACT + NU;

/// The Jacobian pattern and, per entry of each block, its position in the dense
/// block buffers it is gathered from (built once in [`Model::new`]).
struct JacobianGather {
    pattern: DynPattern,
    src_x: Vec<usize>,
    src_xdot: Vec<usize>,
    src_u: Vec<usize>,
}

/// The musculoskeletal model of one runner and material.
#[derive(Debug, Clone)]
pub struct Model {
    pub(super) params: ModelParams,
    pub(super) mb: Multibody,
    /// The 16 muscles in MODEL.md 3.5 order (left copies of the right ones).
    pub(super) muscles: Vec<MuscleParams>,
    pattern: DynPattern,
    /// Second-derivative structure and scatter tables (`hessian.rs`).
    pub(super) hess: HessianTables,
    src_x: Vec<usize>,
    src_xdot: Vec<usize>,
    src_u: Vec<usize>,
    /// Body weight M g [N].
    body_weight: f64,
}

/// Named outputs of one model evaluation, computed on the residual's code path.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    /// The 50 residuals.
    pub residuals: [f64; NX],
    /// [F_x, F_y] per contact point (heel_r, ball_r, heel_l, ball_l) [N].
    pub grf_points: [[f64; 2]; NCONTACT],
    /// [F_x, F_y] per foot (right, left) [N] (MODEL.md 6.7).
    pub grf_feet: [[f64; 2]; 2],
    /// Centre of pressure per foot: x of the contact points weighted by their
    /// vertical forces, Σ F_y,c x_c / Σ F_y,c [m] (the ground is y = 0). NaN if the
    /// foot's vertical force is exactly zero.
    pub cop_x: [f64; 2],
    /// Positions (x_c, y_c) of the contact points [m].
    pub contact_positions: [[f64; 2]; NCONTACT],
    /// Velocities (ẋ_c, ẏ_c) of the contact points [m/s].
    pub contact_velocities: [[f64; 2]; NCONTACT],
    /// Contact point heights y_c [m].
    pub y_c: [f64; NCONTACT],
    /// Smoothed deformation d (P Eq. 4) [m].
    pub d: [f64; NCONTACT],
    /// Deformation rate ḋ [m/s].
    pub d_dot: [f64; NCONTACT],
    /// Muscle part Σ_m d_mj F_SEE,m of the joint moments [N m] (MODEL.md 4.5).
    pub joint_moments_muscle: [f64; NJOINT],
    /// Passive part τ_pas,j [N m] (MODEL.md 4.5).
    pub joint_moments_passive: [f64; NJOINT],
    /// Total joint moments τ_j [N m].
    pub joint_moments: [f64; NJOINT],
    /// Tendon forces F_SEE [N] (MODEL.md 5.5).
    pub f_see: [f64; NU],
    /// CE forces F_CE including damping [N].
    pub f_ce: [f64; NU],
    /// CE velocities v_CE = L̃̇ L_opt [m/s].
    pub v_ce: [f64; NU],
    /// CE powers P_CE = −F_CE v_CE [W] (MODEL.md 5.5).
    pub p_ce: [f64; NU],
}

/// Per-evaluation muscle and joint quantities shared by residuals, Jacobian and outputs.
struct MuscleBlock {
    eval: [MuscleEval; NU],
    tau_muscle: [f64; NJOINT],
    tau_passive: [f64; NJOINT],
    /// ∂τ_pas/∂θ, ∂τ_pas/∂θ̇.
    dtau_passive: [(f64, f64); NJOINT],
}

impl Model {
    /// The parts of the model its second derivatives are built from (`hessian.rs`).
    pub(super) fn hessian_inputs(&self) -> HessianInputs<'_> {
        HessianInputs {
            mb: &self.mb,
            joints: &self.params.joints,
            muscles: &self.muscles,
            body_weight: self.body_weight(),
        }
    }

    /// Build the model and its Jacobian pattern (MODEL.md 7).
    ///
    /// # Panics
    /// If `params.muscles` does not hold the 8 right-leg muscles (the parameter
    /// loader [`super::ModelDefaults`] guarantees this for parameter files).
    pub fn new(params: ModelParams) -> Model {
        assert_eq!(params.muscles.len(), NMUS_LEG, "ModelParams must hold the {NMUS_LEG} right-leg muscles");
        let mut muscles = params.muscles.clone();
        for m in &params.muscles {
            let mut l = m.clone();
            l.name = format!("{}_l", m.name.trim_end_matches("_r"));
            muscles.push(l);
        }
        for m in muscles.iter_mut().take(NMUS_LEG) {
            if !m.name.ends_with("_r") {
                m.name = format!("{}_r", m.name);
            }
        }
        let mb = Multibody::new(&params);
        let body_weight = mb.total_mass() * params.gravity;
        let JacobianGather { pattern, src_x, src_xdot, src_u } = Self::build_pattern();
        let hess = HessianTables::new();
        Model { params, mb, muscles, pattern, hess, src_x, src_xdot, src_u, body_weight }
    }

    /// Structural pattern of ∂f/∂x, ∂f/∂ẋ, ∂f/∂u (row-major, columns ascending) with
    /// the source index of each entry in the dense value buffers.
    ///
    /// Structure (MODEL.md 7, refined by the kinematic tree): an EoM row of one leg
    /// does not depend on the other leg's coordinates; no EoM row depends on q0
    /// (translation invariance of gravity and of the contact law, which sees only
    /// y_c, ẋ_c, ẏ_c); M01 = M10 = 0. Muscle entries use all three joints of the
    /// muscle's leg, so the pattern does not depend on parameter values
    /// (randomised moment arms keep the same pattern).
    fn build_pattern() -> JacobianGather {
        let mut p = DynPattern::default();
        let (mut sx, mut sxd, mut su) = (Vec::new(), Vec::new(), Vec::new());
        for row in 0..NX {
            let mut xs: Vec<(usize, usize)> = Vec::new();
            let mut xds: Vec<(usize, usize)> = Vec::new();
            let mut us: Vec<(usize, usize)> = Vec::new();
            match row {
                0..=8 => {
                    xs.push((X_QDOT + row, BX_KIN + row));
                    xds.push((row, BXD_KIN + row));
                }
                9..=17 => {
                    let j = row - 9;
                    let lj = coord_leg(j);
                    let related = |k: usize| {
                        let lk = coord_leg(k);
                        lj == 0 || lk == 0 || lj == lk
                    };
                    for k in 1..NQ {
                        if related(k) {
                            xs.push((k, BX_EOM + j * 2 * NQ + k));
                        }
                    }
                    for k in 0..NQ {
                        if related(k) {
                            xs.push((NQ + k, BX_EOM + j * 2 * NQ + NQ + k));
                        }
                    }
                    if lj > 0 {
                        let s = lj - 1;
                        for m in 0..NMUS_LEG {
                            let mm = NMUS_LEG * s + m;
                            xs.push((X_LCE + mm, BX_EOM_L + j * NU + mm));
                        }
                    }
                    for k in 0..NQ {
                        if related(k) && !((j == 0 && k == 1) || (j == 1 && k == 0)) {
                            xds.push((NQ + k, BXD_EOM + j * NQ + k));
                        }
                    }
                }
                18..=33 => {
                    let m = row - 18;
                    let s = m / NMUS_LEG;
                    for k in 0..3 {
                        xs.push((3 + 3 * s + k, BX_MUS + 5 * m + k));
                    }
                    xs.push((X_LCE + m, BX_MUS + 5 * m + 3));
                    xs.push((X_ACT + m, BX_MUS + 5 * m + 4));
                    xds.push((X_LCE + m, BXD_MUS + m));
                }
                _ => {
                    let m = row - 34;
                    xs.push((X_ACT + m, BX_ACT + m));
                    xds.push((X_ACT + m, BXD_ACT + m));
                    us.push((m, m));
                }
            }
            xs.sort_unstable();
            xds.sort_unstable();
            for (c, s) in xs {
                p.x.push((row, c));
                sx.push(s);
            }
            for (c, s) in xds {
                p.xdot.push((row, c));
                sxd.push(s);
            }
            for (c, s) in us {
                p.u.push((row, c));
                su.push(s);
            }
        }
        JacobianGather { pattern: p, src_x: sx, src_xdot: sxd, src_u: su }
    }

    /// Height y_c of the lowest contact point at state `x` [m] (standing start, MODEL.md 8.9).
    pub fn lowest_contact_height(&self, x: &[f64]) -> f64 {
        self.outputs(x, &[0.0; NX], &[0.0; NU]).y_c.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// "Not on its toes" (MODEL.md 8.9): every contact point carries at least 5 % of the
    /// largest point's vertical force in the static state (x, u).
    pub fn is_flat_footed(&self, x: &[f64], u: &[f64]) -> bool {
        let o = self.outputs(x, &[0.0; NX], u);
        let max = o.grf_points.iter().map(|f| f[1]).fold(0.0, f64::max);
        o.grf_points.iter().all(|f| f[1] >= 0.05 * max)
    }

    pub fn params(&self) -> &ModelParams {
        &self.params
    }

    /// The 16 muscles in MODEL.md 3.5 order.
    pub fn muscles(&self) -> &[MuscleParams] {
        &self.muscles
    }

    /// The multibody part (segment constants, contact placement).
    pub fn multibody(&self) -> &Multibody {
        &self.mb
    }

    /// Body weight M g [N] (model mass times gravity).
    pub fn body_weight(&self) -> f64 {
        self.body_weight
    }

    /// Mass matrix M(q) (MODEL.md 4.4).
    pub fn mass_matrix(&self, q: &[f64; NQ]) -> [[f64; NQ]; NQ] {
        self.mb.mass_matrix(q)
    }

    /// Generalised gravity forces G(q) (MODEL.md 4.4; −G is the generalised force of gravity).
    pub fn gravity_forces(&self, q: &[f64; NQ]) -> [f64; NQ] {
        let z = [0.0; NQ];
        self.mb.residual(q, &z, &z, Effects { gravity: true, contact: false, drag: false }).0
    }

    /// Generalised velocity forces C(q, q̇) (MODEL.md 4.4).
    pub fn velocity_forces(&self, q: &[f64; NQ], qd: &[f64; NQ]) -> [f64; NQ] {
        self.mb.residual(q, qd, &[0.0; NQ], Effects::NONE).0
    }

    /// Multibody residual M q̈ + C + G (when `gravity`) − J_cᵀF_c (when `contact`)
    /// − J_TᵀF_drag, without joint moments and without the 1/100 scaling.
    pub fn inverse_dynamics(&self, q: &[f64; NQ], qd: &[f64; NQ], qdd: &[f64; NQ], effects: Effects) -> [f64; NQ] {
        self.mb.residual(q, qd, qdd, effects).0
    }

    /// Kinetic plus potential energy of the multibody [J] (ground y = 0 as reference).
    pub fn mechanical_energy(&self, q: &[f64; NQ], qd: &[f64; NQ]) -> f64 {
        self.mb.energy(q, qd)
    }

    /// Whole-body centre of mass [m].
    pub fn com(&self, q: &[f64; NQ]) -> [f64; 2] {
        self.mb.com(q)
    }

    /// Contact point states (positions, velocities, forces, d, ḋ) from q, q̇.
    pub fn contacts(&self, q: &[f64; NQ], qd: &[f64; NQ]) -> [ContactState<f64>; NCONTACT] {
        self.mb.contacts(q, qd)
    }

    /// Joint angles (hip, knee, ankle) of muscle `m`'s leg.
    #[inline]
    fn leg_angles(x: &[f64], m: usize) -> [f64; 3] {
        let o = 3 + 3 * (m / NMUS_LEG);
        [x[o], x[o + 1], x[o + 2]]
    }

    /// Static equilibrium of muscle `m` (0..16): L̃ with g_m = 0 at the joint angles
    /// of its leg (hip, knee, ankle), activation `a` and L̃̇ (MODEL.md 5.7).
    pub fn muscle_equilibrium(&self, m: usize, theta: &[f64; 3], a: f64, ldot: f64) -> Option<f64> {
        self.muscles[m].static_equilibrium(theta, a, ldot)
    }

    fn muscle_block(&self, x: &[f64], xdot: &[f64]) -> MuscleBlock {
        let eval: [MuscleEval; NU] = std::array::from_fn(|m| {
            self.muscles[m].evaluate(&Self::leg_angles(x, m), x[X_LCE + m], xdot[X_LCE + m], x[X_ACT + m])
        });
        let mut tau_muscle = [0.0; NJOINT];
        for (m, e) in eval.iter().enumerate() {
            let s = m / NMUS_LEG;
            let mp = &self.muscles[m];
            for k in 0..3 {
                tau_muscle[3 * s + k] += mp.arms[k] * mp.f_max * e.f_see;
            }
        }
        let mut tau_passive = [0.0; NJOINT];
        let mut dtau_passive = [(0.0, 0.0); NJOINT];
        for j in 0..NJOINT {
            let (t, dt, dtd) = self.params.joints[j % 3].passive_moment(x[3 + j], x[12 + j]);
            tau_passive[j] = t;
            dtau_passive[j] = (dt, dtd);
        }
        MuscleBlock { eval, tau_muscle, tau_passive, dtau_passive }
    }

    /// Residuals (and, when `jac` is given, the Jacobian values in pattern order).
    /// Returns the contact states for the outputs.
    fn eval_impl(
        &self,
        x: &[f64],
        xdot: &[f64],
        u: &[f64],
        f: &mut [f64],
        jac: Option<DynJacobian<'_>>,
    ) -> (MuscleBlock, [ContactState<f64>; NCONTACT]) {
        assert!(x.len() == NX && xdot.len() == NX && u.len() == NU && f.len() == NX, "model eval: wrong lengths");
        let mb = self.muscle_block(x, xdot);
        // rows 0-8: q̇ − ẋ_q
        for k in 0..NQ {
            f[k] = x[NQ + k] - xdot[k];
        }
        // rows 18-49: contraction and activation dynamics
        let mut act = [(0.0, 0.0, 0.0); NU];
        for m in 0..NU {
            f[X_LCE + m] = mb.eval[m].g;
            act[m] = self.muscles[m].activation_residual(x[X_ACT + m], xdot[X_ACT + m], u[m]);
            f[X_ACT + m] = act[m].0;
        }
        let q: [f64; NQ] = std::array::from_fn(|k| x[k]);
        let qd: [f64; NQ] = std::array::from_fn(|k| x[NQ + k]);
        let qdd: [f64; NQ] = std::array::from_fn(|k| xdot[NQ + k]);
        let tau = |j: usize| mb.tau_muscle[j] + mb.tau_passive[j];
        let Some(jac) = jac else {
            // residual only: the same multibody code in f64
            let (r, contacts) = self.mb.residual(&q, &qd, &qdd, Effects::ALL);
            for j in 0..NQ {
                let t = if j >= 3 { tau(j - 3) } else { 0.0 };
                f[NQ + j] = (r[j] - t) * EOM_SCALE;
            }
            return (mb, contacts);
        };
        assert!(
            jac.x.len() == self.src_x.len() && jac.xdot.len() == self.src_xdot.len() && jac.u.len() == self.src_u.len(),
            "model eval: Jacobian value arrays must match the pattern lengths"
        );
        // dual path: seeds 0..9 = q, 9..18 = q̇; q̈ enters as constants (its
        // coefficient is M(q), filled in below)
        let qv: [D18; NQ] = std::array::from_fn(|k| D18::var(q[k], k));
        let qdv: [D18; NQ] = std::array::from_fn(|k| D18::var(qd[k], NQ + k));
        let qddv: [D18; NQ] = std::array::from_fn(|k| D18::cst(qdd[k]));
        let (r, cd) = self.mb.residual(&qv, &qdv, &qddv, Effects::ALL);
        let mut bx = [0.0; NBX];
        let mut bxd = [0.0; NBXD];
        for j in 0..NQ {
            let t = if j >= 3 { tau(j - 3) } else { 0.0 };
            f[NQ + j] = (r[j].v - t) * EOM_SCALE;
            for c in 0..2 * NQ {
                bx[BX_EOM + j * 2 * NQ + c] = r[j].d[c] * EOM_SCALE;
            }
        }
        // joint moments: τ_j = Σ_m d_mj F_max F̃_SEE(L_m(θ), L̃) + τ_pas(θ_j, θ̇_j), subtracted
        for (m, e) in mb.eval.iter().enumerate() {
            let mp = &self.muscles[m];
            let s = m / NMUS_LEG;
            for jk in 0..3 {
                let j = 3 + 3 * s + jk;
                let w = mp.arms[jk] * mp.f_max * e.dfsee_dlm * EOM_SCALE;
                // ∂L_m/∂θ_k = −d_mk, ∂L_m/∂L̃ (through e_S) = −L_opt
                for kk in 0..3 {
                    bx[BX_EOM + j * 2 * NQ + 3 + 3 * s + kk] += w * mp.arms[kk];
                }
                bx[BX_EOM_L + j * NU + m] = w * mp.l_opt;
            }
            bx[BX_MUS + 5 * m] = -mp.arms[0] * e.dfsee_dlm;
            bx[BX_MUS + 5 * m + 1] = -mp.arms[1] * e.dfsee_dlm;
            bx[BX_MUS + 5 * m + 2] = -mp.arms[2] * e.dfsee_dlm;
            bx[BX_MUS + 5 * m + 3] = e.dg_dl;
            bx[BX_MUS + 5 * m + 4] = e.dg_da;
            bxd[BXD_MUS + m] = e.dg_dv;
            bx[BX_ACT + m] = act[m].1;
            bxd[BXD_ACT + m] = 1.0;
        }
        for jj in 0..NJOINT {
            let j = 3 + jj;
            let (dt, dtd) = mb.dtau_passive[jj];
            bx[BX_EOM + j * 2 * NQ + j] -= dt * EOM_SCALE;
            bx[BX_EOM + j * 2 * NQ + NQ + j] -= dtd * EOM_SCALE;
        }
        for k in 0..NQ {
            bx[BX_KIN + k] = 1.0;
            bxd[BXD_KIN + k] = -1.0;
        }
        let mm = self.mb.mass_matrix(&q);
        for j in 0..NQ {
            for k in 0..NQ {
                bxd[BXD_EOM + j * NQ + k] = mm[j][k] * EOM_SCALE;
            }
        }
        for (v, &s) in jac.x.iter_mut().zip(&self.src_x) {
            *v = bx[s];
        }
        for (v, &s) in jac.xdot.iter_mut().zip(&self.src_xdot) {
            *v = bxd[s];
        }
        for (v, &s) in jac.u.iter_mut().zip(&self.src_u) {
            *v = act[s].2;
        }
        let contacts = cd.map(|c| ContactState {
            p: [c.p[0].v, c.p[1].v],
            v: [c.v[0].v, c.v[1].v],
            f: [c.f[0].v, c.f[1].v],
            d: c.d,
            d_dot: c.d_dot,
        });
        (mb, contacts)
    }

    /// All named outputs of one evaluation (same code path as the residuals).
    pub fn outputs(&self, x: &[f64], xdot: &[f64], u: &[f64]) -> Outputs {
        let mut residuals = [0.0; NX];
        let (mb, c) = self.eval_impl(x, xdot, u, &mut residuals, None);
        let grf_points: [[f64; 2]; NCONTACT] = std::array::from_fn(|k| c[k].f);
        let grf_feet: [[f64; 2]; 2] = std::array::from_fn(|s| {
            [grf_points[2 * s][0] + grf_points[2 * s + 1][0], grf_points[2 * s][1] + grf_points[2 * s + 1][1]]
        });
        let cop_x = std::array::from_fn(|s| {
            (c[2 * s].f[1] * c[2 * s].p[0] + c[2 * s + 1].f[1] * c[2 * s + 1].p[0]) / grf_feet[s][1]
        });
        let mut f_see = [0.0; NU];
        let mut f_ce = [0.0; NU];
        let mut v_ce = [0.0; NU];
        let mut p_ce = [0.0; NU];
        for m in 0..NU {
            let mp = &self.muscles[m];
            f_see[m] = mp.f_max * mb.eval[m].f_see;
            f_ce[m] = mp.f_max * mb.eval[m].f_ce;
            v_ce[m] = xdot[X_LCE + m] * mp.l_opt;
            p_ce[m] = -f_ce[m] * v_ce[m];
        }
        Outputs {
            residuals,
            grf_points,
            grf_feet,
            cop_x,
            contact_positions: std::array::from_fn(|k| c[k].p),
            contact_velocities: std::array::from_fn(|k| c[k].v),
            y_c: std::array::from_fn(|k| c[k].p[1]),
            d: std::array::from_fn(|k| c[k].d),
            d_dot: std::array::from_fn(|k| c[k].d_dot),
            joint_moments_muscle: mb.tau_muscle,
            joint_moments_passive: mb.tau_passive,
            joint_moments: std::array::from_fn(|j| mb.tau_muscle[j] + mb.tau_passive[j]),
            f_see,
            f_ce,
            v_ce,
            p_ce,
        }
    }

    /// Residuals and all outputs as JSON, with the key names of the reference vectors
    /// (`residuals`, `grf_points`, `grf_feet`, `joint_moments`, `F_see`, `F_ce`, `v_ce`,
    /// `P_ce`, `d`, `d_dot`) plus the further outputs of [`Outputs`]. Units: N, N m, m,
    /// m/s, W.
    pub fn eval_json(&self, x: &[f64], xdot: &[f64], u: &[f64]) -> serde_json::Value {
        let o = self.outputs(x, xdot, u);
        let names: Vec<&str> = self.muscles.iter().map(|m| m.name.as_str()).collect();
        json!({
            "residuals": o.residuals.to_vec(),
            "grf_points": o.grf_points.to_vec(),
            "grf_feet": o.grf_feet.to_vec(),
            "grf_feet_bw": o.grf_feet.iter().map(|f| [f[0] / self.body_weight, f[1] / self.body_weight]).collect::<Vec<_>>(),
            "cop_x": o.cop_x.to_vec(),
            "contact_points": CONTACT_NAMES.to_vec(),
            "contact_positions": o.contact_positions.to_vec(),
            "contact_velocities": o.contact_velocities.to_vec(),
            "y_c": o.y_c.to_vec(),
            "d": o.d.to_vec(),
            "d_dot": o.d_dot.to_vec(),
            "joints": JOINT_NAMES.to_vec(),
            "joint_moments": o.joint_moments.to_vec(),
            "joint_moments_muscle": o.joint_moments_muscle.to_vec(),
            "joint_moments_passive": o.joint_moments_passive.to_vec(),
            "muscles": names,
            "F_see": o.f_see.to_vec(),
            "F_ce": o.f_ce.to_vec(),
            "v_ce": o.v_ce.to_vec(),
            "P_ce": o.p_ce.to_vec(),
        })
    }
}

impl ImplicitDynamics for Model {
    fn nx(&self) -> usize {
        NX
    }
    fn nu(&self) -> usize {
        NU
    }
    fn pattern(&self) -> &DynPattern {
        &self.pattern
    }
    fn eval(&self, x: &[f64], xdot: &[f64], u: &[f64], f: &mut [f64], jac: Option<DynJacobian<'_>>) {
        self.eval_impl(x, xdot, u, f, jac);
    }
    fn n_outputs(&self) -> usize {
        N_OUTPUTS
    }
    fn hessian_pattern(&self) -> Option<&DynHessianPattern> {
        Some(&self.hess.pattern)
    }
    fn residual_hessian(&self, x: &[f64], xdot: &[f64], u: &[f64], mu: &[f64], vals: &mut [f64]) {
        self.hess.residual_hessian(&self.hessian_inputs(), x, xdot, u, mu, vals, None);
    }
    fn residual_and_output_hessian(
        &self,
        x: &[f64],
        xdot: &[f64],
        u: &[f64],
        mu: &[f64],
        vals: &mut [f64],
        outputs: OutputHessian<'_>,
    ) {
        self.hess.residual_hessian(&self.hessian_inputs(), x, xdot, u, mu, vals, Some(outputs));
    }
    fn output_hessian(&self, x: &[f64], nu: &[f64], vals: &mut [f64]) {
        self.hess.output_hessian(&self.hessian_inputs(), x, nu, vals);
    }
    /// GRF per foot in body weights [GRF_x_r, GRF_y_r, GRF_x_l, GRF_y_l] (MODEL.md 6.7,
    /// 8.4) and the dense ∂y/∂x (4 × 50, row-major; non-zero only in the q, q̇ columns).
    fn outputs_at(&self, x: &[f64], y: &mut [f64], dydx: Option<&mut [f64]>) {
        assert!(x.len() == NX && y.len() == N_OUTPUTS, "outputs_at: wrong lengths");
        let inv = 1.0 / self.body_weight;
        match dydx {
            None => {
                let q: [f64; NQ] = std::array::from_fn(|k| x[k]);
                let qd: [f64; NQ] = std::array::from_fn(|k| x[NQ + k]);
                let c = self.mb.contacts(&q, &qd);
                for s in 0..2 {
                    y[2 * s] = (c[2 * s].f[0] + c[2 * s + 1].f[0]) * inv;
                    y[2 * s + 1] = (c[2 * s].f[1] + c[2 * s + 1].f[1]) * inv;
                }
            }
            Some(dy) => {
                assert!(dy.len() == N_OUTPUTS * NX, "outputs_at: wrong Jacobian length");
                let q: [D18; NQ] = std::array::from_fn(|k| D18::var(x[k], k));
                let qd: [D18; NQ] = std::array::from_fn(|k| D18::var(x[NQ + k], NQ + k));
                let c = self.mb.contacts(&q, &qd);
                dy.fill(0.0);
                for s in 0..2 {
                    for a in 0..2 {
                        let g = (c[2 * s].f[a] + c[2 * s + 1].f[a]) * inv;
                        let row = 2 * s + a;
                        y[row] = g.v;
                        dy[row * NX..row * NX + 2 * NQ].copy_from_slice(&g.d);
                    }
                }
            }
        }
    }
}
