//! HS071 (Hock & Schittkowski problem 71) through our NLP wrapper, with the exact
//! sparse Jacobian and exact Hessian, and with the limited-memory Hessian.

use midsole::ocp::solver::{HessianMode, LowRankSystem, Nlp, ORDERING_THREADS_ENV, SolverOptions, Status, solve};

struct Hs071 {
    jac: Vec<(usize, usize)>,
    hess: Vec<(usize, usize)>,
}

impl Hs071 {
    fn new() -> Self {
        let jac = (0..2).flat_map(|r| (0..4).map(move |c| (r, c))).collect();
        let hess = (0..4).flat_map(|r| (0..=r).map(move |c| (r, c))).collect();
        Self { jac, hess }
    }
}

impl Nlp for Hs071 {
    fn num_variables(&self) -> usize {
        4
    }
    fn num_constraints(&self) -> usize {
        2
    }
    fn bounds(&self, xl: &mut [f64], xu: &mut [f64]) {
        xl.fill(1.0);
        xu.fill(5.0);
    }
    fn constraint_bounds(&self, gl: &mut [f64], gu: &mut [f64]) {
        gl.copy_from_slice(&[25.0, 40.0]);
        gu.copy_from_slice(&[2e19, 40.0]);
    }
    fn initial_point(&self, x: &mut [f64]) {
        x.copy_from_slice(&[1.0, 5.0, 5.0, 1.0]);
    }
    fn objective(&mut self, x: &[f64]) -> f64 {
        x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
    }
    fn gradient(&mut self, x: &[f64], g: &mut [f64]) {
        g[0] = x[3] * (2.0 * x[0] + x[1] + x[2]);
        g[1] = x[0] * x[3];
        g[2] = x[0] * x[3] + 1.0;
        g[3] = x[0] * (x[0] + x[1] + x[2]);
    }
    fn constraints(&mut self, x: &[f64], g: &mut [f64]) {
        g[0] = x[0] * x[1] * x[2] * x[3];
        g[1] = x.iter().map(|v| v * v).sum();
    }
    fn jacobian_structure(&self) -> &[(usize, usize)] {
        &self.jac
    }
    fn jacobian_values(&mut self, x: &[f64], v: &mut [f64]) {
        v[..4].copy_from_slice(&[x[1] * x[2] * x[3], x[0] * x[2] * x[3], x[0] * x[1] * x[3], x[0] * x[1] * x[2]]);
        for k in 0..4 {
            v[4 + k] = 2.0 * x[k];
        }
    }
    fn hessian_structure(&self) -> Option<&[(usize, usize)]> {
        Some(&self.hess)
    }
    fn hessian_values(&mut self, x: &[f64], s: f64, l: &[f64], v: &mut [f64]) -> bool {
        // Dense lower triangle, row-major: (0,0) (1,0) (1,1) (2,0) (2,1) (2,2) (3,0) ...
        let mut h = [[0.0; 4]; 4];
        h[0][0] = s * 2.0 * x[3];
        h[1][0] = s * x[3];
        h[2][0] = s * x[3];
        h[3][0] = s * (2.0 * x[0] + x[1] + x[2]);
        h[3][1] = s * x[0];
        h[3][2] = s * x[0];
        h[1][0] += l[0] * x[2] * x[3];
        h[2][0] += l[0] * x[1] * x[3];
        h[2][1] += l[0] * x[0] * x[3];
        h[3][0] += l[0] * x[1] * x[2];
        h[3][1] += l[0] * x[0] * x[2];
        h[3][2] += l[0] * x[0] * x[1];
        for (k, hk) in h.iter_mut().enumerate() {
            hk[k] += 2.0 * l[1];
        }
        for (k, &(r, c)) in self.hess.iter().enumerate() {
            v[k] = h[r][c];
        }
        true
    }
}

const F_STAR: f64 = 17.014_017_3;
const X_STAR: [f64; 4] = [1.0, 4.742_999_6, 3.821_149_9, 1.379_408_3];

fn run(hessian: HessianMode) -> midsole::ocp::solver::SolveReport {
    run_with(hessian, LowRankSystem::Extended)
}

