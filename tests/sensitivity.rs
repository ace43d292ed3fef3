//! Issue 14: the implicit-function-theorem sensitivities of an optimal running
//! solution to the eight midsole parameters against central finite differences of
//! re-solves warm-started from the optimum (same basin) and polished tightly.
//! Subject 1's default runner, W = 100, SOFT and CONTROL; N = 50 in CI, N = 100
//! `#[ignore]`d: `cargo test --release --test sensitivity -- --ignored --nocapture`.

mod common;
use common::{model_of, subsample, tracking100};

use midsole::metabolics::measures::MeasureOptions;
use midsole::model::parametric::CONTACT_PARAM_NAMES;
use midsole::model::{Model, ParametricDynamics};
use midsole::ocp::collocation::{Collocation, ProblemSpec, Symmetry, gait_bounds};
use midsole::ocp::guess::{RunningGuessOptions, StandingHooks, StandingOptions, running_guess, solve_standing};
use midsole::ocp::sensitivity::parametric_sensitivity;
use midsole::ocp::solver::SolverOptions;
use midsole::ocp::tracking::TrackingData;
use midsole::ocp::{InitialGuess, RunningSolution, check_solution, polish_options, solve_running, warm_start_options};
use midsole::stages::sensitivity::{
    MEASURE_STEP, MeasureSetting, differentiated_measures, measure_derivatives, solution_of,
};

const BODY_MASS: f64 = 62.0;

/// W = 1 cold → W = 100 warm → exact-Hessian polish (the chain of a study item).
fn solved(m: &Model, trk: &TrackingData, n: usize) -> (ProblemSpec, RunningSolution) {
    let low = |x: &[f64]| m.lowest_contact_height(x);
    let flat = |x: &[f64], u: &[f64]| m.is_flat_footed(x, u);
    let hooks = StandingHooks { lowest_contact: Some(&low), accept: Some(&flat) };
    let s = solve_standing(m, &StandingOptions::default(), &hooks).expect("standing solve");
    let spec = ProblemSpec { n_intervals: n, effort_weight: 1.0, ..ProblemSpec::default() };
    let guess = running_guess(m, &s.x, &s.u, trk, &spec, &RunningGuessOptions::default());
    let opts = SolverOptions { tol: 5e-4, max_iter: 5000, ..SolverOptions::default() };
    let w1 = solve_running(m, trk, &spec, &opts, &InitialGuess::cold(guess)).unwrap();
    let spec = ProblemSpec { effort_weight: 100.0, ..spec };
    let w100 = solve_running(m, trk, &spec, &warm_start_options(&opts), &w1.as_guess()).unwrap();
    let polished = solve_running(m, trk, &spec, &polish_options(&opts), &w100.as_guess()).unwrap();
    assert!(check_solution(&polished, &gait_bounds()).passed(), "the W = 100 solution fails its checks");
    (spec, polished)
}

/// Worst relative errors of dJ/dp and dE_met/dp over the parameters whose FD elasticity is not negligible.
struct Comparison {
    worst_j: f64,
    worst_e_met: f64,
}

