//! Exact second derivatives of the model (src/model/hessian.rs) against central
//! finite differences of the exact Jacobians, at random states.

// State vectors are assembled index by index, mirroring MODEL.md 3.4.
#![allow(clippy::needless_range_loop)]

mod common;

use midsole::model::params::{X_ACT, X_LCE};
use midsole::model::{DynJacobian, ImplicitDynamics, Model, ModelDefaults, NQ, NU, NX, NZ, OutputHessian};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn model(material: &str) -> Model {
    Model::new(ModelDefaults::builtin().default_model(1.81, 62.0, midsole::contact::law::paper_tab2(material).unwrap()))
}

/// A random state: joint angles within the bounds of MODEL.md 8.6, the lowest
/// contact point between 1.5 cm below and 3 cm above the ground; z = (x, ẋ, u).
fn random_z(m: &Model, rng: &mut ChaCha8Rng) -> [f64; NZ] {
    let q = common::random_configuration(m, rng);
    let mut z = [0.0; NZ];
    z[..NQ].copy_from_slice(&q);
    for k in 0..NQ {
        z[NQ + k] = rng.random_range(-3.0..3.0);
    }
    z[NQ] = rng.random_range(-1.0..5.0);
    for k in 0..NU {
        z[X_LCE + k] = rng.random_range(0.5..1.5);
        z[X_ACT + k] = rng.random_range(0.0..1.0);
        z[2 * NX + k] = rng.random_range(0.0..1.0);
    }
    for k in 0..NX {
        z[NX + k] = match k {
            0..=8 => rng.random_range(-3.0..3.0),
            9..=17 => rng.random_range(-50.0..50.0),
            18..=33 => rng.random_range(-2.0..2.0),
            _ => rng.random_range(-10.0..10.0),
        };
    }
    z
}

/// μᵀ ∂f/∂z (the gradient of μᵀf) from the exact sparse Jacobian.
fn weighted_jacobian(m: &Model, z: &[f64; NZ], mu: &[f64]) -> [f64; NZ] {
    let p = m.pattern();
    let (mut vx, mut vxd, mut vu) = (vec![0.0; p.x.len()], vec![0.0; p.xdot.len()], vec![0.0; p.u.len()]);
    let mut f = [0.0; NX];
    m.eval(
        &z[..NX],
        &z[NX..2 * NX],
        &z[2 * NX..],
        &mut f,
        Some(DynJacobian { x: &mut vx, xdot: &mut vxd, u: &mut vu }),
    );
    let mut g = [0.0; NZ];
    for (off, pat, vals) in [(0, &p.x, &vx), (NX, &p.xdot, &vxd), (2 * NX, &p.u, &vu)] {
        for (&(r, c), &v) in pat.iter().zip(vals.iter()) {
            g[off + c] += mu[r] * v;
        }
    }
    g
}

/// Central difference with one Richardson step (O(h⁴)).
fn richardson<const K: usize>(f: impl Fn(f64) -> [f64; K], h: f64) -> [f64; K] {
    let (a1, b1, a2, b2) = (f(h), f(-h), f(0.5 * h), f(-0.5 * h));
    std::array::from_fn(|r| {
        let d1 = (a1[r] - b1[r]) / (2.0 * h);
        let d2 = (a2[r] - b2[r]) / h;
        (4.0 * d2 - d1) / 3.0
    })
}

/// Dense symmetric matrix from a lower-triangle pattern.
fn dense(n: usize, pat: &[(usize, usize)], vals: &[f64]) -> Vec<f64> {
    let mut h = vec![0.0; n * n];
    for (&(r, c), &v) in pat.iter().zip(vals) {
        h[r * n + c] = v;
        h[c * n + r] = v;
    }
    h
}

