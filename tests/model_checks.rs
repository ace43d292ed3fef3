//! Checks of the musculoskeletal model against MODEL.md check values (4.5, 4.7,
//! 5.4, 5.7, 6.9), mechanical invariants, finite differences of the Jacobians,
//! energy conservation, standing equilibrium and left/right symmetry.

// State vectors are assembled index by index, mirroring MODEL.md 3.4.
#![allow(clippy::needless_range_loop)]

mod common;

use midsole::contact::Eq1Params;
use midsole::model::params::{X_ACT, X_LCE};
use midsole::model::symmetry::{mirror_controls, mirror_state};
use midsole::model::{DynJacobian, Effects, ImplicitDynamics, Model, ModelDefaults, NQ, NU, NX};
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn model(material: &str) -> Model {
    Model::new(ModelDefaults::builtin().default_model(1.80, 75.0, midsole::contact::law::paper_tab2(material).unwrap()))
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tol {tol})");
}

const Q_STAR: [f64; NQ] = [0.0, 1.0, 0.1, 0.5, -0.8, 0.2, -0.3, -0.4, -0.1];
const QD_STAR: [f64; NQ] = [3.5, -0.2, 0.5, 2.0, -3.0, 1.0, -1.0, 2.0, 0.5];

/// MODEL.md 4.7: M(0) and M(q*) to the printed 4 decimals.
#[test]
fn mass_matrix_check_values() {
    let m = model("soft");
    let m0 = [
        [75.0, 0.0, -6.7672, 4.6381, 1.1884, 0.0382, 4.6381, 1.1884, 0.0382],
        [0.0, 75.0, 0.167, 0.0835, 0.0835, 0.0835, 0.0835, 0.0835, 0.0835],
        [-6.7672, 0.167, 13.894, 2.8273, 0.9878, 0.0599, 2.8273, 0.9878, 0.0599],
        [4.6381, 0.0835, 2.8273, 2.8273, 0.9878, 0.0599, 0.0, 0.0, 0.0],
        [1.1884, 0.0835, 0.9878, 0.9878, 0.4637, 0.043, 0.0, 0.0, 0.0],
        [0.0382, 0.0835, 0.0599, 0.0599, 0.043, 0.0261, 0.0, 0.0, 0.0],
        [4.6381, 0.0835, 2.8273, 0.0, 0.0, 0.0, 2.8273, 0.9878, 0.0599],
        [1.1884, 0.0835, 0.9878, 0.0, 0.0, 0.0, 0.9878, 0.4637, 0.043],
        [0.0382, 0.0835, 0.0599, 0.0, 0.0, 0.0, 0.0599, 0.043, 0.0261],
    ];
    let ms = [
        [75.0, 0.0, -7.5373, 4.0126, 1.1655, 0.0382, 4.4133, 1.0323, 0.083],
        [0.0, 75.0, -1.0943, 1.8029, -0.145, 0.0835, -1.2955, -0.6102, 0.0393],
        [-7.5373, -1.0943, 13.565, 2.5399, 0.8364, 0.07, 2.7856, 0.9706, 0.0791],
        [4.0126, 1.8029, 2.5399, 2.5399, 0.8364, 0.07, 0.0, 0.0, 0.0],
        [1.1655, -0.145, 0.8364, 0.8364, 0.4484, 0.0353, 0.0, 0.0, 0.0],
        [0.0382, 0.0835, 0.07, 0.07, 0.0353, 0.0261, 0.0, 0.0, 0.0],
        [4.4133, -1.2955, 2.7856, 0.0, 0.0, 0.0, 2.7856, 0.9706, 0.0791],
        [1.0323, -0.6102, 0.9706, 0.0, 0.0, 0.0, 0.9706, 0.4709, 0.0466],
        [0.083, 0.0393, 0.0791, 0.0, 0.0, 0.0, 0.0791, 0.0466, 0.0261],
    ];
    for (q, want) in [([0.0; NQ], m0), (Q_STAR, ms)] {
        let got = m.mass_matrix(&q);
        for j in 0..NQ {
            for k in 0..NQ {
                close(got[j][k], want[j][k], 5.01e-5 * want[j][k].abs().max(1.0), &format!("M[{j}][{k}] at {q:?}"));
            }
        }
    }
}

