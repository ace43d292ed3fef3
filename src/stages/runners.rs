//! Stages `tracking` and `cohort`: the Fukuchi et al. (2017) data prepared for
//! tracking (MODEL.md 8.4) and the virtual runners (MODEL.md 9).

use crate::cohort::{CohortOptions, ParamList, SeeSlackRule, build_cohort};
use crate::ingest::fukuchi::{
    FigshareOptions, FootStrike, Participant, TrackingLocation, TrackingSource, load_half_cycle, locate_tracking,
    participant_table_candidates, read_participants,
};
use crate::ingest::tracking::{DEFAULT_NODES, check_conventions, prepare};
use crate::model::{ModelDefaults, MuscleParams};
use crate::pipeline::{Artifact, RawInput, RunCtx, Stage, Study, Table};
use anyhow::{Context, Result, anyhow};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// `[tracking]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingSection {
    /// Data folder (relative to the study file; `MIDSOLE_DATA_DIR` overrides it).
    /// Its files enter the key by content, not by path.
    #[serde(default = "default_data_dir")]
    pub data_dir: String,
    /// Subjects to track (Fukuchi ids).
    #[serde(default = "default_subjects")]
    pub subjects: Vec<u32>,
    /// Collocation intervals N (MODEL.md 8.2).
    #[serde(default = "default_nodes")]
    pub nodes: usize,
}

fn default_data_dir() -> String {
    "../../shared/data".into()
}
fn default_subjects() -> Vec<u32> {
    vec![1, 2, 3]
}
fn default_nodes() -> usize {
    DEFAULT_NODES
}

impl Default for TrackingSection {
    fn default() -> Self {
        TrackingSection { data_dir: default_data_dir(), subjects: default_subjects(), nodes: default_nodes() }
    }
}

/// `[cohort]` (MODEL.md 9).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CohortSection {
    /// Study seed of the per-runner random streams.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Randomized models per subject K (plus the default model).
    #[serde(default = "default_k")]
    pub randomized_per_subject: usize,
    /// Randomized parameters: "toolbox" (14 per muscle) or "paper" (F_max, L_opt, L_0, moment arms).
    #[serde(default = "default_toolbox")]
    pub parameters: String,
    /// SEE slack rule: "toolbox" (keep L_0 − L_SEE,slack) or "paper" (keep the ratio).
    #[serde(default = "default_toolbox")]
    pub see_rule: String,
    /// SD of each draw relative to the default.
    #[serde(default = "default_rel_sd")]
    pub relative_sd: f64,
}

fn default_seed() -> u64 {
    2019
}
fn default_k() -> usize {
    9
}
fn default_toolbox() -> String {
    "toolbox".into()
}
fn default_rel_sd() -> f64 {
    0.1
}

impl Default for CohortSection {
    fn default() -> Self {
        CohortSection {
            seed: default_seed(),
            randomized_per_subject: default_k(),
            parameters: default_toolbox(),
            see_rule: default_toolbox(),
            relative_sd: default_rel_sd(),
        }
    }
}

/// The data folder of a study: `MIDSOLE_DATA_DIR`, else `[tracking] data_dir`.
pub fn data_dir(study: &Study, sec: &TrackingSection) -> PathBuf {
    match std::env::var_os("MIDSOLE_DATA_DIR") {
        Some(p) => PathBuf::from(p),
        None => study.resolve(&sec.data_dir),
    }
}

fn strike(s: Option<FootStrike>) -> String {
    s.map(|f| format!("{f:?}").to_lowercase()).unwrap_or_default()
}

/// Stage `tracking`.
pub struct Tracking;

