//! Issue 14, design optimisation: `pipeline/design-quick.toml` (subject 1, 2
//! runners, N = 50, W = 100, rearfoot α1 and β from SOFT) through the `midsole`
//! binary in a fresh store, then checks on its tables:
//!
//! * the cohort-mean E_met decreases monotonically over the accepted designs;
//! * the gradient at the start (IFT, or central differences for a runner whose KKT
//!   matrix is singular) matches central differences of re-solved objectives
//!   (warm re-solves from the start solutions, relative step `FD_STEP`);
//! * the verification (the optimum solved as a material through the normal chain
//!   from the generic solution) agrees with the loop's prediction;
//! * a second run reuses everything, and the optimum exports as a catalogue entry.

mod common;

use midsole::pipeline::Store;
use midsole::stages::design::{
    DesignSummary, FD_STEP, GradientRow, HistoryRow, VerificationRow, design_space, item_e_met, solve_iterate,
};
use midsole::stages::solve::SolveInputs;
use midsole::stages::solve::record::SolveRow;
use std::path::Path;

const STUDY: &str = "pipeline/design-quick.toml";

/// Relative tolerance of the gradient check. Per item the IFT derivative of E_met
/// agrees with central differences at h = 1e-3 to ≤ 1.5 % (`tests/sensitivity.rs`,
/// SOFT, rearfoot stiffness, where the differences drift linearly with h); the
/// cohort mean of two runners is allowed twice that.
const GRADIENT_TOLERANCE: f64 = 0.03;

/// Relative tolerance of the verification: the chain from the generic solution may
/// end in another local minimum than the warm-started design path; the spread of
/// such minima at N = 50 is up to 0.8 percentage points of ΔE_met for one runner of
/// this cohort (README, multistart-quick). 1 % of the mean E_met covers that.
const VERIFICATION_TOLERANCE: f64 = 0.01;

fn stage_artifact(study_file: &Path, store: &Store, stage: &str) -> midsole::pipeline::Artifact {
    let (study, config) = midsole::stages::load_study(study_file).unwrap();
    let plan = midsole::stages::registry().plan(&study, &config).unwrap();
    let key = &plan.iter().find(|p| p.stage == stage).unwrap().key;
    store.lookup(stage, false, key).unwrap().unwrap_or_else(|| panic!("{stage} {key} not in the store"))
}

