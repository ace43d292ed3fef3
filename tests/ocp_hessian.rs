//! Exact Hessian of the Lagrangian of the collocation NLP (src/ocp/hessian.rs) on
//! the real gait model: against finite differences of σ∇J + Σλ∇g, and the solver
//! comparison L-BFGS vs exact Hessian (slow, `#[ignore]`d; run with
//! `cargo test --release --test ocp_hessian -- --ignored --nocapture`; set
//! `HESS_IPOPT_LOG=<dir>` for IPOPT logs with timing statistics, `SKIP_EXACT_COLD=1`
//! to skip the exact-Hessian solve from the standing guess).
//!
//! Measured (N = 100, RBDS001 SOFT, tol 5e-4, netlib BLAS, shared 2-core machine):
//! W = 100 warm from W = 10: L-BFGS 232 it / 21.0 s, exact 73 it / 13.5 s wall (9.4 s CPU);
//! W = 100 cold from W = 1: L-BFGS 327 it / 33.1 s, exact 124 it / 28.7 s wall (18.7 s CPU);
//! exact polish (monotone μ, 1e-9 pushes, tol 1e-10) of the L-BFGS solution: 8 it / 1.5 s.
//! All J = 7.0039. The exact Hessian from the standing guess does not get going
//! (δ_w ≈ 1e9–1e10 for many iterations).

mod common;
use common::{model_of, small_running_problem, subsample, tracking100};

use midsole::model::{Model, NU, NX};
use midsole::ocp::collocation::{Collocation, ProblemSpec, Symmetry, gait_bounds};
use midsole::ocp::guess::{RunningGuessOptions, StandingHooks, StandingOptions, running_guess, solve_standing};
use midsole::ocp::solver::{HessianMode, Nlp, OptionValue, SolverOptions};
use midsole::ocp::{InitialGuess, RunningSolution, check_solution, solve_running, warm_start_options};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn model() -> Model {
    model_of("soft")
}

/// ∇L = σ∇J + (∂g/∂z)ᵀλ.
fn lagrangian_gradient<P: Nlp>(nlp: &mut P, z: &[f64], sigma: f64, lambda: &[f64]) -> Vec<f64> {
    let n = nlp.num_variables();
    let mut g = vec![0.0; n];
    nlp.gradient(z, &mut g);
    for v in g.iter_mut() {
        *v *= sigma;
    }
    let s = nlp.jacobian_structure().to_vec();
    let mut jv = vec![0.0; s.len()];
    nlp.jacobian_values(z, &mut jv);
    for (&(r, c), &v) in s.iter().zip(&jv) {
        g[c] += lambda[r] * v;
    }
    g
}

#[test]
fn nlp_hessian_matches_finite_differences() {
    let m = model();
    let n = 10;
    let (trk, spec, _, guess) = small_running_problem(&m, n);
    let mut nlp = Collocation::new(&m, &trk, spec, gait_bounds(), Symmetry::gait()).unwrap();
    let l = nlp.layout();
    let mut z = guess.pack(&l);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // perturb the guess so that velocities, L̃̇, excitations are generic
    for i in 0..=n {
        for k in 0..NX {
            z[l.x(i) + k] += 0.01 * rng.random_range(-1.0..1.0);
        }
        for k in 0..NU {
            z[l.u(i) + k] = rng.random_range(0.02..0.5);
        }
    }
    let nv = nlp.num_variables();
    let lambda: Vec<f64> = (0..nlp.num_constraints()).map(|_| rng.random_range(-1.0..1.0)).collect();
    let sigma = 0.7;
    let st = nlp.hessian_structure().expect("exact Hessian").to_vec();
    {
        let mut seen = st.clone();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), st.len(), "structure has no duplicates");
        assert!(st.iter().all(|&(r, c)| r >= c && r < nv));
    }
    let mut hv = vec![0.0; st.len()];
    assert!(nlp.hessian_values(&z, sigma, &lambda, &mut hv));
    let mut dense = vec![0.0; nv * nv];
    let mut in_pat = vec![false; nv * nv];
    for (&(r, c), &v) in st.iter().zip(&hv) {
        dense[r * nv + c] = v;
        dense[c * nv + r] = v;
        in_pat[r * nv + c] = true;
        in_pat[c * nv + r] = true;
    }
    let (mut worst, mut checked, mut outside, mut worst_at) = (0.0f64, 0usize, 0.0f64, (0, 0));
    let step = 1e-5;
    let mut zp = z.clone();
    for c in 0..nv {
        let mut col = |s: f64| {
            zp[c] = z[c] + s;
            let g = lagrangian_gradient(&mut nlp, &zp, sigma, &lambda);
            zp[c] = z[c];
            g
        };
        let (a1, b1, a2, b2) = (col(step), col(-step), col(0.5 * step), col(-0.5 * step));
        for r in 0..nv {
            let fd = (4.0 * (a2[r] - b2[r]) / step - (a1[r] - b1[r]) / (2.0 * step)) / 3.0;
            let a = dense[r * nv + c];
            // floor: 1e-5 of the largest entry of the row (round-off of the differences)
            let big = (0..nv).map(|k| dense[r * nv + k].abs()).fold(0.0, f64::max);
            let floor = (1e-5 * big).max(1e-6);
            let err = (a - fd).abs() / fd.abs().max(floor);
            if fd.abs() >= floor {
                checked += 1;
                if err > worst {
                    worst = err;
                    worst_at = (r, c);
                }
            }
            if !in_pat[r * nv + c] {
                outside = outside.max(fd.abs() / floor);
            }
            assert!(err < 1e-5 || fd.abs() < floor, "H[{r}][{c}] = {a:e}, finite difference {fd:e} (floor {floor:e})");
        }
    }
    eprintln!(
        "NLP Hessian (N = {n}, {} non-zeros): {checked} entries above the floor, max relative error {worst:.3e} at {worst_at:?}, max |FD| outside the structure {outside:.1e} of the floor",
        st.len()
    );
    assert!(outside < 1e-3, "non-zeros outside the structure");
}

