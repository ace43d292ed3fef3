//! Planar 7-segment, 9-DoF multibody model (MODEL.md 3.2-3.3, 4.3-4.4, 4.6) and the
//! kinematics of the four contact points with the paper's contact forces
//! (MODEL.md 6.1-6.5, P Eqs. 1, 4, 5 through [`crate::contact::law`]).
//!
//! The equations of motion are evaluated in recursive Newton–Euler form. For a
//! coordinate q_j that rotates the sub-tree distal to its pivot O_j (the hip for
//! q2, q3, q6; the knee for q4, q7; the ankle for q5, q8) the column j of a point
//! Jacobian is J_P[:, j] = E (P − O_j), so the generalised force of a force F at P
//! is (P − O_j) × F, the moment about the pivot. Hence
//!
//! r_j = Σ_{i distal to j} [ (p_i − O_j) × m_i (p̈_i + g ŷ) + I_i φ̈_i ] − Σ_c (p_c − O_j) × F_c
//!
//! (and the plain force sums for q0, q1). This is exactly
//! r_EoM + Bτ = M(q) q̈ + C(q, q̇) + G(q) − J_cᵀF_c − J_Tᵀ F_drag of MODEL.md 4.4; the
//! joint moments τ are subtracted by the caller. The moments are accumulated from
//! the foot to the hip, so one evaluation costs O(number of bodies).
//!
//! All functions are generic over [`Real`] so that the same code gives residuals
//! (`f64`) and exact derivatives ([`super::dual::Dual`]).

use super::dual::Real;
use super::params::{ContactParams, ModelParams, NCONTACT, NQ, SegmentParams};
use crate::contact::law;

type V2<T> = [T; 2];

