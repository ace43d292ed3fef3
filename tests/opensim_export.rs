//! The OpenSim export checked by OpenSim itself (issue 16): a solved N = 50 running
//! problem of subject 1 (the subject's generic solution, W = 1: one solve of about a
//! minute) is exported with `midsole export opensim --item KEY`, and
//! `scripts/opensim_check.py` loads the files in OpenSim 4.6 (the PyPI wheel that
//! `make setup` installs into `.venv`). Checked against midsole's own numbers:
//!
//! * model mass and whole-body centre of mass at every node: equal to 1e-9 relative;
//!   the contact-point markers where midsole's contact points are;
//! * OpenSim's InverseDynamicsSolver fed the collocation's q, q̇ and backward-difference
//!   q̈ with the exported external loads: the joint moments equal the solve item's
//!   `outputs` τ (muscle + passive, MODEL.md 4.5) at every node of the full stride to
//!   1 % of each joint's peak moment, and the pelvis residual forces vanish;
//! * OpenSim's InverseDynamicsTool on the .mot alone (splines, their derivatives):
//!   a looser check, median error per joint ≤ 10 % of the peak. It differs near the
//!   impacts, where spline accelerations are not the collocation's (its own pelvis
//!   residuals show it).
//!
//! Without the virtual environment the test fails and says how to create it.

