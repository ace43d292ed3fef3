//! The sections of the study report, one function each, in document order. A
//! section turns typed artifact contents into document blocks and the figure
//! files it references; the `report` stage gathers the artifacts, calls these and
//! writes the files. Every section ends with the artifact its numbers come from.

use super::doc::{Block, Document};
use super::figures::{
    BandSeries, DATA, Interval, IntervalPlot, Panel, box_plot_svg, interval_plot_svg, material_color, panel_grid_svg,
};
use crate::contact::Eq1Params;
use crate::ingest::recording::{Material, Region};
use crate::metabolics::curves::{CurveRow, curve_labels};
use crate::model::parametric::{CONTACT_PARAM_LABELS, CONTACT_PARAM_NAMES};
use crate::model::params::MUSCLE_NAMES;
use crate::pipeline::Artifact;
use crate::stages::sensitivity::ElasticityRow;
use crate::stats::multistart::{MultistartRow, SpreadRow};
use crate::stats::results::{DeltaRow, GroupRow, Measure, MuscleTableRow, TestRow};
use crate::stats::summary;
use anyhow::Result;
use std::collections::BTreeMap;

/// Blocks of one section and the files (name, bytes) they reference, in order.
#[derive(Debug, Default)]
pub struct Section {
    pub blocks: Vec<Block>,
    pub files: Vec<(String, Vec<u8>)>,
}

impl Section {
    fn new(d: Document) -> Self {
        Section { blocks: d.blocks, files: Vec::new() }
    }
}

/// `x` with `d` decimals, "–" when not finite (the report's number format).
pub(super) fn f(x: f64, d: usize) -> String {
    if x.is_finite() { format!("{x:.d$}") } else { "–".into() }
}

fn p_fmt(p: f64) -> String {
    if !p.is_finite() {
        "–".into()
    } else if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

fn source(a: &Artifact, file: &str) -> String {
    format!(
        "Source: {}/{}/{file} (stage {}, key {})",
        a.manifest.stage, a.manifest.key, a.manifest.stage, a.manifest.key
    )
}

fn header<const N: usize>(cells: [&str; N]) -> Vec<String> {
    cells.map(String::from).to_vec()
}

/// The headline lines (ΔE_met per W) printed at the end of `make study`.
pub fn headline(tests: &[TestRow]) -> Vec<String> {
    tests
        .iter()
        .filter(|t| t.measure == Measure::EMet)
        .map(|t| {
            format!(
                "W = {}: ΔE_met = {} ± {} % ({} vs {}), one-tailed paired p = {}, {} of {} runners benefit{}",
                t.w,
                f(t.mean_delta_pct, 2),
                f(t.sd_delta_pct, 2),
                t.material.label(),
                t.reference.label(),
                p_fmt(t.p_lower),
                t.n_lower,
                t.n_pairs,
                if t.n_excluded > 0 {
                    format!(" ({} pairs excluded: failed solves)", t.n_excluded)
                } else {
                    String::new()
                }
            )
        })
        .collect()
}

/// "Headline": the [`headline`] lines.
pub fn headline_section(tests: &[TestRow], statistics: &Artifact) -> Section {
    let mut d = Document::default();
    d.h(2, "Headline");
    for h in headline(tests) {
        d.p(&h);
    }
    d.p(&source(statistics, "tests.parquet"));
    Section::new(d)
}

/// Relative changes and tests per W (P Eqs. 7–9, MODEL.md 10.4–10.5).
pub fn comparisons_section(tests: &[TestRow], statistics: &Artifact) -> Section {
    let mut d = Document::default();
    d.h(2, "Each material vs the reference per effort weight W");
    let rows = tests
        .iter()
        .map(|t| {
            vec![
                format!("{} vs {}", t.material.label(), t.reference.label()),
                format!("{}", t.w),
                t.measure.to_string(),
                t.n_pairs.to_string(),
                t.n_excluded.to_string(),
                format!("{} ± {}", f(t.mean_delta_pct, 2), f(t.sd_delta_pct, 2)),
                f(t.t, 3),
                p_fmt(t.p_lower),
                t.n_lower.to_string(),
                f(t.mean_material, 4),
                f(t.mean_reference, 4),
            ]
        })
        .collect();
    d.table(
        header([
            "comparison",
            "W",
            "measure",
            "pairs",
            "excluded",
            "Δ [%] mean ± SD",
            "t",
            "p (material < reference)",
            "material lower",
            "material mean",
            "reference mean",
        ]),
        rows,
    );
    d.p("Δ = (material/reference − 1)·100 % per runner (the paper: SOFT/CONTROL); one-tailed paired t-test on material − reference (MODEL.md 10.4–10.5). E_met in J/(kg m) including the basal 1 W/kg; E_mech in W; energy loss in J (right foot, dissipation form, MODEL.md 6.8). Paper (W = 100, 280 runners): ΔE_mus −1.7 ± 1.8 %, ΔE_mech −0.6 ± 1.9 %, ΔE_met −0.7 ± 1.5 %, 218 of 280 benefit.");
    d.p(&source(statistics, "tests.parquet"));
    Section::new(d)
}

/// One material of the study as the materials section shows it.
pub struct MaterialLaw {
    pub material: Material,
    pub description: String,
    /// Where its Eq. 1 parameters came from.
    pub source: String,
    pub rf: Eq1Params,
    pub ff: Eq1Params,
}

/// What the materials section shows.
pub struct MaterialsInputs<'a> {
    /// The study's materials in `[solve] materials` order.
    pub laws: &'a [MaterialLaw],
    pub reference: &'a Material,
    pub tests: &'a [TestRow],
    pub solves: &'a [SolveSummary<'a>],
    /// Deformation range of the force–deformation figure [mm].
    pub range_mm: f64,
    pub statistics: &'a Artifact,
    pub solve: &'a Artifact,
}