/// Compare an analytic Hessian with finite differences. Floor per row as in the
/// Jacobian tests: 1e-5 of the row's largest entry, at least `abs_floor`.
/// Returns (max relative error above the floor, checked entries, max |FD| outside
/// the pattern relative to the floor, max error below the floor relative to the floor).
fn compare(n: usize, h: &[f64], fd: &[f64], in_pat: &[bool], abs_floor: f64, what: &str) -> (f64, usize, f64, f64) {
    let (mut worst, mut checked, mut outside, mut below) = (0.0f64, 0usize, 0.0f64, 0.0f64);
    for r in 0..n {
        let big = (0..n).map(|c| h[r * n + c].abs().max(fd[r * n + c].abs())).fold(0.0, f64::max);
        let floor = (1e-5 * big).max(abs_floor);
        for c in 0..n {
            let (a, b) = (h[r * n + c], fd[r * n + c]);
            let err = (a - b).abs() / b.abs().max(floor);
            if b.abs() >= floor {
                worst = worst.max(err);
                checked += 1;
            }
            if std::env::var("HESS_DEBUG").is_ok() && err > 1e-6 {
                eprintln!("{what} ({r}, {c}): analytic {a:e}, finite difference {b:e}, floor {floor:e}, err {err:.2e}");
            }
            assert!(
                err < 1e-5 || b.abs() < floor,
                "{what} ({r}, {c}): analytic {a:e}, finite difference {b:e}, floor {floor:e}"
            );
            below = below.max((a - b).abs() / floor);
            if !in_pat[r * n + c] {
                outside = outside.max(b.abs() / floor);
                assert!(b.abs() < 1e-6 * floor.max(1.0), "{what} ({r}, {c}) outside the pattern: {b:e}");
            }
        }
    }
    (worst, checked, outside, below)
}

