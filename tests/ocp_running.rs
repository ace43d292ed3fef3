//! The running problem on the real gait model (MODEL.md 8): derivative checks,
//! standing, and the W = 1 (cold) → W = 100 (warm) chain with timings.
//! Slow solves are `#[ignore]`d; run them with `cargo test --release --test ocp_running -- --ignored --nocapture`.

mod common;
use common::{model_of, small_running_problem, subsample, tracking100};

use midsole::model::{Model, NU};
use midsole::ocp::collocation::{Collocation, ProblemSpec, Symmetry, gait_bounds};
use midsole::ocp::guess::{
    RunningGuessOptions, StandingHooks, StandingOptions, StandingProblem, running_guess, solve_standing, vertical_grf,
};
use midsole::ocp::layout::Trajectory;
use midsole::ocp::solver::{SolverOptions, Status, check_derivatives};
use midsole::ocp::{InitialGuess, RunningSolution, check_solution, solve_running, warm_start_options};

fn model() -> Model {
    model_of("soft")
}

fn standing(m: &Model) -> midsole::ocp::guess::StandingSolution {
    let low = |x: &[f64]| m.lowest_contact_height(x);
    let flat = |x: &[f64], u: &[f64]| m.is_flat_footed(x, u);
    let hooks = StandingHooks { lowest_contact: Some(&low), accept: Some(&flat) };
    solve_standing(m, &StandingOptions::default(), &hooks).expect("standing solve")
}

#[test]
fn real_model_derivatives_match_finite_differences() {
    let m = model();
    let n = 10;
    let (trk, spec, z0, guess) = small_running_problem(&m, n);
    let mut nlp = Collocation::new(&m, &trk, spec, gait_bounds(), Symmetry::gait()).unwrap();
    let mut z = guess.pack(&nlp.layout());
    // Excitations away from 0 so the cubic effort has a gradient everywhere.
    for i in 0..=n {
        for k in 0..NU {
            z[nlp.layout().u(i) + k] = 0.05 + 0.01 * ((i * NU + k) % 7) as f64;
        }
    }
    let terms = nlp.objective_terms(&z);
    eprintln!("objective terms at the test point: {terms:?}");
    let chk = check_derivatives(&mut nlp, &z, 1e-6);
    eprintln!("real model collocation derivative check (N = {n}, step 1e-6): {chk:?}");
    let chk7 = check_derivatives(&mut nlp, &z, 1e-7);
    eprintln!("real model collocation derivative check (N = {n}, step 1e-7): {chk7:?}");
    assert!(chk.gradient_error < 1e-5, "{chk:?}");
    // The worst entries are ∂/∂L̃ through 1/h (large); a truncation error shrinks with the step.
    assert!(chk.jacobian_error.min(chk7.jacobian_error) < 1e-5, "{chk:?}");
    assert!(chk.missing_structure < 1e-5, "{chk:?}");

    let mut sp = StandingProblem::new(&m);
    let chk = check_derivatives(&mut sp, &z0, 1e-6);
    eprintln!("standing derivative check: {chk:?}");
    assert!(chk.jacobian_error < 1e-5 && chk.gradient_error < 1e-8, "{chk:?}");
}

#[test]
fn standing_converges_with_body_weight() {
    let m = model();
    let s = standing(&m);
    eprintln!(
        "standing: {} after {} solves (seed {}), {} iters, {:.3}s, mean u² {:.3e}, flat {}, GRF_y {:.6} BW, ty {:.4}, ankles {:.3}/{:.3}",
        s.report.status_str(),
        s.attempts,
        s.seed,
        s.report.iterations,
        s.report.wall_time,
        s.report.objective,
        s.accepted,
        vertical_grf(&m, &s.x),
        s.x[1],
        s.x[5],
        s.x[8]
    );
    assert_eq!(s.report.status, Status::SolveSucceeded);
    // Rows 10 (vertical force balance) holds, so the feet carry exactly the body weight.
    assert!((vertical_grf(&m, &s.x) - 1.0).abs() < 1e-3, "GRF_y = {}", vertical_grf(&m, &s.x));
    assert!(s.report.constraint_violation < 1e-6);
    // a = u in static equilibrium (activation rows with ȧ = 0).
    for k in 0..NU {
        assert!((s.x[34 + k] - s.u[k]).abs() < 1e-5);
    }
}

fn report(label: &str, s: &RunningSolution) {
    let c = check_solution(s, &gait_bounds());
    let t = &s.terms;
    eprintln!(
        "{label}: {} {} iters, wall {:.1}s cpu {:.1}s, J {:.5} (W·E_eff {:.4}, E_eff {:.5}, E_trk {:.4}, w_reg·E_reg {:.4}), \
         T {:.4}s, peak GRF_y {:.3} BW, DF {:.3}, flight nodes {}, periodicity {:.1e}, viol {:.1e}, issues {:?} {:?}",
        s.report.status_str(),
        s.report.iterations,
        s.report.wall_time,
        s.report.cpu_time,
        t.total(),
        t.weighted_effort(),
        t.effort,
        t.tracking,
        t.weighted_reg(),
        s.trajectory.duration,
        c.peak_grf_y,
        c.duty_factor,
        c.flight_nodes,
        s.periodicity_residual,
        s.report.constraint_violation,
        c.issues,
        c.flags
    );
}

fn chain(n: usize) -> (RunningSolution, RunningSolution) {
    chain_of(n, "soft")
}