/// The materials compared: their laws in one force–deformation figure, the
/// comparison of each with the reference per W (ΔE_met, p, responders, ΔE_mech,
/// ΔE_mus, simulated energy loss) and every failed solve per material.
pub fn materials_section(inp: &MaterialsInputs<'_>) -> Result<Section> {
    let mut d = Document::default();
    let rl = inp.reference.label();
    d.h(2, &format!("Materials compared (reference {rl})"));
    let eq = |p: &Eq1Params| format!("{} / {} / {} / {}", f(p.alpha1, 2), f(p.alpha2, 3), f(p.alpha3, 4), f(p.beta, 4));
    let rows: Vec<Vec<String>> = inp
        .laws
        .iter()
        .map(|l| {
            let mine: Vec<&SolveSummary<'_>> = inp.solves.iter().filter(|s| s.material == l.material).collect();
            vec![
                l.material.label(),
                l.source.clone(),
                eq(&l.rf),
                eq(&l.ff),
                format!("{} of {}", mine.iter().filter(|s| s.success).count(), mine.len()),
            ]
        })
        .collect();
    d.table(
        header(["material", "contact law from", "RF α1 / α2 / α3 / β", "FF α1 / α2 / α3 / β", "solves passed"]),
        rows,
    );
    for l in inp.laws {
        d.p(&format!("{}: {}", l.material.label(), l.description));
    }
    // Comparison table: one row per compared material and W.
    let get = |t: &TestRow| (t.material.clone(), t.w.to_bits());
    let mut by: BTreeMap<(Material, u64), BTreeMap<Measure, &TestRow>> = BTreeMap::new();
    for t in inp.tests {
        by.entry(get(t)).or_default().insert(t.measure, t);
    }
    let order = |m: &Material| inp.laws.iter().position(|l| &l.material == m).unwrap_or(usize::MAX);
    let mut keys: Vec<&(Material, u64)> = by.keys().collect();
    keys.sort_by_key(|(m, w)| (order(m), f64::from_bits(*w).to_bits()));
    let pm = |t: Option<&&TestRow>| {
        t.map_or("–".into(), |t| format!("{} ± {}", f(t.mean_delta_pct, 2), f(t.sd_delta_pct, 2)))
    };
    let rows: Vec<Vec<String>> = keys
        .iter()
        .map(|k| {
            let m = &by[*k];
            let met = m.get(&Measure::EMet);
            let loss = m.get(&Measure::EnergyLoss);
            vec![
                k.0.label(),
                format!("{}", f64::from_bits(k.1)),
                pm(met),
                met.map_or("–".into(), |t| p_fmt(t.p_lower)),
                met.map_or("–".into(), |t| format!("{} of {}", t.n_lower, t.n_pairs)),
                pm(m.get(&Measure::EMech)),
                pm(m.get(&Measure::EMus)),
                loss.map_or("–".into(), |t| format!("{} vs {}", f(t.mean_material, 2), f(t.mean_reference, 2))),
                pm(loss),
            ]
        })
        .collect();
    d.h(3, &format!("Each material vs {rl}"));
    if rows.is_empty() {
        d.p(
            "No comparison: the study compares no material with the reference, or no pair of solves passed the checks.",
        );
    } else {
        d.table(
            vec![
                "material".into(),
                "W".into(),
                "ΔE_met [%]".into(),
                "p (lower)".into(),
                "responders".into(),
                "ΔE_mech [%]".into(),
                "ΔE_mus [%]".into(),
                format!("energy loss [J] material vs {rl}"),
                "Δ energy loss [%]".into(),
            ],
            rows,
        );
    }
    d.p("Δ = (material/reference − 1)·100 % per runner, mean ± SD over the runners whose two solves passed the checks; p: one-tailed paired t-test for material < reference; responders: runners with a lower value than in the reference. Energy loss: simulated midsole dissipation per right-foot contact (MODEL.md 6.8).");
    // One figure with every material's law (elastic part, δ̇ = 0).
    let n = 60;
    let x: Vec<f64> = (0..=n).map(|i| inp.range_mm * i as f64 / n as f64).collect();
    let panels: Vec<Panel> = [(Region::Rf, "rearfoot (heel points)"), (Region::Ff, "forefoot (ball points)")]
        .into_iter()
        .map(|(region, title)| Panel {
            title: format!("Eq. 1, {title}, δ̇ = 0"),
            x_label: "deformation δ [mm]".into(),
            y_label: "force [N]".into(),
            series: inp
                .laws
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    let p = if region == Region::Rf { l.rf } else { l.ff };
                    BandSeries {
                        name: l.material.label(),
                        x: x.clone(),
                        y: x.iter().map(|&dd| p.elastic_force(dd)).collect(),
                        band: None,
                        color: material_color(i),
                        dashed: false,
                    }
                })
                .collect(),
        })
        .collect();
    let svg = panel_grid_svg(&panels, 2, (420, 320))?;
    d.figure("materials_laws.svg", "Force–deformation laws of all materials as simulated (elastic part of Eq. 1)");
    let failed: Vec<String> = inp
        .solves
        .iter()
        .filter(|s| !s.success)
        .map(|s| format!("{} {}: {} {}", s.material.label(), s.item, s.status, s.issues))
        .collect();
    if failed.is_empty() {
        d.p("Every solve of every material passed the checks.");
    } else {
        d.p(&format!("Failed solves ({}), by material (excluded from the comparisons):", failed.len()));
        d.code(&failed.join("\n"));
    }
    d.p(&source(inp.statistics, "tests.parquet"));
    d.p(&source(inp.solve, "solves.parquet"));
    Ok(Section { blocks: d.blocks, files: vec![("materials_laws.svg".into(), svg.into_bytes())] })
}

