//! Stage `report`: the study's findings as HTML and Markdown with SVG figures
//! (Table 2-like fit, Table 3-like muscle table, Figs. 5, 7, 8, convergence),
//! built only from artifacts and naming the artifact keys behind every number.
//! The sections are `crate::report::sections`; this file gathers the artifacts,
//! reads their tables and writes the document and figure files.

use super::StudyConfig;
use super::fit_contact::parameter_rows;
use super::solve::record::{SolveRow, TimingRow};
use super::statistics::MUSCLE_QUANTITIES;
use super::tracking::signal_rows;
use crate::contact::Eq1Params;
use crate::metabolics::curves::CurveRow;
use crate::pipeline::{RunCtx, Stage};
use crate::report::doc::Document;
use crate::report::sections::{
    Fig8Inputs, FitSummary, MidsoleInputs, Section, SolveSummary, TrackedPoint, comparisons_section,
    convergence_section, fig7_section, fig8_section, headline, headline_section, midsole_section, provenance_section,
    table3_section,
};
use crate::stats::results::{GroupRow, MuscleTableRow, TestRow, read_deltas};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

/// `[report]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReportSection {
    /// W of the per-muscle table and of Fig. 7 (the paper's main results use W = 100);
    /// the nearest W of the study is used if it is absent.
    pub main_w: f64,
}

impl Default for ReportSection {
    fn default() -> Self {
        ReportSection { main_w: 100.0 }
    }
}

/// The study's W nearest to the configured main W.
fn nearest_w(ws: &[f64], main_w: f64) -> f64 {
    ws.iter().copied().min_by(|a, b| (a - main_w).abs().total_cmp(&(b - main_w).abs())).unwrap_or(main_w)
}

pub struct Report;

impl Stage<StudyConfig> for Report {
    fn name(&self) -> &'static str {
        "report"
    }
    fn version(&self) -> &'static str {
        "4"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["fit_contact", "tracking", "solve", "metabolics", "statistics"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &StudyConfig) -> Result<()> {
        let fit = ctx.input("fit_contact")?.clone();
        let tracking = ctx.input("tracking")?.clone();
        let solve = ctx.input("solve")?.clone();
        let met = ctx.input("metabolics")?.clone();
        let st = ctx.input("statistics")?.clone();
        let tests: Vec<TestRow> = st.table("tests")?.rows()?;
        let mut ws: Vec<f64> = tests.iter().map(|t| t.w).collect();
        ws.sort_by(|a, b| a.total_cmp(b));
        ws.dedup();
        let main_w = nearest_w(&ws, config.report.main_w);
        let deltas = read_deltas(&st.table("deltas")?)?;
        let groups: Vec<GroupRow> = st.table("groups")?.rows()?;
        let muscle_rows: Vec<MuscleTableRow> = st.table("muscle_table")?.rows()?;
        let curves: Vec<CurveRow> = met.table("curves")?.rows()?;
        let summary: serde_json::Value = fit.json("summary")?;
        let fits: Vec<FitSummary> = parameter_rows(&fit)?
            .iter()
            .map(|p| FitSummary {
                material: p.material,
                region: p.region,
                r2: p.r2,
                params: p.params(),
                se: Eq1Params { alpha1: p.se_alpha1, alpha2: p.se_alpha2, alpha3: p.se_alpha3, beta: p.se_beta },
                rms_n: p.rms_n,
            })
            .collect();
        let signals = signal_rows(&tracking)?;
        let tracked: Vec<TrackedPoint> = signals
            .iter()
            .map(|s| TrackedPoint { variable: &s.variable, node: s.node, mean: s.mean, var: s.var })
            .collect();
        let solves: Vec<SolveRow> = solve.table("solves")?.rows()?;
        let timings: Vec<TimingRow> = solve.table("timings")?.rows()?;
        anyhow::ensure!(
            solves.len() == timings.len(),
            "solves and timings tables of {} differ in length",
            solve.manifest.key
        );
        let summaries: Vec<SolveSummary> = solves
            .iter()
            .zip(&timings)
            .map(|(s, t)| SolveSummary {
                item: &s.item,
                item_key: &s.item_key,
                material: s.material,
                w: s.w,
                status: &s.status,
                success: s.success,
                iterations: s.iterations,
                attempts: s.attempts,
                polish_iterations: s.polish_iterations,
                wall_s: t.wall_s,
                issues: &s.issues,
                flags: &s.flags,
            })
            .collect();
        let sections: Vec<Section> = vec![
            crate::report::gaps::gaps_section(&summaries, curves.len(), &tests, config.report.main_w),
            headline_section(&tests, &st),
            comparisons_section(&tests, &st),
            fig8_section(&Fig8Inputs { deltas: &deltas, groups: &groups, ws: &ws, main_w, statistics: &st })?,
            table3_section(&muscle_rows, &MUSCLE_QUANTITIES, main_w, &st),
            fig7_section(&curves, &tracked, main_w, &met)?,
            midsole_section(MidsoleInputs {
                fits: &fits,
                summary: &summary,
                contact_fitted: config.solve.contact == super::solve::ContactSource::Fitted,
                fig5_svg: fit.bytes("fig5.svg").context("fit_contact fig5.svg")?,
                fig5_png: fit.bytes("fig5.png").context("fit_contact fig5.png")?,
                fit: &fit,
            })?,
            convergence_section(&summaries, &solve),
            provenance_section(&[&fit, &tracking, &solve, &met, &st]),
        ];
        let mut d = Document::new(&format!("midsole study report: {}", ctx.study.name));
        for s in sections {
            for (name, bytes) in &s.files {
                ctx.out.write_bytes(name, bytes, None)?;
            }
            d.blocks.extend(s.blocks);
        }
        ctx.out.write_bytes("report.html", d.to_html().as_bytes(), None)?;
        ctx.out.write_bytes("report.md", d.to_markdown().as_bytes(), None)?;
        ctx.note("headline", headline(&tests));
        Ok(())
    }
}