#[test]
fn design_quick_converges_matches_differences_and_verifies() {
    let tmp = tempfile::tempdir().unwrap();
    let store_dir = tmp.path().join("artifacts");
    let t0 = std::time::Instant::now();
    let (ok, out, err) = common::midsole_in_store(&store_dir, &["run", "--study", STUDY, "--stage", "design"]);
    assert!(ok, "design run failed:\n{out}\n{err}");
    eprintln!("design-quick: {:.0} s\n{err}", t0.elapsed().as_secs_f64());
    // Progress on stderr (a pipe here, so plain lines): each evaluated design, the
    // solves of the first trial design and of the verification as they finish.
    for line in [
        "design: evaluation 0: mean E_met",
        "design evaluation 1: 1 of 2 problems done",
        "design: evaluation 1: mean E_met",
        "design verification: 0 of ",
    ] {
        assert!(err.contains(line), "no progress line {line:?} in:\n{err}");
    }
    // The study's plan (the stage keys) names the store of MIDSOLE_ARTIFACTS, as in
    // the runs above; the only test of this binary, so no other thread reads it.
    // SAFETY: no other thread of this process reads or writes the environment.
    unsafe { std::env::set_var("MIDSOLE_ARTIFACTS", &store_dir) };
    let study_file = Path::new(STUDY).to_path_buf();
    let store = Store::open(&store_dir).unwrap();
    let design = stage_artifact(&study_file, &store, "design");
    let summary: DesignSummary = design.json("design").unwrap();
    let history: Vec<HistoryRow> = design.table("history").unwrap().rows().unwrap();
    let verification: Vec<VerificationRow> = design.table("verification").unwrap().rows().unwrap();
    eprintln!("{summary:?}");
    let gradients: Vec<GradientRow> = design.table("gradients").unwrap().rows().unwrap();
    for h in &history {
        eprintln!(
            "it {} p {:?} E_met {:.6} pg {:.2e} solves {} {:.0} s accepted {}",
            h.iteration,
            h.parameters(),
            h.mean_e_met,
            h.projected_gradient,
            h.solves,
            h.seconds,
            h.accepted
        );
    }

    // Monotone decrease over the accepted designs.
    let accepted: Vec<&HistoryRow> = history.iter().filter(|h| h.accepted).collect();
    assert!(accepted.len() >= 2, "no accepted step: {history:?}");
    for w in accepted.windows(2) {
        assert!(w[1].mean_e_met < w[0].mean_e_met, "E_met rose: {} → {}", w[0].mean_e_met, w[1].mean_e_met);
    }
    let last = accepted.last().unwrap().mean_e_met;
    // design.json (JSON decimals) against the Parquet table: equal to rounding.
    assert!((summary.optimum_e_met - last).abs() <= 1e-12 * last, "{} vs {last}", summary.optimum_e_met);

    // The gradient at the start against central differences of re-solves.
    let (_, config) = midsole::stages::load_study(&study_file).unwrap();
    let input = |s: &str| stage_artifact(&study_file, &store, s);
    let inp = SolveInputs::load(&config, &input("cohort"), &input("tracking"), Some(&input("fit_contact"))).unwrap();
    let solves: Vec<SolveRow> = input("solve").table("solves").unwrap().rows().unwrap();
    let space = design_space(&inp, &config.design).unwrap();
    let section = &config.design;
    let basal = config.metabolics.basal_w_per_kg;
    let start = &history[0];
    let at_start: Vec<&GradientRow> = gradients.iter().filter(|g| g.evaluation == 0).collect();
    assert_eq!(at_start.len(), section.parameters.len());
    let x0: Vec<f64> = at_start.iter().map(|g| g.x).collect();
    for k in 0..x0.len() {
        let mut fd = 0.0;
        for r in &inp.runners {
            let from = solves
                .iter()
                .find(|s| s.runner == r.runner && s.material == section.reference && s.w == section.weight)
                .unwrap();
            let mut e = [0.0; 2];
            for (j, s) in [1.0, -1.0].iter().enumerate() {
                let mut x = x0.clone();
                x[k] += s * FD_STEP * x0[k];
                let a =
                    solve_iterate(&store, &inp, section, &r.runner, &space.parameters_of(&x), &from.item_key).unwrap();
                let rec: midsole::stages::solve::SolveRecord = a.json("record").unwrap();
                assert!(rec.success, "re-solve of {} failed: {:?}", r.runner, rec.check_issues);
                e[j] = item_e_met(&inp, basal, &a).unwrap();
            }
            fd += (e[0] - e[1]) / (2.0 * FD_STEP * x0[k]) / inp.runners.len() as f64;
        }
        let g = at_start[k].gradient;
        let rel = (g - fd).abs() / fd.abs();
        eprintln!(
            "{:?}: gradient {g:.6e}, central difference {fd:.6e}, relative error {rel:.2e}",
            section.parameters[k]
        );
        // An elasticity below 1e-4 % per % is noise for the differences.
        if fd.abs() * x0[k] / start.mean_e_met >= 1e-4 {
            assert!(rel <= GRADIENT_TOLERANCE, "{:?}: {g} vs {fd}", section.parameters[k]);
        }
    }

    // Verification against the prediction.
    let mean = verification.iter().find(|v| v.runner == "mean").unwrap();
    eprintln!("verification {verification:?}");
    assert!(mean.success, "a verification solve failed: {verification:?}");
    assert!(mean.relative_gap.abs() <= VERIFICATION_TOLERANCE, "{verification:?}");

    // Everything is reused by a second run (a killed run resumes from the same items).
    let (ok, out, err) = common::midsole_in_store(&store_dir, &["run", "--study", STUDY, "--stage", "design"]);
    assert!(ok, "{err}");
    assert!(out.contains("ran 0"), "{out}");

    // The optimum as a catalogue entry.
    let cat = tmp.path().join("catalogue");
    std::fs::create_dir_all(&cat).unwrap();
    let (ok, out, err) = common::midsole_in_store(
        &store_dir,
        &["design", "export", "--study", STUDY, "--name", "quick-optimum", "--catalogue", cat.to_str().unwrap()],
    );
    assert!(ok, "{out}\n{err}");
    let entry = midsole::materials::MaterialEntry::load(&cat.join("quick-optimum.toml")).unwrap();
    let (rf, ff) = entry.eq1.unwrap().pair();
    let p = accepted.last().unwrap().parameters();
    assert_eq!(midsole::model::parametric::contact_vector(&rf, &ff), p);

    // The report's section "Design": the loop's method and stop criterion, the history
    // and the force–deformation figure with the design load.
    let (ok, out, err) = common::midsole_in_store(&store_dir, &["run", "--study", STUDY]);
    assert!(ok, "{out}\n{err}");
    let report = stage_artifact(&study_file, &store, "report");
    let md = String::from_utf8(report.bytes("report.md").unwrap()).unwrap();
    let section = &md[md.find("## Design: the energy-optimal midsole").expect("no design section in the report")..];
    assert!(section.contains("Projected quasi-Newton"), "{section}");
    assert!(section.contains(&format!("stopped by {}", summary.stop.describe())), "{section}");
    assert!(section.contains(&format!("{} outer iterations", summary.iterations)), "{section}");
    let svg = String::from_utf8(report.bytes("design_force_deformation.svg").unwrap()).unwrap();
    assert!(svg.contains("design load") && svg.contains("optimum RF"), "figure without its series");
}