/// What the Fig. 8 section shows.
pub struct Fig8Inputs<'a> {
    pub deltas: &'a [DeltaRow],
    pub groups: &'a [GroupRow],
    /// The study's W values, ascending.
    pub ws: &'a [f64],
    pub main_w: f64,
    pub statistics: &'a Artifact,
}

/// Fig. 8 (box plots of ΔE per W and of ΔE_met per tracked subject) and the
/// ΔE_met groups by subject and foot strike at the main W.
pub fn fig8_section(inp: &Fig8Inputs<'_>) -> Result<Section> {
    let (deltas, main_w) = (inp.deltas, inp.main_w);
    let mut files = Vec::new();
    let mut materials: Vec<&Material> = Vec::new();
    for r in deltas {
        if !materials.contains(&&r.material) {
            materials.push(&r.material);
        }
    }
    let several = materials.len() > 1;
    for q in &Measure::ALL[..3] {
        let k = q.index();
        let mut groups: Vec<(String, Vec<f64>)> = Vec::new();
        for m in &materials {
            for &wv in inp.ws {
                let label = if several { format!("{} W={wv}", m.label()) } else { format!("W={wv}") };
                let v = deltas.iter().filter(|r| r.w == wv && &r.material == *m).map(|r| r.delta_pct[k]).collect();
                groups.push((label, v));
            }
        }
        let svg = box_plot_svg(&format!("Δ{q} per W"), "Δ [%]", &groups, (420, 320))?;
        files.push((format!("fig8_{}.svg", q.name().to_lowercase()), svg.into_bytes()));
    }
    let mut by_s: BTreeMap<(usize, i64), Vec<f64>> = BTreeMap::new();
    for r in deltas.iter().filter(|r| r.w == main_w) {
        let mi = materials.iter().position(|m| *m == &r.material).unwrap_or(0);
        by_s.entry((mi, r.subject)).or_default().push(r.delta_pct[Measure::EMet.index()]);
    }
    let groups: Vec<(String, Vec<f64>)> = by_s
        .into_iter()
        .map(|((mi, s), v)| {
            (if several { format!("{} S{s:03}", materials[mi].label()) } else { format!("S{s:03}") }, v)
        })
        .collect();
    let svg = box_plot_svg(&format!("ΔE_met per tracked subject (W = {main_w})"), "Δ [%]", &groups, (420, 320))?;
    files.push(("fig8_subjects.svg".into(), svg.into_bytes()));
    let mut d = Document::default();
    d.h(2, "Fig. 8: relative changes");
    for (name, _) in &files {
        d.figure(name, &format!("{name}: box plots over runners (quartiles, min/max whiskers, points)"));
    }
    let rows = inp
        .groups
        .iter()
        .filter(|g| g.w == main_w)
        .map(|g| {
            vec![
                g.material.label(),
                g.group_by.clone(),
                g.group.clone(),
                g.n.to_string(),
                format!("{} ± {}", f(g.mean_delta_e_met_pct, 2), f(g.sd_delta_e_met_pct, 2)),
                g.n_lower.to_string(),
            ]
        })
        .collect();
    d.h(3, &format!("ΔE_met by tracked subject and foot-strike pattern (W = {main_w})"));
    d.table(header(["material", "by", "group", "n", "ΔE_met [%] vs reference", "lower than reference"]), rows);
    d.p(&source(inp.statistics, "groups.parquet"));
    Ok(Section { blocks: d.blocks, files })
}