impl Stage<super::StudyConfig> for Tracking {
    fn name(&self) -> &'static str {
        "tracking"
    }
    fn version(&self) -> &'static str {
        "2"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &[]
    }
    fn location_keys(&self) -> &'static [&'static str] {
        &["data_dir"]
    }
    fn raw_inputs(&self, study: &Study, config: &super::StudyConfig) -> Result<Vec<RawInput>> {
        let sec = &config.tracking;
        let dir = data_dir(study, sec);
        let table = participant_table_candidates(&dir).into_iter().find(|p| p.is_file()).ok_or_else(|| {
            study.key_error(
                "tracking.data_dir",
                format!(
                    "no participant table (fukuchi2017/RBDSinfo.txt or subjects.csv) under {}; the public dataset is \
                     Fukuchi et al. (2017), figshare doi:10.6084/m9.figshare.4543435",
                    dir.display()
                ),
            )
        })?;
        let rel = |p: &std::path::Path| p.strip_prefix(&dir).unwrap_or(p).display().to_string();
        let mut v = vec![RawInput { label: rel(&table), path: table.clone() }];
        for &s in &sec.subjects {
            match locate_tracking(&dir, s) {
                Ok(TrackingLocation::Csv(p)) => v.push(RawInput { label: rel(&p), path: p }),
                Ok(TrackingLocation::Figshare { processed, forces }) => {
                    v.push(RawInput { label: rel(&processed), path: processed });
                    v.push(RawInput { label: rel(&forces), path: forces });
                }
                Err(looked) => {
                    let looked: Vec<String> = looked.iter().map(|p| p.display().to_string()).collect();
                    return Err(study.key_error(
                        "tracking.subjects",
                        format!(
                            "no tracking data for subject {s} (looked for {}); the full dataset is Fukuchi et al. \
                             (2017), figshare doi:10.6084/m9.figshare.4543435",
                            looked.join(", ")
                        ),
                    ));
                }
            }
        }
        Ok(v)
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let sec = &config.tracking;
        let dir = data_dir(ctx.study, sec);
        let participants = read_participants(&dir)?;
        let mut t: (Vec<i64>, Vec<i64>, Vec<f64>, Vec<String>, Vec<f64>, Vec<f64>) = Default::default();
        let mut subj: (Vec<i64>, Vec<f64>, Vec<f64>, Vec<String>, Vec<String>, Vec<String>) = Default::default();
        for &s in &sec.subjects {
            let p = participants
                .iter()
                .find(|p| p.subject == s)
                .ok_or_else(|| anyhow!("subject {s} is not in the participant table of {}", dir.display()))?;
            let data = load_half_cycle(&dir, s, &FigshareOptions::default())?;
            check_conventions(&data)?;
            let table = prepare(&data, sec.nodes)?;
            for r in &table.rows {
                t.0.push(s as i64);
                t.1.push(r.node as i64);
                t.2.push(r.phase);
                t.3.push(r.variable.clone());
                t.4.push(r.mean);
                t.5.push(r.var);
            }
            subj.0.push(s as i64);
            subj.1.push(p.height_m);
            subj.2.push(p.mass_kg);
            subj.3.push(strike(p.foot_strike_right_35));
            subj.4.push(strike(p.foot_strike_left_35));
            // Paths relative to the data folder, so the table does not depend on where the data live.
            let rel = |p: &std::path::Path| p.strip_prefix(&dir).unwrap_or(p).display().to_string();
            subj.5.push(match &data.source {
                TrackingSource::TrackingCsv { path } => format!("tracking csv {}", rel(path)),
                TrackingSource::Figshare { processed, forces, n_steps } => {
                    format!("figshare {} + {} ({n_steps} steps)", rel(processed), rel(forces))
                }
            });
        }
        let tt = Table::new()
            .with("subject", t.0)
            .with("node", t.1)
            .with("phase", t.2)
            .with("variable", t.3)
            .with("mean", t.4)
            .with("var", t.5)
            .with_meta("units", "angles rad (MODEL.md 3.2 conventions), GRF in body weights")
            .with_meta("nodes", sec.nodes.to_string())
            .with_meta(
                "preparation",
                "mirrored periodic interpolation, variance floor after resampling (MODEL.md 8.4)",
            );
        ctx.out.write_table("tracking", &tt)?;
        let st = Table::new()
            .with("subject", subj.0)
            .with("height_m", subj.1)
            .with("mass_kg", subj.2)
            .with("foot_strike_right", subj.3)
            .with("foot_strike_left", subj.4)
            .with("source", subj.5);
        ctx.out.write_table("subjects", &st)?;
        ctx.note("subjects", sec.subjects.len());
        Ok(())
    }
}