/// MODEL.md 4.7: −G(q*), C(q*, q̇*) and the contact points at (q*, q̇*).
#[test]
fn gravity_velocity_and_contact_check_values() {
    let m = model("soft");
    let g_neg = [0.0, -735.75, 10.73529, -17.68614, 1.42237, -0.81933, 12.70908, 5.98576, -0.38543];
    let c = [-10.26200, 17.40861, -1.81521, -2.05788, -2.14363, 0.14049, 0.24267, -0.10476, 0.08506];
    let g = m.gravity_forces(&Q_STAR);
    let cv = m.velocity_forces(&Q_STAR, &QD_STAR);
    for k in 0..NQ {
        close(-g[k], g_neg[k], 6e-6, &format!("-G[{k}]"));
        close(cv[k], c[k], 6e-6, &format!("C[{k}]"));
    }
    let pts = [
        ([0.10632, 0.13205], [4.22795, 0.43914]),
        ([0.32520, 0.13205], [4.22795, 0.54858]),
        ([-0.42458, 0.18404], [3.86866, -0.70512]),
        ([-0.25718, 0.04304], [4.15067, -0.37031]),
    ];
    let cs = m.contacts(&Q_STAR, &QD_STAR);
    for (k, (p, v)) in pts.iter().enumerate() {
        for a in 0..2 {
            close(cs[k].p[a], p[a], 6e-6, &format!("contact {k} position"));
            close(cs[k].v[a], v[a], 6e-6, &format!("contact {k} velocity"));
        }
    }
}

/// MODEL.md 4.7 neutral pose: contact points on the ground at q1 = 0.9538 m, CoM.
#[test]
fn neutral_pose_check_values() {
    let m = model("soft");
    let mut q = [0.0; NQ];
    q[1] = 0.9538;
    let cs = m.contacts(&q, &[0.0; NQ]);
    let xs = [-0.05472, 0.16416, -0.05472, 0.16416];
    for k in 0..4 {
        close(cs[k].p[1], 0.0, 1e-12, "contact height");
        close(cs[k].p[0], xs[k], 1e-12, "contact x");
    }
    let c = m.com(&q);
    close(c[0], 0.0022272, 6e-8, "CoM x");
    close(c[1], 1.0440289, 6e-8, "CoM y");
}

/// MODEL.md 4.7 invariants at random configurations.
#[test]
fn multibody_invariants() {
    let m = model("control");
    let mass = 75.0;
    let g = 9.81;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..50 {
        let q: [f64; NQ] =
            std::array::from_fn(|k| if k < 2 { rng.random_range(-2.0..2.0) } else { rng.random_range(-3.0..3.0) });
        let qd: [f64; NQ] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        let mm = m.mass_matrix(&q);
        let mat = DMatrix::from_fn(NQ, NQ, |j, k| mm[j][k]);
        assert!((&mat - mat.transpose()).amax() < 1e-12, "M symmetric");
        assert!(mat.clone().cholesky().is_some(), "M positive definite");
        close(mm[0][0], mass, 1e-12, "M00");
        close(mm[1][1], mass, 1e-12, "M11");
        let gq = m.gravity_forces(&q);
        close(gq[0], 0.0, 1e-12, "G0");
        close(gq[1], mass * g, 1e-10, "G1");
        // M and G do not depend on q0, q1
        let mut q2 = q;
        q2[0] += 1.3;
        q2[1] -= 0.7;
        let (mm2, g2) = (m.mass_matrix(&q2), m.gravity_forces(&q2));
        for j in 0..NQ {
            close(g2[j], gq[j], 1e-10, "G(q0, q1)");
            for k in 0..NQ {
                close(mm2[j][k], mm[j][k], 1e-12, "M(q0, q1)");
            }
        }
        // with no muscle, contact or drag forces, the CoM accelerates at (0, -g):
        // solve M q̈ = −C − G, then differentiate the CoM twice along q(t) = q + q̇t + q̈t²/2
        let bias = m.inverse_dynamics(&q, &qd, &[0.0; NQ], Effects { gravity: true, contact: false, drag: false });
        let qdd = mat.clone().lu().solve(&DVector::from_fn(NQ, |k, _| -bias[k])).unwrap();
        let at = |t: f64| {
            let qt: [f64; NQ] = std::array::from_fn(|k| q[k] + qd[k] * t + 0.5 * qdd[k] * t * t);
            m.com(&qt)
        };
        let h = 1e-4;
        let (cp, c0, cm) = (at(h), at(0.0), at(-h));
        let acc = [(cp[0] - 2.0 * c0[0] + cm[0]) / (h * h), (cp[1] - 2.0 * c0[1] + cm[1]) / (h * h)];
        close(acc[0], 0.0, 1e-4, "CoM acceleration x");
        close(acc[1], -g, 1e-4, "CoM acceleration y");
    }
}