/// Table 3 (P Tab. 3): per muscle at the main W, mean ± SD per material with a
/// star where a material is significantly lower; one table per compared
/// material against the reference. `quantities` are the compared quantities in
/// column order (the statistics stage's list).
pub fn table3_section(rows: &[MuscleTableRow], quantities: &[&str], main_w: f64, statistics: &Artifact) -> Section {
    let mut d = Document::default();
    d.h(2, &format!("Table 3: per muscle (W = {main_w}, mean ± SD over runners, one muscle)"));
    let mut comparisons: Vec<(&Material, &Material)> = Vec::new();
    for r in rows {
        if !comparisons.contains(&(&r.material, &r.reference)) {
            comparisons.push((&r.material, &r.reference));
        }
    }
    for (material, reference) in comparisons {
        let mut t3: BTreeMap<usize, (String, BTreeMap<String, String>)> = BTreeMap::new();
        for r in rows.iter().filter(|r| r.w == main_w && &r.material == material) {
            // Activation in percent; E_met with one more decimal.
            let (dec, scale) = match quantities.iter().position(|q| *q == r.quantity) {
                Some(0) => (2, 100.0),
                Some(1) => (2, 1.0),
                _ => (3, 1.0),
            };
            let sig = |p: f64| if p < 0.05 { "*" } else { "" };
            let cell =
                |mean: f64, sd: f64, p: f64| format!("{} ± {}{}", f(scale * mean, dec), f(scale * sd, dec), sig(p));
            let order = MUSCLE_NAMES.iter().position(|n| n.trim_end_matches("_r") == r.muscle).unwrap_or(99);
            let e = t3.entry(order).or_insert_with(|| (r.muscle.clone(), BTreeMap::new()));
            e.1.insert(format!("{}_m", r.quantity), cell(r.material_mean, r.material_sd, r.p_material_lower));
            e.1.insert(format!("{}_r", r.quantity), cell(r.reference_mean, r.reference_sd, r.p_reference_lower));
        }
        let body: Vec<Vec<String>> = t3
            .into_values()
            .map(|(name, c)| {
                let mut r = vec![name];
                for q in quantities {
                    for m in ["m", "r"] {
                        r.push(c.get(&format!("{q}_{m}")).cloned().unwrap_or_default());
                    }
                }
                r
            })
            .collect();
        let (ml, rl) = (material.label(), reference.label());
        d.h(3, &format!("{ml} vs {rl}"));
        d.table(
            vec![
                "muscle".into(),
                format!("a [%] {ml}"),
                format!("a [%] {rl}"),
                format!("E_mech [W] {ml}"),
                format!("E_mech [W] {rl}"),
                format!("E_met [J/kg/m] {ml}"),
                format!("E_met [J/kg/m] {rl}"),
            ],
            body,
        );
    }
    d.p("* significantly lower than the other material (one-tailed paired t-test, p < 0.05).");
    d.p(&source(statistics, "muscle_table.parquet"));
    Section::new(d)
}

/// One tracked value: a signal at a node of one subject (mean and variance of the
/// tracking data, MODEL.md 8.4).
pub struct TrackedPoint<'a> {
    pub variable: &'a str,
    pub node: i64,
    pub mean: f64,
    pub var: f64,
}

/// Tracked data band of one Fig. 7 variable from the tracking data
/// (mean over subjects of the tracked mean, ± sqrt(mean variance)).
struct TrackedBands {
    acc: BTreeMap<(String, i64), (f64, f64, f64)>,
    n_nodes: i64,
}

