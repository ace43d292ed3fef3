//! Stages `ingest_instron` and `fit_contact`: Instron exports to the Eq. 1
//! parameters of each material and region (P Sec. 2.1, MODEL.md 12).

use crate::contact::Eq1Params;
use crate::contact::fit::{FitOptions, Repetition, fit_contact};
use crate::contact::plot::{FitCurve, plot_fit_svg, render_fit_png};
use crate::contact::protocol::{Material, Region};
use crate::ingest::instron::{parse_manifest, read_dataset};
use crate::pipeline::{Artifact, RawInput, RunCtx, Stage, Study, Table};
use crate::stats::paired_t_test;
use anyhow::{Context, Result, anyhow};
use serde::{Deserialize, Serialize};

/// `[ingest_instron]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IngestInstronSection {
    /// Folder with `manifest.toml` and the exports it lists (relative to the study file).
    #[serde(default = "default_instron_dir")]
    pub dir: String,
}

fn default_instron_dir() -> String {
    "../data/instron".into()
}

impl Default for IngestInstronSection {
    fn default() -> Self {
        IngestInstronSection { dir: default_instron_dir() }
    }
}

/// `[fit_contact]` (MODEL.md 12.4; defaults are the contact module's documented choices).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitContactSection {
    /// Load onset = first crossing of this fraction of the setup's F_max.
    #[serde(default)]
    pub onset_fraction: Option<f64>,
    /// Half window of the Savitzky–Golay differentiator for δ̇ [s].
    #[serde(default)]
    pub sg_half_window_s: Option<f64>,
}

fn material(s: &str) -> Result<Material> {
    Material::ALL.into_iter().find(|m| m.as_str() == s).ok_or_else(|| anyhow!("unknown material `{s}`"))
}
fn region(s: &str) -> Result<Region> {
    Region::ALL.into_iter().find(|m| m.as_str() == s).ok_or_else(|| anyhow!("unknown region `{s}`"))
}

/// Stage `ingest_instron`: every export listed in the manifest, parsed, unit-converted
/// and sign-normalised, as one long table.
pub struct IngestInstron;

impl Stage<super::StudyConfig> for IngestInstron {
    fn name(&self) -> &'static str {
        "ingest_instron"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &[]
    }
    fn location_keys(&self) -> &'static [&'static str] {
        &["dir"]
    }
    fn raw_inputs(&self, study: &Study, config: &super::StudyConfig) -> Result<Vec<RawInput>> {
        let sec = &config.ingest_instron;
        let dir = study.resolve(&sec.dir);
        let mpath = dir.join("manifest.toml");
        let text = std::fs::read_to_string(&mpath)
            .map_err(|e| study.key_error("ingest_instron.dir", format!("cannot read {}: {e}", mpath.display())))?;
        let manifest = parse_manifest(&text, &mpath)?;
        let mut v = vec![RawInput { label: "manifest.toml".into(), path: mpath }];
        for r in manifest.recordings {
            let path = dir.join(&r.file);
            if !path.is_file() {
                return Err(study.key_error(
                    "ingest_instron.dir",
                    format!("{} lists {}, which does not exist", dir.join("manifest.toml").display(), path.display()),
                ));
            }
            v.push(RawInput { label: r.file.clone(), path });
        }
        Ok(v)
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let sec = &config.ingest_instron;
        let recs = read_dataset(&ctx.study.resolve(&sec.dir))?;
        let mut t: (Vec<String>, Vec<String>, Vec<i64>, Vec<i64>, Vec<f64>, Vec<f64>, Vec<f64>) = Default::default();
        let mut files: (Vec<String>, Vec<String>, Vec<i64>) = Default::default();
        for r in &recs {
            let n = r.curve.t_s.len();
            t.0.extend(std::iter::repeat_n(r.entry.material.as_str().to_string(), n));
            t.1.extend(std::iter::repeat_n(r.entry.region.as_str().to_string(), n));
            t.2.extend(std::iter::repeat_n(r.entry.setup as i64, n));
            t.3.extend(std::iter::repeat_n(r.entry.repetition as i64, n));
            t.4.extend(&r.curve.t_s);
            t.5.extend(&r.curve.d_mm);
            t.6.extend(&r.curve.f_n);
            files.0.push(r.entry.file.clone());
            files.1.push(format!("{:?}", r.format));
            files.2.push(n as i64);
        }
        let table = Table::new()
            .with("material", t.0)
            .with("region", t.1)
            .with("setup", t.2)
            .with("rep", t.3)
            .with("t_s", t.4)
            .with("d_mm", t.5)
            .with("F_N", t.6)
            .with_meta("units", "s, mm, N; compression positive");
        ctx.out.write_table("curves", &table)?;
        let ft = Table::new().with("file", files.0).with("format", files.1).with("samples", files.2);
        ctx.out.write_table("recordings", &ft)?;
        ctx.note("recordings", recs.len());
        Ok(())
    }
}