fn chain_of(n: usize, material: &str) -> (RunningSolution, RunningSolution) {
    let m = model_of(material);
    let full = tracking100();
    let trk = if n == 100 { full } else { subsample(&full, 100 / n) };
    let s = standing(&m);
    let spec = ProblemSpec { n_intervals: n, effort_weight: 1.0, ..ProblemSpec::default() };
    let guess: Trajectory = running_guess(&m, &s.x, &s.u, &trk, &spec, &RunningGuessOptions::default());
    let opts = SolverOptions { tol: 5e-4, max_iter: 5000, ..SolverOptions::default() };
    let w1 = solve_running(&m, &trk, &spec, &opts, &InitialGuess::cold(guess)).unwrap();
    report(&format!("N={n} W=1 cold"), &w1);
    let spec100 = ProblemSpec { effort_weight: 100.0, ..spec };
    let w100 = solve_running(&m, &trk, &spec100, &warm_start_options(&opts), &w1.as_guess()).unwrap();
    report(&format!("N={n} W=100 warm from W=1"), &w100);
    (w1, w100)
}

fn assert_running(s: &RunningSolution) {
    let c = check_solution(s, &gait_bounds());
    assert_eq!(s.report.status, Status::SolveSucceeded);
    assert!(s.periodicity_residual < 1e-6);
    assert!(c.flight_nodes > 0 && c.duty_factor < 0.5, "{c:?}");
    assert!((2.0..=3.5).contains(&c.peak_grf_y), "{c:?}");
    assert!(c.clean(), "{c:?}");
}

#[test]
#[ignore = "slow: two N = 50 solves"]
fn running_chain_n50() {
    let (w1, w100) = chain(50);
    assert_running(&w1);
    assert_running(&w100);
}

/// Issue 6 on real subject 1 at the paper's N = 100 (runs in CI: about 3 minutes).
#[test]
fn running_chain_n100_both_materials() {
    let (w1, w100) = chain_of(100, "soft");
    assert_running(&w1);
    assert_running(&w100);
    // MODEL.md 8.11 (SOFT): J = 0.81184 (W = 1) and 7.00390 (W = 100); local minima
    // allow a little, but more than 2 % off at W = 100 points to an error.
    let (j1, j100) = (w1.terms.total(), w100.terms.total());
    assert!((j1 / 0.81184 - 1.0).abs() < 0.02, "J(W=1) = {j1}");
    assert!((j100 / 7.00390 - 1.0).abs() < 0.02, "J(W=100) = {j100}");
    assert!((w1.trajectory.duration - 0.3144).abs() < 0.01 && (w100.trajectory.duration - 0.3327).abs() < 0.01);
    let (c1, c100) = chain_of(100, "control");
    assert_running(&c1);
    assert_running(&c100);
    // Same runner and data: only the contact differs, and the softer midsole costs less effort.
    assert!(c100.terms.total() > j100, "J CONTROL {} vs SOFT {j100}", c100.terms.total());
}

/// Same problem, same start, two fresh processes: the same iterations and the same
/// bits. (Without `ocp::solver::pin_ordering_threads`, SCOTCH's threads made repeated
/// N = 100 L-BFGS solves differ by up to 100 iterations and 1e-3 in J.)
#[test]
fn a_solve_is_bit_identical_across_processes() {
    let exe = std::env::current_exe().unwrap();
    let run = || {
        std::process::Command::new(&exe)
            .args(["--exact", "determinism_child", "--ignored", "--nocapture", "--test-threads", "1"])
            .env("MIDSOLE_DETERMINISM_CHILD", "1")
            .env_remove(midsole::ocp::solver::ORDERING_THREADS_ENV)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (run(), run());
    let out = |c: std::process::Child| {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success());
        let s = String::from_utf8_lossy(&o.stdout).to_string();
        // The harness prints "test determinism_child ... " before the child's own output.
        s.lines().find_map(|l| l.find("determinism:").map(|i| l[i..].to_string())).expect("child result line")
    };
    let (ra, rb) = (out(a), out(b));
    eprintln!("{ra}\n{rb}");
    assert_eq!(ra, rb);
}

/// Child of [`a_solve_is_bit_identical_across_processes`]: N = 100, W = 1, L-BFGS from
/// the standing-based guess; prints iterations and the bits of J and of the solution.
#[test]
#[ignore = "child process of a_solve_is_bit_identical_across_processes"]
fn determinism_child() {
    if std::env::var_os("MIDSOLE_DETERMINISM_CHILD").is_none() {
        return;
    }
    let m = model();
    let trk = tracking100();
    let s = standing(&m);
    let spec = ProblemSpec { n_intervals: 100, effort_weight: 1.0, ..ProblemSpec::default() };
    let guess = running_guess(&m, &s.x, &s.u, &trk, &spec, &RunningGuessOptions::default());
    let opts = SolverOptions { tol: 5e-4, max_iter: 5000, ..SolverOptions::default() };
    let w1 = solve_running(&m, &trk, &spec, &opts, &InitialGuess::cold(guess)).unwrap();
    let mut h: u64 = 0;
    for x in w1.trajectory.x.iter().flatten().chain(w1.trajectory.u.iter().flatten()) {
        h = h.rotate_left(7) ^ x.to_bits();
    }
    println!(
        "determinism: {} iterations, J bits {:016x}, solution hash {h:016x}",
        w1.report.iterations,
        w1.terms.total().to_bits()
    );
}