use midsole::export::opensim::{MOMENTS_FILE, MOTION_FILE, moment_column};
use midsole::model::params::{CONTACT_NAMES, COORD_NAMES, NJOINT, NQ};
use midsole::pipeline::Store;
use midsole::stages::solve::item::{ItemOutputs, read_solution};
use midsole::stages::solve::{SolveInputs, SolveRecord, ensure_guess};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Python of the project's virtual environment, checked to import opensim.
fn opensim_python() -> PathBuf {
    let venv = std::env::var_os("MIDSOLE_VENV").map(PathBuf::from).unwrap_or_else(|| repo().join(".venv"));
    let py = venv.join("bin/python");
    let probe = Command::new(&py).args(["-c", "import opensim; print(opensim.__version__)"]).output();
    match probe {
        Ok(o) if o.status.success() => {
            eprintln!("OpenSim {} in {}", String::from_utf8_lossy(&o.stdout).trim(), venv.display());
            py
        }
        Ok(o) => panic!(
            "OpenSim does not import in {} ({}): run `make setup` (scripts/setup.sh creates the venv with opensim 4.6)",
            venv.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!(
            "no Python at {} ({e}): run `make setup` (scripts/setup.sh creates the venv with opensim 4.6)",
            py.display()
        ),
    }
}

fn midsole(store: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_midsole"))
        .args(args)
        .current_dir(repo())
        .env("MIDSOLE_ARTIFACTS", store)
        .output()
        .expect("run midsole");
    (out.status.success(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

/// A one-subject study at N = 50 (only its upstream stages and the generic solution are built).
fn write_study(dir: &Path, store: &Path) -> PathBuf {
    let data = repo().join("../shared/data");
    let text = format!(
        "[study]\nname = \"opensim\"\nartifacts = {store:?}\ncatalogue = {catalogue:?}\n\n\
         [tracking]\ndata_dir = {data:?}\nsubjects = [1]\nnodes = 50\n\n[cohort]\nseed = 2019\nrandomized_per_subject = 0\n\n\
         [solve]\nmaterials = [\"soft\"]\nreference = \"soft\"\nweights = [1.0]\n",
        store = store.display().to_string(),
        catalogue = repo().join("data/materials").display().to_string(),
        data = data.display().to_string(),
    );
    let p = dir.join("opensim.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[derive(serde::Deserialize)]
struct OpenSimResult {
    opensim_version: String,
    coordinates: Vec<String>,
    times: Vec<f64>,
    mass: f64,
    com: Vec<[f64; 3]>,
    markers: BTreeMap<String, Vec<[f64; 3]>>,
    display_shapes: Vec<String>,
    id_solver: BTreeMap<String, Vec<f64>>,
    mot_vs_states_max_abs_rad: f64,
    kinematic_residual_max: f64,
    id_tool_ok: bool,
    id_tool: BTreeMap<String, Vec<f64>>,
}

#[test]
fn opensim_inverse_dynamics_reproduces_midsole_joint_moments() {
    let started = std::time::Instant::now();
    let python = opensim_python();
    let tmp = tempfile::tempdir().unwrap();
    let store_dir = tmp.path().join("artifacts");
    let study = write_study(tmp.path(), &store_dir);
    let study_arg = study.to_str().unwrap();

    // Upstream stages through the binary, then the subject's generic solution here.
    let (ok, out) = midsole(&store_dir, &["run", "--study", study_arg, "--stage", "cohort"]);
    assert!(ok, "{out}");
    let (st, config) = midsole::stages::load_study(&study).unwrap();
    let plan = midsole::stages::registry().plan(&st, &config).unwrap();
    let store = Store::open(&store_dir).unwrap();
    let art = |stage: &str| {
        let key = &plan.iter().find(|p| p.stage == stage).unwrap().key;
        store.lookup(stage, false, key).unwrap().unwrap_or_else(|| panic!("{stage} artifact missing"))
    };
    let inp = SolveInputs::load(&config, &art("cohort"), &art("tracking"), None).unwrap();
    let item = ensure_guess(&store, &inp, 1).unwrap();
    let item_key = item.dir.file_name().unwrap().to_string_lossy().to_string();
    let rec: SolveRecord = item.json("record").unwrap();
    assert!(rec.success && rec.flight_nodes > 0, "the test problem did not solve to a running gait: {rec:?}");
    eprintln!(
        "solved {} {} W = {} (N = {}) in {:.0?}",
        rec.runner,
        rec.material,
        rec.w,
        rec.n_intervals,
        started.elapsed()
    );

    // Selecting by runner/material/W needs the solve stage's table, which this study lacks.
    let export_dir = tmp.path().join("export");
    let (ok, out) = midsole(
        &store_dir,
        &[
            "export",
            "opensim",
            "--study",
            study_arg,
            "--runner",
            &rec.runner,
            "--material",
            "soft",
            "--w",
            "1",
            "--out",
            export_dir.to_str().unwrap(),
        ],
    );
    assert!(!ok && out.contains("has not finished") && out.contains("--item KEY"), "{out}");
    let (ok, out) = midsole(
        &store_dir,
        &["export", "opensim", "--study", study_arg, "--item", &item_key, "--out", export_dir.to_str().unwrap()],
    );
    assert!(ok, "{out}");
    eprintln!("{out}");
    assert!(std::fs::read_to_string(export_dir.join(MOTION_FILE)).unwrap().contains("inDegrees=yes"));
    assert!(export_dir.join(MOMENTS_FILE).exists());

    // OpenSim.
    let json = tmp.path().join("opensim.json");
    let run = Command::new(&python)
        .arg(repo().join("scripts/opensim_check.py"))
        .arg(&export_dir)
        .arg(&json)
        .output()
        .expect("run the OpenSim check script");
    let log = format!("{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "scripts/opensim_check.py failed:\n{log}");
    let os: OpenSimResult = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    eprintln!("OpenSim {}: {} coordinates, {} nodes", os.opensim_version, os.coordinates.len(), os.times.len());
    let mut names = os.coordinates.clone();
    names.sort();
    let mut ours: Vec<String> = COORD_NAMES.iter().map(|s| s.to_string()).collect();
    ours.sort();
    assert_eq!(names, ours, "OpenSim's coordinates are midsole's");
    assert!(
        os.mot_vs_states_max_abs_rad < 1e-12,
        "motion.mot and states.sto differ by {}",
        os.mot_vs_states_max_abs_rad
    );
    // The mirrored, translated second half continues the first: its increments are its
    // speeds (to the solver tolerance; a wrong mirror or translation gives O(1/h)).
    eprintln!("max |(q_i − q_i−1)/h − q̇_i| over the stride: {:.1e}", os.kinematic_residual_max);
    assert!(
        os.kinematic_residual_max < 1e-4,
        "the motion's increments and speeds differ by {}",
        os.kinematic_residual_max
    );

    // midsole's side: the item's solution and outputs, the model of the solve stage.
    let sol = read_solution(&item.table("solution").unwrap()).unwrap();
    let outputs = ItemOutputs::from_table(&item.table("outputs").unwrap()).unwrap();
    let runner = inp.runner(&rec.runner).unwrap();
    let model = inp.model(runner, &rec.material).unwrap();
    let n = sol.n_intervals();
    assert_eq!(os.times.len(), 2 * n + 1, "a full stride of 2N + 1 nodes");
    let stride = midsole::export::opensim::Stride::from_half_cycle(sol.duration, rec.speed, &sol.x, &sol.u).unwrap();

    // Mass and whole-body CoM.
    let mass = model.multibody().total_mass();
    let mass_err = (os.mass - mass).abs() / mass;
    let mut com_err: f64 = 0.0;
    for (i, c) in os.com.iter().enumerate() {
        let q: [f64; NQ] = stride.q(i);
        let m = model.com(&q);
        let e = ((c[0] - m[0]).powi(2) + (c[1] - m[1]).powi(2) + c[2].powi(2)).sqrt() / (m[0].hypot(m[1]));
        com_err = com_err.max(e);
    }
    // The contact points as markers, where midsole's contact forces act.
    let mut marker_err: f64 = 0.0;
    for (c, name) in CONTACT_NAMES.iter().enumerate() {
        let track = os.markers.get(*name).unwrap_or_else(|| panic!("marker {name} missing"));
        for (i, m) in track.iter().enumerate() {
            let p = model.contacts(&stride.q(i), &stride.qdot(i))[c].p;
            marker_err = marker_err.max((m[0] - p[0]).hypot(m[1] - p[1]).max(m[2].abs()));
        }
    }
    eprintln!("contact-point markers: max distance to midsole's contact points {marker_err:.1e} m");
    assert!(marker_err <= 1e-12, "markers are {marker_err} m off the contact points");
    assert_eq!(os.display_shapes.len(), 7, "one display shape per body: {:?}", os.display_shapes);
    eprintln!("mass: OpenSim {} kg, midsole {mass} kg, relative error {mass_err:.1e}", os.mass);
    eprintln!("whole-body CoM: max relative error over {} nodes {com_err:.1e}", os.com.len());
    assert!(mass_err <= 1e-9, "mass differs: {} vs {mass}", os.mass);
    assert!(com_err <= 1e-9, "whole-body CoM differs by {com_err:.1e} relative");

    // Joint moments over the stride: node i ≤ N from the item's outputs, node N + k from
    // node k with the legs swapped (MODEL.md 3.7).
    let tau_mid = |j: usize, i: usize| -> f64 {
        if i <= n { outputs.joints[j][0][i] } else { outputs.joints[(j + 3) % NJOINT][0][i - n] }
    };
    let mut worst_solver: f64 = 0.0;
    let mut worst_tool_median: f64 = 0.0;
    eprintln!("joint            peak [N m]   InverseDynamicsSolver max error   ID tool median / max error");
    for j in 0..NJOINT {
        let coord = COORD_NAMES[3 + j];
        let mid: Vec<f64> = (0..=2 * n).map(|i| tau_mid(j, i)).collect();
        let peak = mid.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let solver = &os.id_solver[coord];
        let err = mid.iter().zip(solver).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
        let tool = &os.id_tool[&moment_column(3 + j)];
        assert_eq!(tool.len(), mid.len(), "ID tool nodes");
        let mut tool_err: Vec<f64> = mid.iter().zip(tool).map(|(a, b)| (a - b).abs()).collect();
        tool_err.sort_by(f64::total_cmp);
        let (median, max) = (tool_err[tool_err.len() / 2], tool_err[tool_err.len() - 1]);
        eprintln!(
            "{coord:<16} {peak:>10.2}   {err:>10.3e} N m = {:>9.2e} % of peak     {:>5.2} % / {:>6.1} %",
            100.0 * err / peak,
            100.0 * median / peak,
            100.0 * max / peak
        );
        assert!(peak > 1.0, "{coord}: no moment at all ({peak} N m)");
        worst_solver = worst_solver.max(err / peak);
        worst_tool_median = worst_tool_median.max(median / peak);
    }
    // The pelvis rows: with the collocation's accelerations the external loads balance the
    // motion (the residual forces are the equations-of-motion constraint violation).
    let bw = model.body_weight();
    let pelvis = ["pelvis_tx", "pelvis_ty", "pelvis_tilt"]
        .iter()
        .flat_map(|c| os.id_solver[*c].iter())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    let tool_pelvis = ["pelvis_tx_force", "pelvis_ty_force"]
        .iter()
        .flat_map(|c| os.id_tool[*c].iter())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    eprintln!(
        "pelvis residuals: InverseDynamicsSolver max {pelvis:.2e} (N, N m); ID tool max force {tool_pelvis:.1} N = {:.2} BW",
        tool_pelvis / bw
    );
    eprintln!("test time {:.0?}", started.elapsed());
    assert!(
        worst_solver <= 0.01,
        "OpenSim's inverse dynamics differs from midsole's τ by {:.3} % of a peak",
        100.0 * worst_solver
    );
    assert!(pelvis <= 1e-3 * bw, "pelvis residual {pelvis} with the collocation's accelerations");
    assert!(os.id_tool_ok, "the ID tool failed:\n{log}");
    assert!(worst_tool_median <= 0.10, "ID tool: median error {:.1} % of a peak", 100.0 * worst_tool_median);
}
