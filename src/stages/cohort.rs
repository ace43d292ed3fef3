//! Stage `cohort`: the virtual runners of the study (MODEL.md 9) built from the
//! tracked subjects: runners, their muscle parameters and Winter-scaled segments.

use super::tracking::participants;
use crate::cohort::{CohortOptions, ParamList, RunnerSegment, SeeSlackRule, build_cohort};
use crate::ingest::fukuchi::FootStrike;
use crate::model::params::NMUS_LEG;
use crate::model::{ModelDefaults, MuscleParams};
use crate::pipeline::{Artifact, RunCtx, Stage, Table};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `[cohort]` (MODEL.md 9). The defaults are those of [`CohortOptions`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CohortSection {
    /// Study seed of the per-runner random streams.
    pub seed: u64,
    /// Randomized models per subject K (plus the default model).
    pub randomized_per_subject: usize,
    /// Randomized parameters: "toolbox" (14 per muscle) or "paper" (F_max, L_opt, L_0, moment arms).
    pub parameters: ParamList,
    /// SEE slack rule: "toolbox" (keep L_0 − L_SEE,slack) or "paper" (keep the ratio).
    pub see_rule: SeeSlackRule,
    /// SD of each draw relative to the default.
    pub relative_sd: f64,
}

impl Default for CohortSection {
    fn default() -> Self {
        let d = CohortOptions::default();
        CohortSection {
            seed: d.seed,
            randomized_per_subject: d.randomized_per_subject,
            parameters: d.params,
            see_rule: d.see_rule,
            relative_sd: d.relative_sd,
        }
    }
}

impl CohortSection {
    /// Ranges: `randomized_per_subject` in 0..=99 (the model index has two
    /// digits), `relative_sd` finite and ≥ 0.
    pub fn validate(&self) -> Result<(), super::Invalid> {
        if self.randomized_per_subject > 99 {
            return Err(super::Invalid::new(
                "randomized_per_subject",
                format!("{} must be at most 99 (the model index has two digits)", self.randomized_per_subject),
            ));
        }
        super::non_negative("relative_sd", self.relative_sd)
    }

    /// The cohort options of this section (the redraw limit is not a study setting).
    pub fn options(&self) -> CohortOptions {
        CohortOptions {
            seed: self.seed,
            randomized_per_subject: self.randomized_per_subject,
            params: self.parameters,
            see_rule: self.see_rule,
            relative_sd: self.relative_sd,
            ..CohortOptions::default()
        }
    }
}

/// A runner's row of the cohort's `runners` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunnerRow {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub height_m: f64,
    pub mass_kg: f64,
    /// [`FootStrike::name`] ("" = not recorded).
    pub foot_strike_right: String,
    pub foot_strike_left: String,
    /// Hex of the runner's stream seed ([`crate::cohort::runner_seed`]).
    pub seed: String,
    /// Rejected draws before the accepted one.
    pub redraws: i64,
}

/// One muscle of one runner (the `muscles` table): the [`MuscleParams`] fields
/// in their order (the three moment arms as `arm_hip`, `arm_knee`, `arm_ankle`),
/// then the derived k_SEE and muscle mass, recomputed by the model's methods and
/// stored for readers of the table (MODEL.md 1 and 5.6 units). This type and its
/// two conversions are the only place the fields are listed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuscleRow {
    pub runner: String,
    pub muscle: String,
    pub f_max: f64,
    pub l_opt: f64,
    pub width: f64,
    pub l_pee_slack: f64,
    pub l_see_slack: f64,
    pub l0: f64,
    pub arm_hip: f64,
    pub arm_knee: f64,
    pub arm_ankle: f64,
    pub ft: f64,
    pub k_pee: f64,
    pub u_max: f64,
    pub v_max: f64,
    pub t_act: f64,
    pub t_deact: f64,
    pub g_max: f64,
    pub a_rel: f64,
    /// [`MuscleParams::k_see`].
    pub k_see: f64,
    /// [`MuscleParams::mass`].
    pub muscle_mass: f64,
}

impl MuscleRow {
    pub fn new(runner: &str, m: &MuscleParams) -> Self {
        MuscleRow {
            runner: runner.into(),
            muscle: m.name.clone(),
            f_max: m.f_max,
            l_opt: m.l_opt,
            width: m.width,
            l_pee_slack: m.l_pee_slack,
            l_see_slack: m.l_see_slack,
            l0: m.l0,
            arm_hip: m.arms[0],
            arm_knee: m.arms[1],
            arm_ankle: m.arms[2],
            ft: m.ft,
            k_pee: m.k_pee,
            u_max: m.u_max,
            v_max: m.v_max,
            t_act: m.t_act,
            t_deact: m.t_deact,
            g_max: m.g_max,
            a_rel: m.a_rel,
            k_see: m.k_see(),
            muscle_mass: m.mass(),
        }
    }

    /// The model's parameters (the derived columns are recomputed by its methods).
    pub fn params(&self) -> MuscleParams {
        MuscleParams {
            name: self.muscle.clone(),
            f_max: self.f_max,
            l_opt: self.l_opt,
            width: self.width,
            l_pee_slack: self.l_pee_slack,
            l_see_slack: self.l_see_slack,
            l0: self.l0,
            arms: [self.arm_hip, self.arm_knee, self.arm_ankle],
            ft: self.ft,
            k_pee: self.k_pee,
            u_max: self.u_max,
            v_max: self.v_max,
            t_act: self.t_act,
            t_deact: self.t_deact,
            g_max: self.g_max,
            a_rel: self.a_rel,
        }
    }
}