#[test]
fn residual_hessian_matches_finite_differences() {
    for material in ["soft", "control"] {
        let m = model(material);
        let pat = m.hessian_pattern().expect("model has a Hessian");
        let n = NZ;
        let mut in_pat = vec![false; n * n];
        for &(r, c) in &pat.z {
            in_pat[r * n + c] = true;
            in_pat[c * n + r] = true;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(if material == "soft" { 7 } else { 8 });
        let mut vals = vec![0.0; pat.z.len()];
        let (mut worst, mut checked, mut outside, mut below) = (0.0f64, 0usize, 0.0f64, 0.0f64);
        for _ in 0..100 {
            let z = random_z(&m, &mut rng);
            let mu: Vec<f64> = (0..NX).map(|_| rng.random_range(-1.0..1.0)).collect();
            m.residual_hessian(&z[..NX], &z[NX..2 * NX], &z[2 * NX..], &mu, &mut vals);
            let h = dense(n, &pat.z, &vals);
            let mut fd = vec![0.0; n * n];
            for c in 0..n {
                let col = richardson(
                    |s| {
                        let mut z2 = z;
                        z2[c] += s;
                        weighted_jacobian(&m, &z2, &mu)
                    },
                    1e-5,
                );
                for r in 0..n {
                    fd[r * n + c] = col[r];
                }
            }
            let (w, k, o, b) = compare(n, &h, &fd, &in_pat, 1e-4, "residual Hessian");
            worst = worst.max(w);
            checked += k;
            outside = outside.max(o);
            below = below.max(b);
        }
        eprintln!(
            "{material}: residual Hessian ({} non-zeros): {checked} entries above the floor, max relative error {worst:.3e}, max |FD| outside the pattern {outside:.1e} of the floor, max error below the floor {below:.1e} of the floor",
            pat.z.len()
        );
    }
}

#[test]
fn output_hessian_matches_finite_differences() {
    let m = model("soft");
    let pat = m.hessian_pattern().unwrap();
    let n = NX;
    let mut in_pat = vec![false; n * n];
    for &(r, c) in &pat.y {
        in_pat[r * n + c] = true;
        in_pat[c * n + r] = true;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let mut vals = vec![0.0; pat.y.len()];
    let (mut worst, mut checked, mut below) = (0.0f64, 0usize, 0.0f64);
    for _ in 0..100 {
        let z = random_z(&m, &mut rng);
        let x = &z[..NX];
        let nu: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        m.output_hessian(x, &nu, &mut vals);
        let h = dense(n, &pat.y, &vals);
        let mut fd = vec![0.0; n * n];
        for c in 0..n {
            let col: [f64; NX] = richardson(
                |s| {
                    let mut x2 = [0.0; NX];
                    x2.copy_from_slice(x);
                    x2[c] += s;
                    let (mut y, mut dy) = ([0.0; 4], [0.0; 4 * NX]);
                    m.outputs_at(&x2, &mut y, Some(&mut dy));
                    std::array::from_fn(|k| (0..4).map(|r| nu[r] * dy[r * NX + k]).sum())
                },
                1e-5,
            );
            for r in 0..n {
                fd[r * n + c] = col[r];
            }
        }
        // floor 3e-3 BW per unit² (about 2 N), as in the output Jacobian test
        let (w, k, _, b) = compare(n, &h, &fd, &in_pat, 3e-3, "output Hessian");
        worst = worst.max(w);
        checked += k;
        below = below.max(b);
    }
    eprintln!(
        "output Hessian ({} non-zeros): {checked} entries above the floor, max relative error {worst:.3e}, max error below the floor {below:.1e} of the floor",
        pat.y.len()
    );
}

#[test]
fn hessian_is_linear_in_the_multipliers() {
    let m = model("soft");
    let pat = m.hessian_pattern().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let z = random_z(&m, &mut rng);
    let (x, xd, u) = (&z[..NX], &z[NX..2 * NX], &z[2 * NX..]);
    let mut sum = vec![0.0; pat.z.len()];
    let mut one = vec![0.0; pat.z.len()];
    let mut mu = vec![0.0; NX];
    for r in 0..NX {
        mu.fill(0.0);
        mu[r] = 1.0 + r as f64;
        m.residual_hessian(x, xd, u, &mu, &mut one);
        for (s, o) in sum.iter_mut().zip(&one) {
            *s += o;
        }
    }
    let all: Vec<f64> = (0..NX).map(|r| 1.0 + r as f64).collect();
    m.residual_hessian(x, xd, u, &all, &mut one);
    for (a, b) in sum.iter().zip(&one) {
        assert!((a - b).abs() <= 1e-10 * (1.0 + b.abs()), "{a} vs {b}");
    }
    m.residual_hessian(x, xd, u, &[0.0; NX], &mut one);
    assert!(one.iter().all(|&v| v == 0.0));
}

/// The residual and output Hessians from one shared multibody pass are, bit for bit,
/// those of the two separate calls (the NLP's Hessian relies on it to stay the same
/// solve for solve), also when the EoM multipliers vanish and the pass is skipped.
#[test]
fn shared_pass_gives_the_separate_hessians_bit_for_bit() {
    let m = model("control");
    let pat = m.hessian_pattern().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..40 {
        let z = random_z(&m, &mut rng);
        let (x, xd, u) = (&z[..NX], &z[NX..2 * NX], &z[2 * NX..]);
        let mut mu: Vec<f64> = (0..NX).map(|_| rng.random_range(-1.0..1.0)).collect();
        if case % 10 == 9 {
            mu[NQ..2 * NQ].fill(0.0);
        }
        let nu: Vec<f64> = (0..m.n_outputs()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (mut hz, mut hy) = (vec![0.0; pat.z.len()], vec![0.0; pat.y.len()]);
        m.residual_hessian(x, xd, u, &mu, &mut hz);
        m.output_hessian(x, &nu, &mut hy);
        let (mut sz, mut sy) = (vec![f64::NAN; pat.z.len()], vec![f64::NAN; pat.y.len()]);
        m.residual_and_output_hessian(x, xd, u, &mu, &mut sz, OutputHessian { nu: &nu, vals: &mut sy });
        let bits = |v: &[f64]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&hz), bits(&sz), "residual Hessian, case {case}");
        assert_eq!(bits(&hy), bits(&sy), "output Hessian, case {case}");
        assert!(hy.iter().any(|&v| v != 0.0), "case {case}: the output Hessian should not vanish");
    }
}
