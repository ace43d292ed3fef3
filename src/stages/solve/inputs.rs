//! What the solve items are made of, loaded from the input artifacts, and the
//! items' ids and keys (all known before anything is solved).

use super::key::{ProblemKey, SolveItem, SolveItemKey};
use super::{ContactSource, SolveSection};
use crate::contact::Eq1Params;
use crate::ingest::fukuchi::TRACKING_VARIABLES;
use crate::ingest::recording::Material;
use crate::materials::{MaterialEntry, RegionParams};
use crate::model::{Model, ModelDefaults, MuscleParams};
use crate::ocp::continuation::shared_start_material;
use crate::ocp::multistart::StartPerturbation;
use crate::ocp::tracking::{TrackedSignal, TrackingData, gait_signal_kind};
use crate::pipeline::Artifact;
use crate::stages::StudyConfig;
use crate::stages::cohort::{RunnerRow, muscles_by_runner, runners};
use anyhow::{Context, Result, anyhow, bail};
use std::collections::BTreeMap;

/// The OCP's tracking data from prepared rows (variable, node, mean, variance),
/// signals in [`TRACKING_VARIABLES`] order, nodes ascending.
pub fn tracking_data<'a>(rows: impl Iterator<Item = (&'a str, usize, f64, f64)>) -> Result<TrackingData> {
    let mut vars: BTreeMap<&str, Vec<(usize, f64, f64)>> = BTreeMap::new();
    for (v, n, m, s2) in rows {
        vars.entry(v).or_default().push((n, m, s2));
    }
    let mut signals = Vec::new();
    for name in TRACKING_VARIABLES {
        let mut rows = vars.remove(name).ok_or_else(|| anyhow!("no tracked `{name}`"))?;
        rows.sort_by_key(|r| r.0);
        anyhow::ensure!(rows.iter().enumerate().all(|(i, r)| r.0 == i), "`{name}`: nodes are not 0..N-1");
        let kind = gait_signal_kind(name).ok_or_else(|| anyhow!("unknown tracked signal `{name}`"))?;
        signals.push(TrackedSignal {
            name: name.to_string(),
            kind,
            mean: rows.iter().map(|r| r.1).collect(),
            var: rows.iter().map(|r| r.2).collect(),
        });
    }
    Ok(TrackingData { signals })
}

/// One chain of the solve stage: a runner and material from one starting point.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct ChainId {
    pub runner: String,
    pub material: Material,
    /// 1 = the subject's generic solution; s ≥ 2 its perturbation s ([`StartPerturbation`]).
    pub start: u32,
}

impl ChainId {
    /// Start 1 of a runner and material (today's only chain).
    pub fn first(runner: &str, material: &Material) -> Self {
        ChainId { runner: runner.to_string(), material: material.clone(), start: 1 }
    }
    /// The same runner and start with another material.
    pub fn with_material(&self, material: &Material) -> Self {
        ChainId { material: material.clone(), ..self.clone() }
    }
    /// The id of its item at W: `S001-M02/soft/W100` for start 1 (as before
    /// multi-start), `S001-M02/soft/W100/s3` for start 3.
    pub fn item_id(&self, w: f64) -> String {
        let id = format!("{}/{}/W{w}", self.runner, self.material.as_str());
        if self.start == 1 { id } else { format!("{id}/s{}", self.start) }
    }
}

/// A subject's tracking data in the OCP's form, and its content hash.
#[derive(Clone)]
pub struct SubjectTracking {
    pub data: TrackingData,
    pub hash: String,
}

/// Everything a worker needs, loaded from the input artifacts.
#[derive(Clone)]
pub struct SolveInputs {
    pub cfg: SolveSection,
    pub runners: Vec<RunnerRow>,
    pub muscles: BTreeMap<String, Vec<MuscleParams>>,
    pub tracking: BTreeMap<i64, SubjectTracking>,
    /// Per material: (RF, FF) Eq. 1 parameters.
    pub contact: BTreeMap<Material, (Eq1Params, Eq1Params)>,
    pub n_intervals: usize,
    /// Input artifact keys (recorded in item manifests).
    pub input_keys: BTreeMap<String, String>,
}