/// Participants of the tracked subjects, from the tracking artifact.
pub fn participants(tracking: &Artifact) -> Result<Vec<Participant>> {
    let t = tracking.table("subjects")?;
    let parse = |s: &str| FootStrike::parse(s).map_err(|e| anyhow!(e));
    (0..t.n_rows())
        .map(|i| {
            Ok(Participant {
                subject: t.i64("subject")?[i] as u32,
                age: None,
                height_m: t.f64("height_m")?[i],
                mass_kg: t.f64("mass_kg")?[i],
                gender: None,
                foot_strike_right_35: parse(&t.str("foot_strike_right")?[i])?,
                foot_strike_left_35: parse(&t.str("foot_strike_left")?[i])?,
            })
        })
        .collect()
}

/// Stage `cohort`.
pub struct Cohort;

const MUSCLE_COLS: [&str; 17] = [
    "f_max",
    "l_opt",
    "width",
    "l_pee_slack",
    "l_see_slack",
    "l0",
    "arm_hip",
    "arm_knee",
    "arm_ankle",
    "ft",
    "k_pee",
    "u_max",
    "v_max",
    "t_act",
    "t_deact",
    "g_max",
    "a_rel",
];

fn muscle_values(m: &MuscleParams) -> [f64; 17] {
    [
        m.f_max,
        m.l_opt,
        m.width,
        m.l_pee_slack,
        m.l_see_slack,
        m.l0,
        m.arms[0],
        m.arms[1],
        m.arms[2],
        m.ft,
        m.k_pee,
        m.u_max,
        m.v_max,
        m.t_act,
        m.t_deact,
        m.g_max,
        m.a_rel,
    ]
}

impl Stage<super::StudyConfig> for Cohort {
    fn name(&self) -> &'static str {
        "cohort"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["tracking"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let sec = &config.cohort;
        let list = match sec.parameters.as_str() {
            "toolbox" => ParamList::Toolbox,
            "paper" => ParamList::Paper,
            o => return Err(ctx.study.key_error("cohort.parameters", format!("`{o}` (expected toolbox or paper)"))),
        };
        let see_rule = match sec.see_rule.as_str() {
            "toolbox" => SeeSlackRule::Toolbox,
            "paper" => SeeSlackRule::Paper,
            o => return Err(ctx.study.key_error("cohort.see_rule", format!("`{o}` (expected toolbox or paper)"))),
        };
        let opts = CohortOptions {
            seed: sec.seed,
            n_random: sec.randomized_per_subject,
            params: list,
            see_rule,
            rel_sd: sec.relative_sd,
            ..CohortOptions::default()
        };
        let parts = participants(ctx.input("tracking")?)?;
        let c = build_cohort(&parts, &ModelDefaults::builtin(), &opts)?;
        let r = &c.runners;
        let rt = Table::new()
            .with("runner", r.iter().map(|x| x.runner.clone()).collect::<Vec<_>>())
            .with("subject", r.iter().map(|x| x.subject as i64).collect::<Vec<_>>())
            .with("model_index", r.iter().map(|x| x.model_index as i64).collect::<Vec<_>>())
            .with("height_m", r.iter().map(|x| x.height_m).collect::<Vec<_>>())
            .with("mass_kg", r.iter().map(|x| x.mass_kg).collect::<Vec<_>>())
            .with("foot_strike_right", r.iter().map(|x| strike(x.foot_strike_right)).collect::<Vec<_>>())
            .with("foot_strike_left", r.iter().map(|x| strike(x.foot_strike_left)).collect::<Vec<_>>())
            .with("seed", r.iter().map(|x| x.seed.clone()).collect::<Vec<_>>())
            .with("redraws", r.iter().map(|x| x.redraws as i64).collect::<Vec<_>>());
        ctx.out.write_table("runners", &rt)?;
        let mut mt = Table::new()
            .with("runner", c.muscles.iter().map(|m| m.runner.clone()).collect::<Vec<_>>())
            .with("muscle", c.muscles.iter().map(|m| m.muscle.clone()).collect::<Vec<_>>());
        let params: Vec<MuscleParams> = c.muscles.iter().map(|m| m.to_params()).collect();
        for (k, name) in MUSCLE_COLS.iter().enumerate() {
            mt.push(name, params.iter().map(|p| muscle_values(p)[k]).collect::<Vec<_>>());
        }
        mt.push("k_see", params.iter().map(|p| p.k_see()).collect::<Vec<_>>());
        mt.push("muscle_mass", params.iter().map(|p| p.mass()).collect::<Vec<_>>());
        let mt = mt.with_meta("units", "MODEL.md 1 and 5.6 (N, m, L_opt, s); derived k_see, muscle_mass recomputed");
        ctx.out.write_table("muscles", &mt)?;
        let s = &c.segments;
        let st = Table::new()
            .with("runner", s.iter().map(|x| x.runner.clone()).collect::<Vec<_>>())
            .with("segment", s.iter().map(|x| x.segment.clone()).collect::<Vec<_>>())
            .with("mass", s.iter().map(|x| x.mass).collect::<Vec<_>>())
            .with("inertia", s.iter().map(|x| x.inertia).collect::<Vec<_>>())
            .with("com_x", s.iter().map(|x| x.com_x).collect::<Vec<_>>())
            .with("com_y", s.iter().map(|x| x.com_y).collect::<Vec<_>>())
            .with("length", s.iter().map(|x| x.length).collect::<Vec<_>>());
        ctx.out.write_table("segments", &st)?;
        ctx.note("runners", r.len());
        Ok(())
    }
}

