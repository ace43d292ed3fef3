//! Stage `report`: the study's findings as HTML and Markdown with SVG figures
//! (Table 2-like fit, Table 3-like muscle table, Figs. 5, 7, 8, convergence),
//! built only from artifacts and naming the artifact keys behind every number.
//! The sections are `crate::report::sections`; this file gathers the artifacts,
//! reads their tables and writes the document and figure files.

use super::StudyConfig;
use super::fit_contact::fitted_parameters;
use super::fit_contact::parameter_rows;
use super::sensitivity::ElasticityRow;
use super::solve::ContactSource;
use super::solve::SolveRecord;
use super::solve::inputs::{LawOrigin, contact_parameters, law_origin};
use super::solve::item::{ItemOutputs, Solution, read_solution};
use super::solve::record::{SolveRow, TimingRow};
use super::statistics::MUSCLE_QUANTITIES;
use super::tracking::signal_rows;
use crate::contact::Eq1Params;
use crate::ingest::recording::Material;
use crate::metabolics::curves::CurveRow;
use crate::model::multibody::Multibody;
use crate::model::params::ModelDefaults;
use crate::pipeline::Store;
use crate::pipeline::{RunCtx, Stage};
use crate::report::animation::{AnimationOptions, StrideMotion, SubjectStride, motion_section};
use crate::report::doc::Document;
use crate::report::sections::{
    Fig8Inputs, FitSummary, MaterialLaw, MaterialsInputs, MidsoleInputs, Section, SolveSummary, TrackedPoint,
    comparisons_section, convergence_section, fig7_section, fig8_section, headline, headline_section,
    local_minima_section, materials_section, midsole_section, provenance_section, sensitivity_section, table3_section,
};
use crate::stats::multistart::{MultistartRow, SpreadRow};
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

impl ReportSection {
    /// Range: `main_w` finite and > 0 (like every W).
    pub fn validate(&self) -> Result<(), super::Invalid> {
        super::positive("main_w", self.main_w)
    }
}

/// The last component of a path, for tables.
fn file_name(p: &std::path::Path) -> String {
    p.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default()
}

/// The study's W nearest to the configured main W.
fn nearest_w(ws: &[f64], main_w: f64) -> f64 {
    ws.iter().copied().min_by(|a, b| (a - main_w).abs().total_cmp(&(b - main_w).abs())).unwrap_or(main_w)
}

/// One solve item loaded for the stride animation.
struct LoadedStride {
    key: String,
    record: SolveRecord,
    solution: Solution,
    outputs: ItemOutputs,
}

/// Per tracked subject, the solve items of its default runner (model 0) at `w`, at
/// most two: the study's reference material and the first other one. Until the
/// materials carry a reference flag (issue 13) the reference is the last material of
/// the solve order (`[solve] materials`, today control, P's baseline), and the other
/// is the first.
fn default_runner_strides(
    store: &Store,
    solves: &[SolveRow],
    reference: &Material,
    w: f64,
) -> Result<Vec<(i64, Vec<LoadedStride>)>> {
    let mut by_subject: std::collections::BTreeMap<i64, Vec<&SolveRow>> = Default::default();
    for r in solves.iter().filter(|r| r.model_index == 0 && r.w == w) {
        by_subject.entry(r.subject).or_default().push(r);
    }
    let mut out = Vec::new();
    for (subject, rows) in by_subject {
        // The reference beside the first other material of the study.
        let reference_row = rows.iter().find(|r| &r.material == reference);
        let other = rows.iter().find(|r| &r.material != reference);
        let picked: Vec<&SolveRow> = reference_row.into_iter().chain(other).copied().collect();
        if picked.is_empty() {
            continue;
        }
        let mut loaded = Vec::new();
        for r in picked {
            let a = store
                .lookup("solve", true, &r.item_key)?
                .with_context(|| format!("solve item {} is missing or failed hash verification", r.item_key))?;
            loaded.push(LoadedStride {
                key: r.item_key.clone(),
                record: a.json("record")?,
                solution: read_solution(&a.table("solution")?)?,
                outputs: ItemOutputs::from_table(&a.table("outputs")?)?,
            });
        }
        out.push((subject, loaded));
    }
    Ok(out)
}

/// The animation's view of the loaded items (the runner's model from its record).
fn stride_views(strides: &[(i64, Vec<LoadedStride>)]) -> Vec<SubjectStride<'_>> {
    let defaults = ModelDefaults::builtin();
    strides
        .iter()
        .filter_map(|(subject, items)| {
            let first = items.first()?;
            let panels = items
                .iter()
                .map(|it| {
                    let rec = &it.record;
                    // kinematics need segments and contact points only: no muscles
                    let params =
                        defaults.instantiate(rec.height, rec.body_mass, vec![], rec.contact_rf, rec.contact_ff);
                    let model = Multibody::new(&params);
                    let excluded = if rec.success { "" } else { " (excluded: failed checks)" };
                    StrideMotion {
                        label: format!("{}{excluded}", rec.material),
                        body_weight: rec.body_mass * model.gravity,
                        model,
                        half: &it.solution.x,
                        duration: it.solution.duration,
                        grf: std::array::from_fn(|f| {
                            [it.outputs.feet[f][0].as_slice(), it.outputs.feet[f][1].as_slice()]
                        }),
                        cop_x: std::array::from_fn(|f| it.outputs.feet[f][2].as_slice()),
                    }
                })
                .collect();
            Some(SubjectStride {
                subject: *subject,
                runner: first.record.runner.clone(),
                w: first.record.w,
                panels,
                item_keys: items.iter().map(|it| it.key.clone()).collect(),
            })
        })
        .collect()
}