/// z-component of the planar cross product a × b.
#[inline]
fn cross<T: Real>(a: V2<T>, b: V2<T>) -> T {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn sub<T: Real>(a: V2<T>, b: V2<T>) -> V2<T> {
    [a[0] - b[0], a[1] - b[1]]
}

/// One rigid body of the chain: its angle rate and acceleration, and a frame
/// rotation (sin, cos) of its absolute angle.
#[derive(Clone, Copy)]
struct Frame<T> {
    sin: T,
    cos: T,
    omega: T,
    alpha: T,
}

impl<T: Real> Frame<T> {
    fn new(phi: T, omega: T, alpha: T) -> Self {
        let (sin, cos) = phi.sin_cos();
        Frame { sin, cos, omega, alpha }
    }
    /// R(φ) ρ (MODEL.md 4.3).
    #[inline]
    fn rot(&self, rho: [f64; 2]) -> V2<T> {
        [self.cos * rho[0] - self.sin * rho[1], self.sin * rho[0] + self.cos * rho[1]]
    }
    /// Position, velocity and acceleration of the body-fixed point O + R(φ)ρ
    /// (MODEL.md 4.3: ṗ = ṗ_O + φ̇ E R ρ, p̈ = p̈_O + φ̈ E R ρ − φ̇² R ρ).
    #[inline]
    fn point(&self, o: &PointKin<T>, rho: [f64; 2]) -> PointKin<T> {
        let r = self.rot(rho);
        let er = [-r[1], r[0]];
        let w2 = self.omega * self.omega;
        PointKin {
            p: [o.p[0] + r[0], o.p[1] + r[1]],
            v: [o.v[0] + self.omega * er[0], o.v[1] + self.omega * er[1]],
            a: [o.a[0] + self.alpha * er[0] - w2 * r[0], o.a[1] + self.alpha * er[1] - w2 * r[1]],
        }
    }
}

/// Position, velocity and acceleration of a point in the ground frame.
#[derive(Clone, Copy)]
pub struct PointKin<T> {
    pub p: V2<T>,
    pub v: V2<T>,
    pub a: V2<T>,
}

/// One leg's kinematics (thigh, shank, foot).
#[derive(Clone, Copy)]
struct LegKin<T> {
    frames: [Frame<T>; 3],
    knee: PointKin<T>,
    ankle: PointKin<T>,
    /// CoM of thigh, shank, foot.
    com: [PointKin<T>; 3],
    /// heel, ball.
    contact: [PointKin<T>; 2],
}

/// One leg's part of the multibody residual ([`Multibody::leg_residual`]).
#[derive(Clone, Copy)]
pub struct LegResidual<T> {
    /// Residual rows 3 + 3s … 5 + 3s: the moments about the hip, knee and ankle.
    pub rows: [T; 3],
    /// Net force of the leg on the hip (inertial, gravity and contact) [N]; its
    /// moment about the hip is `rows[0]`.
    pub force: V2<T>,
    /// Heel and ball contact states.
    pub contacts: [ContactState<T>; 2],
}

/// What the trunk rows need of a leg: its force on the hip and moment about it.
pub struct LegLoad<T> {
    pub force: V2<T>,
    pub moment: T,
}

/// What the trunk rows need of the HAT ([`Multibody::hat_load`]): its inertial,
/// gravity and drag force, that force's moment about the hip, and the HAT's
/// rotational inertia term.
pub struct HatLoad<T> {
    pub force: V2<T>,
    pub moment: T,
    pub spin: T,
}

/// Rows 0–2 of the residual (the force balance and the moment about the hip of the
/// whole body) from the legs' loads (right, left) and the HAT's. Both legs come first,
/// in the same order for every row, so that mirrored states give bitwise mirrored
/// residuals. Generic in any number type with addition: the exact Hessian applies it
/// entry by entry to the second-order parts of the loads ([`super::hessian`]).
pub fn trunk_sum<T: Copy + std::ops::Add<Output = T>>(legs: &[LegLoad<T>; 2], hat: &HatLoad<T>) -> [T; 3] {
    let [l0, l1] = legs;
    [
        (l0.force[0] + l1.force[0]) + hat.force[0],
        (l0.force[1] + l1.force[1]) + hat.force[1],
        ((l0.moment + l1.moment) + hat.moment) + hat.spin,
    ]
}

impl<T: Real> LegResidual<T> {
    pub fn load(&self) -> LegLoad<T> {
        LegLoad { force: self.force, moment: self.rows[0] }
    }
}

/// The hip's kinematics: the coordinates q0, q1 and their rates and accelerations.
#[inline]
fn hip_of<T: Real>(q: &[T; NQ], qd: &[T; NQ], qdd: &[T; NQ]) -> PointKin<T> {
    PointKin { p: [q[0], q[1]], v: [qd[0], qd[1]], a: [qdd[0], qdd[1]] }
}

/// Inertial-plus-gravity force m (p̈ + g ŷ) of a body.
#[inline]
fn inertial<T: Real>(m: f64, k: &PointKin<T>, g: f64) -> V2<T> {
    [k.a[0] * m, (k.a[1] + T::cst(g)) * m]
}

/// State and force of one contact point (MODEL.md 6.2-6.5).
#[derive(Clone, Copy, Debug)]
pub struct ContactState<T> {
    /// Position (x_c, y_c) [m].
    pub p: V2<T>,
    /// Velocity (ẋ_c, ẏ_c) [m/s].
    pub v: V2<T>,
    /// Force (F_x, F_y) on the foot [N].
    pub f: V2<T>,
    /// Smoothed deformation d of P Eq. 4 [m].
    pub d: f64,
    /// Its exact time derivative ḋ = (∂d/∂y_c) ẏ_c [m/s] (MODEL.md 6.3, proposal).
    pub d_dot: f64,
}

/// Points of one leg in the ground frame [m].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegPoints {
    pub knee: [f64; 2],
    pub ankle: [f64; 2],
    /// The heel and ball contact points (MODEL.md 6.1).
    pub heel: [f64; 2],
    pub ball: [f64; 2],
}

