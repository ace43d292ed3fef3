//! cohort (see docs/ARCHITECTURE.md): the virtual runners of the study (MODEL.md 9).
//!
//! Per tracked subject one model with the default muscle parameters (model index 0)
//! and K models with randomised muscle parameters (indices 1..=K, K = 9 [PAPER]).
//! Segments are Winter-scaled from the subject's height and mass (MODEL.md 4.1,
//! [`ModelDefaults::segments`]); muscle parameters are not scaled (MODEL.md 4.1).
//!
//! Every runner draws from its own random stream, a ChaCha20 generator seeded with
//! SHA-256(study seed, subject, model index) ([`runner_seed`]), so a runner's
//! parameters depend on nothing else: adding subjects or raising K leaves existing
//! runners unchanged, and SOFT/CONTROL and all W share identical runners (MODEL.md 9
//! [PROPOSAL]).

pub mod design;

use crate::ingest::fukuchi::{FootStrike, Participant};
use crate::model::{ModelDefaults, MuscleParams};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Which muscle parameters are randomised (MODEL.md 9 [CONFLICT]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ParamList {
    /// [TOOLBOX] `getRandomParticipant`: F_max, L_opt, w, L_0, the three moment arms,
    /// k_PEE, u_max, V_max, T_act, T_deact, G_max, A_rel (14 per muscle).
    Toolbox,
    /// [PAPER] wording: F_max, L_opt, L_0 and the moment arms.
    Paper,
}

/// How the SEE slack length follows a drawn L_0 (MODEL.md 9 [CONFLICT]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SeeSlackRule {
    /// [TOOLBOX]: keep L_0 − L_SEE,slack, i.e. L_SEE,new = L_SEE,def + (L_0,new − L_0,def).
    Toolbox,
    /// [PAPER]: keep L_SEE,slack / L_0, i.e. L_SEE,new = L_SEE,def · L_0,new / L_0,def.
    Paper,
}

/// Options of the cohort. Default: toolbox parameter list and toolbox SEE rule — the
/// MODEL.md 9 [PROPOSAL], because the toolbox routine is documented as the one used
/// for this study, whereas the paper's sentence may be a summary; the paper variant is
/// kept for the sensitivity run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CohortOptions {
    /// Study seed; with (subject, model index) it determines each runner's stream.
    pub seed: u64,
    /// Randomised models per subject K (MODEL.md 9: 9).
    pub randomized_per_subject: usize,
    pub params: ParamList,
    pub see_rule: SeeSlackRule,
    /// SD of each draw relative to |default| (MODEL.md 9: 10 %).
    pub relative_sd: f64,
    /// Give up after this many rejected draws of one model.
    pub max_redraws: u32,
}

impl Default for CohortOptions {
    fn default() -> Self {
        Self {
            seed: 2019,
            randomized_per_subject: 9,
            params: ParamList::Toolbox,
            see_rule: SeeSlackRule::Toolbox,
            relative_sd: 0.1,
            max_redraws: 1000,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CohortError {
    #[error("runner {runner}: no valid muscle parameter set after {redraws} draws")]
    TooManyRedraws { runner: String, redraws: u32 },
    #[error("invalid cohort option: {0}")]
    Options(String),
    #[error("subject {0} listed twice")]
    DuplicateSubject(u32),
}

/// A drawn scalar of [`MuscleParams`]: the randomisable fields (MODEL.md 9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Param {
    FMax,
    LOpt,
    Width,
    L0,
    ArmHip,
    ArmKnee,
    ArmAnkle,
    KPee,
    UMax,
    VMax,
    TAct,
    TDeact,
    GMax,
    ARel,
}

impl Param {
    /// Mutable access to this field of a muscle.
    pub fn field(self, m: &mut MuscleParams) -> &mut f64 {
        match self {
            Self::FMax => &mut m.f_max,
            Self::LOpt => &mut m.l_opt,
            Self::Width => &mut m.width,
            Self::L0 => &mut m.l0,
            Self::ArmHip => &mut m.arms[0],
            Self::ArmKnee => &mut m.arms[1],
            Self::ArmAnkle => &mut m.arms[2],
            Self::KPee => &mut m.k_pee,
            Self::UMax => &mut m.u_max,
            Self::VMax => &mut m.v_max,
            Self::TAct => &mut m.t_act,
            Self::TDeact => &mut m.t_deact,
            Self::GMax => &mut m.g_max,
            Self::ARel => &mut m.a_rel,
        }
    }
    /// Value of this field.
    pub fn get(self, m: &MuscleParams) -> f64 {
        match self {
            Self::FMax => m.f_max,
            Self::LOpt => m.l_opt,
            Self::Width => m.width,
            Self::L0 => m.l0,
            Self::ArmHip => m.arms[0],
            Self::ArmKnee => m.arms[1],
            Self::ArmAnkle => m.arms[2],
            Self::KPee => m.k_pee,
            Self::UMax => m.u_max,
            Self::VMax => m.v_max,
            Self::TAct => m.t_act,
            Self::TDeact => m.t_deact,
            Self::GMax => m.g_max,
            Self::ARel => m.a_rel,
        }
    }
}

impl ParamList {
    /// The drawn parameters in draw order.
    pub fn params(self) -> &'static [Param] {
        use Param::*;
        match self {
            Self::Toolbox => {
                &[FMax, LOpt, Width, L0, ArmHip, ArmKnee, ArmAnkle, KPee, UMax, VMax, TAct, TDeact, GMax, ARel]
            }
            Self::Paper => &[FMax, LOpt, L0, ArmHip, ArmKnee, ArmAnkle],
        }
    }
}

/// Identity of a virtual runner: subject and model index (0 = default muscles).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RunnerId {
    pub subject: u32,
    pub model: u32,
}

