//! Cost of one evaluation of the collocation NLP's callbacks (MODEL.md 8.2–8.3)
//! on the real gait model at N = 100: objective + gradient, constraints, the
//! constraint Jacobian values and the exact Hessian of the Lagrangian.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use midsole::model::{Model, ModelDefaults, NX};
use midsole::ocp::collocation::{Collocation, ProblemSpec, Symmetry, gait_bounds};
use midsole::ocp::guess::{RunningGuessOptions, StandingHooks, StandingOptions, running_guess, standing_start};
use midsole::ocp::solver::Nlp;
use midsole::ocp::tracking::{TrackingData, gait_signal_kind};

fn bench(c: &mut Criterion) {
    let dir = std::env::var_os("MIDSOLE_REFERENCE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference")));
    let trk = TrackingData::from_csv(&dir.join("tracking_RBDS001runT35_N100_mirror_floored.csv"), gait_signal_kind)
        .expect("tracking file");
    let m = Model::new(ModelDefaults::builtin().default_model(
        1.81,
        62.0,
        midsole::contact::law::paper_tab2("soft").unwrap(),
    ));
    let spec = ProblemSpec { n_intervals: 100, ..ProblemSpec::default() };
    let z0 = standing_start(&m, 0, &StandingOptions::default(), &StandingHooks::default());
    let g = running_guess(&m, &z0[..NX], &z0[NX..], &trk, &spec, &RunningGuessOptions::default());
    let mut nlp = Collocation::new(&m, &trk, spec.clone(), gait_bounds(), Symmetry::gait()).expect("nlp");
    let z = g.pack(&nlp.layout());
    let mut grad = vec![0.0; nlp.num_variables()];
    let mut cons = vec![0.0; nlp.num_constraints()];
    let mut jac = vec![0.0; nlp.jacobian_structure().len()];
    c.bench_function("ocp N=100 objective+gradient", |b| {
        b.iter(|| {
            let f = nlp.objective(black_box(&z));
            nlp.gradient(black_box(&z), &mut grad);
            black_box(f)
        })
    });
    c.bench_function("ocp N=100 constraints", |b| b.iter(|| nlp.constraints(black_box(&z), &mut cons)));
    c.bench_function("ocp N=100 jacobian values", |b| b.iter(|| nlp.jacobian_values(black_box(&z), &mut jac)));
    let lambda: Vec<f64> = (0..nlp.num_constraints()).map(|k| ((k as f64) * 0.37).sin()).collect();
    let mut hv = vec![0.0; nlp.hessian_structure().expect("exact Hessian").len()];
    c.bench_function("ocp N=100 hessian values", |b| {
        b.iter(|| nlp.hessian_values(black_box(&z), 1.0, black_box(&lambda), &mut hv))
    });
    c.bench_function("ocp N=100 build (structure incl. Hessian)", |b| {
        b.iter(|| Collocation::new(&m, &trk, spec.clone(), gait_bounds(), Symmetry::gait()).expect("nlp").layout())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