/// A state vector from parts.
fn state(q: &[f64; NQ], qd: &[f64; NQ], l: &[f64; NU], a: &[f64; NU]) -> [f64; NX] {
    let mut x = [0.0; NX];
    x[..NQ].copy_from_slice(q);
    x[NQ..2 * NQ].copy_from_slice(qd);
    x[X_LCE..X_ACT].copy_from_slice(l);
    x[X_ACT..].copy_from_slice(a);
    x
}

/// MODEL.md 4.5 through the model path: passive moments at the check angles.
#[test]
fn passive_moments_through_model() {
    let m = model("soft");
    // (joint index 0..6, angle [deg], rate [rad/s], moment [N m])
    let cases = [
        (0, 0.0, 0.0, 0.4241),
        (3, -90.0, 0.0, 86.917),
        (0, 165.0, 0.0, -452.796),
        (1, 0.0, 0.0, -86.721),
        (4, -30.0, 0.0, -2.2344),
        (1, 5.0, 0.0, -452.609),
        (4, 5.0, 1.0, -452.619),
        (2, 0.0, 0.0, 0.0),
        (5, -30.0, 0.0, 1.9361),
        (2, 60.0, 0.0, -86.539),
        (5, 65.0, 0.0, -452.440),
    ];
    for (j, deg, rate, want) in cases {
        let mut q = [0.0; NQ];
        let mut qd = [0.0; NQ];
        q[1] = 1.2;
        q[3 + j] = f64::to_radians(deg);
        qd[3 + j] = rate;
        let x = state(&q, &qd, &[1.0; NU], &[0.0; NU]);
        let o = m.outputs(&x, &[0.0; NX], &[0.0; NU]);
        close(o.joint_moments_passive[j], want, 6e-4, &format!("joint {j} at {deg} deg"));
    }
}

/// MODEL.md 5.7 (both tables) and 5.4 through the model path.
#[test]
fn muscle_and_activation_check_values_through_model() {
    let m = model("soft");
    let fsee1 = [1498.83, 1741.71, 2198.01, 1147.89, 3112.15, 2906.40, 3200.46, 1293.57];
    let slow = [495.27, 818.70, 842.80, 409.76, 2185.22, 1014.24, 1306.81, 396.06];
    let p_slow = [50.587, 164.334, 87.888, 33.216, 203.583, 55.811, 71.926, 32.576];
    for mm in 0..NU {
        let k = mm % 8;
        let side = mm / 8;
        // neutral pose, a = 1, L̃̇ = 0
        let l = m.muscle_equilibrium(mm, &[0.0; 3], 1.0, 0.0).unwrap();
        let mut ls = [1.0; NU];
        ls[mm] = l;
        let mut a = [0.0; NU];
        a[mm] = 1.0;
        let mut q = [0.0; NQ];
        q[1] = 1.2;
        let x = state(&q, &[0.0; NQ], &ls, &a);
        let o = m.outputs(&x, &[0.0; NX], &[0.0; NU]);
        close(o.residuals[X_LCE + mm], 0.0, 1e-10, "contraction residual");
        close(o.f_see[mm], fsee1[k], 6e-3, &m.muscles()[mm].name);
        // hip 0.5, knee -0.8, ankle 0.2, a = 0.5, L̃̇ = -1
        let th = [0.5, -0.8, 0.2];
        let l = m.muscle_equilibrium(mm, &th, 0.5, -1.0).unwrap();
        ls[mm] = l;
        a[mm] = 0.5;
        q[3 + 3 * side..6 + 3 * side].copy_from_slice(&th);
        let x = state(&q, &[0.0; NQ], &ls, &a);
        let mut xdot = [0.0; NX];
        xdot[X_LCE + mm] = -1.0;
        let o = m.outputs(&x, &xdot, &[0.0; NU]);
        close(o.residuals[X_LCE + mm], 0.0, 1e-10, "contraction residual");
        close(o.f_see[mm], slow[k], 6e-3, &m.muscles()[mm].name);
        close(o.p_ce[mm], p_slow[k], 6e-4, &m.muscles()[mm].name);
        close(o.v_ce[mm], -m.muscles()[mm].l_opt, 1e-15, "v_ce");
    }
    // activation dynamics: (u, a, ȧ) with ȧ from MODEL.md 5.4
    for (u, a, adot) in [(0.5, 0.2, 20.0), (0.0, 0.5, -16.667), (1.0, 0.0, 100.0)] {
        let x = state(&Q_STAR, &[0.0; NQ], &[1.0; NU], &[a; NU]);
        let mut xdot = [0.0; NX];
        for k in 34..NX {
            xdot[k] = adot;
        }
        let o = m.outputs(&x, &xdot, &[u; NU]);
        for k in 34..NX {
            close(o.residuals[k], 0.0, 4e-4, "activation residual");
        }
    }
}