impl std::fmt::Display for RunnerId {
    /// `S001-M00`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "S{:03}-M{:02}", self.subject, self.model)
    }
}

/// Seed of a runner's stream: SHA-256 over a domain tag, the study seed (u64 LE), the
/// subject (u32 LE) and the model index (u32 LE). Depends on nothing else.
pub fn runner_seed(study_seed: u64, id: RunnerId) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(b"midsole/cohort/runner/v1");
    h.update(study_seed.to_le_bytes());
    h.update(id.subject.to_le_bytes());
    h.update(id.model.to_le_bytes());
    h.finalize().into()
}

/// Draw one randomised muscle set (right leg; the left leg uses the same values,
/// MODEL.md 9) from `rng`. Each listed parameter of each muscle ~ Normal(default,
/// relative_sd·|default|), independently; zero defaults (moment arms at other joints) are
/// not drawn and stay zero. The SEE slack length follows L_0 by `see_rule`. A set with
/// a value of the wrong sign (including a derived L_SEE,slack ≤ 0) or T_deact < T_act
/// (c1 < 0, MODEL.md 5.4) is rejected and redrawn from the same stream (MODEL.md 9).
/// Returns the set and the number of rejected draws.
pub fn draw_muscles(
    defaults: &[MuscleParams],
    rng: &mut ChaCha20Rng,
    list: ParamList,
    see_rule: SeeSlackRule,
    relative_sd: f64,
    max_redraws: u32,
) -> Option<(Vec<MuscleParams>, u32)> {
    let std = Normal::new(0.0, 1.0).ok()?;
    let mut out = defaults.to_vec();
    for redraws in 0..=max_redraws {
        let mut ok = true;
        for (m, d) in out.iter_mut().zip(defaults) {
            m.clone_from(d);
            for &p in list.params() {
                let def = p.get(d);
                if def == 0.0 {
                    continue;
                }
                let v = def + relative_sd * def.abs() * std.sample(rng);
                ok &= v.signum() == def.signum() && v != 0.0;
                *p.field(m) = v;
            }
            m.l_see_slack = match see_rule {
                SeeSlackRule::Toolbox => d.l_see_slack + (m.l0 - d.l0),
                SeeSlackRule::Paper => d.l_see_slack * m.l0 / d.l0,
            };
            ok &= m.l_see_slack > 0.0 && m.t_deact >= m.t_act;
        }
        if ok {
            return Some((out, redraws));
        }
    }
    None
}

/// One runner of the cohort (the runners table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Runner {
    /// `S001-M00`.
    pub runner: String,
    pub subject: u32,
    pub model_index: u32,
    pub height_m: f64,
    pub mass_kg: f64,
    pub foot_strike_right: Option<FootStrike>,
    pub foot_strike_left: Option<FootStrike>,
    /// Hex of the 32-byte stream seed ([`runner_seed`]); unused for model 0.
    pub seed: String,
    /// Rejected draws before the accepted one (0 for model 0).
    pub redraws: u32,
}

/// Muscle parameters of one muscle of one runner (right-leg name; the left muscle is
/// identical). The derived constants (k_SEE, c1–c3, mass) are the methods of
/// [`MuscleParams`] (MODEL.md 5.2, 5.4, 10.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunnerMuscle {
    pub runner: String,
    pub params: MuscleParams,
}

