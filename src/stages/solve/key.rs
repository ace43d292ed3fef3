//! The description of a solve item: one struct holding everything that changes
//! a solution, whose serialization is the item's content key. A field added
//! here enters every key; a `[solve]` setting that changes a solution must be
//! a field here (the tests below fail otherwise).

use super::{SolveSection, VERSION};
use crate::contact::Eq1Params;
use crate::ingest::recording::Material;
use crate::model::MuscleParams;
use crate::ocp::multistart::StartPerturbation;
use crate::ocp::solver::{HessianMode, KktScaling};
use crate::pipeline::stage::item_key;
use crate::stages::cohort::RunnerRow;
use anyhow::Result;
use serde::{Deserialize, Serialize};

/// What of `[solve]` the generic guess solve uses (and so every item, whose
/// chain starts from it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuessSettings {
    pub speed: f64,
    pub w_reg: f64,
    pub tol: f64,
    pub max_iter: i32,
    pub guess_duration: f64,
    pub guess_material: Material,
    pub kkt_scaling: KktScaling,
}

/// What of `[solve]` only the chain solves use (MODEL.md 8.9–8.10 policy).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainSolverSettings {
    pub hessian: HessianMode,
    pub start_hessian: HessianMode,
    pub warm_max_iter: i32,
    pub start_lbfgs_max_iter: i32,
    pub polish: bool,
}

impl SolveSection {
    /// The section's share of every item key; `workers` (execution only) is not in it.
    pub fn guess_settings(&self) -> GuessSettings {
        GuessSettings {
            speed: self.speed,
            w_reg: self.w_reg,
            tol: self.tol,
            max_iter: self.max_iter,
            guess_duration: self.guess_duration,
            guess_material: self.guess_material.clone(),
            kkt_scaling: self.kkt_scaling,
        }
    }
    /// The section's further share of the chain items' keys.
    pub fn chain_solver_settings(&self) -> ChainSolverSettings {
        ChainSolverSettings {
            hessian: self.hessian,
            start_hessian: self.start_hessian,
            warm_max_iter: self.warm_max_iter,
            start_lbfgs_max_iter: self.start_lbfgs_max_iter,
            polish: self.polish,
        }
    }
}

/// The runner as it enters the key: identity and body (the cohort's runners table
/// has more columns, e.g. the RNG seed, that do not change a solution beyond the
/// muscles, which enter separately). Field names and order are the keys' since
/// solve version 6; a new field here re-keys every item.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunnerKey {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub height_m: f64,
    pub mass_kg: f64,
    pub foot_strike_right: String,
}

impl From<&RunnerRow> for RunnerKey {
    fn from(r: &RunnerRow) -> Self {
        RunnerKey {
            runner: r.runner.clone(),
            subject: r.subject,
            model_index: r.model_index,
            height_m: r.height_m,
            mass_kg: r.mass_kg,
            foot_strike_right: r.foot_strike_right.clone(),
        }
    }
}

/// One runner × material problem without its W: the model, the tracking data
/// and the settings of the generic guess.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemKey {
    pub runner: RunnerKey,
    pub muscles: Vec<MuscleParams>,
    pub material: Material,
    /// Eq. 1 parameters of the heel (RF) and ball (FF) points, as used.
    pub contact: [Eq1Params; 2],
    /// Content hash of the subject's tracking data.
    pub tracking: String,
    pub n_intervals: usize,
    /// Hash of the built-in model file.
    pub model_file: String,
    pub solve: GuessSettings,
}

/// The description of a solve item (its JSON is the item's `config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum SolveItemKey {
    /// A subject's generic solution, solved at the first W.
    Guess { w: f64, base: ProblemKey },
    /// One W of a chain, started from the item keyed `start` (the previous W, the
    /// generic guess, or the shared start's item at the same W), so a change early in a
    /// chain re-solves what follows. The first item of a chain's start s ≥ 2 also holds
    /// the perturbation of the generic solution it starts from (absent for start 1, so
    /// its keys are unchanged). An item after the first that starts from the shared
    /// start holds the chain's previous item as `fallback`, its start when the shared
    /// one ends invalid.
    Solve {
        w: f64,
        start: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fallback: Option<String>,
        base: ProblemKey,
        chain_solver: ChainSolverSettings,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        perturbation: Option<StartPerturbation>,
    },
}

