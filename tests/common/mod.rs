//! Helpers shared by the model and optimal-control integration tests.
#![allow(dead_code)]

use midsole::model::{Model, ModelDefaults, NQ};
use midsole::ocp::tracking::{TrackedSignal, TrackingData, gait_signal_kind};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

/// `$MIDSOLE_REFERENCE_DIR`, else `../shared/reference` beside the repository.
pub fn reference_dir() -> PathBuf {
    std::env::var_os("MIDSOLE_REFERENCE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference")))
}

/// RBDS001's default model (1.81 m, 62 kg) with the paper's parameters of `material`.
pub fn model_of(material: &str) -> Model {
    Model::new(ModelDefaults::builtin().default_model(
        1.81,
        62.0,
        midsole::contact::law::paper_tab2(material).expect("material"),
    ))
}

/// The reference tracking data of RBDS001 at N = 100 (a test input, never a guess).
pub fn tracking100() -> TrackingData {
    let p = reference_dir().join("tracking_RBDS001runT35_N100_mirror_floored.csv");
    TrackingData::from_csv(&p, gait_signal_kind).expect("tracking file")
}

/// Every `step`-th node of the N = 100 data (for small-N problems).
pub fn subsample(t: &TrackingData, step: usize) -> TrackingData {
    TrackingData {
        signals: t
            .signals
            .iter()
            .map(|s| TrackedSignal {
                name: s.name.clone(),
                kind: s.kind,
                mean: s.mean.iter().step_by(step).copied().collect(),
                var: s.var.iter().step_by(step).copied().collect(),
            })
            .collect(),
    }
}

/// Random generalised coordinates: joint angles within the bounds of MODEL.md 8.6 and
/// the lowest contact point between 1.5 cm below and 3 cm above the ground.
pub fn random_configuration(m: &Model, rng: &mut ChaCha8Rng) -> [f64; NQ] {
    let mut q = [0.0; NQ];
    q[0] = rng.random_range(-1.0..1.0);
    q[2] = rng.random_range(-0.4..0.4);
    for s in 0..2 {
        q[3 + 3 * s] = rng.random_range(-0.7..1.2);
        q[4 + 3 * s] = rng.random_range(-2.0..-0.02);
        q[5 + 3 * s] = rng.random_range(-0.6..0.6);
    }
    let cs = m.contacts(&q, &[0.0; NQ]);
    let lowest = cs.iter().map(|c| c.p[1]).fold(f64::INFINITY, f64::min);
    q[1] = rng.random_range(-0.015..0.03) - lowest;
    q
}

/// The small derivative-check problem of RBDS001: N = `n`, W = 10, the tracking data
/// subsampled to `n` nodes, the standing start point (x, u) and the running guess
/// built from it.
pub fn small_running_problem(
    m: &Model,
    n: usize,
) -> (TrackingData, midsole::ocp::collocation::ProblemSpec, Vec<f64>, midsole::ocp::layout::Trajectory) {
    use midsole::model::NX;
    use midsole::ocp::collocation::ProblemSpec;
    use midsole::ocp::guess::{RunningGuessOptions, StandingHooks, StandingOptions, running_guess, standing_start};
    let trk = subsample(&tracking100(), 100 / n);
    let spec = ProblemSpec { n_intervals: n, effort_weight: 10.0, ..ProblemSpec::default() };
    let low = |x: &[f64]| m.lowest_contact_height(x);
    let hooks = StandingHooks { lowest_contact: Some(&low), accept: None };
    let z0 = standing_start(m, 0, &StandingOptions::default(), &hooks);
    let guess = running_guess(m, &z0[..NX], &z0[NX..], &trk, &spec, &RunningGuessOptions::default());
    (trk, spec, z0, guess)
}

/// Run the `midsole` binary from the repository root with its artifact store at
/// `store`: (success, stdout, stderr).
pub fn midsole_in_store(store: &std::path::Path, args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_midsole"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("MIDSOLE_ARTIFACTS", store)
        .env("MIDSOLE_BIN", env!("CARGO_BIN_EXE_midsole"))
        .output()
        .expect("run midsole");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
