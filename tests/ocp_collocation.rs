//! Collocation NLP (MODEL.md 8.2–8.7) on a toy implicit dynamics: derivative
//! checks against finite differences and a full solve.

use midsole::model::{DynJacobian, DynPattern, ImplicitDynamics};
use midsole::ocp::collocation::{Bounds, Collocation, ProblemSpec, Symmetry};
use midsole::ocp::layout::Trajectory;
use midsole::ocp::solver::{Nlp, SolverOptions, Status, check_derivatives, solve};
use midsole::ocp::tracking::{SignalKind, TrackedSignal, TrackingData};

/// A symmetric two-"leg" toy with the structure of the gait model: a translated
/// coordinate p driven forward by two first-order "activations", two oscillators
/// q1, q2 pushed apart by their difference, and outputs that depend on the state.
///
/// x = [p, q1, q2, ṗ, q̇1, q̇2, a0, a1], u = [u0, u1]; mirror swaps 1↔2, 4↔5, 6↔7, u0↔u1.
struct Toy {
    pattern: DynPattern,
}

const OMEGA2: f64 = 30.0;
const DRAG: f64 = 0.5;
const B: f64 = 4.0;
const C1: f64 = 20.0;
const C2: f64 = 5.0;

impl Toy {
    fn new() -> Self {
        let mut p = DynPattern::default();
        for k in 0..3 {
            p.x.push((k, 3 + k)); // velocity-state minus derivative
            p.xdot.push((k, k));
            p.xdot.push((3 + k, 3 + k));
        }
        p.x.extend([(3, 3), (3, 6), (3, 7), (4, 1), (4, 6), (4, 7), (5, 2), (5, 6), (5, 7), (6, 6), (7, 7)]);
        p.x.extend([(4, 4), (5, 5)]);
        p.xdot.extend([(6, 6), (7, 7)]);
        p.u.extend([(6, 0), (7, 1)]);
        Self { pattern: p }
    }
}

impl ImplicitDynamics for Toy {
    fn nx(&self) -> usize {
        8
    }
    fn nu(&self) -> usize {
        2
    }
    fn pattern(&self) -> &DynPattern {
        &self.pattern
    }
    fn eval(&self, x: &[f64], xd: &[f64], u: &[f64], f: &mut [f64], jac: Option<DynJacobian<'_>>) {
        for k in 0..3 {
            f[k] = x[3 + k] - xd[k];
        }
        f[3] = xd[3] - (x[6] + x[7]) + DRAG * x[3] * x[3];
        f[4] = xd[4] + OMEGA2 * x[1] - B * (x[6] - x[7]) + 0.3 * x[4];
        f[5] = xd[5] + OMEGA2 * x[2] - B * (x[7] - x[6]) + 0.3 * x[5];
        for m in 0..2 {
            f[6 + m] = xd[6 + m] - (u[m] - x[6 + m]) * (C1 * u[m] + C2);
        }
        if let Some(j) = jac {
            // x entries in pattern order.
            let mut v = vec![1.0, 1.0, 1.0];
            v.extend([2.0 * DRAG * x[3], -1.0, -1.0, OMEGA2, -B, B, OMEGA2, B, -B]);
            v.extend([C1 * u[0] + C2, C1 * u[1] + C2, 0.3, 0.3]);
            j.x.copy_from_slice(&v);
            for k in 0..3 {
                j.xdot[2 * k] = -1.0;
                j.xdot[2 * k + 1] = 1.0;
            }
            j.xdot[6] = 1.0;
            j.xdot[7] = 1.0;
            for m in 0..2 {
                j.u[m] = -((C1 * u[m] + C2) + (u[m] - x[6 + m]) * C1);
            }
        }
    }
    fn n_outputs(&self) -> usize {
        2
    }
    fn outputs_at(&self, x: &[f64], y: &mut [f64], dydx: Option<&mut [f64]>) {
        // "Vertical force" of each leg: large when its oscillator is low.
        y[0] = (-(x[1] + 0.2) * 5.0).exp() * (1.0 + 0.1 * x[3]);
        y[1] = (-(x[2] + 0.2) * 5.0).exp() * (1.0 + 0.1 * x[3]);
        if let Some(d) = dydx {
            d.fill(0.0);
            d[1] = -5.0 * y[0];
            d[3] = (-(x[1] + 0.2) * 5.0).exp() * 0.1;
            d[8 + 2] = -5.0 * y[1];
            d[8 + 3] = (-(x[2] + 0.2) * 5.0).exp() * 0.1;
        }
    }
}

fn tracking(n: usize) -> TrackingData {
    let ph = |i: usize| std::f64::consts::PI * i as f64 / n as f64;
    let sig = |name: &str, kind, f: &dyn Fn(usize) -> f64, var: f64| TrackedSignal {
        name: name.into(),
        kind,
        mean: (0..n).map(f).collect(),
        var: vec![var; n],
    };
    TrackingData {
        signals: vec![
            sig("q1", SignalKind::State(1), &|i| 0.3 * ph(i).cos(), 0.01),
            sig("q2", SignalKind::State(2), &|i| -0.3 * ph(i).cos(), 0.01),
            sig("y0", SignalKind::Output(0), &|i| 1.0 + ph(i).sin(), 0.04),
        ],
    }
}

