//! Exact second derivatives of the model (for an exact Hessian of the Lagrangian in
//! the optimal control problem, MODEL.md 8.8, 8.10).
//!
//! Provided, for multipliers μ ∈ R⁵⁰ of the residuals and weights ν ∈ R⁴ of the GRF
//! outputs:
//!
//! * ∇²_z (μᵀf(x, ẋ, u)) with z = (x, ẋ, u) (116 variables);
//! * ∇²_x (νᵀy(x)).
//!
//! Both as lower triangles in the fixed structure [`DynHessianPattern`], built once in
//! [`Model::new`](super::Model::new).
//!
//! How each part is obtained:
//!
//! * multibody rows (9–17): the Newton–Euler residual evaluated once with the
//!   second-order dual [`HDual`] seeded in q1..q8 and q̇0..q̇8 (17 directions; no row
//!   depends on q0) with q̈ as constants; the weighted sum Σ_j μ_j r_j/100 of the row
//!   Hessians gives the (q, q̇) block. Each leg's part (its three rows, its load on
//!   the hip, its contacts) depends on the trunk's and its own coordinates only, so
//!   it is evaluated over those 11 directions ([`Multibody::leg_residual`]; 66
//!   second-order entries instead of 153). The HAT's part of the trunk rows
//!   ([`Multibody::hat_load`]) reads the trunk's coordinates only and is evaluated
//!   over their 5 directions (15 entries), and the trunk rows, which only add the
//!   legs' and the HAT's loads ([`trunk_sum`]), are summed entry by entry from those
//!   parts. Every entry is computed by the same operations as in one pass over all
//!   17 directions; the entries that pass adds for the other parts are exact zeros,
//!   so the values are bit-identical, signs of zero included (tested). The rows are
//!   linear in q̈ with coefficient M(q), so ∂²/∂q̈_k∂q_l = ∂(M w)_k/∂q_l with
//!   w = μ_{9..17}/100; M w is the same residual with q̇ = 0, q̈ = w and no external
//!   effects, differentiated with `Dual<9>` (M is symmetric). ∂²/∂q̈² = ∂²/∂q̈∂q̇ = 0.
//! * joint moments in the EoM rows and the contraction rows: the SEE force depends on
//!   (θ, L̃) through the elongation e_S = L_m(θ) − L̃ L_opt − L_SEE,slack only, so its
//!   part is a rank-one term F̃_SEE″ ∇e_S ∇e_Sᵀ weighted by μ_g − Σ_j μ_j d_mj F_max/100;
//!   force–length × force–velocity, PEE, passive moments and activation are analytic
//!   ([`MuscleParams::curvature`], [`JointParams::passive_moment_curvature`],
//!   [`MuscleParams::activation_curvature`]).
//! * rows 0–8 are linear.
//!
//! The SEE and PEE laws (max(0, ·)² terms) and the force–velocity switch at L̃̇ = 0 are
//! C¹ only: their second derivatives are those of the branch the residual takes
//! (one-sided at the kink). Everything lives on the stack (no heap allocation per call).
//!
//! [`MuscleParams::curvature`]: super::MuscleParams::curvature
//! [`MuscleParams::activation_curvature`]: super::MuscleParams::activation_curvature
//! [`JointParams::passive_moment_curvature`]: super::params::JointParams::passive_moment_curvature

// Index loops over fixed-size arrays are the clearest form here.
#![allow(clippy::needless_range_loop)]

use super::dual::{Dual, HDual, Real, packed};
use super::layout::{EOM_SCALE, N_OUTPUTS, coord_leg};
use super::multibody::{ContactState, Effects, HatLoad, LegLoad, LegResidual, Multibody, trunk_sum};
use super::params::{JointParams, MuscleParams, NMUS_LEG, NQ, NU, NX, X_ACT, X_LCE};
use super::{DynHessianPattern, OutputHessian};