/// The model's joint positions at one posture, from [`Multibody::skeleton`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Skeleton {
    pub hip: [f64; 2],
    /// Top of the HAT segment (hip + L_HAT along the trunk, MODEL.md 4.1).
    pub shoulder: [f64; 2],
    /// Right, left.
    pub legs: [LegPoints; 2],
}

/// Which external effects the multibody residual includes (the full model uses all;
/// tests of M, C, G and energy switch them off).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effects {
    pub gravity: bool,
    pub contact: bool,
    pub drag: bool,
}

impl Effects {
    pub const ALL: Effects = Effects { gravity: true, contact: true, drag: true };
    pub const NONE: Effects = Effects { gravity: false, contact: false, drag: false };
}

/// Segment and contact constants of the multibody model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Multibody {
    pub hat: SegmentParams,
    pub thigh: SegmentParams,
    pub shank: SegmentParams,
    pub foot: SegmentParams,
    pub gravity: f64,
    pub air_drag: f64,
    pub contact: ContactParams,
}

/// Pivot of each rotational coordinate q2..q8 (MODEL.md 3.3): 0 hip, 1 knee_r,
/// 2 ankle_r, 3 knee_l, 4 ankle_l.
const PIVOT: [usize; NQ] = [0, 0, 0, 0, 1, 2, 0, 3, 4];

impl Multibody {
    pub fn new(p: &ModelParams) -> Self {
        Multibody {
            hat: p.hat,
            thigh: p.thigh,
            shank: p.shank,
            foot: p.foot,
            gravity: p.gravity,
            air_drag: p.air_drag,
            contact: p.contact,
        }
    }

    /// Total mass of the seven segments [kg].
    pub fn total_mass(&self) -> f64 {
        self.hat.mass + 2.0 * (self.thigh.mass + self.shank.mass + self.foot.mass)
    }

    fn leg<T: Real>(&self, hip: &PointKin<T>, trunk: (T, T, T), q: [T; 3], qd: [T; 3], qdd: [T; 3]) -> LegKin<T> {
        // absolute angles, rates and accelerations (MODEL.md 3.3), accumulated from
        // the trunk's down the leg (`from_fn` calls in index order)
        let (mut phi, mut om, mut al) = trunk;
        let frames: [Frame<T>; 3] = std::array::from_fn(|k| {
            phi += q[k];
            om += qd[k];
            al += qdd[k];
            Frame::new(phi, om, al)
        });
        let [th, sh, ft] = &frames;
        let knee = th.point(hip, [0.0, -self.thigh.length]);
        let ankle = sh.point(&knee, [0.0, -self.shank.length]);
        let com = [th.point(hip, self.thigh.com), sh.point(&knee, self.shank.com), ft.point(&ankle, self.foot.com)];
        let contact = [ft.point(&ankle, self.contact.heel), ft.point(&ankle, self.contact.ball)];
        LegKin { frames, knee, ankle, com, contact }
    }