/// Stage `cohort`.
pub struct Cohort;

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
        let parts = participants(ctx.input("tracking")?)?;
        let c = build_cohort(&parts, &ModelDefaults::builtin(), &config.cohort.options())?;
        let runners: Vec<RunnerRow> = c
            .runners
            .iter()
            .map(|x| RunnerRow {
                runner: x.runner.clone(),
                subject: x.subject as i64,
                model_index: x.model_index as i64,
                height_m: x.height_m,
                mass_kg: x.mass_kg,
                foot_strike_right: FootStrike::name(x.foot_strike_right).into(),
                foot_strike_left: FootStrike::name(x.foot_strike_left).into(),
                seed: x.seed.clone(),
                redraws: x.redraws as i64,
            })
            .collect();
        ctx.out.write_table("runners", &Table::from_rows(&runners)?)?;
        let muscles: Vec<MuscleRow> = c.muscles.iter().map(|m| MuscleRow::new(&m.runner, &m.params)).collect();
        let mt = Table::from_rows(&muscles)?
            .with_meta("units", "MODEL.md 1 and 5.6 (N, m, L_opt, s); derived k_see, muscle_mass recomputed");
        ctx.out.write_table("muscles", &mt)?;
        // The domain's segment type has exactly the table's scalar columns.
        ctx.out.write_table("segments", &Table::from_rows::<RunnerSegment>(&c.segments)?)?;
        ctx.note("runners", runners.len());
        Ok(())
    }
}

/// Right-leg muscle parameters of every runner, from the cohort artifact.
pub fn muscles_by_runner(cohort: &Artifact) -> Result<BTreeMap<String, Vec<MuscleParams>>> {
    let rows: Vec<MuscleRow> = cohort.table("muscles")?.rows()?;
    let mut out: BTreeMap<String, Vec<MuscleParams>> = BTreeMap::new();
    for r in &rows {
        out.entry(r.runner.clone()).or_default().push(r.params());
    }
    for (r, m) in &out {
        anyhow::ensure!(m.len() == NMUS_LEG, "runner {r} has {} muscles in the cohort table", m.len());
    }
    Ok(out)
}

/// All runners of the cohort artifact, in table order.
pub fn runners(cohort: &Artifact) -> Result<Vec<RunnerRow>> {
    cohort.table("runners").context("cohort artifact")?.rows()
}

/// The segments of every runner, from the cohort artifact.
pub fn segments(cohort: &Artifact) -> Result<Vec<RunnerSegment>> {
    cohort.table("segments")?.rows()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cohort::build_cohort;
    use crate::ingest::fukuchi::Participant;
    use crate::pipeline::table::assert_round_trip;

    fn cohort() -> crate::cohort::Cohort {
        let p = Participant {
            subject: 1,
            age: None,
            height_m: 1.8,
            mass_kg: 72.0,
            gender: None,
            foot_strike_right_35: Some(FootStrike::Rearfoot),
            foot_strike_left_35: None,
        };
        let opts = CohortOptions { randomized_per_subject: 2, ..CohortOptions::default() };
        build_cohort(&[p], &ModelDefaults::builtin(), &opts).unwrap()
    }

    #[test]
    fn muscles_table_round_trips_to_equal_muscle_params() {
        let c = cohort();
        let rows: Vec<MuscleRow> = c.muscles.iter().map(|m| MuscleRow::new(&m.runner, &m.params)).collect();
        assert_round_trip(&rows);
        let t = Table::from_rows(&rows).unwrap();
        let cols = [
            "runner",
            "muscle",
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
            "k_see",
            "muscle_mass",
        ];
        assert_eq!(t.names(), cols);
        // write → read → the same MuscleParams, bit for bit, and the derived columns are the methods'
        let back: Vec<MuscleRow> = t.rows().unwrap();
        for (r, m) in back.iter().zip(&c.muscles) {
            assert_eq!(r.params(), m.params);
            assert_eq!(r.runner, m.runner);
            assert_eq!(r.k_see.to_bits(), m.params.k_see().to_bits());
            assert_eq!(r.muscle_mass.to_bits(), m.params.mass().to_bits());
        }
        assert_eq!(back.len(), 3 * NMUS_LEG);
    }

    #[test]
    fn runners_and_segments_round_trip() {
        let c = cohort();
        let r = RunnerRow {
            runner: "S001-M01".into(),
            subject: 1,
            model_index: 1,
            height_m: 1.8,
            mass_kg: 72.0,
            foot_strike_right: "rearfoot".into(),
            foot_strike_left: String::new(),
            seed: c.runners[1].seed.clone(),
            redraws: 0,
        };
        assert_round_trip(std::slice::from_ref(&r));
        assert_eq!(
            Table::from_rows(&[r]).unwrap().names(),
            [
                "runner",
                "subject",
                "model_index",
                "height_m",
                "mass_kg",
                "foot_strike_right",
                "foot_strike_left",
                "seed",
                "redraws"
            ]
        );
        assert_round_trip(&c.segments);
        assert_eq!(
            Table::from_rows(&c.segments).unwrap().names(),
            ["runner", "segment", "mass", "inertia", "com_x", "com_y", "length"]
        );
    }

    #[test]
    fn section_keys_are_the_domain_enums_with_the_old_strings() {
        let s: CohortSection = toml::from_str("parameters = \"paper\"\nsee_rule = \"toolbox\"").unwrap();
        assert_eq!((s.parameters, s.see_rule, s.seed), (ParamList::Paper, SeeSlackRule::Toolbox, 2019));
        let v = serde_json::to_value(CohortSection::default()).unwrap();
        assert_eq!(v["parameters"], "toolbox");
        assert_eq!(v["see_rule"], "toolbox");
        assert!(toml::from_str::<CohortSection>("parameters = \"other\"").is_err());
    }
}