impl TrackedBands {
    fn new(tracking: &[TrackedPoint<'_>]) -> Self {
        let mut acc: BTreeMap<(String, i64), (f64, f64, f64)> = BTreeMap::new();
        for p in tracking {
            let e = acc.entry((p.variable.to_string(), p.node)).or_default();
            e.0 += p.mean;
            e.1 += p.var;
            e.2 += 1.0;
        }
        let n_nodes = tracking.iter().map(|p| p.node).max().map_or(0, |m| m + 1);
        TrackedBands { acc, n_nodes }
    }

    fn curve(&self, var: &str, scale: f64) -> Option<BandSeries> {
        let (r, l) = match var {
            "grf_x" => ("GRF_x_r", "GRF_x_l"),
            "grf_y" => ("GRF_y_r", "GRF_y_l"),
            "hip_flexion" => ("hip_flexion_r", "hip_flexion_l"),
            "knee_angle" => ("knee_angle_r", "knee_angle_l"),
            "ankle_angle" => ("ankle_angle_r", "ankle_angle_l"),
            _ => return None,
        };
        let mut y = Vec::new();
        let mut b = Vec::new();
        for side in [r, l] {
            for k in 0..self.n_nodes {
                let e = self.acc.get(&(side.to_string(), k))?;
                y.push(scale * e.0 / e.2);
                b.push(scale * (e.1 / e.2).sqrt());
            }
        }
        let x = (0..y.len()).map(|i| 100.0 * i as f64 / y.len() as f64).collect();
        Some(BandSeries { name: "tracked data".into(), x, y, band: Some(b), color: DATA, dashed: true })
    }
}

/// Fig. 7: mean ± SD over runners of the gait-cycle curves at the main W, with
/// the tracked data band.
pub fn fig7_section(
    curves: &[CurveRow],
    tracking: &[TrackedPoint<'_>],
    materials: &[Material],
    main_w: f64,
    metabolics: &Artifact,
) -> Result<Section> {
    let mut acc: BTreeMap<(&str, &str, i64), Vec<f64>> = BTreeMap::new();
    for c in curves.iter().filter(|c| c.w == main_w) {
        acc.entry((c.variable.as_str(), c.material.as_str(), c.sample)).or_default().push(c.value);
    }
    let tracked = TrackedBands::new(tracking);
    let mut panels_by_group: BTreeMap<&str, Vec<Panel>> = BTreeMap::new();
    for (var, label) in &curve_labels() {
        let group = if var.starts_with("grf") {
            "grf"
        } else if var.starts_with("moment") {
            "moments"
        } else if var.starts_with("u_") {
            "excitations"
        } else {
            "angles"
        };
        let mut series = Vec::new();
        if let Some(t) = tracked.curve(var, if group == "angles" { 180.0 / std::f64::consts::PI } else { 1.0 }) {
            series.push(t);
        }
        for (i, m) in materials.iter().enumerate() {
            let (mat, color) = (m.as_str(), material_color(i));
            let mut y = Vec::new();
            let mut b = Vec::new();
            let mut k = 0;
            while let Some(v) = acc.get(&(*var, mat, k)) {
                let s = summary(v);
                y.push(s.mean);
                b.push(if s.sd.is_finite() { s.sd } else { 0.0 });
                k += 1;
            }
            if y.is_empty() {
                continue;
            }
            let x = (0..y.len()).map(|i| 100.0 * i as f64 / y.len() as f64).collect();
            series.push(BandSeries { name: mat.to_uppercase(), x, y, band: Some(b), color, dashed: false });
        }
        panels_by_group.entry(group).or_default().push(Panel {
            title: label.to_string(),
            x_label: "% gait cycle (right leg)".into(),
            y_label: String::new(),
            series,
        });
    }
    let mut d = Document::default();
    let mut files = Vec::new();
    d.h(2, &format!("Fig. 7: gait-cycle curves (W = {main_w}, mean ± SD across runners)"));
    for (group, panels) in &panels_by_group {
        let svg = panel_grid_svg(panels, panels.len().min(4), (360, 260))?;
        let name = format!("fig7_{group}.svg");
        let names: Vec<String> = materials.iter().map(|m| m.label()).collect();
        d.figure(&name, &format!("Fig. 7 ({group}): {}, grey dashed = tracked data (mean ± SD)", names.join(" vs ")));
        files.push((name, svg.into_bytes()));
    }
    d.p(&source(metabolics, "curves.parquet"));
    Ok(Section { blocks: d.blocks, files })
}

/// One fitted material × region of Table 2.
pub struct FitSummary {
    pub material: Material,
    pub region: Region,
    /// Squared Pearson correlation of measured and fitted force.
    pub r2: f64,
    pub params: Eq1Params,
    /// Standard errors of `params`, field by field.
    pub se: Eq1Params,
    pub rms_n: f64,
}

/// What the midsole characterization section shows (fit_contact artifact).
pub struct MidsoleInputs<'a> {
    pub fits: &'a [FitSummary],
    /// The fit's `summary.json`.
    pub summary: &'a serde_json::Value,
    /// Where each material's contact parameters came from (the laws section
    /// lists them); a sentence for this section.
    pub contact_note: String,
    /// Fig. 5 of the fit, SVG and PNG.
    /// `None` when no material of the study has recordings (nothing was fitted).
    pub fig5_svg: Option<Vec<u8>>,
    pub fig5_png: Option<Vec<u8>>,
    pub fit: &'a Artifact,
}

/// Midsole characterization: Table 2-like fit of Eq. 1, Fig. 5 and the Instron
/// energy-loss tests.
pub fn midsole_section(inp: MidsoleInputs<'_>) -> Result<Section> {
    let rows: Vec<Vec<String>> = inp
        .fits
        .iter()
        .map(|x| {
            let (p, se) = (&x.params, &x.se);
            vec![
                format!("{}-{}", x.material.label(), x.region.as_str().to_uppercase()),
                f(x.r2, 4),
                format!("{} ± {}", f(p.alpha1, 2), f(se.alpha1, 2)),
                format!("{} ± {}", f(p.alpha2, 3), f(se.alpha2, 3)),
                format!("{} ± {}", f(p.alpha3, 4), f(se.alpha3, 4)),
                format!("{} ± {}", f(p.beta, 4), f(se.beta, 4)),
                f(x.rms_n, 1),
            ]
        })
        .collect();
    let mut d = Document::default();
    d.h(2, "Midsole characterization (Table 2-like fit of Eq. 1)");
    d.table(header(["set", "R²", "α1 [N/mm]", "α2 [N/mm²]", "α3 [N/mm³]", "β [N s/mm²]", "RMS [N]"]), rows);
    d.p("Paper (P Tab. 2): SOFT-RF 27.48 / 2.80 / 0.14 / 0.03, SOFT-FF 111.50 / −6.63 / 1.67 / 0.15, CONTROL-RF 42.28 / 4.01 / 0.24 / 0.07, CONTROL-FF 111.30 / −3.24 / 2.02 / 0.29. The Instron files shipped in data/instron are synthetic stand-ins (see data/instron/README.md).");
    d.p(&inp.contact_note);
    d.p(&source(inp.fit, "parameters.parquet"));
    if inp.fig5_svg.is_some() {
        d.figure(
            "fig5.svg",
            "Fig. 5: measured vs fitted force–deformation, RF-1, every material with recordings (also fig5.png)",
        );
    } else {
        d.p("No material of this study has Instron recordings: nothing was fitted (no Fig. 5).");
    }
    for c in inp.summary.get("energy_tests").and_then(|v| v.as_array()).into_iter().flatten() {
        let name = |k: &str| c[k].as_str().unwrap_or("?").to_uppercase();
        for (k, label) in [("energy_test_measured", "measured"), ("energy_test_fitted", "fitted")] {
            if let Some(t) = c.get(k).filter(|v| !v.is_null()) {
                d.p(&format!(
                    "Instron energy loss per step ({label}), {} − {}: mean {} J, t = {}, p = {} (n = {}).",
                    name("material"),
                    name("reference"),
                    f(t["mean_diff"].as_f64().unwrap_or(f64::NAN), 3),
                    f(t["t"].as_f64().unwrap_or(f64::NAN), 2),
                    p_fmt(t["p_less"].as_f64().unwrap_or(f64::NAN)),
                    t["n"]
                ));
            }
        }
    }
    d.p(&source(inp.fit, "summary.json"));
    let files = [("fig5.svg", inp.fig5_svg), ("fig5.png", inp.fig5_png)]
        .into_iter()
        .filter_map(|(n, b)| b.map(|b| (n.to_string(), b)))
        .collect();
    Ok(Section { blocks: d.blocks, files })
}

/// One solve as the convergence section reports it.
pub struct SolveSummary<'a> {
    pub item: &'a str,
    pub item_key: &'a str,
    pub material: Material,
    pub w: f64,
    /// IPOPT status.
    pub status: &'a str,
    /// Passed the checks of MODEL.md 8.9.
    pub success: bool,
    pub iterations: i64,
    pub attempts: i64,
    pub polish_iterations: i64,
    /// Wall time of the item, every attempt and the polish included [s].
    pub wall_s: f64,
    /// Failed checks and notes on other attempts, "; "-joined.
    pub issues: &'a str,
    /// Plausibility flags, "; "-joined.
    pub flags: &'a str,
}