/// Isometric muscle at L̃ = 1, a = 1, v = 0 gives F_CE = F_max.
#[test]
fn isometric_optimal_length_gives_fmax() {
    let m = model("soft");
    let x = state(&Q_STAR, &[0.0; NQ], &[1.0; NU], &[1.0; NU]);
    let o = m.outputs(&x, &[0.0; NX], &[0.0; NU]);
    for k in 0..NU {
        close(o.f_ce[k], m.muscles()[k].f_max, 1e-9, &m.muscles()[k].name);
    }
}

/// MODEL.md 6.9 through the model path: all four points at height y_c (neutral pose,
/// shifted), moving with (ẋ_c, ẏ_c) (pure translation of the body).
#[test]
fn contact_check_values_through_model() {
    let cases = [
        (0.0, 0.0, 0.0),
        (-0.005, 0.0, 0.0),
        (-0.010, 0.0, 0.0),
        (-0.010, -0.3, 0.05),
        (-0.010, 0.3, -0.2),
        (0.05, 0.0, 0.0),
    ];
    // (F_y, F_x) per case for RF and FF of each material
    let soft_rf =
        [(30.420, 0.0), (237.789, 0.0), (707.294, 0.0), (797.302, -356.564), (617.285, 552.117), (0.551, 0.0)];
    let soft_ff =
        [(106.540, 0.0), (634.021, 0.0), (2169.947, 0.0), (2619.991, -1171.695), (1719.904, 1538.329), (2.226, 0.0)];
    let ctrl_rf =
        [(46.530, 0.0), (361.265, 0.0), (1083.167, 0.0), (1293.188, -578.331), (873.147, 780.967), (0.847, 0.0)];
    let ctrl_ff =
        [(110.080, 0.0), (773.389, 0.0), (2874.175, 0.0), (3744.258, -1674.483), (2004.091, 1792.513), (2.224, 0.0)];
    for (material, rf, ff) in [("soft", soft_rf, soft_ff), ("control", ctrl_rf, ctrl_ff)] {
        let m = model(material);
        for (i, &(yc, ydot, xdot_c)) in cases.iter().enumerate() {
            let mut q = [0.0; NQ];
            q[1] = 0.9538 + yc;
            let mut qd = [0.0; NQ];
            qd[0] = xdot_c;
            qd[1] = ydot;
            let x = state(&q, &qd, &[1.0; NU], &[0.0; NU]);
            let o = m.outputs(&x, &[0.0; NX], &[0.0; NU]);
            for (k, want) in [(0, rf[i]), (1, ff[i]), (2, rf[i]), (3, ff[i])] {
                let what = format!("{material} case {i} point {k}");
                close(o.grf_points[k][1], want.0, 1.5e-3, &what);
                close(o.grf_points[k][0], want.1, 1.5e-3, &what);
                close(o.y_c[k], yc, 1e-12, &what);
            }
        }
    }
}

/// Eq. 1 by hand with SOFT-RF at a given penetration and rate, compared with the
/// right heel force of the model.
#[test]
fn contact_force_equals_eq1_by_hand() {
    let m = model("soft");
    let (yc, ydot, xdot_c) = (-0.0123, -0.41, 0.07);
    let mut q = [0.0; NQ];
    q[1] = 0.9538 + yc;
    let mut qd = [0.0; NQ];
    qd[0] = xdot_c;
    qd[1] = ydot;
    let x = state(&q, &qd, &[1.0; NU], &[0.0; NU]);
    let o = m.outputs(&x, &[0.0; NX], &[0.0; NU]);
    let y0: f64 = 0.002;
    let s = (yc * yc + y0 * y0).sqrt();
    let d = 0.5 * (s - yc);
    let d_dot = 0.5 * (yc / s - 1.0) * ydot;
    let (dl, dr) = (1000.0 * d, 1000.0 * d_dot);
    let p = Eq1Params::PAPER_SOFT_RF;
    let fy = 27.48 * dl + 2.80 * dl * dl + 0.14 * dl * dl * dl + 0.03 * dl * dr;
    assert_eq!(p.alpha1, 27.48);
    let fx = -fy * xdot_c / (xdot_c * xdot_c + 0.01).sqrt();
    close(o.d[0], d, 1e-15, "d");
    close(o.d_dot[0], d_dot, 1e-15, "d_dot");
    close(o.grf_points[0][1], fy, 1e-9 * fy, "F_y");
    close(o.grf_points[0][0], fx, 1e-9 * fy, "F_x");
}

