//! The model against the reference vectors of an independent implementation of
//! MODEL.md (`shared/reference/model_vectors.json`): residuals and every output.

use midsole::model::{Model, ModelDefaults};
use serde_json::Value;
use std::path::PathBuf;

fn reference_dir() -> PathBuf {
    std::env::var_os("MIDSOLE_REFERENCE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference")))
}

/// Flatten numbers and nested arrays of numbers.
fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Number(n) => vec![n.as_f64().unwrap()],
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        other => panic!("not numeric: {other}"),
    }
}

/// Relative tolerance 1e-9 with an absolute floor scaled to the typical size of the
/// quantity (residuals of a converged solution are round-off: their reference
/// values are ~1e-15 while the terms that cancel in them are O(1)..O(10)).
fn compare(key: &str, got: &[f64], want: &[f64], floor: f64, worst: &mut f64) {
    assert_eq!(got.len(), want.len(), "{key}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs();
        let tol = 1e-9 * w.abs() + floor;
        *worst = worst.max(err / (w.abs() + floor / 1e-9));
        assert!(err <= tol, "{key}[{i}]: got {g:.15e}, reference {w:.15e}, error {err:.3e} > {tol:.3e}");
    }
}

#[test]
fn residuals_and_outputs_match_reference_vectors() {
    let path = reference_dir().join("model_vectors.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let doc: Value = serde_json::from_str(&text).expect("reference json");
    let vectors = doc["vectors"].as_array().expect("vectors");
    assert_eq!(vectors.len(), 10);
    let defaults = ModelDefaults::builtin();
    let mut worst = 0.0f64;
    for v in vectors {
        let h = v["height_m"].as_f64().unwrap();
        let m = v["mass_kg"].as_f64().unwrap();
        let material = v["material"].as_str().unwrap();
        let model = Model::new(defaults.default_model(h, m, midsole::contact::law::paper_tab2(material).unwrap()));
        let (x, xdot, u) = (flat(&v["x"]), flat(&v["xdot"]), flat(&v["u"]));
        let out = model.eval_json(&x, &xdot, &u);
        let label = format!("{h}/{m}/{material}/node {}", v["node"]);
        // absolute floors: 1e-9 of the quantity's natural scale
        let keys: [(&str, f64); 10] = [
            ("residuals", 1e-10),
            ("grf_points", 1e-9),
            ("grf_feet", 1e-9),
            ("joint_moments", 1e-9),
            ("F_see", 1e-9),
            ("F_ce", 1e-9),
            ("v_ce", 1e-12),
            ("P_ce", 1e-9),
            ("d", 1e-15),
            ("d_dot", 1e-13),
        ];
        for (key, floor) in keys {
            compare(&format!("{label} {key}"), &flat(&out[key]), &flat(&v[key]), floor, &mut worst);
        }
    }
    eprintln!("worst relative deviation (with floors): {worst:.3e}");
}