fn bounds() -> Bounds {
    Bounds {
        x_lower: vec![-5.0, -2.0, -2.0, -10.0, -20.0, -20.0, 0.0, 0.0],
        x_upper: vec![10.0, 2.0, 2.0, 10.0, 20.0, 20.0, 5.0, 5.0],
        u_lower: vec![0.0; 2],
        u_upper: vec![5.0; 2],
        t_lower: 0.2,
        t_upper: 2.0,
        node0_fixed: vec![(0, 0.0)],
    }
}

fn symmetry() -> Symmetry {
    Symmetry { state_perm: vec![0, 2, 1, 3, 5, 4, 7, 6], control_perm: vec![1, 0], translated: Some(0) }
}

fn guess(n: usize, speed: f64, t: f64) -> Trajectory {
    let h = t / n as f64;
    let x = (0..=n)
        .map(|i| {
            let c = 0.3 * (std::f64::consts::PI * i as f64 / n as f64).cos();
            vec![speed * h * i as f64, c, -c, speed, 0.0, 0.0, 0.5, 0.5]
        })
        .collect();
    Trajectory { x, u: vec![vec![0.5, 0.5]; n + 1], duration: t }
}

fn pseudo_random(k: usize) -> f64 {
    // Deterministic values in [-1, 1) so the check does not sit on a special point.
    let v = (k as u64 + 1).wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((v >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

#[test]
fn toy_derivatives_match_finite_differences() {
    let n = 6;
    let toy = Toy::new();
    let trk = tracking(n);
    let spec = ProblemSpec { n_intervals: n, speed: 1.2, effort_weight: 3.0, w_reg: 0.1 };
    let mut nlp = Collocation::new(&toy, &trk, spec, bounds(), symmetry()).unwrap();
    let mut z = guess(n, 1.2, 0.7).pack(&nlp.layout());
    for (k, v) in z.iter_mut().enumerate() {
        *v += 0.2 * pseudo_random(k);
    }
    let t = nlp.layout().t();
    z[t] = 0.7;
    let chk = check_derivatives(&mut nlp, &z, 1e-6);
    eprintln!("toy derivative check: {chk:?}");
    assert!(chk.gradient_error < 1e-6, "{chk:?}");
    assert!(chk.jacobian_error < 1e-6, "{chk:?}");
    assert!(chk.missing_structure < 1e-6, "{chk:?}");
    // Structure: no duplicates.
    let mut s = nlp.jacobian_structure().to_vec();
    let len = s.len();
    s.sort();
    s.dedup();
    assert_eq!(s.len(), len);
}

#[test]
fn toy_problem_solves_and_is_periodic() {
    let n = 40;
    let toy = Toy::new();
    let trk = tracking(n);
    let spec = ProblemSpec { n_intervals: n, speed: 1.2, effort_weight: 1.0, w_reg: 1e-4 };
    let mut nlp = Collocation::new(&toy, &trk, spec, bounds(), symmetry()).unwrap();
    let z0 = guess(n, 1.2, 0.7).pack(&nlp.layout());
    let opts = SolverOptions { tol: 1e-8, constr_viol_tol: 1e-9, ..SolverOptions::default() };
    let r = solve(&mut nlp, &z0, None, &opts).unwrap();
    eprintln!(
        "toy N={n}: {} {} iters, J {:.6}, viol {:.2e}, T {:.4}, {:.3}s",
        r.status_str(),
        r.iterations,
        r.objective,
        r.constraint_violation,
        r.x[nlp.layout().t()],
        r.wall_time
    );
    assert_eq!(r.status, Status::SolveSucceeded);
    // IPOPT checks the scaled violation against constr_viol_tol; ours is unscaled.
    assert!(r.constraint_violation < 1e-6, "viol {}", r.constraint_violation);
    assert!(nlp.periodicity_residual(&r.x) < 1e-6);
    let terms = nlp.objective_terms(&r.x);
    assert!((terms.total() - r.objective).abs() < 1e-12);
    let tr = Trajectory::unpack(&nlp.layout(), &r.x);
    // Mean forward speed is exactly v (pelvis_tx fixed at node 0, translated by vT).
    assert!((tr.x[n][0] - 1.2 * tr.duration).abs() < 1e-6);
    // Warm start from the solution converges immediately.
    let opts_w = SolverOptions { warm_start: true, mu_init: Some(1e-8), bound_push: 1e-8, bound_frac: 1e-8, ..opts };
    let w = solve(&mut nlp, &r.x, Some(&r.multipliers), &opts_w).unwrap();
    eprintln!("toy warm: {} {} iters, J {:.6}", w.status_str(), w.iterations, w.objective);
    assert_eq!(w.status, Status::SolveSucceeded);
    assert!((w.objective - r.objective).abs() < 1e-6 * r.objective.abs().max(1.0));
    assert!(w.iterations < r.iterations);
}