/// A random feasible state: joint angles within the bounds of MODEL.md 8.6, the
/// lowest contact point between 1.5 cm below and 3 cm above the ground.
fn random_point(m: &Model, rng: &mut ChaCha8Rng) -> ([f64; NX], [f64; NX], [f64; NU]) {
    let q = common::random_configuration(m, rng);
    let mut qd: [f64; NQ] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
    qd[0] = rng.random_range(-1.0..5.0);
    let l: [f64; NU] = std::array::from_fn(|_| rng.random_range(0.5..1.5));
    let a: [f64; NU] = std::array::from_fn(|_| rng.random_range(0.0..1.0));
    let x = state(&q, &qd, &l, &a);
    let mut xdot = [0.0; NX];
    for k in 0..NX {
        xdot[k] = match k {
            0..=8 => rng.random_range(-3.0..3.0),
            9..=17 => rng.random_range(-50.0..50.0),
            18..=33 => rng.random_range(-2.0..2.0),
            _ => rng.random_range(-10.0..10.0),
        };
    }
    let u: [f64; NU] = std::array::from_fn(|_| rng.random_range(0.0..1.0));
    (x, xdot, u)
}

/// Dense Jacobian blocks from the model's sparse values.
fn dense_jacobian(m: &Model, x: &[f64], xdot: &[f64], u: &[f64]) -> [DMatrix<f64>; 3] {
    let p = m.pattern();
    let (mut vx, mut vxd, mut vu) = (vec![0.0; p.x.len()], vec![0.0; p.xdot.len()], vec![0.0; p.u.len()]);
    let mut f = [0.0; NX];
    m.eval(x, xdot, u, &mut f, Some(DynJacobian { x: &mut vx, xdot: &mut vxd, u: &mut vu }));
    let mut f0 = [0.0; NX];
    m.eval(x, xdot, u, &mut f0, None);
    assert_eq!(f, f0, "residuals with and without Jacobian");
    let mut out = [DMatrix::zeros(NX, NX), DMatrix::zeros(NX, NX), DMatrix::zeros(NX, NU)];
    for (b, (pat, vals)) in [(&p.x, &vx), (&p.xdot, &vxd), (&p.u, &vu)].into_iter().enumerate() {
        for (&(r, c), &v) in pat.iter().zip(vals.iter()) {
            out[b][(r, c)] = v;
        }
    }
    out
}

/// Central difference with one Richardson step (O(h⁴)).
fn richardson(f: impl Fn(f64) -> [f64; NX], h: f64) -> [f64; NX] {
    let (a1, b1, a2, b2) = (f(h), f(-h), f(0.5 * h), f(-0.5 * h));
    std::array::from_fn(|r| {
        let d1 = (a1[r] - b1[r]) / (2.0 * h);
        let d2 = (a2[r] - b2[r]) / h;
        (4.0 * d2 - d1) / 3.0
    })
}