/// Number of Hessian variables z = (x, ẋ, u).
pub const NZ: usize = 2 * NX + NU;
/// Seeded directions of the multibody pass: q1..q8, q̇0..q̇8 = x indices 1..=17.
const ND: usize = 17;
const NH: usize = ND * (ND + 1) / 2;
/// The second-order type over all 17 (the reference the split passes are tested against).
#[cfg(test)]
type H17 = HDual<ND, NH>;
/// Seeded directions of one leg's pass: the trunk's q1, q2, q̇0, q̇1, q̇2 and the
/// leg's three angles and their rates ([`leg_dirs`]).
const NL: usize = 11;
const NLH: usize = NL * (NL + 1) / 2;
type H11 = HDual<NL, NLH>;
/// Seeded directions of the HAT's pass: the trunk's q1, q2, q̇0, q̇1, q̇2 ([`TRUNK_DIRS`]).
const NT: usize = 5;
const NTH: usize = NT * (NT + 1) / 2;
type H5 = HDual<NT, NTH>;
/// Marker for "not in the pattern" (structurally zero).
const NONE: usize = usize::MAX;

/// Leg of state index k ∈ 0..18 (q or q̇): 0 trunk, 1 right, 2 left.
fn state_leg(k: usize) -> usize {
    coord_leg(k % NQ)
}

/// x indices of leg s's directions (0 right, 1 left), in the order of its pass.
/// Ascending, as in the pass over all 17: the second-order rules are symmetric in
/// a pair (i, j) only up to rounding (`lift_c2` forms (f″ x_i) x_j with i ≥ j), so
/// the two passes give the same bits only if every pair keeps its orientation.
const fn leg_dirs(s: usize) -> [usize; NL] {
    let o = 3 + 3 * s;
    [1, 2, o, o + 1, o + 2, NQ, NQ + 1, NQ + 2, NQ + o, NQ + o + 1, NQ + o + 2]
}

/// x indices of the HAT's directions ([`Multibody::hat_load`] reads q0…q2 and their
/// rates; q0 enters no row), ascending for the reason [`leg_dirs`] gives.
const TRUNK_DIRS: [usize; NT] = [1, 2, NQ, NQ + 1, NQ + 2];

/// Whether two q/q̇ state indices can interact (not one in each leg).
fn related(a: usize, b: usize) -> bool {
    let (la, lb) = (state_leg(a), state_leg(b));
    la == 0 || lb == 0 || la == lb
}

/// Structure and scatter tables of the second derivatives.
#[derive(Debug, Clone)]
pub(super) struct HessianTables {
    pub(super) pattern: DynHessianPattern,
    /// Packed multibody direction pair → position in `pattern.z`.
    mb: [usize; NH],
    /// Packed multibody direction pair → position in `pattern.y`.
    out: [usize; NH],
    /// (q̈_k, q_l) → position in `pattern.z`.
    mq: [[usize; NQ]; NQ],
    /// Per muscle, packed pairs over (θ_hip, θ_knee, θ_ankle, L̃) → position.
    see: [[usize; 10]; NU],
    /// Per muscle: (L̃, L̃), (a, L̃), (L̃̇, L̃), (L̃̇, a), (L̃̇, L̃̇).
    ce: [[usize; 5]; NU],
    /// Per muscle: (u, u), (u, a).
    act: [[usize; 2]; NU],
    /// Per leg, packed multibody direction pair → packed pair of the leg's pass
    /// ([`leg_dirs`]), or `NONE` when one of the two is not among its directions.
    leg_pair: [[usize; NH]; 2],
    /// Packed multibody direction pair → packed pair of the HAT's pass
    /// ([`TRUNK_DIRS`]), or `NONE`.
    trunk_pair: [usize; NH],
}

/// z index of ẋ_k and u_k.
const fn zxd(k: usize) -> usize {
    NX + k
}
const fn zu(k: usize) -> usize {
    2 * NX + k
}

