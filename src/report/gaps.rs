//! What the report cannot show. A study whose solves all failed (an iteration
//! limit too small, a bad weight) still gets a complete report; this section,
//! placed first, says which results are missing and why, instead of leaving empty
//! figures and NaN tables unexplained.

use super::doc::Document;
use super::sections::{Section, SolveSummary};
use crate::stats::results::TestRow;

/// The "Missing results" section, or an empty section when nothing is missing.
pub fn gaps_section(solves: &[SolveSummary<'_>], n_curve_rows: usize, tests: &[TestRow], main_w: f64) -> Section {
    let mut lines = Vec::new();
    let succeeded = solves.iter().filter(|s| s.success).count();
    if solves.is_empty() {
        lines.push("The study has no solves: no simulation results at all.".to_string());
    } else if succeeded == 0 {
        lines.push(format!(
            "No solve passed the checks ({} of {} failed; see Convergence for each status): there are no gait \
             curves (Fig. 7), no paired comparisons and no muscle table; the statistics are empty or undefined (–).",
            solves.len(),
            solves.len()
        ));
    } else if succeeded < solves.len() {
        lines.push(format!(
            "{} of {} solves failed their checks and are excluded with their pairs (see Convergence).",
            solves.len() - succeeded,
            solves.len()
        ));
    }
    if succeeded > 0 && n_curve_rows == 0 {
        lines.push("The metabolics stage produced no gait curves: Fig. 7 shows the tracked data only.".to_string());
    }
    let mut unpaired: Vec<f64> = tests.iter().filter(|t| t.n_pairs == 0).map(|t| t.w).collect();
    unpaired.dedup();
    if !unpaired.is_empty() && succeeded > 0 {
        let ws: Vec<String> = unpaired.iter().map(|w| format!("{w}")).collect();
        lines
            .push(format!("No valid SOFT/CONTROL pair at W = {}: those comparisons are undefined (–).", ws.join(", ")));
    }
    if !tests.is_empty() && !tests.iter().any(|t| t.w == main_w) {
        lines.push(format!("The report's main W = {main_w} was not solved; the nearest solved W is shown."));
    }
    let mut d = Document::default();
    if !lines.is_empty() {
        d.h(2, "Missing results");
        for l in &lines {
            d.p(l);
        }
    }
    Section { blocks: d.blocks, files: Vec::new() }
}