#[test]
fn jacobian_matches_finite_differences() {
    let m = model("soft");
    let p = m.pattern();
    // sizes documented in docs/model.md
    assert_eq!((p.x.len(), p.xdot.len(), p.u.len()), (270, 102, 16));
    for pat in [&p.x, &p.xdot, &p.u] {
        let mut s = pat.clone();
        s.dedup();
        assert_eq!(s.len(), pat.len(), "pattern has no duplicates");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(2019);
    let (mut worst, mut worst_abs, mut n_checked) = (0.0f64, 0.0f64, 0usize);
    let eval = |x: &[f64], xd: &[f64], u: &[f64]| {
        let mut f = [0.0; NX];
        m.eval(x, xd, u, &mut f, None);
        f
    };
    for _ in 0..100 {
        let (x, xdot, u) = random_point(&m, &mut rng);
        let jac = dense_jacobian(&m, &x, &xdot, &u);
        let f0 = eval(&x, &xdot, &u);
        // Floor per row: the difference quotient of row r carries a round-off error of
        // about ε·(size of the cancelling terms)/h, and the terms scale with the row's
        // largest partial derivative. Entries above the floor must agree to 1e-6
        // relative; entries below it to 1e-6 of the floor.
        let row_floor: [f64; NX] = std::array::from_fn(|r| {
            let big = (0..3)
                .map(|b| (0..jac[b].ncols()).map(|c| jac[b][(r, c)].abs()).fold(0.0, f64::max))
                .fold(0.0, f64::max);
            (1e-5 * big).max(1e-2)
        });
        for b in 0..3 {
            let ncol = if b == 2 { NU } else { NX };
            for c in 0..ncol {
                let perturbed = |h: f64| {
                    let (mut x2, mut xd2, mut u2) = (x, xdot, u);
                    match b {
                        0 => x2[c] += h,
                        1 => xd2[c] += h,
                        _ => u2[c] += h,
                    }
                    eval(&x2, &xd2, &u2)
                };
                let fd = richardson(perturbed, 1e-5);
                // structural zeros: a large change of an input outside a row's pattern
                // must leave that row unchanged up to round-off
                let big_step = perturbed(0.3);
                let pat = [&p.x, &p.xdot, &p.u][b];
                for r in 0..NX {
                    let v = jac[b][(r, c)];
                    let err = (v - fd[r]).abs();
                    let scale = fd[r].abs().max(row_floor[r]);
                    if fd[r].abs() >= row_floor[r] {
                        worst = worst.max(err / scale);
                        n_checked += 1;
                    } else {
                        worst_abs = worst_abs.max(err / row_floor[r]);
                    }
                    assert!(err <= 1e-6 * scale, "block {b} ({r}, {c}): analytic {v:e}, finite difference {:e}", fd[r]);
                    if !pat.contains(&(r, c)) {
                        assert_eq!(v, 0.0);
                        let change = (big_step[r] - f0[r]).abs();
                        assert!(
                            change <= 1e-12 * (1.0 + f0[r].abs()),
                            "row {r} depends on block {b} column {c} outside the pattern ({change:e})"
                        );
                    }
                }
            }
        }
    }
    eprintln!("Jacobian: {n_checked} entries above the floor, max relative error {worst:.3e}");
    eprintln!("Jacobian: max error below the floor, relative to the floor {worst_abs:.3e}");
}

#[test]
fn outputs_jacobian_matches_finite_differences() {
    let m = model("control");
    assert_eq!(m.n_outputs(), 4);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst = 0.0f64;
    for _ in 0..100 {
        let (x, xdot, u) = random_point(&m, &mut rng);
        let (mut y, mut y0) = ([0.0; 4], [0.0; 4]);
        let mut dy = [0.0; 4 * NX];
        m.outputs_at(&x, &mut y, Some(&mut dy));
        m.outputs_at(&x, &mut y0, None);
        assert_eq!(y, y0);
        let o = m.outputs(&x, &xdot, &u);
        let bw = 75.0 * 9.81;
        for s in 0..2 {
            close(y[2 * s], o.grf_feet[s][0] / bw, 1e-14 * y[2 * s].abs().max(1.0), "GRF x");
            close(y[2 * s + 1], o.grf_feet[s][1] / bw, 1e-14 * y[2 * s + 1].abs().max(1.0), "GRF y");
        }
        for c in 0..NX {
            let fd = richardson(
                |h| {
                    let mut x2 = x;
                    x2[c] += h;
                    let mut yy = [0.0; 4];
                    m.outputs_at(&x2, &mut yy, None);
                    std::array::from_fn(|k| if k < 4 { yy[k] } else { 0.0 })
                },
                1e-5,
            );
            for r in 0..4 {
                // floor as in the residual Jacobian test: 1e-5 of the row's largest entry, at least 3e-3 BW (2 N) per unit
                let big = (0..NX).map(|k| dy[r * NX + k].abs()).fold(0.0, f64::max);
                let err = (dy[r * NX + c] - fd[r]).abs() / fd[r].abs().max((1e-5 * big).max(3e-3));
                worst = worst.max(err);
                assert!(err < 1e-6, "dy[{r}][{c}] = {} vs {}", dy[r * NX + c], fd[r]);
            }
        }
    }
    eprintln!("outputs Jacobian: max relative error {worst:.3e}");
}

/// Mirroring x, ẋ and u left/right mirrors the residuals exactly (MODEL.md 3.7, 4.7).
#[test]
fn mirrored_inputs_give_mirrored_residuals() {
    let m = model("soft");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let (x, xdot, u) = random_point(&m, &mut rng);
        let (mut f, mut fm) = ([0.0; NX], [0.0; NX]);
        m.eval(&x, &xdot, &u, &mut f, None);
        m.eval(&mirror_state(&x), &mirror_state(&xdot), &mirror_controls(&u), &mut fm, None);
        assert_eq!(mirror_state(&f), fm);
    }
}