    /// Contact force of P Eqs. 1, 4, 5 at a point with height y_c and velocity
    /// (ẋ_c, ẏ_c), using the shared law and the chain rule for derivatives.
    fn contact_force<T: Real>(&self, k: &PointKin<T>, heel: bool) -> ContactState<T> {
        let c = &self.contact;
        let eq = if heel { &c.rf } else { &c.ff };
        let (yc, vx, vy) = (k.p[1], k.v[0], k.v[1]);
        let (d, dd, d2) = law::deformation(yc.val(), c.y0);
        let d_dot = dd * vy.val();
        // P Eq. 1 is in mm and mm/s (MODEL.md 1, 6.4)
        let (delta, delta_dot) = (1000.0 * d, 1000.0 * d_dot);
        let (fy, f_delta, f_rate) = eq.force_partials(delta, delta_dot);
        // gradients of δ and δ̇ with respect to (y_c, ẏ_c)
        let vyv = vy.val();
        let g_delta = 1000.0 * dd;
        let g_rate = [1000.0 * d2 * vyv, 1000.0 * dd];
        let g_fy = [f_delta * g_delta + f_rate * g_rate[0], f_rate * g_rate[1]];
        // curvature [yy, yv, vv] (only for second-order types): with F_δδ = 2α2 + 6α3δ,
        // F_δδ̇ = β, F_δ̇δ̇ = 0, ∂²δ/∂y² = 1000 d″, ∂²δ̇/∂y² = 1000 d‴ ẏ, ∂²δ̇/∂y∂ẏ = 1000 d″
        let h_fy = if T::SECOND_ORDER {
            let s = (yc.val() * yc.val() + c.y0 * c.y0).sqrt();
            let d3 = -1.5 * c.y0 * c.y0 * yc.val() / (s * s * s * s * s);
            let f_dd = 2.0 * eq.alpha2 + 6.0 * eq.alpha3 * delta;
            let f_dr = eq.beta;
            [
                f_dd * g_delta * g_delta
                    + 2.0 * f_dr * g_delta * g_rate[0]
                    + f_delta * 1000.0 * d2
                    + f_rate * 1000.0 * d3 * vyv,
                f_dr * g_delta * g_rate[1] + f_rate * 1000.0 * d2,
                0.0,
            ]
        } else {
            [0.0; 3]
        };
        let fy = yc.lift2_c2(vy, fy, g_fy, h_fy);
        let (fx, fx_fy, fx_vx) = law::friction(fy.val(), vx.val(), c.friction, c.v0);
        // F_x = −ζ F_y g(ẋ), g = ẋ/√(ẋ² + v0²): curvature [F_yF_y, F_yẋ, ẋẋ] = [0, −ζ g′, −ζ F_y g″]
        let h_fx = if T::SECOND_ORDER {
            let (v, v0) = (vx.val(), c.v0);
            let s = (v * v + v0 * v0).sqrt();
            let g1 = v0 * v0 / (s * s * s);
            let g2 = -3.0 * v0 * v0 * v / (s * s * s * s * s);
            [0.0, -c.friction * g1, -c.friction * fy.val() * g2]
        } else {
            [0.0; 3]
        };
        let fx = fy.lift2_c2(vx, fx, [fx_fy, fx_vx], h_fx);
        ContactState { p: k.p, v: k.v, f: [fx, fy], d, d_dot }
    }

    /// Kinematics of both legs and the trunk frame.
    fn kinematics<T: Real>(&self, q: &[T; NQ], qd: &[T; NQ], qdd: &[T; NQ]) -> (PointKin<T>, Frame<T>, [LegKin<T>; 2]) {
        let trunk = Frame::new(q[2], qd[2], qdd[2]);
        (hip_of(q, qd, qdd), trunk, [self.leg_of(q, qd, qdd, 0), self.leg_of(q, qd, qdd, 1)])
    }

    /// Kinematics of leg s (0 right, 1 left): reads q0…q2, the leg's own coordinates
    /// and their rates and accelerations, not the other leg's.
    fn leg_of<T: Real>(&self, q: &[T; NQ], qd: &[T; NQ], qdd: &[T; NQ], s: usize) -> LegKin<T> {
        let o = 3 + 3 * s;
        self.leg(
            &hip_of(q, qd, qdd),
            (q[2], qd[2], qdd[2]),
            [q[o], q[o + 1], q[o + 2]],
            [qd[o], qd[o + 1], qd[o + 2]],
            [qdd[o], qdd[o + 1], qdd[o + 2]],
        )
    }