fn model_file_hash() -> String {
    crate::pipeline::hash::sha256_hex(include_str!("../../../data/model/gait2d_paper.toml").as_bytes())
}

/// Where a material's Eq. 1 parameters come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawOrigin<'a> {
    /// The catalogue entry's `[eq1]`.
    Explicit(&'a RegionParams),
    /// The fit_contact stage's fit of its recordings.
    Fitted,
}

/// The one rule of [`ContactSource`]: with `catalogue` an entry's explicit
/// parameters when it has them, otherwise (and always with `fitted`) the fit.
pub fn law_origin(source: ContactSource, entry: &MaterialEntry) -> LawOrigin<'_> {
    match (source, &entry.eq1) {
        (ContactSource::Catalogue, Some(p)) => LawOrigin::Explicit(p),
        _ => LawOrigin::Fitted,
    }
}

/// The (RF, FF) Eq. 1 parameters of a material ([`law_origin`]).
pub fn contact_parameters(
    source: ContactSource,
    entry: &MaterialEntry,
    fitted: impl Fn(&Material) -> Result<(Eq1Params, Eq1Params)>,
) -> Result<(Eq1Params, Eq1Params)> {
    match law_origin(source, entry) {
        LawOrigin::Explicit(p) => Ok(p.pair()),
        LawOrigin::Fitted => fitted(&entry.name),
    }
}

impl SolveInputs {
    /// `fit` is needed (and read) only for materials whose parameters come from it.
    pub fn load(config: &StudyConfig, cohort: &Artifact, tracking: &Artifact, fit: Option<&Artifact>) -> Result<Self> {
        let cfg = config.solve.clone();
        let runners = runners(cohort)?;
        let muscles = muscles_by_runner(cohort)?;
        let t = tracking.table("tracking")?;
        let (subj, var, node, mean, vv) =
            (t.i64("subject")?, t.str("variable")?, t.i64("node")?, t.f64("mean")?, t.f64("var")?);
        let mut by: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        for i in 0..t.n_rows() {
            by.entry(subj[i]).or_default().push(i);
        }
        let mut tr = BTreeMap::new();
        let mut n_intervals = 0;
        for (s, rows) in by {
            let data = tracking_data(rows.iter().map(|&i| (var[i].as_str(), node[i] as usize, mean[i], vv[i])))
                .with_context(|| format!("tracking data of subject {s}"))?;
            n_intervals = data.signals[0].mean.len();
            let hash = crate::pipeline::hash::content_key(
                &data.signals.iter().map(|s| (&s.name, &s.mean, &s.var)).collect::<Vec<_>>(),
            )?;
            tr.insert(s, SubjectTracking { data, hash });
        }
        let fitted = |m: &Material| match fit {
            Some(f) => crate::stages::fit_contact::fitted_parameters(f, m.as_str()),
            None => {
                bail!("material `{}` takes its contact parameters from fit_contact, which is not loaded", m.as_str())
            }
        };
        let mut contact = BTreeMap::new();
        let mut uses_fit = false;
        for m in config.used_materials() {
            let entry = config.material(&m)?;
            uses_fit |= law_origin(cfg.contact, entry) == LawOrigin::Fitted;
            contact.insert(m, contact_parameters(cfg.contact, entry, fitted)?);
        }
        let mut input_keys = BTreeMap::from([
            ("cohort".to_string(), cohort.manifest.key.clone()),
            ("tracking".to_string(), tracking.manifest.key.clone()),
        ]);
        // Recorded in the item manifests only when some parameters came from it.
        if let Some(f) = fit.filter(|_| uses_fit) {
            input_keys.insert("fit_contact".into(), f.manifest.key.clone());
        }
        Ok(SolveInputs { cfg, runners, muscles, tracking: tr, contact, n_intervals, input_keys })
    }

    pub fn runner(&self, id: &str) -> Result<&RunnerRow> {
        self.runners.iter().find(|r| r.runner == id).ok_or_else(|| anyhow!("runner `{id}` is not in the cohort"))
    }