/// Lower-triangle pair.
fn lower(a: usize, b: usize) -> (usize, usize) {
    if a >= b { (a, b) } else { (b, a) }
}

impl HessianTables {
    pub(super) fn new() -> HessianTables {
        let mut z: Vec<(usize, usize)> = Vec::new();
        let mut y: Vec<(usize, usize)> = Vec::new();
        // multibody (q, q̇) block: directions i ↔ x index i + 1
        for i in 0..ND {
            for j in 0..=i {
                if related(i + 1, j + 1) {
                    z.push((i + 1, j + 1));
                    y.push((i + 1, j + 1));
                }
            }
        }
        // (q̈_k, q_l): M depends on the angles q2..q8, and not across the legs
        for k in 0..NQ {
            for l in 2..NQ {
                if related(k, l) {
                    z.push(lower(zxd(NQ + k), l));
                }
            }
        }
        let see_vars = |m: usize| {
            let o = 3 + 3 * (m / NMUS_LEG);
            [o, o + 1, o + 2, X_LCE + m]
        };
        let ce_pairs = |m: usize| {
            let (l, a, v) = (X_LCE + m, X_ACT + m, zxd(X_LCE + m));
            [(l, l), (a, l), (v, l), (v, a), (v, v)]
        };
        let act_pairs = |m: usize| [(zu(m), zu(m)), (zu(m), X_ACT + m)];
        for m in 0..NU {
            let v = see_vars(m);
            for i in 0..4 {
                for j in 0..=i {
                    z.push(lower(v[i], v[j]));
                }
            }
            z.extend(ce_pairs(m));
            z.extend(act_pairs(m));
        }
        z.sort_unstable();
        z.dedup();
        y.sort_unstable();
        let find = |p: &[(usize, usize)], e: (usize, usize)| p.binary_search(&e).unwrap_or(NONE);
        let mut mb = [NONE; NH];
        let mut out = [NONE; NH];
        for i in 0..ND {
            for j in 0..=i {
                mb[packed(i, j)] = find(&z, (i + 1, j + 1));
                out[packed(i, j)] = find(&y, (i + 1, j + 1));
            }
        }
        let mut mq = [[NONE; NQ]; NQ];
        for k in 0..NQ {
            for l in 0..NQ {
                mq[k][l] = find(&z, lower(zxd(NQ + k), l));
            }
        }
        let mut see = [[NONE; 10]; NU];
        let mut ce = [[NONE; 5]; NU];
        let mut act = [[NONE; 2]; NU];
        for m in 0..NU {
            let v = see_vars(m);
            for i in 0..4 {
                for j in 0..=i {
                    see[m][packed(i, j)] = find(&z, lower(v[i], v[j]));
                }
            }
            for (c, e) in ce[m].iter_mut().zip(ce_pairs(m)) {
                *c = find(&z, e);
            }
            for (c, e) in act[m].iter_mut().zip(act_pairs(m)) {
                *c = find(&z, e);
            }
        }
        let mut leg_pair = [[NONE; NH]; 2];
        for (s, pairs) in leg_pair.iter_mut().enumerate() {
            let dirs = leg_dirs(s);
            for a in 0..NL {
                for b in 0..=a {
                    pairs[packed(dirs[a] - 1, dirs[b] - 1)] = packed(a, b);
                }
            }
        }
        let mut trunk_pair = [NONE; NH];
        for a in 0..NT {
            for b in 0..=a {
                trunk_pair[packed(TRUNK_DIRS[a] - 1, TRUNK_DIRS[b] - 1)] = packed(a, b);
            }
        }
        HessianTables { pattern: DynHessianPattern { z, y }, mb, out, mq, see, ce, act, leg_pair, trunk_pair }
    }
}

/// Seeded (q, q̇) of one pass over all 17 directions: q0 and q̈ enter as constants.
#[cfg(test)]
fn seeded(x: &[f64]) -> ([H17; NQ], [H17; NQ]) {
    let q = std::array::from_fn(|k| if k == 0 { H17::cst(x[0]) } else { H17::var(x[k], k - 1) });
    let qd = std::array::from_fn(|k| H17::var(x[NQ + k], NQ - 1 + k));
    (q, qd)
}