    /// Joint and segment end positions at q (MODEL.md 3.2-3.3, 4.3), for drawing.
    pub fn skeleton(&self, q: &[f64; NQ]) -> Skeleton {
        let zero = [0.0; NQ];
        let (hip, trunk, legs) = self.kinematics(q, &zero, &zero);
        let top = trunk.rot([0.0, self.hat.length]);
        let leg = |l: &LegKin<f64>| LegPoints {
            knee: l.knee.p,
            ankle: l.ankle.p,
            heel: l.contact[0].p,
            ball: l.contact[1].p,
        };
        Skeleton { hip: hip.p, shoulder: [hip.p[0] + top[0], hip.p[1] + top[1]], legs: [leg(&legs[0]), leg(&legs[1])] }
    }

    /// Contact states of heel_r, ball_r, heel_l, ball_l (MODEL.md 6.2) from q, q̇.
    pub fn contacts<T: Real>(&self, q: &[T; NQ], qd: &[T; NQ]) -> [ContactState<T>; NCONTACT] {
        let [[h0, b0], [h1, b1]] = [self.leg_contacts(q, qd, 0), self.leg_contacts(q, qd, 1)];
        [h0, b0, h1, b1]
    }

    /// Heel and ball contact states of leg s (0 right, 1 left) from q, q̇, reading
    /// only the trunk's and this leg's coordinates.
    pub fn leg_contacts<T: Real>(&self, q: &[T; NQ], qd: &[T; NQ], s: usize) -> [ContactState<T>; 2] {
        let l = self.leg_of(q, qd, &[T::cst(0.0); NQ], s);
        [self.contact_force(&l.contact[0], true), self.contact_force(&l.contact[1], false)]
    }

    /// Multibody residual without joint moments, r_EoM + Bτ (MODEL.md 4.4), and the
    /// contact states. With `Effects::ALL` this is M q̈ + C + G − J_cᵀF_c − J_Tᵀ F_drag.
    ///
    /// Composed of [`Self::leg_residual`] for each leg and [`Self::trunk_rows`], which
    /// the exact Hessian also calls apart, each leg in a second-order type over its own
    /// directions only ([`super::hessian`]).
    pub fn residual<T: Real>(
        &self,
        q: &[T; NQ],
        qd: &[T; NQ],
        qdd: &[T; NQ],
        fx: Effects,
    ) -> ([T; NQ], [ContactState<T>; NCONTACT]) {
        let legs = [self.leg_residual(q, qd, qdd, 0, fx), self.leg_residual(q, qd, qdd, 1, fx)];
        let trunk = self.trunk_rows(q, qd, qdd, [legs[0].load(), legs[1].load()], fx);
        let mut r = [T::cst(0.0); NQ];
        r[..3].copy_from_slice(&trunk);
        for (s, l) in legs.iter().enumerate() {
            r[3 + 3 * s..6 + 3 * s].copy_from_slice(&l.rows);
        }
        let [l0, l1] = legs;
        (r, [l0.contacts[0], l0.contacts[1], l1.contacts[0], l1.contacts[1]])
    }