    pub fn contact(&self, material: &Material) -> Result<(Eq1Params, Eq1Params)> {
        self.contact.get(material).copied().ok_or_else(|| anyhow!("material `{}` not configured", material.as_str()))
    }

    pub fn tracking(&self, subject: i64) -> Result<&SubjectTracking> {
        self.tracking.get(&subject).ok_or_else(|| anyhow!("no tracking for subject {subject}"))
    }

    fn muscles(&self, r: &RunnerRow) -> Result<&Vec<MuscleParams>> {
        self.muscles.get(&r.runner).ok_or_else(|| anyhow!("no muscles for {}", r.runner))
    }

    pub fn model(&self, r: &RunnerRow, material: &Material) -> Result<Model> {
        self.model_with_contact(r, self.contact(material)?)
    }

    /// Runner `r`'s model with the (RF, FF) contact parameters `contact`.
    pub fn model_with_contact(&self, r: &RunnerRow, contact: (Eq1Params, Eq1Params)) -> Result<Model> {
        let muscles = self.muscles(r)?.clone();
        Ok(Model::new(ModelDefaults::builtin().instantiate(r.height_m, r.mass_kg, muscles, contact.0, contact.1)))
    }

    /// The description of `r`'s problem with `material`, without W.
    pub fn problem_key(&self, r: &RunnerRow, material: &Material) -> Result<ProblemKey> {
        let (rf, ff) = self.contact(material)?;
        Ok(ProblemKey {
            runner: r.into(),
            muscles: self.muscles(r)?.clone(),
            material: material.clone(),
            contact: [rf, ff],
            tracking: self.tracking(r.subject)?.hash.clone(),
            n_intervals: self.n_intervals,
            model_file: model_file_hash(),
            solve: self.cfg.guess_settings(),
        })
    }

    /// The default runner (model index 0) of a subject.
    pub fn default_runner(&self, subject: i64) -> Result<&RunnerRow> {
        self.runners
            .iter()
            .find(|r| r.subject == subject && r.model_index == 0)
            .ok_or_else(|| anyhow!("subject {subject} has no default model in the cohort"))
    }

    /// The first W, at which the generic guesses are solved.
    pub fn first_weight(&self) -> Result<f64> {
        self.cfg.weights.first().copied().ok_or_else(|| anyhow!("[solve] weights is empty"))
    }

    /// The description of a subject's generic guess.
    pub fn guess_key(&self, subject: i64) -> Result<SolveItemKey> {
        let r = self.default_runner(subject)?;
        Ok(SolveItemKey::Guess { w: self.first_weight()?, base: self.problem_key(r, &self.cfg.guess_material)? })
    }

    /// A subject's generic guess item (`guess/S00k`).
    pub fn guess_item(&self, subject: i64) -> Result<SolveItem> {
        SolveItem::new(format!("guess/S{subject:03}"), &self.guess_key(subject)?)
    }

    /// The chains (runner, material, start) in deterministic order: every runner and
    /// material of start 1 (today's chains), then those of start 2, … K.
    pub fn chains(&self) -> Vec<ChainId> {
        let mut v = Vec::new();
        for start in 1..=self.cfg.starts {
            for r in &self.runners {
                for m in &self.cfg.materials {
                    v.push(ChainId { runner: r.runner.clone(), material: m.clone(), start });
                }
            }
        }
        v
    }