/// Seeded (q, q̇) of leg s's pass ([`leg_dirs`]); the other coordinates are constants.
#[inline]
fn seeded_leg(x: &[f64], s: usize) -> ([H11; NQ], [H11; NQ]) {
    let dirs = leg_dirs(s);
    let at = |k: usize| match dirs.iter().position(|&d| d == k) {
        Some(i) => H11::var(x[k], i),
        None => H11::cst(x[k]),
    };
    (std::array::from_fn(at), std::array::from_fn(|k| at(NQ + k)))
}

/// Seeded (q, q̇) of the HAT's pass ([`TRUNK_DIRS`]); the other coordinates are constants.
#[inline]
fn seeded_trunk(x: &[f64]) -> ([H5; NQ], [H5; NQ]) {
    let at = |k: usize| match TRUNK_DIRS.iter().position(|&d| d == k) {
        Some(i) => H5::var(x[k], i),
        None => H5::cst(x[k]),
    };
    (std::array::from_fn(at), std::array::from_fn(|k| at(NQ + k)))
}

/// What the second derivatives read from the model (borrowed from
/// [`super::Model`], which owns them): keeps this module independent of the
/// dynamics module that calls it.
pub(super) struct HessianInputs<'a> {
    pub(super) mb: &'a Multibody,
    pub(super) joints: &'a [JointParams; 3],
    /// The 16 muscles in MODEL.md 3.5 order.
    pub(super) muscles: &'a [MuscleParams],
    /// Body weight M g [N].
    pub(super) body_weight: f64,
}