/// Convergence of the solves (`solve` is the artifact the summaries come from).
pub fn convergence_section(solves: &[SolveSummary<'_>], solve: &Artifact) -> Section {
    // Rows by W, then material name (the order of the first reports).
    let mut conv: BTreeMap<(u64, &str), Vec<&SolveSummary<'_>>> = BTreeMap::new();
    for s in solves {
        conv.entry((s.w.to_bits(), s.material.as_str())).or_default().push(s);
    }
    let med = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
    };
    let rows: Vec<Vec<String>> = conv
        .iter()
        .map(|((wb, mat), v)| {
            vec![
                format!("{}", f64::from_bits(*wb)),
                mat.to_string(),
                v.len().to_string(),
                v.iter().filter(|s| s.success).count().to_string(),
                v.iter().filter(|s| s.status == "Solve_Succeeded").count().to_string(),
                v.iter().filter(|s| s.attempts > 1).count().to_string(),
                f(med(v.iter().map(|s| s.iterations as f64).collect()), 0),
                f(med(v.iter().map(|s| s.wall_s).collect()), 1),
            ]
        })
        .collect();
    let mut d = Document::default();
    d.h(2, "Convergence");
    d.table(
        header([
            "W",
            "material",
            "problems",
            "passed checks",
            "Solve_Succeeded",
            "retried",
            "median iterations",
            "median wall [s]",
        ]),
        rows,
    );
    let total_wall: f64 = solves.iter().map(|s| s.wall_s).sum();
    let total_it: i64 = solves.iter().map(|s| s.iterations).sum();
    let polish_it: i64 = solves.iter().map(|s| s.polish_iterations).sum();
    d.p(&format!(
        "Solver time over the {} problems, every attempt and polish included: {} min summed ({} s per problem), {} IPOPT iterations of the accepted attempts and {} polish iterations (times from timings.parquet; the generic guess solutions are not counted).",
        solves.len(),
        f(total_wall / 60.0, 1),
        f(total_wall / solves.len().max(1) as f64, 1),
        total_it,
        polish_it
    ));
    let failed: Vec<String> = solves
        .iter()
        .filter(|s| !s.success)
        .map(|s| format!("{} {}: {} ({})", s.item, s.status, s.issues, s.item_key))
        .collect();
    if failed.is_empty() {
        d.p("Every solve passed the checks of MODEL.md 8.9 (IPOPT success, T away from its bounds, a flight phase, duty factor < 0.5, J in a sane range, periodicity).");
    } else {
        d.p("Solves that failed the checks (excluded from the paired statistics):");
        d.code(&failed.join("\n"));
    }
    let flagged: Vec<String> = solves
        .iter()
        .filter(|s| s.success && !s.flags.is_empty())
        .map(|s| format!("{}: {}", s.item, s.flags))
        .collect();
    if flagged.is_empty() {
        d.p("No solution was flagged for a peak vertical GRF outside 2–3.5 BW.");
    } else {
        d.p(&format!(
            "{} valid solutions have a peak vertical GRF outside 2–3.5 BW (a plausibility flag, not an exclusion: each was retried once and the better attempt kept; they are included in the statistics):",
            flagged.len()
        ));
        d.code(&flagged.join("\n"));
    }
    d.p(&source(solve, "solves.parquet"));
    Section::new(d)
}