    /// The perturbation of start `start` of runner `r` (`None` for start 1).
    pub fn start_perturbation(&self, r: &RunnerRow, start: u32) -> Result<Option<StartPerturbation>> {
        if start == 1 {
            return Ok(None);
        }
        let seed: [u8; 32] = hex::decode(&r.seed)
            .ok()
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| anyhow!("runner {}: stream seed `{}` is not 32 bytes of hex", r.runner, r.seed))?;
        Ok(StartPerturbation::for_start(&seed, start))
    }

    /// The chain whose solution at the same W each of `chain`'s items starts from, if
    /// any: the same runner and start at the material the policy names
    /// ([`crate::ocp::continuation::shared_start_material`], solve versions 13 and 14;
    /// after the first W moved by the chain's own difference to it one W before, version
    /// 15, from solutions the item's key holds already). `None`: the chain starts from its subject's generic solution (perturbed for a
    /// start s ≥ 2) and follows its own path in W.
    pub fn shared_start(&self, chain: &ChainId) -> Option<ChainId> {
        shared_start_material(&chain.material, &self.cfg.guess_material, &self.cfg.materials)
            .map(|m| chain.with_material(m))
    }

    /// The items of one chain, in W order; each key includes the previous one, the
    /// first one of a start s ≥ 2 its perturbation; in a chain with a
    /// [`Self::shared_start`] each key includes that chain's key at the same W as its
    /// start, and the previous one as its fallback.
    pub fn chain_items(&self, chain: &ChainId) -> Result<Vec<SolveItem>> {
        let r = self.runner(&chain.runner)?;
        let shared = self.shared_start(chain).map(|from| self.chain_items(&from)).transpose()?;
        // The first item's own start: the subject's generic solution, perturbed for a
        // start s ≥ 2 (with a shared start the perturbation is in that chain's first key).
        let mut prev = self.guess_item(r.subject)?.key;
        let mut perturbation = if shared.is_some() { None } else { self.start_perturbation(r, chain.start)? };
        let base = self.problem_key(r, &chain.material)?;
        let mut out = Vec::new();
        for (k, &w) in self.cfg.weights.iter().enumerate() {
            // The first item's fallback, the generic solution, is in the shared start's key.
            let (start, fallback) = match &shared {
                Some(items) if k == 0 => (items[0].key.clone(), None),
                Some(items) => (items[k].key.clone(), Some(prev)),
                None => (prev, None),
            };
            let desc = SolveItemKey::Solve {
                w,
                start,
                fallback,
                base: base.clone(),
                chain_solver: self.cfg.chain_solver_settings(),
                perturbation: perturbation.take(),
            };
            let item = SolveItem::new(chain.item_id(w), &desc)?;
            prev = item.key.clone();
            out.push(item);
        }
        Ok(out)
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// Inputs of one subject with two runners, without artifacts; fitted contact
    /// parameters differ from P Tab. 2 so that `contact` changes the keys as it does
    /// with a real fit.
    pub fn synthetic_inputs(cfg: SolveSection) -> SolveInputs {
        let soft = crate::contact::law::paper_tab2("soft").unwrap();
        let muscles = ModelDefaults::builtin().default_model(1.8, 70.0, soft).muscles;
        let runners: Vec<RunnerRow> = (0..2)
            .map(|k| RunnerRow {
                runner: format!("S001-M{k:02}"),
                subject: 1,
                model_index: k,
                height_m: 1.8,
                mass_kg: 70.0,
                foot_strike_right: "rearfoot".into(),
                foot_strike_left: "rearfoot".into(),
                seed: format!("{k:064x}"),
                redraws: 0,
            })
            .collect();
        let entry = |m: &Material| MaterialEntry {
            name: m.clone(),
            description: String::new(),
            file: Default::default(),
            eq1: crate::contact::law::paper_tab2(m.as_str()).map(|(rf, ff)| crate::materials::RegionParams { rf, ff }),
            instron_dir: None,
        };
        let fitted = |m: &Material| {
            let (mut rf, ff) = entry(m).eq1.expect("a paper material").pair();
            rf.alpha1 *= 1.01;
            Ok((rf, ff))
        };
        let contact = cfg
            .materials
            .iter()
            .chain([&cfg.guess_material])
            .map(|m| (m.clone(), contact_parameters(cfg.contact, &entry(m), fitted).unwrap()))
            .collect();
        SolveInputs {
            muscles: runners.iter().map(|r| (r.runner.clone(), muscles.clone())).collect(),
            runners,
            tracking: BTreeMap::from([(
                1,
                SubjectTracking { data: TrackingData { signals: vec![] }, hash: "h".into() },
            )]),
            contact,
            n_intervals: 100,
            input_keys: BTreeMap::new(),
            cfg,
        }
    }
}