/// Free fall and free swinging: no muscles, contact, drag or passive moments
/// (B = K2 = 0); implicit midpoint steps solved by Newton. Energy must be conserved.
#[test]
fn energy_is_conserved_without_dissipation() {
    let m = model("soft");
    let effects = Effects { gravity: true, contact: false, drag: false };
    let h = 1e-3;
    let mut q = Q_STAR;
    let mut qd = QD_STAR;
    let e0 = m.mechanical_energy(&q, &qd);
    let mut worst = 0.0f64;
    let mut energy_scale = e0.abs();
    for _ in 0..1000 {
        let step = |z: &DVector<f64>| -> DVector<f64> {
            let mut r = DVector::zeros(2 * NQ);
            let qm: [f64; NQ] = std::array::from_fn(|k| 0.5 * (q[k] + z[k]));
            let vm: [f64; NQ] = std::array::from_fn(|k| 0.5 * (qd[k] + z[NQ + k]));
            let acc: [f64; NQ] = std::array::from_fn(|k| (z[NQ + k] - qd[k]) / h);
            let e = m.inverse_dynamics(&qm, &vm, &acc, effects);
            for k in 0..NQ {
                r[k] = z[k] - q[k] - h * vm[k];
                r[NQ + k] = e[k];
            }
            r
        };
        let mut z = DVector::from_fn(2 * NQ, |k, _| if k < NQ { q[k] + h * qd[k] } else { qd[k - NQ] });
        for _ in 0..20 {
            let r = step(&z);
            if r.amax() < 1e-11 {
                break;
            }
            let mut jac = DMatrix::zeros(2 * NQ, 2 * NQ);
            for c in 0..2 * NQ {
                let mut z2 = z.clone();
                z2[c] += 1e-7;
                jac.set_column(c, &((step(&z2) - &r) / 1e-7));
            }
            z -= jac.lu().solve(&r).unwrap();
        }
        assert!(step(&z).amax() < 1e-9, "Newton did not converge");
        q = std::array::from_fn(|k| z[k]);
        qd = std::array::from_fn(|k| z[NQ + k]);
        let e = m.mechanical_energy(&q, &qd);
        let ke = e - 75.0 * 9.81 * m.com(&q)[1];
        energy_scale = energy_scale.max(ke.abs());
        worst = worst.max((e - e0).abs());
    }
    let rel = worst / energy_scale;
    eprintln!("energy drift over 1 s: {worst:.3e} J, relative {rel:.3e}");
    assert!(rel < 1e-3, "energy not conserved: {rel}");
    // the body really fell and moved
    assert!(q[1] < Q_STAR[1] - 4.0);
}