/// Section "Local minima" (studies with `[solve] starts` > 1, issue 18, MODEL.md
/// 8.9): per comparison and W, a figure of each runner's ΔE_met interval over the
/// starts (sorted by the best-J ΔE_met, which is marked), the summary (share of
/// runners with a robust sign, range of the effect over starts, the cohort with
/// start 1 only against the best-J pairs) and the per-runner table. Empty without
/// multi-start rows.
pub fn local_minima_section(
    spreads: &[SpreadRow],
    summary: &[MultistartRow],
    tol: f64,
    statistics: &Artifact,
) -> Result<Section> {
    if summary.is_empty() {
        return Ok(Section::default());
    }
    let mut d = Document::default();
    let mut files = Vec::new();
    d.h(2, "Local minima");
    d.p(&format!(
        "Every runner and material was solved from {} starting points: the subject's generic solution (start 1) and \
         seeded perturbations of it (duration, joint angles, excitations; the same perturbed start for every \
         material of a runner, so each start gives a paired ΔE_met). The study's answer uses each problem's \
         solution with the lowest J (best J). A runner's sign is robust when all its paired starts give ΔE_met of \
         one sign; minima are distinct when their J differ by more than the solver tolerance ({tol:e}, relative).",
        summary[0].starts
    ));
    let cohort =
        |mean: f64, sd: f64, p: f64, n: i64| format!("{} ± {} (p = {}, n = {n})", f(mean, 2), f(sd, 2), p_fmt(p));
    let rows = summary
        .iter()
        .map(|m| {
            vec![
                format!("{} vs {}", m.material.label(), m.reference.label()),
                m.w.to_string(),
                format!("{} of {} ({} %)", m.n_robust, m.n_compared, f(100.0 * m.share_robust, 0)),
                format!("{} / {}", f(m.median_range_pct, 2), f(m.worst_range_pct, 2)),
                cohort(m.start1_mean_pct, m.start1_sd_pct, m.start1_p_lower, m.start1_n),
                cohort(m.best_mean_pct, m.best_sd_pct, m.best_p_lower, m.best_n),
            ]
        })
        .collect();
    d.table(
        header([
            "comparison",
            "W",
            "robust sign",
            "ΔE_met range over starts, median / worst [%]",
            "ΔE_met start 1 only [%]",
            "ΔE_met best-J pairs [%]",
        ]),
        rows,
    );
    d.p(&source(statistics, "multistart.parquet"));
    for m in summary {
        let mut at: Vec<&SpreadRow> =
            spreads.iter().filter(|s| s.w == m.w && s.material == m.material && s.reference == m.reference).collect();
        at.sort_by(|a, b| a.delta_best_pct.total_cmp(&b.delta_best_pct));
        let items: Vec<Interval> = at
            .iter()
            .map(|s| Interval {
                label: s.runner.clone(),
                low: s.delta_min_pct,
                high: s.delta_max_pct,
                point: s.delta_best_pct,
            })
            .collect();
        let name = format!("local_minima_{}_W{}.svg", m.material.as_str(), m.w);
        let title = format!("ΔE_met over starts, {} vs {}, W = {}", m.material.label(), m.reference.label(), m.w);
        let plot = IntervalPlot { title: &title, y_label: "ΔE_met [%]", point_name: "best J", items: &items };
        let svg = interval_plot_svg(&plot, (560, 340))?;
        d.figure(&name, &format!("{name}: per runner (sorted by best-J ΔE_met) the range of ΔE_met over the starts, the best-J pair marked"));
        files.push((name, svg.into_bytes()));
        let rows = at
            .iter()
            .map(|s| {
                vec![
                    s.runner.clone(),
                    s.n_starts.to_string(),
                    format!("{} … {}", f(s.delta_min_pct, 2), f(s.delta_max_pct, 2)),
                    f(s.delta_sd_pct, 2),
                    format!("{} / {}", s.distinct_minima_material, s.distinct_minima_reference),
                    if s.sign_robust {
                        "yes".into()
                    } else if s.n_starts >= 2 {
                        "no".into()
                    } else {
                        "–".into()
                    },
                    f(s.delta_start1_pct, 2),
                    format!(
                        "{} (starts {} / {})",
                        f(s.delta_best_pct, 2),
                        s.best_start_material,
                        s.best_start_reference
                    ),
                ]
            })
            .collect();
        d.h(3, &format!("Per runner: {} vs {}, W = {}", m.material.label(), m.reference.label(), m.w));
        d.table(
            header([
                "runner",
                "paired starts",
                "ΔE_met min … max [%]",
                "SD [%]",
                "distinct minima (material / reference)",
                "robust sign",
                "ΔE_met start 1 [%]",
                "ΔE_met best J [%]",
            ]),
            rows,
        );
    }
    d.p(&source(statistics, "start_spread.parquet"));
    Ok(Section { blocks: d.blocks, files })
}