/// Stage `fit_contact`: averaged setups, the Eq. 1 fit per material × region
/// (Table 2-like), per-setup quality, hysteresis energy and Fig. 5.
pub struct FitContact;

impl Stage<super::StudyConfig> for FitContact {
    fn name(&self) -> &'static str {
        "fit_contact"
    }
    fn version(&self) -> &'static str {
        "2"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["ingest_instron"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let sec = &config.fit_contact;
        let mut opts = FitOptions::default();
        if let Some(f) = sec.onset_fraction {
            opts.onset_fraction = f;
        }
        if let Some(w) = sec.sg_half_window_s {
            opts.sg_half_window_s = w;
        }
        let c = ctx.input("ingest_instron")?.table("curves")?;
        let (mat, reg, setup, rep) = (c.str("material")?, c.str("region")?, c.i64("setup")?, c.i64("rep")?);
        let (t, d, f) = (c.f64("t_s")?, c.f64("d_mm")?, c.f64("F_N")?);
        // Contiguous row ranges of each recording.
        let mut ranges = Vec::new();
        let mut start = 0;
        for i in 1..=c.n_rows() {
            if i == c.n_rows()
                || rep[i] != rep[start]
                || setup[i] != setup[start]
                || reg[i] != reg[start]
                || mat[i] != mat[start]
            {
                ranges.push((start, i));
                start = i;
            }
        }
        let mut reps = Vec::with_capacity(ranges.len());
        for &(a, b) in &ranges {
            reps.push(Repetition {
                material: material(&mat[a])?,
                region: region(&reg[a])?,
                setup: setup[a] as u32,
                repetition: rep[a] as u32,
                source: "ingest_instron/curves",
                t_s: &t[a..b],
                d_mm: &d[a..b],
                f_n: &f[a..b],
            });
        }
        let (report, averaged) = fit_contact(&reps, &opts)?;
        // Table 2-like parameters.
        let fits = &report.fits;
        let p = |g: &dyn Fn(&crate::contact::fit::RegionFit) -> f64| fits.iter().map(g).collect::<Vec<f64>>();
        let pt = Table::new()
            .with("material", fits.iter().map(|x| x.material.as_str().to_string()).collect::<Vec<_>>())
            .with("region", fits.iter().map(|x| x.region.as_str().to_string()).collect::<Vec<_>>())
            .with("n_setups", fits.iter().map(|x| x.n_setups as i64).collect::<Vec<_>>())
            .with("n_samples", fits.iter().map(|x| x.fit.n_samples as i64).collect::<Vec<_>>())
            .with("r2", p(&|x| x.fit.r2_pearson))
            .with("r2_cod", p(&|x| x.fit.r2_cod))
            .with("alpha1", p(&|x| x.fit.params.alpha1))
            .with("alpha2", p(&|x| x.fit.params.alpha2))
            .with("alpha3", p(&|x| x.fit.params.alpha3))
            .with("beta", p(&|x| x.fit.params.beta))
            .with("se_alpha1", p(&|x| x.fit.std_errors[0]))
            .with("se_alpha2", p(&|x| x.fit.std_errors[1]))
            .with("se_alpha3", p(&|x| x.fit.std_errors[2]))
            .with("se_beta", p(&|x| x.fit.std_errors[3]))
            .with("rms_n", p(&|x| x.fit.rms_n))
            .with("setup_weighted_alpha1", p(&|x| x.fit_setup_weighted.params.alpha1))
            .with("setup_weighted_alpha2", p(&|x| x.fit_setup_weighted.params.alpha2))
            .with("setup_weighted_alpha3", p(&|x| x.fit_setup_weighted.params.alpha3))
            .with("setup_weighted_beta", p(&|x| x.fit_setup_weighted.params.beta))
            .with_meta("units", "alpha1 N/mm, alpha2 N/mm^2, alpha3 N/mm^3, beta N s/mm^2, rms N")
            .with_meta(
                "r2",
                "squared Pearson correlation of measured and fitted force (MODEL.md 12.4); r2_cod = 1 - SSres/SStot",
            );
        ctx.out.write_table("parameters", &pt)?;
        let s = &report.setups;
        let q = |g: &dyn Fn(&crate::contact::fit::SetupResult) -> f64| s.iter().map(g).collect::<Vec<f64>>();
        let st = Table::new()
            .with("material", s.iter().map(|x| x.material.as_str().to_string()).collect::<Vec<_>>())
            .with("region", s.iter().map(|x| x.region.as_str().to_string()).collect::<Vec<_>>())
            .with("setup", s.iter().map(|x| x.setup as i64).collect::<Vec<_>>())
            .with("n_repetitions", s.iter().map(|x| x.n_repetitions as i64).collect::<Vec<_>>())
            .with("r2", q(&|x| x.r2_pearson))
            .with("r2_cod", q(&|x| x.r2_cod))
            .with("rms_n", q(&|x| x.rms_n))
            .with("peak_force_n", q(&|x| x.peak_force_n))
            .with("peak_deformation_mm", q(&|x| x.peak_deformation_mm))
            .with("energy_measured_j", q(&|x| x.energy_measured_j))
            .with("energy_fitted_j", q(&|x| x.energy_fitted_j));
        ctx.out.write_table("setups", &st)?;
        // Energy loss per step (RF-k + FF-k) and the paired test SOFT < CONTROL (MODEL.md 12.5).
        let steps = &report.steps;
        let et = Table::new()
            .with("material", steps.iter().map(|x| x.material.as_str().to_string()).collect::<Vec<_>>())
            .with("setup", steps.iter().map(|x| x.setup as i64).collect::<Vec<_>>())
            .with("measured_j", steps.iter().map(|x| x.measured_j).collect::<Vec<_>>())
            .with("fitted_j", steps.iter().map(|x| x.fitted_j).collect::<Vec<_>>());
        ctx.out.write_table("energy", &et)?;
        let by = |m: Material, fitted: bool| {
            let mut v: Vec<(u32, f64)> = steps
                .iter()
                .filter(|x| x.material == m)
                .map(|x| (x.setup, if fitted { x.fitted_j } else { x.measured_j }))
                .collect();
            v.sort_by_key(|x| x.0);
            v.into_iter().map(|x| x.1).collect::<Vec<f64>>()
        };
        let test_measured = paired_t_test(&by(Material::Soft, false), &by(Material::Control, false));
        let test_fitted = paired_t_test(&by(Material::Soft, true), &by(Material::Control, true));
        ctx.out.write_json(
            "summary",
            &serde_json::json!({
                "report": report, "energy_test_measured": test_measured, "energy_test_fitted": test_fitted,
            }),
        )?;
        // Fig. 5: measured vs fitted force-deformation, RF-1, both materials.
        let curves: Vec<FitCurve> = averaged
            .iter()
            .filter(|a| a.region == Region::Rf && a.setup == 1)
            .filter_map(|a| report.params(a.material, a.region).map(|p| FitCurve::from_averaged(a, &p)))
            .collect();
        let tmp = ctx.out.tmp_dir().join("fig5.svg.part");
        let title = "RF-1: measured vs Eq. 1 fit";
        plot_fit_svg(&tmp, title, &curves, (720, 480))?;
        let svg = std::fs::read(&tmp).context("reading the rendered Fig. 5")?;
        std::fs::remove_file(&tmp)?;
        ctx.out.write_bytes("fig5.svg", &svg, None)?;
        ctx.out.write_bytes("fig5.png", &render_fit_png(title, &curves, (720, 480))?, None)?;
        ctx.note("table2", report.table2_markdown());
        Ok(())
    }
}

/// (RF, FF) Eq. 1 parameters of a material from the fit_contact artifact's
/// `parameters.parquet` (columns material, region, alpha1, alpha2, alpha3, beta).
pub fn fitted_parameters(fit: &Artifact, material: &str) -> Result<(Eq1Params, Eq1Params)> {
    let t = fit.table("parameters")?;
    let (mat, reg) = (t.str("material")?, t.str("region")?);
    let (a1, a2, a3, b) = (t.f64("alpha1")?, t.f64("alpha2")?, t.f64("alpha3")?, t.f64("beta")?);
    let find = |region: &str| {
        (0..t.n_rows())
            .find(|&i| mat[i] == material && reg[i] == region)
            .map(|i| Eq1Params { alpha1: a1[i], alpha2: a2[i], alpha3: a3[i], beta: b[i] })
            .ok_or_else(|| anyhow!("fit_contact has no {material}/{region} parameters"))
    };
    Ok((find("rf")?, find("ff")?))
}