impl HessianTables {
    /// ∇²_z (μᵀf) in `hessian_pattern().z` order (see the module documentation).
    ///
    /// With `outputs`, also ∇²_x (νᵀy) at the same x, as [`Self::output_hessian`]
    /// gives it, from the contact forces of this multibody pass: the residual's pass
    /// already holds their exact Hessians (the contact forces depend on q and q̇
    /// only, computed by the same operations as in `output_hessian`'s own pass, so
    /// the values are bit-identical), and the separate pass cost as much again as
    /// the multibody part of the residual's (`benches/model.rs`).
    // The node's point (x, ẋ, u), its multipliers and the two value arrays: grouping
    // them would only rename the arguments.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn residual_hessian(
        &self,
        model: &HessianInputs<'_>,
        x: &[f64],
        xdot: &[f64],
        u: &[f64],
        mu: &[f64],
        vals: &mut [f64],
        mut outputs: Option<OutputHessian<'_>>,
    ) {
        let t = self;
        assert!(
            x.len() == NX && xdot.len() == NX && u.len() == NU && mu.len() == NX && vals.len() == t.pattern.z.len(),
            "residual_hessian: wrong lengths"
        );
        vals.fill(0.0);
        // multibody rows
        let w: [f64; NQ] = std::array::from_fn(|j| EOM_SCALE * mu[NQ + j]);
        if w.iter().any(|&v| v != 0.0) {
            let (block, legs) = t.multibody_pass(model, x, xdot, &w);
            if let Some(o) = outputs.take() {
                t.contact_output_hessian(model, [&legs[0].contacts, &legs[1].contacts], o.nu, o.vals);
            }
            for (p, &v) in block.iter().enumerate() {
                let pos = t.mb[p];
                if pos != NONE {
                    vals[pos] += v;
                } else {
                    debug_assert!(v == 0.0, "multibody Hessian entry outside the pattern");
                }
            }
            // ∂²/∂q̈_k∂q_l = ∂(M w)_k/∂q_l
            let qv: [Dual<NQ>; NQ] = std::array::from_fn(|k| Dual::var(x[k], k));
            let zero = [Dual::<NQ>::cst(0.0); NQ];
            let wv: [Dual<NQ>; NQ] = std::array::from_fn(|k| Dual::cst(w[k]));
            let (mw, _) = model.mb.residual(&qv, &zero, &wv, Effects::NONE);
            for k in 0..NQ {
                for l in 0..NQ {
                    let pos = t.mq[k][l];
                    if pos != NONE {
                        vals[pos] += mw[k].d[l];
                    } else {
                        debug_assert!(mw[k].d[l] == 0.0, "mass-matrix derivative outside the pattern");
                    }
                }
            }
        }
        // passive moments (subtracted in the EoM rows)
        for jj in 0..6 {
            let c = model.joints[jj % 3].passive_moment_curvature(x[3 + jj]);
            vals[t.mb[packed(2 + jj, 2 + jj)]] -= w[3 + jj] * c;
        }
        // muscles: SEE (EoM and contraction rows), CE and PEE, activation
        for m in 0..NU {
            let mp = &model.muscles[m];
            let o = 3 + 3 * (m / NMUS_LEG);
            let th = [x[o], x[o + 1], x[o + 2]];
            let c = mp.curvature(&th, x[X_LCE + m], xdot[X_LCE + m], x[X_ACT + m]);
            let mg = mu[X_LCE + m];
            // τ_j = Σ d_mj F_max F̃_SEE enters row 9 + j as −τ_j/100
            let w_see = mg - mp.f_max * (w[o] * mp.arms[0] + w[o + 1] * mp.arms[1] + w[o + 2] * mp.arms[2]);
            let cs = w_see * c.d2fsee_dlm2;
            if cs != 0.0 {
                let g = [-mp.arms[0], -mp.arms[1], -mp.arms[2], -mp.l_opt];
                let s = &t.see[m];
                for i in 0..4 {
                    for j in 0..=i {
                        vals[s[packed(i, j)]] += cs * g[i] * g[j];
                    }
                }
            }
            let e = &t.ce[m];
            vals[e[0]] += mg * c.g_ll;
            vals[e[1]] += mg * c.g_la;
            vals[e[2]] += mg * c.g_lv;
            vals[e[3]] += mg * c.g_va;
            vals[e[4]] += mg * c.g_vv;
            let (uu, ua) = mp.activation_curvature();
            let ma = mu[X_ACT + m];
            vals[t.act[m][0]] += ma * uu;
            vals[t.act[m][1]] += ma * ua;
        }
        // no multibody pass ran (all EoM multipliers zero): the outputs need their own
        if let Some(o) = outputs {
            t.output_hessian(model, x, o.nu, o.vals);
        }
    }

    /// ∇²_x (νᵀy) of the GRF outputs (in BW) in `hessian_pattern().y` order.
    pub(super) fn output_hessian(&self, model: &HessianInputs<'_>, x: &[f64], nu: &[f64], vals: &mut [f64]) {
        let t = self;
        assert!(
            x.len() == NX && nu.len() == N_OUTPUTS && vals.len() == t.pattern.y.len(),
            "output_hessian: wrong lengths"
        );
        if nu.iter().all(|&v| v == 0.0) {
            vals.fill(0.0);
            return;
        }
        let c: [[ContactState<H11>; 2]; 2] = std::array::from_fn(|s| {
            let (q, qd) = seeded_leg(x, s);
            model.mb.leg_contacts(&q, &qd, s)
        });
        t.contact_output_hessian(model, [&c[0], &c[1]], nu, vals);
    }

    /// Σ_j w_j ∇²r_j of the multibody rows over the 17 directions (packed), and each
    /// leg's pass (its contact states give the GRF outputs' Hessian): the legs over
    /// their own directions, the HAT's load over the trunk's, and the trunk rows,
    /// which only add the loads ([`trunk_sum`]), entry by entry from those parts
    /// (module documentation).
    fn multibody_pass(
        &self,
        model: &HessianInputs<'_>,
        x: &[f64],
        xdot: &[f64],
        w: &[f64; NQ],
    ) -> ([f64; NH], [LegResidual<H11>; 2]) {
        let t = self;
        let leg = |s: usize| {
            let (q, qd) = seeded_leg(x, s);
            let qdd: [H11; NQ] = std::array::from_fn(|k| H11::cst(xdot[NQ + k]));
            model.mb.leg_residual(&q, &qd, &qdd, s, Effects::ALL)
        };
        // an array literal rather than `from_fn`, whose loop moves each 10 kB result
        let legs: [LegResidual<H11>; 2] = [leg(0), leg(1)];
        let (q, qd) = seeded_trunk(x);
        let qdd: [H5; NQ] = std::array::from_fn(|k| H5::cst(xdot[NQ + k]));
        let hat = model.mb.hat_load(&q, &qd, &qdd, Effects::ALL);
        let mut block = [0.0; NH];
        for (p, v) in block.iter_mut().enumerate() {
            // The trunk rows' entry p: the same sums of the same entries as in a pass
            // over all 17 directions, where a part without the pair holds an exact
            // zero. (There the HAT's zeros may be −0, but the legs' sum they are added
            // to is then never −0: at most one leg has such a pair, and the other
            // leg's +0 makes the sum +0 or nonzero. So the bits agree, zeros included.)
            let leg_load = |s: usize| match t.leg_pair[s][p] {
                NONE => LegLoad { force: [0.0; 2], moment: 0.0 },
                e => LegLoad { force: [legs[s].force[0].h[e], legs[s].force[1].h[e]], moment: legs[s].rows[0].h[e] },
            };
            let hat_load = match t.trunk_pair[p] {
                NONE => HatLoad { force: [0.0; 2], moment: 0.0, spin: 0.0 },
                e => HatLoad {
                    force: [hat.force[0].h[e], hat.force[1].h[e]],
                    moment: hat.moment.h[e],
                    spin: hat.spin.h[e],
                },
            };
            let trunk = trunk_sum(&[leg_load(0), leg_load(1)], &hat_load);
            // Σ_j w_j r_j″ in row order; a leg's rows have no entry outside its
            // directions (exact zeros in a pass over all 17, which change no sum)
            for j in 0..3 {
                *v += w[j] * trunk[j];
            }
            for (s, l) in legs.iter().enumerate() {
                let e = t.leg_pair[s][p];
                if e != NONE {
                    for k in 0..3 {
                        *v += w[3 + 3 * s + k] * l.rows[k].h[e];
                    }
                }
            }
        }
        (block, legs)
    }

    /// ∇²_x (νᵀy) from the contact states (heel, ball) of each leg's pass, seeded
    /// by [`seeded_leg`].
    fn contact_output_hessian(
        &self,
        model: &HessianInputs<'_>,
        c: [&[ContactState<H11>; 2]; 2],
        nu: &[f64],
        vals: &mut [f64],
    ) {
        let t = self;
        assert!(nu.len() == N_OUTPUTS && vals.len() == t.pattern.y.len(), "output_hessian: wrong lengths");
        vals.fill(0.0);
        if nu.iter().all(|&v| v == 0.0) {
            return;
        }
        let inv = 1.0 / model.body_weight;
        let wt: [f64; N_OUTPUTS] = std::array::from_fn(|k| nu[k] * inv);
        for p in 0..NH {
            let mut v = 0.0;
            for s in 0..2 {
                let e = self.leg_pair[s][p];
                if e == NONE {
                    continue;
                }
                for a in 0..2 {
                    v += wt[2 * s + a] * (c[s][0].f[a].h[e] + c[s][1].f[a].h[e]);
                }
            }
            let pos = t.out[p];
            if pos != NONE {
                vals[pos] += v;
            } else {
                debug_assert!(v == 0.0, "output Hessian entry outside the pattern");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Model, ModelDefaults};

    /// A node's state, its rate, the EoM rows' weights and the GRF outputs' weights.
    struct Probe {
        x: [f64; NX],
        xd: [f64; NX],
        w: [f64; NQ],
        nu: [f64; 4],
    }

    /// Random states near the running motion's (seeded), with nonzero multipliers.
    fn states(n: usize) -> Vec<Probe> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2545);
        (0..n)
            .map(|_| {
                let mut x: [f64; NX] = std::array::from_fn(|_| rng.random_range(-0.3..0.3));
                let xd = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
                // hip 0.9–1.0 m high: the feet reach the ground in some states
                x[1] = rng.random_range(0.9..1.0);
                let w = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                let nu = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                Probe { x, xd, w, nu }
            })
            .collect()
    }

    #[test]
    fn leg_passes_give_the_full_pass_bit_for_bit() {
        let m = Model::new(ModelDefaults::builtin().default_model(
            1.81,
            62.0,
            crate::contact::law::paper_tab2("soft").unwrap(),
        ));
        let inputs = m.hessian_inputs();
        let t = HessianTables::new();
        let mut contact_seen = 0;
        for Probe { x, xd, w, nu } in states(40) {
            let (block, legs) = t.multibody_pass(&inputs, &x, &xd, &w);
            // the reference: one pass over all 17 directions
            let (q, qd) = seeded(&x);
            let qdd: [H17; NQ] = std::array::from_fn(|k| H17::cst(xd[NQ + k]));
            let (r, c) = inputs.mb.residual(&q, &qd, &qdd, Effects::ALL);
            for p in 0..NH {
                let mut v = 0.0;
                for j in 0..NQ {
                    v += w[j] * r[j].h[p];
                }
                assert_eq!(v.to_bits(), block[p].to_bits(), "multibody pair {p}: {v} vs {}", block[p]);
            }
            let inv = 1.0 / inputs.body_weight;
            let wt: [f64; 4] = std::array::from_fn(|k| nu[k] * inv);
            let mut got = vec![0.0; t.pattern.y.len()];
            t.contact_output_hessian(&inputs, [&legs[0].contacts, &legs[1].contacts], &nu, &mut got);
            let mut want = vec![0.0; t.pattern.y.len()];
            for p in 0..NH {
                let mut v = 0.0;
                for s in 0..2 {
                    for a in 0..2 {
                        v += wt[2 * s + a] * (c[2 * s].f[a].h[p] + c[2 * s + 1].f[a].h[p]);
                    }
                }
                if t.out[p] != NONE {
                    want[t.out[p]] += v;
                }
            }
            for (g, e) in got.iter().zip(&want) {
                assert_eq!(g.to_bits(), e.to_bits(), "GRF output Hessian: {g} vs {e}");
            }
            contact_seen += usize::from(c.iter().any(|k| k.f[1].v != 0.0));
        }
        assert!(contact_seen > 5, "too few states with ground contact ({contact_seen})");
    }

    #[test]
    fn pattern_is_sorted_lower_and_consistent() {
        let t = HessianTables::new();
        for p in [&t.pattern.z, &t.pattern.y] {
            assert!(p.windows(2).all(|w| w[0] < w[1]));
            assert!(p.iter().all(|&(r, c)| r >= c));
        }
        assert!(t.pattern.z.iter().all(|&(r, _)| r < NZ));
        assert!(t.pattern.y.iter().all(|&(r, _)| r < 2 * NQ));
        // every table entry points into the pattern at the right pair
        for m in 0..NU {
            for &p in t.see[m].iter().chain(&t.ce[m]).chain(&t.act[m]) {
                assert!(p < t.pattern.z.len());
            }
        }
        for i in 0..ND {
            for j in 0..=i {
                let p = t.mb[packed(i, j)];
                assert_eq!(p == NONE, !related(i + 1, j + 1));
                if p != NONE {
                    assert_eq!(t.pattern.z[p], (i + 1, j + 1));
                }
            }
        }
    }
}