fn compare(material: &str, n: usize, steps: &[f64]) -> Vec<Comparison> {
    let m = model_of(material);
    let full = tracking100();
    let trk = if n == 100 { full } else { subsample(&full, 100 / n) };
    let (spec, sol) = solved(&m, &trk, n);
    let z = &sol.report.x;
    let mut nlp = Collocation::new(&m, &trk, spec.clone(), gait_bounds(), Symmetry::gait()).unwrap();
    let layout = nlp.layout();
    let t0 = std::time::Instant::now();
    let sens = parametric_sensitivity(&mut nlp, z, &sol.report.multipliers).expect("sensitivities");
    eprintln!("KKT assembly {:.2} s, factorisation and solve {:.2} s", sens.assembly_seconds, sens.solve_seconds);
    let setting =
        MeasureSetting { body_mass: BODY_MASS, speed: spec.speed, options: MeasureOptions { basal_w_per_kg: 1.0 } };
    let dq = measure_derivatives(&m, &layout, z, &sens, &setting, MEASURE_STEP).unwrap();
    let seconds = t0.elapsed().as_secs_f64();
    eprintln!(
        "{material} N={n}: KKT {} ({:?}), residual {:.1e}, stationarity {:.1e}, {seconds:.2} s (solve {:.1} s)",
        sens.kkt_size, sens.active, sens.kkt_residual, sens.stationarity, sol.report.wall_time
    );
    assert!(sens.stationarity < 1e-6, "λ does not fit L = J + λᵀg: {:.2e}", sens.stationarity);
    let j0 = sol.terms.total();
    let q0 = differentiated_measures(&m, &solution_of(&layout, z), &setting).unwrap();
    let p = m.param_values();
    let opts = polish_options(&SolverOptions { tol: 5e-4, max_iter: 5000, ..SolverOptions::default() });
    let mut out = Vec::new();
    for &h in steps {
        let mut cmp = Comparison { worst_j: 0.0, worst_e_met: 0.0 };
        for k in 0..p.len() {
            // envelope theorem against the path derivative: the same number two ways, up
            // to Σ_j z_L,j dz_j/dp over the bound-active variables, which the barrier
            // curvature lets move by O(μ) (ocp::sensitivity): 1e-5 relative
            let (dj, dj_path) = (sens.dj_dp[k], sens.dj_dp_path[k]);
            assert!((dj - dj_path).abs() <= 1e-5 * dj.abs().max(1e-3 * j0 / p[k].abs()), "k {k}: {dj} vs {dj_path}");
            let resolve = |s: f64| {
                let mut pp = p.clone();
                pp[k] *= 1.0 + s * h;
                let mk = m.with_contact_vector(&pp);
                let r = solve_running(&mk, &trk, &spec, &opts, &sol.as_guess()).unwrap();
                assert!(r.report.status.is_success(), "re-solve {k} {s}: {}", r.report.status_str());
                let q = differentiated_measures(&mk, &solution_of(&layout, &r.report.x), &setting).unwrap();
                (r.terms.total(), q[0], r.report.iterations)
            };
            let ((jp, ep, ip), (jm, em, im)) = (resolve(1.0), resolve(-1.0));
            let dp = 2.0 * h * p[k];
            let (fd_j, fd_e) = ((jp - jm) / dp, (ep - em) / dp);
            // elasticities (% per %) decide what is negligible: below 1e-4 the
            // change over the step is at the re-solves' noise
            let (el_j, el_e) = (fd_j * p[k] / j0, fd_e * p[k] / q0[0]);
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
            let (ej, ee) = (rel(dj, fd_j), rel(dq[k][0], fd_e));
            eprintln!(
                "  h {h:.0e} {:<9} dJ/dp {dj:+.6e} FD {fd_j:+.6e} (el {el_j:+.2e}) err {ej:.2e} | dEmet/dp {:+.6e} FD {fd_e:+.6e} (el {el_e:+.2e}) err {ee:.2e} | iters {ip}/{im}",
                CONTACT_PARAM_NAMES[k], dq[k][0]
            );
            if el_j.abs() >= 1e-4 {
                cmp.worst_j = cmp.worst_j.max(ej);
            }
            if el_e.abs() >= 1e-4 {
                cmp.worst_e_met = cmp.worst_e_met.max(ee);
            }
        }
        eprintln!("  h {h:.0e}: worst relative error J {:.2e}, E_met {:.2e}", cmp.worst_j, cmp.worst_e_met);
        out.push(cmp);
    }
    out
}

fn check(material: &str, n: usize) {
    let c = &compare(material, n, &[1e-3])[0];
    assert!(c.worst_j <= 0.02 && c.worst_e_met <= 0.02, "{material}: J {:.3}, E_met {:.3}", c.worst_j, c.worst_e_met);
}

#[test]
fn sensitivities_match_finite_differences_n50() {
    check("soft", 50);
    check("control", 50);
}

#[test]
#[ignore = "slow: N = 100, both materials"]
fn sensitivities_match_finite_differences_n100() {
    check("soft", 100);
    check("control", 100);
}

/// The step study behind the CI step: relative steps 1e-3, 3e-3, 1e-2.
#[test]
#[ignore = "slow: step study"]
fn finite_difference_step_study() {
    for material in ["soft", "control"] {
        compare(material, 50, &[1e-3, 3e-3, 1e-2]);
    }
}