/// One row of the solver comparison.
fn row(label: &str, s: &RunningSolution) {
    let c = check_solution(s, &gait_bounds());
    eprintln!(
        "| {label} | {} | {} | {:.2} | {:.5} | {:.4} | {} |",
        s.report.status_str(),
        s.report.iterations,
        s.report.wall_time,
        s.terms.total(),
        s.trajectory.duration,
        if c.passed() { "ok".to_string() } else { format!("{:?}", c.issues) }
    );
}

/// L-BFGS vs exact Hessian along the chain standing → W = 1 → 10 → 100 (MODEL.md 8.9–8.11).
fn compare_hessians(n: usize) {
    let m = model();
    let full = tracking100();
    let trk = if n == 100 { full } else { subsample(&full, 100 / n) };
    let low = |x: &[f64]| m.lowest_contact_height(x);
    let flat = |x: &[f64], u: &[f64]| {
        let o = m.outputs(x, &[0.0; NX], u);
        let max = o.grf_points.iter().map(|f| f[1]).fold(0.0, f64::max);
        o.grf_points.iter().all(|f| f[1] >= 0.05 * max)
    };
    let hooks = StandingHooks { lowest_contact: Some(&low), accept: Some(&flat) };
    let st = solve_standing(&m, &StandingOptions::default(), &hooks).expect("standing");
    let spec1 = ProblemSpec { n_intervals: n, effort_weight: 1.0, ..ProblemSpec::default() };
    let guess = running_guess(&m, &st.x, &st.u, &trk, &spec1, &RunningGuessOptions::default());
    let lbfgs = SolverOptions { tol: 5e-4, max_iter: 5000, ..SolverOptions::default() };
    // IPOPT log of the exact-Hessian solves (iteration lines and timing statistics)
    let log = |name: &str| -> Vec<(String, OptionValue)> {
        match std::env::var("HESS_IPOPT_LOG") {
            Ok(dir) => vec![
                ("output_file".into(), OptionValue::Str(format!("{dir}/ipopt_n{n}_{name}.log"))),
                ("file_print_level".into(), OptionValue::Int(5)),
                ("print_timing_statistics".into(), OptionValue::Str("yes".into())),
            ],
            Err(_) => Vec::new(),
        }
    };
    let exact = SolverOptions { hessian: HessianMode::Exact, max_iter: 2000, ..lbfgs.clone() };
    let with_log = |o: &SolverOptions, name: &str| SolverOptions { extra: log(name), ..o.clone() };
    let spec10 = ProblemSpec { effort_weight: 10.0, ..spec1.clone() };
    let spec100 = ProblemSpec { effort_weight: 100.0, ..spec1.clone() };
    eprintln!("| N = {n} | status | iterations | wall [s] | J | T [s] | check |");
    eprintln!("|---|---|---|---|---|---|---|");
    // (iii) W = 1 from the standing-based guess
    let w1 = solve_running(&m, &trk, &spec1, &lbfgs, &InitialGuess::cold(guess.clone())).unwrap();
    row("W=1 from standing, L-BFGS", &w1);
    let w10 = solve_running(&m, &trk, &spec10, &warm_start_options(&lbfgs), &w1.as_guess()).unwrap();
    row("W=10 warm from W=1, L-BFGS", &w10);
    // (i) W = 100 warm-started from W = 10
    let a = solve_running(&m, &trk, &spec100, &warm_start_options(&lbfgs), &w10.as_guess()).unwrap();
    row("W=100 warm from W=10, L-BFGS", &a);
    let b = solve_running(&m, &trk, &spec100, &with_log(&warm_start_options(&exact), "w100_warm"), &w10.as_guess())
        .unwrap();
    row("W=100 warm from W=10, exact", &b);
    // (ii) W = 100 cold (no multipliers, default options) from the W = 1 solution
    let cold = InitialGuess::cold(w1.trajectory.clone());
    let c = solve_running(&m, &trk, &spec100, &lbfgs, &cold).unwrap();
    row("W=100 cold from W=1, L-BFGS", &c);
    let d = solve_running(&m, &trk, &spec100, &with_log(&exact, "w100_cold"), &cold).unwrap();
    row("W=100 cold from W=1, exact", &d);
    // polish of the L-BFGS W = 100 solution (MODEL.md 8.10)
    let polish = midsole::ocp::polish_options(&SolverOptions::default());
    let p = solve_running(&m, &trk, &spec100, &with_log(&polish, "polish"), &a.as_guess()).unwrap();
    row("polish of L-BFGS W=100 (exact, tol 1e-10)", &p);
    let p2 = solve_running(&m, &trk, &spec100, &warm_start_options(&exact), &a.as_guess()).unwrap();
    row("re-solve of L-BFGS W=100 (exact, warm, tol 5e-4)", &p2);
    if std::env::var("SKIP_EXACT_COLD").is_err() {
        let w1e = solve_running(&m, &trk, &spec1, &with_log(&exact, "w1_cold"), &InitialGuess::cold(guess)).unwrap();
        row("W=1 from standing, exact", &w1e);
    }
}

#[test]
#[ignore = "slow: L-BFGS vs exact Hessian, N = 50"]
fn hessian_comparison_n50() {
    compare_hessians(50);
}

#[test]
#[ignore = "slow: L-BFGS vs exact Hessian, N = 100"]
fn hessian_comparison_n100() {
    compare_hessians(100);
}
