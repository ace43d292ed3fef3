//! Stage `report`: the study's findings as HTML and Markdown with SVG figures
//! (Table 2-like fit, Table 3-like muscle table, Figs. 5, 7, 8, convergence),
//! built only from artifacts and naming the artifact keys behind every number.

use crate::pipeline::{Artifact, RunCtx, Stage, Table};
use crate::report::doc::Document;
use crate::report::figures::{BandSeries, CONTROL, DATA, Panel, SOFT, box_plot_svg, panel_grid_svg};
use crate::stats::summary;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `[report]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportSection {
    /// W of the per-muscle table and of Fig. 7 (the paper's main results use W = 100);
    /// the nearest W of the study is used if it is absent.
    #[serde(default = "default_w")]
    pub main_w: f64,
}

fn default_w() -> f64 {
    100.0
}

impl Default for ReportSection {
    fn default() -> Self {
        ReportSection { main_w: default_w() }
    }
}

fn f(x: f64, d: usize) -> String {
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

/// The headline lines printed at the end of `make study`.
pub fn headline(tests: &Table) -> Result<Vec<String>> {
    let (w, m) = (tests.f64("w")?, tests.str("measure")?);
    let (mean, sd, p) = (tests.f64("mean_delta_pct")?, tests.f64("sd_delta_pct")?, tests.f64("p_soft_lower")?);
    let (n, nl, ex) = (tests.i64("n_pairs")?, tests.i64("n_soft_lower")?, tests.i64("n_excluded")?);
    let mut out = Vec::new();
    for i in 0..tests.n_rows() {
        if m[i] == "E_met" {
            out.push(format!(
                "W = {}: ΔE_met = {} ± {} % (SOFT vs CONTROL), one-tailed paired p = {}, {} of {} runners benefit{}",
                w[i],
                f(mean[i], 2),
                f(sd[i], 2),
                p_fmt(p[i]),
                nl[i],
                n[i],
                if ex[i] > 0 { format!(" ({} pairs excluded: failed solves)", ex[i]) } else { String::new() }
            ));
        }
    }
    Ok(out)
}

pub struct Report;

impl Stage<super::StudyConfig> for Report {
    fn name(&self) -> &'static str {
        "report"
    }
    fn version(&self) -> &'static str {
        "4"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["fit_contact", "tracking", "solve", "metabolics", "statistics"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let cfg = &config.report;
        let fit = ctx.input("fit_contact")?.clone();
        let tracking = ctx.input("tracking")?.clone();
        let solve = ctx.input("solve")?.clone();
        let met = ctx.input("metabolics")?.clone();
        let st = ctx.input("statistics")?.clone();
        let tests = st.table("tests")?;
        let ws = {
            let mut v = tests.f64("w")?.to_vec();
            v.sort_by(|a, b| a.total_cmp(b));
            v.dedup();
            v
        };
        let main_w = ws
            .iter()
            .copied()
            .min_by(|a, b| (a - cfg.main_w).abs().total_cmp(&(b - cfg.main_w).abs()))
            .unwrap_or(cfg.main_w);
        let mut d = Document::new(&format!("midsole study report: {}", ctx.study.name));
        let head = headline(&tests)?;
        d.h(2, "Headline");
        for h in &head {
            d.p(h);
        }
        d.p(&source(&st, "tests.parquet"));

        // Relative changes and tests per W (P Eqs. 7-9).
        d.h(2, "SOFT vs CONTROL per effort weight W");
        let (w, m) = (tests.f64("w")?, tests.str("measure")?);
        let rows: Vec<Vec<String>> = (0..tests.n_rows())
            .map(|i| -> Result<Vec<String>> {
                Ok(vec![
                    format!("{}", w[i]),
                    m[i].clone(),
                    tests.i64("n_pairs")?[i].to_string(),
                    tests.i64("n_excluded")?[i].to_string(),
                    format!("{} ± {}", f(tests.f64("mean_delta_pct")?[i], 2), f(tests.f64("sd_delta_pct")?[i], 2)),
                    f(tests.f64("t")?[i], 3),
                    p_fmt(tests.f64("p_soft_lower")?[i]),
                    tests.i64("n_soft_lower")?[i].to_string(),
                    f(tests.f64("mean_soft")?[i], 4),
                    f(tests.f64("mean_control")?[i], 4),
                ])
            })
            .collect::<Result<_>>()?;
        d.table(
            [
                "W",
                "measure",
                "pairs",
                "excluded",
                "Δ [%] mean ± SD",
                "t",
                "p (SOFT < CONTROL)",
                "SOFT lower",
                "SOFT mean",
                "CONTROL mean",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        );
        d.p("Δ = (SOFT/CONTROL − 1)·100 % per runner; one-tailed paired t-test on SOFT − CONTROL (MODEL.md 10.4–10.5). E_met in J/(kg m) including the basal 1 W/kg; E_mech in W; energy loss in J (right foot, dissipation form, MODEL.md 6.8). Paper (W = 100, 280 runners): ΔE_mus −1.7 ± 1.8 %, ΔE_mech −0.6 ± 1.9 %, ΔE_met −0.7 ± 1.5 %, 218 of 280 benefit.");
        d.p(&source(&st, "tests.parquet"));

        // Fig. 8: box plots.
        let deltas = st.table("deltas")?;
        let dw = deltas.f64("w")?;
        let mut fig8 = Vec::new();
        for q in ["E_mus", "E_mech", "E_met"] {
            let col = deltas.f64(&format!("delta_{q}_pct"))?;
            let groups: Vec<(String, Vec<f64>)> = ws
                .iter()
                .map(|&wv| (format!("W={wv}"), (0..deltas.n_rows()).filter(|&i| dw[i] == wv).map(|i| col[i]).collect()))
                .collect();
            let svg = box_plot_svg(&format!("Δ{q} per W"), "Δ [%]", &groups, (420, 320))?;
            let name = format!("fig8_{}.svg", q.to_lowercase());
            ctx.out.write_bytes(&name, svg.as_bytes(), None)?;
            fig8.push(name);
        }
        let subj = deltas.i64("subject")?;
        let de = deltas.f64("delta_E_met_pct")?;
        let mut by_s: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
        for i in (0..deltas.n_rows()).filter(|&i| dw[i] == main_w) {
            by_s.entry(subj[i]).or_default().push(de[i]);
        }
        let groups: Vec<(String, Vec<f64>)> = by_s.into_iter().map(|(s, v)| (format!("S{s:03}"), v)).collect();
        let svg = box_plot_svg(&format!("ΔE_met per tracked subject (W = {main_w})"), "Δ [%]", &groups, (420, 320))?;
        ctx.out.write_bytes("fig8_subjects.svg", svg.as_bytes(), None)?;
        fig8.push("fig8_subjects.svg".into());
        d.h(2, "Fig. 8: relative changes");
        for f8 in &fig8 {
            d.figure(f8, &format!("{f8}: box plots over runners (quartiles, min/max whiskers, points)"));
        }
        let groups_t = st.table("groups")?;
        let gw = groups_t.f64("w")?;
        let rows: Vec<Vec<String>> = (0..groups_t.n_rows())
            .filter(|&i| gw[i] == main_w)
            .map(|i| -> Result<Vec<String>> {
                Ok(vec![
                    groups_t.str("group_by")?[i].clone(),
                    groups_t.str("group")?[i].clone(),
                    groups_t.i64("n")?[i].to_string(),
                    format!(
                        "{} ± {}",
                        f(groups_t.f64("mean_delta_E_met_pct")?[i], 2),
                        f(groups_t.f64("sd_delta_E_met_pct")?[i], 2)
                    ),
                    groups_t.i64("n_soft_lower")?[i].to_string(),
                ])
            })
            .collect::<Result<_>>()?;
        d.h(3, &format!("ΔE_met by tracked subject and foot-strike pattern (W = {main_w})"));
        d.table(["by", "group", "n", "ΔE_met [%]", "SOFT lower"].map(String::from).to_vec(), rows);
        d.p(&source(&st, "groups.parquet"));

        // Table 3.
        let mt = st.table("muscle_table")?;
        let (mw, mm, mq) = (mt.f64("w")?, mt.str("muscle")?, mt.str("quantity")?);
        let mut t3: BTreeMap<usize, (String, BTreeMap<String, String>)> = BTreeMap::new();
        for i in (0..mt.n_rows()).filter(|&i| mw[i] == main_w) {
            let (dec, scale) = match mq[i].as_str() {
                "mean_activation" => (2, 100.0),
                "e_mech_w" => (2, 1.0),
                _ => (3, 1.0),
            };
            let sig = |p: f64| if p < 0.05 { "*" } else { "" };
            let cell_s = format!(
                "{} ± {}{}",
                f(scale * mt.f64("soft_mean")?[i], dec),
                f(scale * mt.f64("soft_sd")?[i], dec),
                sig(mt.f64("p_soft_lower")?[i])
            );
            let cell_c = format!(
                "{} ± {}{}",
                f(scale * mt.f64("control_mean")?[i], dec),
                f(scale * mt.f64("control_sd")?[i], dec),
                sig(mt.f64("p_control_lower")?[i])
            );
            let order =
                crate::model::params::MUSCLE_NAMES.iter().position(|n| n.trim_end_matches("_r") == mm[i]).unwrap_or(99);
            let e = t3.entry(order).or_insert_with(|| (mm[i].clone(), BTreeMap::new()));
            e.1.insert(format!("{}_soft", mq[i]), cell_s);
            e.1.insert(format!("{}_control", mq[i]), cell_c);
        }
        let cols = ["mean_activation", "e_mech_w", "e_met_j_per_kg_m"];
        let rows: Vec<Vec<String>> = t3
            .into_values()
            .map(|(name, c)| {
                let mut r = vec![name];
                for q in cols {
                    for m in ["soft", "control"] {
                        r.push(c.get(&format!("{q}_{m}")).cloned().unwrap_or_default());
                    }
                }
                r
            })
            .collect();
        d.h(2, &format!("Table 3: per muscle (W = {main_w}, mean ± SD over runners, one muscle)"));
        d.table(
            [
                "muscle",
                "a [%] SOFT",
                "a [%] CONTROL",
                "E_mech [W] SOFT",
                "E_mech [W] CONTROL",
                "E_met [J/kg/m] SOFT",
                "E_met [J/kg/m] CONTROL",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        );
        d.p("* significantly lower than the other material (one-tailed paired t-test, p < 0.05).");
        d.p(&source(&st, "muscle_table.parquet"));

        // Fig. 7: mean ± SD over runners of the gait-cycle curves.
        let curves = met.table("curves")?;
        let (cr, cm, cw, cv, cs, cval) = (
            curves.str("runner")?,
            curves.str("material")?,
            curves.f64("w")?,
            curves.str("variable")?,
            curves.i64("sample")?,
            curves.f64("value")?,
        );
        let mut acc: BTreeMap<(String, String, i64), Vec<f64>> = BTreeMap::new();
        let _ = cr;
        for i in (0..curves.n_rows()).filter(|&i| cw[i] == main_w) {
            acc.entry((cv[i].clone(), cm[i].clone(), cs[i])).or_default().push(cval[i]);
        }
        // Tracked data band: mean over subjects of the tracked mean, ± sqrt(mean variance).
        let tt = tracking.table("tracking")?;
        let (tv, tn, tm, tvar) = (tt.str("variable")?, tt.i64("node")?, tt.f64("mean")?, tt.f64("var")?);
        let mut trk: BTreeMap<(String, i64), (f64, f64, f64)> = BTreeMap::new();
        for i in 0..tt.n_rows() {
            let e = trk.entry((tv[i].clone(), tn[i])).or_default();
            e.0 += tm[i];
            e.1 += tvar[i];
            e.2 += 1.0;
        }
        let n_nodes = tn.iter().copied().max().map_or(0, |m| m + 1);
        let tracked_curve = |var: &str, scale: f64| -> Option<BandSeries> {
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
                for k in 0..n_nodes {
                    let e = trk.get(&(side.to_string(), k))?;
                    y.push(scale * e.0 / e.2);
                    b.push(scale * (e.1 / e.2).sqrt());
                }
            }
            let x = (0..y.len()).map(|i| 100.0 * i as f64 / y.len() as f64).collect();
            Some(BandSeries { name: "tracked data".into(), x, y, band: Some(b), color: DATA, dashed: true })
        };
        let labels = crate::metabolics::curves::curve_labels();
        let mut panels_by_group: BTreeMap<&str, Vec<Panel>> = BTreeMap::new();
        for (var, label) in &labels {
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
            if let Some(t) = tracked_curve(var, if group == "angles" { 180.0 / std::f64::consts::PI } else { 1.0 }) {
                series.push(t);
            }
            for (mat, color) in [("soft", SOFT), ("control", CONTROL)] {
                let mut y = Vec::new();
                let mut b = Vec::new();
                let mut k = 0;
                while let Some(v) = acc.get(&(var.to_string(), mat.to_string(), k)) {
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
        d.h(2, &format!("Fig. 7: gait-cycle curves (W = {main_w}, mean ± SD across runners)"));
        for (group, panels) in &panels_by_group {
            let svg = panel_grid_svg(panels, panels.len().min(4), (360, 260))?;
            let name = format!("fig7_{group}.svg");
            ctx.out.write_bytes(&name, svg.as_bytes(), None)?;
            d.figure(&name, &format!("Fig. 7 ({group}): SOFT vs CONTROL, grey dashed = tracked data (mean ± SD)"));
        }
        d.p(&source(&met, "curves.parquet"));

        // Midsole characterization: Table 2 and Fig. 5.
        let params = fit.table("parameters")?;
        let rows: Vec<Vec<String>> = (0..params.n_rows())
            .map(|i| -> Result<Vec<String>> {
                let g = |c: &str| params.f64(c).map(|v| v[i]);
                Ok(vec![
                    format!(
                        "{}-{}",
                        params.str("material")?[i].to_uppercase(),
                        params.str("region")?[i].to_uppercase()
                    ),
                    f(g("r2")?, 4),
                    format!("{} ± {}", f(g("alpha1")?, 2), f(g("se_alpha1")?, 2)),
                    format!("{} ± {}", f(g("alpha2")?, 3), f(g("se_alpha2")?, 3)),
                    format!("{} ± {}", f(g("alpha3")?, 4), f(g("se_alpha3")?, 4)),
                    format!("{} ± {}", f(g("beta")?, 4), f(g("se_beta")?, 4)),
                    f(g("rms_n")?, 1),
                ])
            })
            .collect::<Result<_>>()?;
        d.h(2, "Midsole characterization (Table 2-like fit of Eq. 1)");
        d.table(
            ["set", "R²", "α1 [N/mm]", "α2 [N/mm²]", "α3 [N/mm³]", "β [N s/mm²]", "RMS [N]"].map(String::from).to_vec(),
            rows,
        );
        d.p("Paper (P Tab. 2): SOFT-RF 27.48 / 2.80 / 0.14 / 0.03, SOFT-FF 111.50 / −6.63 / 1.67 / 0.15, CONTROL-RF 42.28 / 4.01 / 0.24 / 0.07, CONTROL-FF 111.30 / −3.24 / 2.02 / 0.29. The Instron files shipped in data/instron are synthetic stand-ins (see data/instron/README.md).");
        let solve_cfg: super::solve::SolveSection =
            serde_json::from_value(ctx.study.section("solve").clone()).unwrap_or_default();
        d.p(&format!(
            "Contact parameters used by the simulations: {}.",
            if solve_cfg.contact == "fitted" { "this fit" } else { "P Tab. 2" }
        ));
        d.p(&source(&fit, "parameters.parquet"));
        ctx.out.write_bytes("fig5.svg", &std::fs::read(fit.path("fig5.svg")).context("fit_contact fig5.svg")?, None)?;
        ctx.out.write_bytes("fig5.png", &std::fs::read(fit.path("fig5.png")).context("fit_contact fig5.png")?, None)?;
        d.figure("fig5.svg", "Fig. 5: measured vs fitted force–deformation, RF-1, both materials (also fig5.png)");
        let summ: serde_json::Value = fit.json("summary")?;
        for (k, label) in [("energy_test_measured", "measured"), ("energy_test_fitted", "fitted")] {
            if let Some(t) = summ.get(k).filter(|v| !v.is_null()) {
                d.p(&format!(
                    "Instron energy loss per step ({label}), SOFT − CONTROL: mean {} J, t = {}, p = {} (n = {}).",
                    f(t["mean_diff"].as_f64().unwrap_or(f64::NAN), 3),
                    f(t["t"].as_f64().unwrap_or(f64::NAN), 2),
                    p_fmt(t["p_less"].as_f64().unwrap_or(f64::NAN)),
                    t["n"]
                ));
            }
        }
        d.p(&source(&fit, "summary.json"));

        // Convergence summary.
        let solves = solve.table("solves")?;
        let (sw, smat, sst, sok, sit, swall, satt) = (
            solves.f64("w")?,
            solves.str("material")?,
            solves.str("status")?,
            solves.bool("success")?,
            solves.i64("iterations")?,
            solve.table("timings")?.f64("wall_s")?.to_vec(),
            solves.i64("attempts")?,
        );
        let mut conv: BTreeMap<(u64, String), Vec<usize>> = BTreeMap::new();
        for i in 0..solves.n_rows() {
            conv.entry((sw[i].to_bits(), smat[i].clone())).or_default().push(i);
        }
        let med = |mut v: Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
        };
        let rows: Vec<Vec<String>> = conv
            .iter()
            .map(|((wb, mat), idx)| {
                vec![
                    format!("{}", f64::from_bits(*wb)),
                    mat.clone(),
                    idx.len().to_string(),
                    idx.iter().filter(|&&i| sok[i]).count().to_string(),
                    idx.iter().filter(|&&i| sst[i] == "Solve_Succeeded").count().to_string(),
                    idx.iter().filter(|&&i| satt[i] > 1).count().to_string(),
                    f(med(idx.iter().map(|&i| sit[i] as f64).collect()), 0),
                    f(med(idx.iter().map(|&i| swall[i]).collect()), 1),
                ]
            })
            .collect();
        d.h(2, "Convergence");
        d.table(
            [
                "W",
                "material",
                "problems",
                "passed checks",
                "Solve_Succeeded",
                "retried",
                "median iterations",
                "median wall [s]",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        );
        let total_wall: f64 = swall.iter().sum();
        let total_it: i64 = sit.iter().sum();
        let polish_it: i64 = solves.i64("polish_iterations")?.iter().sum();
        d.p(&format!(
            "Solver time over the {} problems, every attempt and polish included: {} min summed ({} s per problem), {} IPOPT iterations of the accepted attempts and {} polish iterations (times from timings.parquet; the generic guess solutions are not counted).",
            solves.n_rows(),
            f(total_wall / 60.0, 1),
            f(total_wall / solves.n_rows().max(1) as f64, 1),
            total_it,
            polish_it
        ));
        let failed: Vec<String> = (0..solves.n_rows())
            .filter(|&i| !sok[i])
            .map(|i| {
                format!(
                    "{} {}: {} ({})",
                    solves.str("item").map(|v| v[i].clone()).unwrap_or_default(),
                    sst[i],
                    solves.str("issues").map(|v| v[i].clone()).unwrap_or_default(),
                    solves.str("item_key").map(|v| v[i].clone()).unwrap_or_default()
                )
            })
            .collect();
        if failed.is_empty() {
            d.p("Every solve passed the checks of MODEL.md 8.9 (IPOPT success, T away from its bounds, a flight phase, duty factor < 0.5, J in a sane range, periodicity).");
        } else {
            d.p("Solves that failed the checks (excluded from the paired statistics):");
            d.code(&failed.join("\n"));
        }
        let sflags = solves.str("flags")?;
        let flagged: Vec<String> = (0..solves.n_rows())
            .filter(|&i| sok[i] && !sflags[i].is_empty())
            .map(|i| format!("{}: {}", solves.str("item").map(|v| v[i].clone()).unwrap_or_default(), sflags[i]))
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
        d.p(&source(&solve, "solves.parquet"));

        // Provenance.
        d.h(2, "Artifacts behind this report");
        let keys: Vec<String> = [&fit, &tracking, &solve, &met, &st]
            .iter()
            .map(|a| format!("{:<12} {}", a.manifest.stage, a.manifest.key))
            .collect();
        d.code(&keys.join("\n"));
        d.p("Audit any of them with `midsole audit <key>`; print a table with `midsole show artifacts/<stage>/<key>/<table>.parquet`.");

        ctx.out.write_bytes("report.html", d.to_html().as_bytes(), None)?;
        ctx.out.write_bytes("report.md", d.to_markdown().as_bytes(), None)?;
        ctx.note("headline", &head);
        Ok(())
    }
}