/// Right-leg muscle parameters of every runner, from the cohort artifact.
pub fn muscles_by_runner(cohort: &Artifact) -> Result<BTreeMap<String, Vec<MuscleParams>>> {
    let t = cohort.table("muscles")?;
    let cols: Vec<&[f64]> = MUSCLE_COLS.iter().map(|c| t.f64(c)).collect::<Result<_>>()?;
    let mut out: BTreeMap<String, Vec<MuscleParams>> = BTreeMap::new();
    for (i, (runner, muscle)) in t.str("runner")?.iter().zip(t.str("muscle")?).enumerate() {
        let v: Vec<f64> = cols.iter().map(|c| c[i]).collect();
        out.entry(runner.clone()).or_default().push(MuscleParams {
            name: muscle.clone(),
            f_max: v[0],
            l_opt: v[1],
            width: v[2],
            l_pee_slack: v[3],
            l_see_slack: v[4],
            l0: v[5],
            arms: [v[6], v[7], v[8]],
            ft: v[9],
            k_pee: v[10],
            u_max: v[11],
            v_max: v[12],
            t_act: v[13],
            t_deact: v[14],
            g_max: v[15],
            a_rel: v[16],
        });
    }
    for (r, m) in &out {
        anyhow::ensure!(m.len() == 8, "runner {r} has {} muscles in the cohort table", m.len());
    }
    Ok(out)
}

/// A runner's row of the cohort's runners table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunnerRow {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub height_m: f64,
    pub mass_kg: f64,
    pub foot_strike_right: String,
}

/// All runners of the cohort artifact, in table order.
pub fn runners(cohort: &Artifact) -> Result<Vec<RunnerRow>> {
    let t = cohort.table("runners").context("cohort artifact")?;
    (0..t.n_rows())
        .map(|i| {
            Ok(RunnerRow {
                runner: t.str("runner")?[i].clone(),
                subject: t.i64("subject")?[i],
                model_index: t.i64("model_index")?[i],
                height_m: t.f64("height_m")?[i],
                mass_kg: t.f64("mass_kg")?[i],
                foot_strike_right: t.str("foot_strike_right")?[i].clone(),
            })
        })
        .collect()
}
