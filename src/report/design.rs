//! Report section "Design" (issue 14): the design stage's outer-loop history, the
//! optimum against the reference material and its static force–deformation
//! curves (P Eq. 1 with δ̇ = 0), from the `design` artifact only.

use super::doc::Document;
use super::figures::{BandSeries, CONTROL, DATA, SOFT, line_band_svg};
use super::sections::{Section, f};
use crate::contact::Eq1Params;
use crate::design::OuterMethod;
use crate::design::results::{DesignSummary, HistoryRow, OptimumRow, VerificationRow};
use crate::model::parametric::{N_CONTACT_PARAMS, contact_pair};
use crate::pipeline::Artifact;
use anyhow::Result;

/// The section; empty when the stage is disabled (`[design] enabled = false`).
pub fn design_section(design: &Artifact) -> Result<Section> {
    if design.manifest.notes.get("enabled").and_then(|v| v.as_bool()) != Some(true) {
        return Ok(Section::default());
    }
    let summary: DesignSummary = design.json("design")?;
    let history: Vec<HistoryRow> = design.table("history")?.rows()?;
    let optimum: Vec<OptimumRow> = design.table("optimum")?.rows()?;
    let verification: Vec<VerificationRow> = design.table("verification")?.rows()?;
    let mut d = Document::default();
    d.h(2, "Design: the energy-optimal midsole");
    let saving = 100.0 * (summary.optimum_e_met - summary.start_e_met) / summary.start_e_met;
    d.p(&format!(
        "{} on the scaled parameters p / p_ref (stage `design`): {} outer iterations, stopped by \
         {}; cohort-mean E_met {} → {} J/(kg m) ({}%), {} solves; the stage (loop and verification) took {} s. Verified by solving the optimum as a \
         material through the normal chain: mean E_met {} J/(kg m).",
        match summary.method {
            OuterMethod::ProjectedGradient => "Projected gradient",
            OuterMethod::ProjectedBfgs => "Projected quasi-Newton (two-metric, damped BFGS)",
        },
        summary.iterations,
        summary.stop.describe(),
        f(summary.start_e_met, 5),
        f(summary.optimum_e_met, 5),
        f(saving, 3),
        summary.solves,
        f(summary.seconds, 0),
        f(summary.verified_e_met, 5),
    ));
    // The designed parameters' values in each evaluated design.
    let designed: Vec<usize> = optimum.iter().enumerate().filter(|(_, o)| o.designed).map(|(k, _)| k).collect();
    let names: Vec<&str> = designed.iter().map(|k| optimum[*k].parameter.as_str()).collect();
    let rows = history
        .iter()
        .map(|h| {
            vec![
                h.iteration.to_string(),
                designed.iter().map(|k| f(h.parameters()[*k], 4)).collect::<Vec<_>>().join(", "),
                f(h.mean_e_met, 5),
                f(h.projected_gradient, 5),
                f(h.static_deformation_mm, 2),
                h.solves.to_string(),
                f(h.seconds, 1),
                if h.accepted { "yes".into() } else { "no".into() },
            ]
        })
        .collect();
    d.table(
        ["iteration".to_string(), names.join(", ")]
            .into_iter()
            .chain(["mean E_met", "proj. gradient", "static δ [mm]", "solves", "s", "accepted"].map(String::from))
            .collect(),
        rows,
    );
    let rows = optimum
        .iter()
        .filter(|o| o.designed)
        .map(|o| {
            vec![o.parameter.clone(), f(o.reference, 4), f(o.optimum, 4), f(o.ratio, 3), format!("{:.3e}", o.gradient)]
        })
        .collect();
    d.table(
        ["parameter", "reference", "optimum", "ratio", "dE_met/dp at the optimum"].map(String::from).to_vec(),
        rows,
    );
    let rows = verification
        .iter()
        .map(|v| {
            vec![
                v.runner.clone(),
                f(v.predicted_e_met, 5),
                f(v.verified_e_met, 5),
                f(100.0 * v.relative_gap, 3),
                v.success.to_string(),
            ]
        })
        .collect();
    d.table(["runner", "predicted E_met", "verified E_met", "gap %", "solves passed"].map(String::from).to_vec(), rows);
    let reference: Vec<f64> = optimum.iter().map(|o| o.reference).collect();
    let best: Vec<f64> = optimum.iter().map(|o| o.optimum).collect();
    let mut files = Vec::new();
    if reference.len() == N_CONTACT_PARAMS {
        // Solid: rearfoot (heel point), dashed: forefoot (ball point). Each curve up to
        // FORCE_RANGE × the design load, the range the manufacturability limit is about
        // (the cubic terms make the forces of larger deformations dwarf it).
        const FORCE_RANGE: f64 = 3.0;
        let load = summary.static_load_n;
        let curves = |p: &[f64], name: &str, color| -> Vec<BandSeries> {
            let (rf, ff) = contact_pair(p);
            [("RF", rf), ("FF", ff)]
                .into_iter()
                .map(|(region, law): (&str, Eq1Params)| {
                    let (x, y): (Vec<f64>, Vec<f64>) = (0..=120)
                        .map(|i| 0.25 * i as f64)
                        .map(|d| (d, law.elastic_force(d)))
                        .take_while(|&(_, force)| force <= FORCE_RANGE * load)
                        .unzip();
                    BandSeries { name: format!("{name} {region}"), x, y, band: None, color, dashed: region == "FF" }
                })
                .collect()
        };
        let mut series = curves(&reference, "reference", SOFT);
        series.extend(curves(&best, "optimum", CONTROL));
        let x_max = series.iter().filter_map(|s| s.x.last().copied()).fold(0.0, f64::max);
        series.push(BandSeries {
            name: "design load".into(),
            x: vec![0.0, x_max],
            y: vec![load, load],
            band: None,
            color: DATA,
            dashed: true,
        });
        let svg = line_band_svg(
            "Static force–deformation (P Eq. 1, δ̇ = 0)",
            "deformation δ [mm]",
            "force [N]",
            &series,
            (640, 400),
        )?;
        files.push(("design_force_deformation.svg".to_string(), svg.into_bytes()));
        d.figure(
            "design_force_deformation.svg",
            &format!(
                "Elastic force of the reference and the optimum per region (solid: rearfoot, dashed: forefoot), \
                 up to {}× the design load; the manufacturability limit is the deformation under the design \
                 load, {} N (grey).",
                FORCE_RANGE,
                f(summary.static_load_n, 0)
            ),
        );
    }
    d.p(&format!(
        "Source: {}/{} (history, optimum, verification, material.toml). Add the optimum to a catalogue with \
         `midsole design export --study <study> --name <name>`.",
        design.manifest.stage, design.manifest.key
    ));
    Ok(Section { blocks: d.blocks, files })
}