/// Standing: solve f = 0 with q̇ = 0, ẋ = 0 and u = a for the height and trunk tilt
/// (q1, q2), one net activation per joint (agonist b + s, antagonist b − s with a
/// baseline co-contraction b: hip Iliopsoas/Glutei, knee Vasti, ankle
/// TibialisAnt/Soleus) and the 16 CE lengths, at a fixed slightly flexed posture.
/// The vertical GRF must then equal body weight.
#[test]
fn standing_equilibrium_carries_body_weight() {
    let m = model("soft");
    let base = 0.1;
    let mut q = [0.0; NQ];
    q[1] = 0.9538 - 0.008;
    for s in 0..2 {
        // hip slightly flexed, knee flexed, ankle dorsiflexed: foot flat with the ankle
        // about 4 cm behind the CoM, so the plantarflexors carry the body
        q[3 + 3 * s] = 0.05;
        q[4 + 3 * s] = -0.2;
        q[5 + 3 * s] = 0.15;
    }
    // (agonist, antagonist) muscle of each joint's net activation; None: baseline only
    let pairs: [(usize, Option<usize>); 3] = [(0, Some(1)), (4, None), (7, Some(6))];
    let activations = |sv: &[f64; 6]| {
        let mut a = [base; NU];
        for side in 0..2 {
            for (j, &(ag, an)) in pairs.iter().enumerate() {
                a[8 * side + ag] = base + sv[3 * side + j];
                if let Some(an) = an {
                    a[8 * side + an] = base - sv[3 * side + j];
                }
            }
        }
        a
    };
    let mut sv = [0.0; 6];
    let mut l = [1.0; NU];
    for mm in 0..NU {
        let o = 3 + 3 * (mm / 8);
        l[mm] = m.muscle_equilibrium(mm, &[q[o], q[o + 1], q[o + 2]], base, 0.0).unwrap();
    }
    let xdot = [0.0; NX];
    let build = |q: &[f64; NQ], l: &[f64; NU], sv: &[f64; 6]| state(q, &[0.0; NQ], l, &activations(sv));
    // equations: EoM rows 1..9 and the contraction rows; unknowns q1, q2, s (6), L̃ (16)
    let rows: Vec<usize> = (10..18).chain(X_LCE..X_ACT).collect();
    let n = rows.len();
    let residual = |x: &[f64; NX]| {
        let mut f = [0.0; NX];
        let u: [f64; NU] = std::array::from_fn(|k| x[X_ACT + k]);
        m.eval(x, &xdot, &u, &mut f, None);
        DVector::from_fn(n, |i, _| f[rows[i]])
    };
    let mut converged = false;
    for _ in 0..50 {
        let x = build(&q, &l, &sv);
        let r = residual(&x);
        if r.amax() < 1e-10 {
            converged = true;
            break;
        }
        let u: [f64; NU] = std::array::from_fn(|k| x[X_ACT + k]);
        let jac = dense_jacobian(&m, &x, &xdot, &u);
        let jm = DMatrix::from_fn(n, n, |i, k| {
            let row = rows[i];
            match k {
                0 => jac[0][(row, 1)],
                1 => jac[0][(row, 2)],
                2..=7 => {
                    // ∂/∂s = ∂/∂a_agonist − ∂/∂a_antagonist
                    let (side, j) = ((k - 2) / 3, (k - 2) % 3);
                    let (ag, an) = pairs[j];
                    let mut v = jac[0][(row, 34 + 8 * side + ag)];
                    if let Some(an) = an {
                        v -= jac[0][(row, 34 + 8 * side + an)];
                    }
                    v
                }
                _ => jac[0][(row, X_LCE + k - 8)],
            }
        });
        let dz = jm.lu().solve(&r).expect("regular Jacobian");
        // backtracking line search on the residual norm
        let mut step = 1.0;
        loop {
            let (mut q2, mut l2, mut s2) = (q, l, sv);
            q2[1] -= step * dz[0];
            q2[2] -= step * dz[1];
            for k in 0..6 {
                s2[k] -= step * dz[2 + k];
            }
            for k in 0..NU {
                l2[k] -= step * dz[8 + k];
            }
            if residual(&build(&q2, &l2, &s2)).norm() < (1.0 - 1e-4 * step) * r.norm() || step < 1e-6 {
                (q, l, sv) = (q2, l2, s2);
                break;
            }
            step *= 0.5;
        }
    }
    assert!(converged, "standing equilibrium not found");
    let x = build(&q, &l, &sv);
    let u: [f64; NU] = std::array::from_fn(|k| x[X_ACT + k]);
    let o = m.outputs(&x, &xdot, &u);
    let fy: f64 = o.grf_feet.iter().map(|g| g[1]).sum();
    let bw = 75.0 * 9.81;
    eprintln!(
        "standing: q1 = {:.5} m, q2 = {:.5} rad, net activations {sv:.4?}, F_y = {fy:.6} N (BW {bw} N)",
        q[1], q[2]
    );
    assert!((fy - bw).abs() < 1e-3 * bw, "vertical GRF {fy} vs body weight {bw}");
    assert!(o.grf_feet.iter().all(|g| g[0].abs() < 1e-9), "no friction at rest");
    // a plausible solution: activations stay in 0..1, trunk nearly upright
    assert!(activations(&sv).iter().all(|&a| (0.0..=1.0).contains(&a)), "activations {sv:?}");
    assert!(q[2].abs() < 0.5);
}