    /// Leg `s`'s part of the residual (0 right, 1 left): its rows 3 + 3s … 5 + 3s (the
    /// moments about hip, knee and ankle, accumulated from the foot up), its load on
    /// the hip and its two contact states. It reads the trunk coordinates (q0…q2 and
    /// their rates) and the leg's own; the other leg's entries are not read.
    pub fn leg_residual<T: Real>(
        &self,
        q: &[T; NQ],
        qd: &[T; NQ],
        qdd: &[T; NQ],
        s: usize,
        fx: Effects,
    ) -> LegResidual<T> {
        let hip = hip_of(q, qd, qdd);
        let l = self.leg_of(q, qd, qdd, s);
        let g = if fx.gravity { self.gravity } else { 0.0 };
        let zero = T::cst(0.0);
        let contacts = if fx.contact {
            [self.contact_force(&l.contact[0], true), self.contact_force(&l.contact[1], false)]
        } else {
            [ContactState { p: [zero; 2], v: [zero; 2], f: [zero; 2], d: 0.0, d_dot: 0.0 }; 2]
        };
        let segs = [&self.thigh, &self.shank, &self.foot];
        let f_seg: [V2<T>; 3] = std::array::from_fn(|k| inertial(segs[k].mass, &l.com[k], g));
        let mut rows = [zero; 3];
        // foot: moment about the ankle
        let mut net = f_seg[2];
        let mut mom = cross(sub(l.com[2].p, l.ankle.p), f_seg[2]) + l.frames[2].alpha * self.foot.inertia;
        for c in &contacts {
            net = sub(net, c.f);
            mom -= cross(sub(c.p, l.ankle.p), c.f);
        }
        rows[2] = mom;
        // shank: moment about the knee
        mom += cross(sub(l.ankle.p, l.knee.p), net)
            + cross(sub(l.com[1].p, l.knee.p), f_seg[1])
            + l.frames[1].alpha * self.shank.inertia;
        net = [net[0] + f_seg[1][0], net[1] + f_seg[1][1]];
        rows[1] = mom;
        // thigh: moment about the hip
        mom += cross(sub(l.knee.p, hip.p), net)
            + cross(sub(l.com[0].p, hip.p), f_seg[0])
            + l.frames[0].alpha * self.thigh.inertia;
        net = [net[0] + f_seg[0][0], net[1] + f_seg[0][1]];
        rows[0] = mom;
        LegResidual { rows, force: net, contacts }
    }

    /// Rows 0–2 of the residual (the force balance and the moment about the hip of
    /// the whole body) from the legs' loads ([`LegResidual::load`], right then left)
    /// and the HAT with its air drag: [`trunk_sum`] of the loads and [`Self::hat_load`].
    pub fn trunk_rows<T: Real>(
        &self,
        q: &[T; NQ],
        qd: &[T; NQ],
        qdd: &[T; NQ],
        legs: [LegLoad<T>; 2],
        fx: Effects,
    ) -> [T; 3] {
        trunk_sum(&legs, &self.hat_load(q, qd, qdd, fx))
    }

    /// The HAT's part of the trunk rows (MODEL.md 4.4, 4.6): the inertial and gravity
    /// force of the HAT with the air drag at its CoM, that force's moment about the
    /// hip and its rotational inertia term. It reads the trunk's coordinates q0…q2,
    /// their rates and accelerations only (not the legs').
    pub fn hat_load<T: Real>(&self, q: &[T; NQ], qd: &[T; NQ], qdd: &[T; NQ], fx: Effects) -> HatLoad<T> {
        let hip = hip_of(q, qd, qdd);
        let trunk = Frame::new(q[2], qd[2], qdd[2]);
        let g = if fx.gravity { self.gravity } else { 0.0 };
        // HAT, with the air drag at its CoM (MODEL.md 4.6)
        let hat = trunk.point(&hip, self.hat.com);
        let mut f_hat = inertial(self.hat.mass, &hat, g);
        if fx.drag && self.air_drag != 0.0 {
            let v = hat.v;
            let speed2 = (v[0] * v[0] + v[1] * v[1]).val();
            let speed = speed2.sqrt();
            // |v| as a differentiable function of (vx, vy); zero slope at rest
            let (sx, sy) = if speed > 0.0 { (v[0].val() / speed, v[1].val() / speed) } else { (0.0, 0.0) };
            // curvature of |v|: (I − n nᵀ)/|v|
            let h = if speed > 0.0 {
                [(1.0 - sx * sx) / speed, -sx * sy / speed, (1.0 - sy * sy) / speed]
            } else {
                [0.0; 3]
            };
            let norm = v[0].lift2_c2(v[1], speed, [sx, sy], h);
            // F_drag = −c_d |v| v enters the residual as −F_drag
            f_hat = [f_hat[0] + norm * v[0] * self.air_drag, f_hat[1] + norm * v[1] * self.air_drag];
        }
        HatLoad { force: f_hat, moment: cross(sub(hat.p, hip.p), f_hat), spin: trunk.alpha * self.hat.inertia }
    }

