//! The design stage's tables (issue 14): one row type per table, shared by the
//! stage that writes them and the report section that reads them.

use super::{DesignParameter, OuterMethod, Stop};
use crate::model::parametric::N_CONTACT_PARAMS;
use serde::{Deserialize, Serialize};

/// One row of `history`: an evaluated design (start, accepted step or rejected
/// trial), with the full P Eq. 1 vector of the design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryRow {
    /// Evaluation number (0 = start), in the order the loop asked for them.
    pub evaluation: i64,
    /// Outer iteration (0 = start).
    pub iteration: i64,
    pub rf_alpha1: f64,
    pub rf_alpha2: f64,
    pub rf_alpha3: f64,
    pub rf_beta: f64,
    pub ff_alpha1: f64,
    pub ff_alpha2: f64,
    pub ff_alpha3: f64,
    pub ff_beta: f64,
    /// Cohort-mean E_met [J/(kg m)] (NaN: not admissible, not solved; +∞: a solve failed).
    pub mean_e_met: f64,
    /// Relative projected-gradient norm (accepted designs only, else NaN).
    pub projected_gradient: f64,
    /// Solve items behind this evaluation (the runners' solves and, at an accepted
    /// design, the difference solves of a runner without IFT gradient; at the start
    /// the solve stage's items; 0 for a design rejected before solving).
    pub solves: i64,
    /// Their solve time, from their records [s].
    pub seconds: f64,
    pub accepted: bool,
    pub static_deformation_mm: f64,
}

impl HistoryRow {
    /// The P Eq. 1 vector ([`crate::model::parametric::CONTACT_PARAM_NAMES`] order).
    pub fn parameters(&self) -> [f64; N_CONTACT_PARAMS] {
        [
            self.rf_alpha1,
            self.rf_alpha2,
            self.rf_alpha3,
            self.rf_beta,
            self.ff_alpha1,
            self.ff_alpha2,
            self.ff_alpha3,
            self.ff_beta,
        ]
    }
}

/// One row of `gradients`: at an accepted design, one design variable x = p / p_ref
/// and d mean E_met / dx.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GradientRow {
    pub evaluation: i64,
    pub iteration: i64,
    pub parameter: DesignParameter,
    pub x: f64,
    pub gradient: f64,
}

/// One row of `optimum`: a parameter at the reference and at the optimum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimumRow {
    pub parameter: String,
    pub designed: bool,
    pub reference: f64,
    pub optimum: f64,
    pub ratio: f64,
    /// d mean E_met / dp at the optimum (designed parameters).
    pub gradient: f64,
}

/// One row of `verification`: per runner, and a last row "mean" for the cohort.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerificationRow {
    pub runner: String,
    /// E_met of the design loop's last accepted iterate.
    pub predicted_e_met: f64,
    /// E_met of the optimum solved as a material (chain from the generic solution).
    pub verified_e_met: f64,
    /// (verified − predicted) / predicted.
    pub relative_gap: f64,
    pub success: bool,
    pub item_key: String,
}

/// Facts of the run (`design.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignSummary {
    /// The outer loop's method (absent in artifacts written before it was a choice:
    /// those ran the projected gradient).
    #[serde(default = "projected_gradient")]
    pub method: OuterMethod,
    pub stop: Stop,
    pub iterations: usize,
    pub start_e_met: f64,
    pub optimum_e_met: f64,
    pub verified_e_met: f64,
    /// Solves run by the run that built the artifact (0 when all were in the store).
    pub solves: usize,
    /// Runners whose gradient came from finite differences (singular K), per accepted design.
    pub fd_gradients: usize,
    pub static_load_n: f64,
    pub seconds: f64,
}

fn projected_gradient() -> OuterMethod {
    OuterMethod::ProjectedGradient
}