/// Winter-scaled segment of one runner (MODEL.md 4.1); identical for left and right.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunnerSegment {
    pub runner: String,
    /// `hat`, `thigh`, `shank`, `foot`.
    pub segment: String,
    pub mass: f64,
    pub inertia: f64,
    pub com_x: f64,
    pub com_y: f64,
    pub length: f64,
}

/// Segment names in [`ModelDefaults::segments`] order.
pub const SEGMENT_NAMES: [&str; 4] = ["hat", "thigh", "shank", "foot"];

/// The cohort: runners, per-runner muscles (8 rows each, MODEL.md 3.5 order) and
/// segments (4 rows each). Runners are ordered by subject, then model index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cohort {
    pub options: CohortOptions,
    pub runners: Vec<Runner>,
    pub muscles: Vec<RunnerMuscle>,
    pub segments: Vec<RunnerSegment>,
}

impl Cohort {
    /// The muscle set of a runner (right-leg order), or None for an unknown id.
    pub fn muscles_of(&self, runner: &str) -> Option<Vec<MuscleParams>> {
        let v: Vec<MuscleParams> =
            self.muscles.iter().filter(|m| m.runner == runner).map(|m| m.params.clone()).collect();
        (!v.is_empty()).then_some(v)
    }
}

/// Muscle set of one runner: the defaults for model 0, else a draw from the runner's
/// own stream. Returns (muscles, seed, redraws).
pub fn runner_muscles(
    defaults: &[MuscleParams],
    id: RunnerId,
    opts: &CohortOptions,
) -> Result<(Vec<MuscleParams>, [u8; 32], u32), CohortError> {
    let seed = runner_seed(opts.seed, id);
    if id.model == 0 {
        return Ok((defaults.to_vec(), seed, 0));
    }
    let mut rng = ChaCha20Rng::from_seed(seed);
    draw_muscles(defaults, &mut rng, opts.params, opts.see_rule, opts.relative_sd, opts.max_redraws)
        .map(|(m, r)| (m, seed, r))
        .ok_or(CohortError::TooManyRedraws { runner: id.to_string(), redraws: opts.max_redraws })
}

/// Build the cohort for the given participants (MODEL.md 9): per participant models
/// 0..=K with Winter-scaled segments from its height and mass and default (model 0) or
/// randomised muscles.
pub fn build_cohort(
    participants: &[Participant],
    defaults: &ModelDefaults,
    opts: &CohortOptions,
) -> Result<Cohort, CohortError> {
    if !(opts.relative_sd.is_finite() && opts.relative_sd >= 0.0) {
        return Err(CohortError::Options(format!("relative_sd = {} must be a non-negative number", opts.relative_sd)));
    }
    let model_count = u32::try_from(opts.randomized_per_subject).ok().and_then(|k| k.checked_add(1));
    let Some(model_count) = model_count.filter(|&c| c <= 100) else {
        return Err(CohortError::Options(format!(
            "randomized_per_subject = {} must be at most 99 (model index has two digits)",
            opts.randomized_per_subject
        )));
    };
    let mut subjects: Vec<&Participant> = participants.iter().collect();
    subjects.sort_by_key(|p| p.subject);
    if let Some(w) = subjects.windows(2).find(|w| w[0].subject == w[1].subject) {
        return Err(CohortError::DuplicateSubject(w[0].subject));
    }
    let base = defaults.muscles();
    let n = subjects.len() * model_count as usize;
    let mut cohort = Cohort {
        options: opts.clone(),
        runners: Vec::with_capacity(n),
        muscles: Vec::with_capacity(n * base.len()),
        segments: Vec::with_capacity(n * 4),
    };
    for p in subjects {
        let segs = defaults.segments(p.height_m, p.mass_kg);
        for model in 0..model_count {
            let id = RunnerId { subject: p.subject, model };
            let name = id.to_string();
            let (muscles, seed, redraws) = runner_muscles(&base, id, opts)?;
            cohort.runners.push(Runner {
                runner: name.clone(),
                subject: p.subject,
                model_index: model,
                height_m: p.height_m,
                mass_kg: p.mass_kg,
                foot_strike_right: p.foot_strike_right_35,
                foot_strike_left: p.foot_strike_left_35,
                seed: hex::encode(seed),
                redraws,
            });
            cohort.muscles.extend(muscles.into_iter().map(|params| RunnerMuscle { runner: name.clone(), params }));
            cohort.segments.extend(SEGMENT_NAMES.iter().zip(&segs).map(|(s, g)| RunnerSegment {
                runner: name.clone(),
                segment: s.to_string(),
                mass: g.mass,
                inertia: g.inertia,
                com_x: g.com[0],
                com_y: g.com[1],
                length: g.length,
            }));
        }
    }
    Ok(cohort)
}