    /// Positions of the seven CoMs (HAT, thigh_r, shank_r, foot_r, thigh_l, shank_l,
    /// foot_l) and the pivots (hip, knee_r, ankle_r, knee_l, ankle_l).
    fn com_and_pivots(&self, q: &[f64; NQ]) -> ([[f64; 2]; 7], [[f64; 2]; 5]) {
        let zero = [0.0; NQ];
        let (hip, trunk, legs) = self.kinematics(q, &zero, &zero);
        let hat = trunk.point(&hip, self.hat.com);
        let coms = [
            hat.p,
            legs[0].com[0].p,
            legs[0].com[1].p,
            legs[0].com[2].p,
            legs[1].com[0].p,
            legs[1].com[1].p,
            legs[1].com[2].p,
        ];
        let pivots = [hip.p, legs[0].knee.p, legs[0].ankle.p, legs[1].knee.p, legs[1].ankle.p];
        (coms, pivots)
    }

    fn bodies(&self) -> [&SegmentParams; 7] {
        [&self.hat, &self.thigh, &self.shank, &self.foot, &self.thigh, &self.shank, &self.foot]
    }

    /// Coordinates whose rotation moves body i (MODEL.md 3.3: φ_i = s_iᵀ q).
    fn rotates(i: usize, j: usize) -> bool {
        match j {
            2 => true,
            3..=5 => (1..=3).contains(&i) && j - 3 < i,
            6..=8 => (4..=6).contains(&i) && j - 6 < i - 3,
            _ => false,
        }
    }

    /// Mass matrix M(q) = Σ m_i J_iᵀJ_i + I_i s_i s_iᵀ (MODEL.md 4.4).
    pub fn mass_matrix(&self, q: &[f64; NQ]) -> [[f64; NQ]; NQ] {
        let (coms, pivots) = self.com_and_pivots(q);
        let mut m = [[0.0; NQ]; NQ];
        for (i, b) in self.bodies().iter().enumerate() {
            // columns of the CoM Jacobian: unit vectors for q0, q1, E (p − O_j) otherwise
            let mut jac = [[0.0; 2]; NQ];
            jac[0] = [1.0, 0.0];
            jac[1] = [0.0, 1.0];
            let mut sel = [0.0; NQ];
            for j in 2..NQ {
                if Self::rotates(i, j) {
                    let o = pivots[PIVOT[j]];
                    jac[j] = [-(coms[i][1] - o[1]), coms[i][0] - o[0]];
                    sel[j] = 1.0;
                }
            }
            for j in 0..NQ {
                for k in 0..NQ {
                    m[j][k] += b.mass * (jac[j][0] * jac[k][0] + jac[j][1] * jac[k][1]) + b.inertia * sel[j] * sel[k];
                }
            }
        }
        m
    }

    /// Whole-body centre of mass [m].
    pub fn com(&self, q: &[f64; NQ]) -> [f64; 2] {
        let (coms, _) = self.com_and_pivots(q);
        let mut c = [0.0; 2];
        for (i, b) in self.bodies().iter().enumerate() {
            c[0] += b.mass * coms[i][0];
            c[1] += b.mass * coms[i][1];
        }
        let m = self.total_mass();
        [c[0] / m, c[1] / m]
    }

    /// Kinetic plus potential energy ½ q̇ᵀM q̇ + Σ m_i g y_i [J].
    pub fn energy(&self, q: &[f64; NQ], qd: &[f64; NQ]) -> f64 {
        let m = self.mass_matrix(q);
        let mut ke = 0.0;
        for j in 0..NQ {
            for k in 0..NQ {
                ke += 0.5 * qd[j] * m[j][k] * qd[k];
            }
        }
        ke + self.total_mass() * self.gravity * self.com(q)[1]
    }
}
