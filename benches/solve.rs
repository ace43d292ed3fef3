//! Wall time of one N = 100, W = 100 running solve of real subject RBDS001 (SOFT,
//! default model) with the solve stage's IPOPT settings, single-threaded:
//! warm-started from the W = 10 solution (primal and dual values) and cold from
//! the W = 1 solution (primal only). The chain standing → W = 1 → W = 10 that
//! produces the starting points is solved once, outside the measurement.
//! Iteration counts are printed to stderr.

use std::time::Duration;

use criterion::{Criterion, criterion_group};
use midsole::ingest::fukuchi::{FigshareOptions, load_half_cycle};
use midsole::ingest::tracking::prepare;
use midsole::model::{Model, ModelDefaults};
use midsole::ocp::collocation::ProblemSpec;
use midsole::ocp::guess::{RunningGuessOptions, StandingHooks, StandingOptions, running_guess, solve_standing};
use midsole::ocp::solver::{HessianMode, SolverOptions};
use midsole::ocp::{InitialGuess, solve_running};
use midsole::stages::solve::{SolveSection, tracking_data};

fn bench(c: &mut Criterion) {
    let data_dir = std::env::var_os("MIDSOLE_DATA_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")));
    let half = load_half_cycle(&data_dir, 1, &FigshareOptions::default()).expect("RBDS001 tracking data");
    let table = prepare(&half, 100).expect("prepared tracking");
    let trk = tracking_data(table.rows.iter().map(|r| (r.variable.as_str(), r.node, r.mean, r.var))).unwrap();
    let m = Model::new(ModelDefaults::builtin().default_model(
        1.81,
        62.0,
        midsole::contact::law::paper_tab2("soft").unwrap(),
    ));
    let cfg = SolveSection::default();
    // The stage's settings: L-BFGS from the standing-based guess, exact Hessian after.
    let opts = cfg.solver();
    let warm = cfg.warm_solver();
    let cold = SolverOptions { hessian: HessianMode::Exact, ..cfg.solver() };
    let low = |x: &[f64]| m.lowest_contact_height(x);
    let flat = |x: &[f64], u: &[f64]| m.is_flat_footed(x, u);
    let hooks = StandingHooks { lowest_contact: Some(&low), accept: Some(&flat) };
    let standing = solve_standing(&m, &StandingOptions::default(), &hooks).expect("standing");
    let spec = |w: f64| ProblemSpec { n_intervals: 100, speed: cfg.speed, effort_weight: w, w_reg: cfg.w_reg };
    let guess = running_guess(&m, &standing.x, &standing.u, &trk, &spec(1.0), &RunningGuessOptions::default());
    let w1 = solve_running(&m, &trk, &spec(1.0), &opts, &InitialGuess::cold(guess)).expect("W = 1");
    eprintln!(
        "setup: W=1 from standing {} iters {:.1}s J {:.5}",
        w1.report.iterations,
        w1.report.wall_time,
        w1.terms.total()
    );
    let w10 = solve_running(&m, &trk, &spec(10.0), &warm, &w1.as_guess()).expect("W = 10");
    eprintln!(
        "setup: W=10 warm {} iters {:.1}s J {:.5}",
        w10.report.iterations,
        w10.report.wall_time,
        w10.terms.total()
    );

    let mut g = c.benchmark_group("solve N=100 W=100");
    g.sample_size(10).warm_up_time(Duration::from_millis(1)).measurement_time(Duration::from_secs(60));
    g.bench_function("warm from W=10", |b| {
        b.iter(|| {
            let s = solve_running(&m, &trk, &spec(100.0), &warm, &w10.as_guess()).unwrap();
            eprintln!(
                "  warm: {} {} iters {:.2}s J {:.5}",
                s.report.status_str(),
                s.report.iterations,
                s.report.wall_time,
                s.terms.total()
            );
            s.terms.total()
        })
    });
    g.bench_function("cold from W=1 solution", |b| {
        b.iter(|| {
            let s = solve_running(&m, &trk, &spec(100.0), &cold, &InitialGuess::cold(w1.trajectory.clone())).unwrap();
            eprintln!(
                "  cold: {} {} iters {:.2}s J {:.5}",
                s.report.status_str(),
                s.report.iterations,
                s.report.wall_time,
                s.terms.total()
            );
            s.terms.total()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
fn main() {
    // The solves' numerical environment, as in the `midsole` binary's worker processes.
    midsole::ocp::numenv::pin_solver_process();
    benches();
    Criterion::default().configure_from_args().final_summary();
}