/// A solve item: its id, description and content key.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveItem {
    pub id: String,
    pub description: serde_json::Value,
    pub key: String,
}

impl SolveItem {
    pub fn new(id: String, desc: &SolveItemKey) -> Result<Self> {
        let description = serde_json::to_value(desc)?;
        let key = item_key("solve", VERSION, &id, &description)?;
        Ok(SolveItem { id, description, key })
    }
}

#[cfg(test)]
mod tests {
    use super::super::inputs::ChainId;
    use super::super::inputs::tests::synthetic_inputs;
    use super::*;
    use serde_json::Value;

    /// Paths of every leaf of a JSON value.
    fn leaves(v: &Value, path: String, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => m.iter().for_each(|(k, x)| leaves(x, format!("{path}/{k}"), out)),
            Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| leaves(x, format!("{path}/{i}"), out)),
            _ => out.push(path),
        }
    }

    /// A different value of the same type: numbers changed, bools flipped,
    /// strings replaced by the first candidate that still deserializes.
    fn perturbed(v: &Value, candidates: &[&str]) -> Vec<Value> {
        match v {
            Value::Bool(b) => vec![Value::Bool(!b)],
            Value::Number(n) if n.is_i64() || n.is_u64() => vec![serde_json::json!(n.as_i64().unwrap_or(0) + 1)],
            Value::Number(n) => vec![serde_json::json!(n.as_f64().unwrap() * 1.5 + 0.25)],
            Value::String(s) => candidates.iter().filter(|c| *c != s).map(|c| Value::String(c.to_string())).collect(),
            _ => vec![],
        }
    }

    /// Number of fields of each struct of the description, by JSON pointer: a new
    /// field must be added here, i.e. looked at (every leaf is perturbed below).
    const FIELDS: [(&str, usize); 6] =
        [("", 5), ("/base", 8), ("/base/runner", 6), ("/base/solve", 7), ("/chain_solver", 5), ("/perturbation", 5)];

    #[test]
    fn changing_any_field_of_the_item_description_changes_the_key() {
        let inp = synthetic_inputs(SolveSection::default());
        let guess = inp.guess_key(1).unwrap();
        let base = inp.problem_key(inp.runner("S001-M00").unwrap(), &Material::soft()).unwrap();
        let chain_solver = inp.cfg.chain_solver_settings();
        let item = SolveItemKey::Solve {
            w: 10.0,
            start: "abc".into(),
            fallback: None,
            base,
            chain_solver,
            perturbation: None,
        };
        // The first item of a start ≥ 2 also holds its perturbation.
        let r = inp.runner("S001-M01").unwrap();
        let SolveItemKey::Solve { w, start, base, chain_solver, .. } = item.clone() else { unreachable!() };
        let perturbation = inp.start_perturbation(r, 2).unwrap();
        let first_of_start = SolveItemKey::Solve {
            w,
            start: start.clone(),
            fallback: None,
            base: base.clone(),
            chain_solver: chain_solver.clone(),
            perturbation,
        };
        // A later W of a chain with a shared start also holds its fallback.
        let shared =
            SolveItemKey::Solve { w, start, fallback: Some("def".into()), base, chain_solver, perturbation: None };
        // Field values that stay valid after a change (enum names, other strings).
        let candidates = ["exact", "limited-memory", "soft", "control", "automatic", "none", "other"];
        for desc in [&guess, &item, &first_of_start, &shared] {
            let json = serde_json::to_value(desc).unwrap();
            for (p, n) in FIELDS {
                if let Some(obj) = json.pointer(p) {
                    let n = match desc {
                        _ if !p.is_empty() => n,
                        SolveItemKey::Guess { .. } => 3,
                        SolveItemKey::Solve { perturbation, fallback, .. } => {
                            n + usize::from(perturbation.is_some()) + usize::from(fallback.is_some())
                        }
                    };
                    assert_eq!(obj.as_object().unwrap().len(), n, "fields of {p:?}");
                }
            }
            let key = SolveItem::new("id".into(), desc).unwrap().key;
            let mut paths = Vec::new();
            leaves(&json, String::new(), &mut paths);
            for p in paths.iter().filter(|p| *p != "/kind") {
                let mut changed = false;
                for alt in perturbed(json.pointer(p).unwrap(), &candidates) {
                    let mut j = json.clone();
                    *j.pointer_mut(p).unwrap() = alt;
                    // Back through the struct: the field must exist and reach the key.
                    let Ok(back) = serde_json::from_value::<SolveItemKey>(j) else { continue };
                    assert_ne!(SolveItem::new("id".into(), &back).unwrap().key, key, "{p} does not change the key");
                    changed = true;
                    break;
                }
                assert!(changed, "no valid change of {p}");
            }
        }
    }

    /// Every item key of the synthetic inputs under `cfg`.
    fn all_keys(cfg: SolveSection) -> Vec<String> {
        let inp = synthetic_inputs(cfg);
        let mut keys = vec![SolveItem::new("guess/S001".into(), &inp.guess_key(1).unwrap()).unwrap().key];
        for c in inp.chains() {
            keys.extend(inp.chain_items(&c).unwrap().into_iter().map(|i| i.key));
        }
        keys
    }

    /// Item (id, key) of every chain of start `start` under `cfg`.
    fn start_items(cfg: SolveSection, start: u32) -> Vec<SolveItem> {
        let inp = synthetic_inputs(cfg);
        inp.chains().into_iter().filter(|c| c.start == start).flat_map(|c| inp.chain_items(&c).unwrap()).collect()
    }

    #[test]
    fn one_start_keeps_every_key_and_more_starts_keep_the_earlier_ones() {
        let one = SolveSection::default();
        assert_eq!(one.starts, 1);
        let with = |k: u32| SolveSection { starts: k, ..SolveSection::default() };
        // K = 1 written out is the study without the line.
        assert_eq!(all_keys(with(1)), all_keys(one.clone()));
        let (k1, k3, k5) = (all_keys(with(1)), all_keys(with(3)), all_keys(with(5)));
        assert_eq!(k3.len(), 1 + 3 * (k1.len() - 1));
        // Start 1 of a multi-start study is today's study, ids included.
        assert_eq!(start_items(with(3), 1), start_items(one, 1));
        // Raising K from 3 to 5 adds starts 4 and 5 and keeps starts 1-3.
        assert!(k3.iter().all(|k| k5.contains(k)));
        assert_eq!(k5.len() - k3.len(), 2 * (k1.len() - 1));
        let s3 = start_items(with(3), 3);
        assert_eq!(s3, start_items(with(5), 3));
        assert!(s3.iter().all(|i| i.id.ends_with("/s3")), "{:?}", s3[0].id);
        // Each start differs from the others, and every material of a runner starts
        // from the same perturbed point (a paired ΔE_met per start): the generic
        // material's first W holds the perturbation, and the other materials' first W
        // starts from that item (the shared start, solve version 13).
        let inp = synthetic_inputs(SolveSection { weights: vec![100.0, 1000.0], ..with(3) });
        let pert = |c: &ChainId| -> Vec<Option<serde_json::Value>> {
            inp.chain_items(c).unwrap().iter().map(|i| i.description.get("perturbation").cloned()).collect()
        };
        let soft2 = ChainId { start: 2, ..ChainId::first("S001-M01", &Material::soft()) };
        let p = pert(&soft2);
        assert!(p[0].is_some() && p[1].is_none());
        let control2 = soft2.with_material(&Material::control());
        assert!(pert(&control2).iter().all(Option::is_none));
        let first_key = |c: &ChainId| inp.chain_items(c).unwrap().swap_remove(0);
        assert_eq!(first_key(&control2).description["start"], first_key(&soft2).key.as_str());
        assert_ne!(p, pert(&ChainId { start: 3, ..soft2.clone() }));
        assert_ne!(p, pert(&ChainId { runner: "S001-M00".into(), ..soft2 }));
        assert!(pert(&ChainId::first("S001-M01", &Material::soft())).iter().all(Option::is_none));
    }

    #[test]
    fn other_materials_start_each_w_from_the_generic_materials_solution_of_the_runner() {
        let inp = synthetic_inputs(SolveSection::default());
        assert_eq!(inp.cfg.guess_material, Material::soft());
        let soft = ChainId::first("S001-M01", &Material::soft());
        let control = soft.with_material(&Material::control());
        assert_eq!(inp.shared_start(&soft), None, "the generic solution's material starts from it");
        assert_eq!(inp.shared_start(&control), Some(soft.clone()));
        let (s, c) = (inp.chain_items(&soft).unwrap(), inp.chain_items(&control).unwrap());
        assert_eq!(s[0].description["start"], inp.guess_item(1).unwrap().key.as_str());
        assert_eq!(c[0].description["start"], s[0].key.as_str());
        assert!(c[0].description.get("fallback").is_none(), "the generic solution, in SOFT's first key");
        // Every later W starts from SOFT's item at that W, with the chain's own previous
        // item as the fallback (solve version 14); SOFT continues along its own chain.
        assert_eq!(c.len(), s.len());
        for k in 1..c.len() {
            assert_eq!(c[k].description["start"], s[k].key.as_str(), "W {k}");
            assert_eq!(c[k].description["fallback"], c[k - 1].key.as_str(), "W {k}");
            assert_eq!(s[k].description["start"], s[k - 1].key.as_str(), "W {k}");
            assert!(s[k].description.get("fallback").is_none());
        }
        // A study without the generic solution's material: every chain from the generic solution.
        let without = synthetic_inputs(SolveSection {
            materials: vec![Material::control()],
            reference: Material::control(),
            ..SolveSection::default()
        });
        assert_eq!(without.shared_start(&control), None);
        let c = without.chain_items(&control).unwrap();
        assert_eq!(c[0].description["start"], without.guess_item(1).unwrap().key.as_str());
        assert_eq!(c[1].description["start"], c[0].key.as_str());
        assert!(c.iter().all(|i| i.description.get("fallback").is_none()));
    }

    /// `[solve]` settings that change no solution: how to run (`workers`), and
    /// which material the statistics compare the others with (`reference`).
    const EXECUTION_ONLY: [&str; 2] = ["workers", "reference"];

    #[test]
    fn every_section_field_but_the_execution_only_ones_changes_the_keys() {
        let base = SolveSection::default();
        let json = serde_json::to_value(&base).unwrap();
        let base_keys = all_keys(base);
        let candidates = ["soft", "control", "exact", "limited-memory", "catalogue", "fitted", "automatic", "none"];
        let fields = json.as_object().unwrap();
        assert_eq!(fields.len(), 17, "a new [solve] field: is it in the key or execution-only?");
        for (name, v) in fields {
            let alts: Vec<Value> = match v {
                // A list: one element fewer.
                Value::Array(a) => vec![Value::Array(a[..a.len() - 1].to_vec())],
                _ => perturbed(v, &candidates),
            };
            let mut seen = false;
            for alt in alts {
                let mut j = json.clone();
                j[name] = alt;
                let Ok(cfg) = serde_json::from_value::<SolveSection>(j) else { continue };
                let changed = all_keys(cfg) != base_keys;
                assert_eq!(changed, !EXECUTION_ONLY.contains(&name.as_str()), "[solve] {name}");
                seen = true;
                break;
            }
            assert!(seen, "no valid change of [solve] {name}");
        }
    }

    #[test]
    fn workers_change_no_key() {
        let keys = all_keys(SolveSection::default());
        for w in [1, 2, 7] {
            assert_eq!(all_keys(SolveSection { workers: w, ..SolveSection::default() }), keys);
        }
    }

    #[test]
    fn chain_solver_settings_enter_chain_keys_only() {
        let base = synthetic_inputs(SolveSection::default());
        let alt = |f: &dyn Fn(&mut SolveSection)| {
            let mut s = SolveSection::default();
            f(&mut s);
            let inp = synthetic_inputs(s);
            (
                inp.guess_key(1).unwrap() != base.guess_key(1).unwrap(),
                inp.cfg.chain_solver_settings() != base.cfg.chain_solver_settings(),
            )
        };
        assert_eq!(alt(&|s| s.start_hessian = HessianMode::Exact), (false, true));
        assert_eq!(alt(&|s| s.hessian = HessianMode::LimitedMemory), (false, true));
        assert_eq!(alt(&|s| s.warm_max_iter = 100), (false, true));
        assert_eq!(alt(&|s| s.start_lbfgs_max_iter = 5000), (false, true));
        assert_eq!(alt(&|s| s.polish = false), (false, true));
        // what the generic guess solve uses changes its key (and so every chain's)
        assert_eq!(alt(&|s| s.tol = 1e-3), (true, false));
        assert_eq!(alt(&|s| s.guess_duration = 0.3), (true, false));
        assert_eq!(alt(&|s| s.kkt_scaling = KktScaling::None), (true, false));
    }
}