fn run_with(hessian: HessianMode, low_rank_system: LowRankSystem) -> midsole::ocp::solver::SolveReport {
    let mut p = Hs071::new();
    let mut x0 = [0.0; 4];
    p.initial_point(&mut x0);
    let opts = SolverOptions {
        tol: 1e-9,
        constr_viol_tol: 1e-9,
        compl_inf_tol: 1e-9,
        acceptable_tol: 1e-10,
        bound_push: 1e-2,
        bound_frac: 1e-2,
        hessian,
        low_rank_system,
        ..SolverOptions::default()
    };
    let r = solve(&mut p, &x0, None, &opts).expect("ipopt setup");
    eprintln!(
        "HS071 {hessian:?}: {} iters {} f {:.10} viol {:.2e} wall {:.4}s cpu {:.4}s x {:?}",
        r.status_str(),
        r.iterations,
        r.objective,
        r.constraint_violation,
        r.wall_time,
        r.cpu_time,
        r.x
    );
    r
}

fn check(r: &midsole::ocp::solver::SolveReport, xtol: f64) {
    assert_eq!(r.status, Status::SolveSucceeded);
    assert_eq!(r.status_str(), "Solve_Succeeded");
    assert!((r.objective - F_STAR).abs() < 1e-6, "f = {}", r.objective);
    // IPOPT relaxes bounds by bound_relax_factor (1e-8 relative), so allow a few 1e-8.
    assert!(r.constraint_violation < 1e-7, "viol {}", r.constraint_violation);
    assert!(r.bound_violation < 1e-8);
    for (k, (x, xs)) in r.x.iter().zip(X_STAR).enumerate() {
        assert!((x - xs).abs() < xtol, "x[{k}] = {x}");
    }
    assert!(r.iterations > 0);
    assert!(r.wall_time >= 0.0 && r.cpu_time >= 0.0);
    assert_eq!(r.multipliers.lambda.len(), 2);
    assert_eq!(r.multipliers.z_l.len(), 4);
}

/// The solve reads no `ipopt.opt` from its working directory: this one would stop
/// IPOPT at its first check (it is an option midsole does not set itself), so the exact
/// test, run again by this binary in the file's directory, would fail.
#[test]
fn an_options_file_in_the_working_directory_is_not_read() {
    let dir = tempfile::tempdir().expect("temporary directory");
    std::fs::write(dir.path().join("ipopt.opt"), "max_cpu_time 1e-9\n").expect("ipopt.opt");
    let me = std::env::current_exe().expect("test binary");
    let out = std::process::Command::new(me)
        .args(["--exact", "hs071_exact_hessian", "--test-threads", "1"])
        .current_dir(dir.path())
        .output()
        .expect("run the test binary");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "HS071 in a directory with an ipopt.opt:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn hs071_exact_hessian() {
    let r = run(HessianMode::Exact);
    check(&r, 1e-5);
    // Warm start from the solution and its multipliers converges in very few iterations.
    let mut p = Hs071::new();
    let opts = SolverOptions {
        tol: 1e-9,
        constr_viol_tol: 1e-9,
        hessian: HessianMode::Exact,
        warm_start: true,
        bound_push: 1e-9,
        bound_frac: 1e-9,
        mu_init: Some(1e-9),
        ..SolverOptions::default()
    };
    let w = solve(&mut p, &r.x, Some(&r.multipliers), &opts).unwrap();
    assert_eq!(w.status, Status::SolveSucceeded);
    assert!((w.objective - F_STAR).abs() < 1e-6);
    assert!(w.iterations <= 3, "warm start took {} iterations", w.iterations);
}

#[test]
fn hs071_limited_memory() {
    let r = run(HessianMode::LimitedMemory);
    check(&r, 1e-4);
}

/// Both ways of solving the L-BFGS primal-dual system reach IPOPT (an option it did
/// not know would be an error) and find the optimum; they are different linear
/// algebra, so the iterates need not be the same.
#[test]
fn hs071_limited_memory_with_either_low_rank_system() {
    for system in [LowRankSystem::ShermanMorrison, LowRankSystem::Extended] {
        let r = run_with(HessianMode::LimitedMemory, system);
        check(&r, 1e-4);
    }
}

/// MUMPS's SCOTCH ordering is multithreaded and then not reproducible; a solve pins
/// it to one thread unless the caller chose otherwise (`ocp::solver::pin_ordering_threads`).
#[test]
fn a_solve_pins_the_ordering_to_one_thread() {
    let preset = std::env::var(ORDERING_THREADS_ENV).ok();
    let r = run(HessianMode::Exact);
    assert_eq!(r.status, Status::SolveSucceeded);
    let now = std::env::var(ORDERING_THREADS_ENV).ok();
    assert_eq!(now.as_deref(), Some(preset.as_deref().unwrap_or("1")));
}