pub struct Report;

impl Stage<StudyConfig> for Report {
    fn name(&self) -> &'static str {
        "report"
    }
    fn version(&self) -> &'static str {
        "10"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["fit_contact", "tracking", "solve", "sensitivity", "metabolics", "design", "statistics"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &StudyConfig) -> Result<()> {
        let fit = ctx.input("fit_contact")?.clone();
        let tracking = ctx.input("tracking")?.clone();
        let solve = ctx.input("solve")?.clone();
        let met = ctx.input("metabolics")?.clone();
        let st = ctx.input("statistics")?.clone();
        let sens = ctx.input("sensitivity")?.clone();
        let elasticities: Vec<ElasticityRow> = sens.table("elasticities")?.rows()?;
        let tests: Vec<TestRow> = st.table("tests")?.rows()?;
        let mut ws: Vec<f64> = tests.iter().map(|t| t.w).collect();
        ws.sort_by(|a, b| a.total_cmp(b));
        ws.dedup();
        let main_w = nearest_w(&ws, config.report.main_w);
        let deltas = read_deltas(&st.table("deltas")?)?;
        let groups: Vec<GroupRow> = st.table("groups")?.rows()?;
        let muscle_rows: Vec<MuscleTableRow> = st.table("muscle_table")?.rows()?;
        let curves: Vec<CurveRow> = met.table("curves")?.rows()?;
        // Multi-start studies only (`[solve] starts` > 1): the local minima tables.
        let (spreads, multistart): (Vec<SpreadRow>, Vec<MultistartRow>) = if config.solve.starts > 1 {
            (st.table("start_spread")?.rows()?, st.table("multistart")?.rows()?)
        } else {
            (Vec::new(), Vec::new())
        };
        let summary: serde_json::Value = fit.json("summary")?;
        let fits: Vec<FitSummary> = parameter_rows(&fit)?
            .iter()
            .map(|p| FitSummary {
                material: p.material.clone(),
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
                material: s.material.clone(),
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
        let mut laws = Vec::new();
        for m in &config.solve.materials {
            let e = config.material(m)?;
            let (rf, ff) = contact_parameters(config.solve.contact, e, |m| fitted_parameters(&fit, m.as_str()))?;
            let source = match (law_origin(config.solve.contact, e), &e.instron_dir) {
                (LawOrigin::Explicit(_), _) => format!("catalogue [eq1] ({})", file_name(&e.file)),
                (LawOrigin::Fitted, Some(dir)) => format!("fit of the Instron recordings in {}", file_name(dir)),
                (LawOrigin::Fitted, None) => "–".into(),
            };
            laws.push(MaterialLaw { material: m.clone(), description: e.description.clone(), source, rf, ff });
        }
        let contact_note = format!(
            "Contact parameters used by the simulations: {} (`[solve] contact = \"{}\"`; per material in \"Materials compared\").",
            match config.solve.contact {
                ContactSource::Catalogue =>
                    "the catalogue's explicit Eq. 1 parameters where an entry has them, else this fit",
                ContactSource::Fitted => "this fit, for every material",
            },
            serde_json::to_value(config.solve.contact)?.as_str().unwrap_or_default()
        );
        let strides = default_runner_strides(ctx.store, &solves, &config.solve.reference, main_w)?;
        // Fig. 5 exists when something was fitted; a listed file must verify.
        let fig5 = |name: &str| -> Result<Option<Vec<u8>>> {
            if fit.manifest.outputs.iter().any(|o| o.file == name) {
                Ok(Some(fit.bytes(name).with_context(|| format!("fit_contact {name}"))?))
            } else {
                Ok(None)
            }
        };
        let sections: Vec<Section> = vec![
            crate::report::gaps::gaps_section(&summaries, curves.len(), &tests, config.report.main_w),
            headline_section(&tests, &st),
            materials_section(&MaterialsInputs {
                laws: &laws,
                reference: &config.solve.reference,
                tests: &tests,
                solves: &summaries,
                range_mm: 15.0,
                statistics: &st,
                solve: &solve,
            })?,
            comparisons_section(&tests, &st),
            fig8_section(&Fig8Inputs { deltas: &deltas, groups: &groups, ws: &ws, main_w, statistics: &st })?,
            table3_section(&muscle_rows, &MUSCLE_QUANTITIES, main_w, &st),
            fig7_section(&curves, &tracked, &config.solve.materials, main_w, &met)?,
            motion_section(&stride_views(&strides), &AnimationOptions::default())?,
            midsole_section(MidsoleInputs {
                fits: &fits,
                summary: &summary,
                contact_note,
                fig5_svg: fig5("fig5.svg")?,
                fig5_png: fig5("fig5.png")?,
                fit: &fit,
            })?,
            local_minima_section(&spreads, &multistart, config.solve.tol, &st)?,
            sensitivity_section(&elasticities, &sens),
            convergence_section(&summaries, &solve),
            crate::report::design::design_section(ctx.input("design")?)?,
            provenance_section(&[&fit, &tracking, &solve, &sens, &met, &st]),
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