/// "Midsole sensitivities" (issue 14): per material and W, the cohort's elasticity
/// of E_met to each midsole parameter of P Eq. 1 and the share of runners whose
/// E_met falls when the parameter is lowered, from the `sensitivity` stage. Empty
/// when the stage is off.
pub fn sensitivity_section(rows: &[ElasticityRow], sensitivity: &Artifact) -> Section {
    if rows.is_empty() {
        return Section::default();
    }
    let notes = &sensitivity.manifest.notes;
    let number = |k: &str| notes.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    let failed: Vec<String> = notes
        .get("failed_items")
        .and_then(|v| v.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_str().map(str::to_string)).collect())
        .unwrap_or_default();
    let mut d = Document::default();
    d.h(2, "Midsole sensitivities");
    d.p(&format!(
        "For every solved problem, the derivatives of the optimum with respect to the eight midsole parameters of \
         Eq. 1, from its converged KKT system by the implicit function theorem (no re-solve; active bounds act \
         as equalities). The elasticity is the % change of E_met per % change of the parameter. The last column \
         counts the runners with dE_met/dp > 0, for whom lowering the parameter (a softer foam for an α, less \
         damping for β) lowers E_met; for forefoot α2, whose value is negative (P Tab. 2), those runners have a \
         negative elasticity. {} items, {} without sensitivities; their KKT solves took {} s, {} % of the solve \
         time.",
        number("items"),
        failed.len(),
        f(number("seconds"), 0),
        f(100.0 * number("share_of_solve_time"), 1),
    ));
    let label = |name: &str| {
        CONTACT_PARAM_NAMES.iter().position(|n| *n == name).map_or(name.to_string(), |k| CONTACT_PARAM_LABELS[k].into())
    };
    let table = rows
        .iter()
        .map(|r| {
            vec![
                r.material.label(),
                r.w.to_string(),
                label(&r.parameter),
                r.runners.to_string(),
                // elasticities span decades (1e-5 … 1e-1): significant digits, not decimals
                format!("{:+.2e} ± {:.1e}", r.mean, r.sd),
                format!("{} %", f(100.0 * r.share_lower_lowers_e_met, 0)),
            ]
        })
        .collect();
    d.table(
        header([
            "material",
            "W",
            "parameter",
            "runners",
            "elasticity of E_met [% per %], mean ± SD",
            "runners whose E_met falls when it is lowered",
        ]),
        table,
    );
    for item in &failed {
        d.p(&format!("No sensitivities: {item}"));
    }
    d.p(&source(sensitivity, "elasticities.parquet"));
    Section::new(d)
}

/// Provenance: the keys of the artifacts behind the report.
pub fn provenance_section(artifacts: &[&Artifact]) -> Section {
    let keys: Vec<String> = artifacts.iter().map(|a| format!("{:<12} {}", a.manifest.stage, a.manifest.key)).collect();
    let mut d = Document::default();
    d.h(2, "Artifacts behind this report");
    d.code(&keys.join("\n"));
    d.p("Audit any of them with `midsole audit <key>`; print a table with `midsole show artifacts/<stage>/<key>/<table>.parquet`.");
    Section::new(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headline_lists_e_met_per_w() {
        let row = |w: f64, measure: Measure, excluded: i64| TestRow {
            material: Material::soft(),
            reference: Material::control(),
            w,
            measure,
            n_pairs: 2,
            n_excluded: excluded,
            mean_delta_pct: -0.99,
            sd_delta_pct: 0.04,
            t: -30.0,
            df: 1.0,
            p_lower: 0.013,
            p_higher: 0.987,
            n_lower: 2,
            mean_material: 3.5,
            mean_reference: 3.6,
            significant: true,
        };
        let h = headline(&[row(1.0, Measure::EMus, 0), row(1.0, Measure::EMet, 0), row(100.0, Measure::EMet, 1)]);
        assert_eq!(h.len(), 2);
        assert_eq!(
            h[0],
            "W = 1: ΔE_met = -0.99 ± 0.04 % (SOFT vs CONTROL), one-tailed paired p = 0.013, 2 of 2 runners benefit"
        );
        assert!(h[1].ends_with("(1 pairs excluded: failed solves)"));
    }
}
