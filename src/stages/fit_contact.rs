//! Stage `fit_contact`: averaged setups, the Eq. 1 fit per material × region
//! (P Tab. 2-like), per-setup quality, hysteresis energy and Fig. 5 (P Sec. 2.1,
//! MODEL.md 12.4–12.5).

use super::ingest_instron::{read_curves, sources};
use crate::contact::Eq1Params;
use crate::contact::fit::{
    AveragedSetup, ContactFitReport, FitOptions, RegionFit, SetupResult, StepEnergy, fit_contact, step_pairs,
};
use crate::ingest::instron::read_entries;
use crate::ingest::recording::{Material, Region, Repetition};
use crate::pipeline::{Artifact, RunCtx, Stage, Study, Table};
use crate::report::fit_plot::{FitCurve, plot_fit_svg, render_fit_png};
use crate::stats::paired_t_test;
use anyhow::{Context, Result, anyhow};
use serde::{Deserialize, Serialize};

/// `[fit_contact]` (MODEL.md 12.4). An absent fit option keeps the contact
/// module's documented choice ([`FitOptions::default`], the one set of
/// defaults); the absent keys are part of the stage key as they are.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitContactSection {
    /// Load onset = first crossing of this fraction of the setup's F_max.
    pub onset_fraction: Option<f64>,
    /// Half window of the Savitzky–Golay differentiator for δ̇ [s].
    pub sg_half_window_s: Option<f64>,
    /// Smallest accepted R² (squared Pearson correlation, MODEL.md 12.4) of a
    /// material × region fit; the synthetic stand-ins give 0.994–0.998.
    pub min_r2: f64,
    /// Deformation range over which every contact law used must stiffen
    /// (dF/dδ > 0) [mm]: twice the 8–10 mm that the P Tab. 1 protocol and the
    /// running solves reach, so a law that turns over just beyond the tested
    /// range is caught too.
    pub law_range_mm: f64,
}

impl Default for FitContactSection {
    fn default() -> Self {
        FitContactSection { onset_fraction: None, sg_half_window_s: None, min_r2: 0.95, law_range_mm: 20.0 }
    }
}

impl FitContactSection {
    /// Ranges: `onset_fraction` in (0, 1), `sg_half_window_s` in (0, 0.1] s (a
    /// loading lasts about 0.1 s), `min_r2` in [0, 1], `law_range_mm` > 0.
    pub fn validate(&self) -> Result<(), super::Invalid> {
        if let Some(f) = self.onset_fraction {
            super::open_unit("onset_fraction", f)?;
        }
        if let Some(h) = self.sg_half_window_s {
            super::positive("sg_half_window_s", h)?;
            if h > 0.1 {
                return Err(super::Invalid::new(
                    "sg_half_window_s",
                    format!("{h} s is longer than a loading (at most 0.1 s)"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.min_r2) {
            return Err(super::Invalid::new("min_r2", format!("{} must lie between 0 and 1", self.min_r2)));
        }
        super::positive("law_range_mm", self.law_range_mm)
    }

    /// The fit options: the defaults with the keys given in the study file.
    pub fn options(&self) -> FitOptions {
        let d = FitOptions::default();
        FitOptions {
            onset_fraction: self.onset_fraction.unwrap_or(d.onset_fraction),
            sg_half_window_s: self.sg_half_window_s.unwrap_or(d.sg_half_window_s),
            ..d
        }
    }
}

/// One material × region of the `parameters` table (units: alpha1 N/mm, alpha2
/// N/mm², alpha3 N/mm³, beta N s/mm², rms N).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterRow {
    pub material: Material,
    pub region: Region,
    pub n_setups: i64,
    pub n_samples: i64,
    /// Squared Pearson correlation of measured and fitted force (MODEL.md 12.4).
    pub r2: f64,
    /// 1 − SS_res/SS_tot.
    pub r2_cod: f64,
    pub alpha1: f64,
    pub alpha2: f64,
    pub alpha3: f64,
    pub beta: f64,
    pub se_alpha1: f64,
    pub se_alpha2: f64,
    pub se_alpha3: f64,
    pub se_beta: f64,
    pub rms_n: f64,
    pub setup_weighted_alpha1: f64,
    pub setup_weighted_alpha2: f64,
    pub setup_weighted_alpha3: f64,
    pub setup_weighted_beta: f64,
}

impl ParameterRow {
    fn new(x: &RegionFit) -> Self {
        let (f, w) = (&x.fit, &x.fit_setup_weighted);
        ParameterRow {
            material: x.material.clone(),
            region: x.region,
            n_setups: x.n_setups as i64,
            n_samples: f.n_samples as i64,
            r2: f.r2_pearson,
            r2_cod: f.r2_cod,
            alpha1: f.params.alpha1,
            alpha2: f.params.alpha2,
            alpha3: f.params.alpha3,
            beta: f.params.beta,
            se_alpha1: f.std_errors[0],
            se_alpha2: f.std_errors[1],
            se_alpha3: f.std_errors[2],
            se_beta: f.std_errors[3],
            rms_n: f.rms_n,
            setup_weighted_alpha1: w.params.alpha1,
            setup_weighted_alpha2: w.params.alpha2,
            setup_weighted_alpha3: w.params.alpha3,
            setup_weighted_beta: w.params.beta,
        }
    }

    /// The fitted Eq. 1 parameters.
    pub fn params(&self) -> Eq1Params {
        Eq1Params { alpha1: self.alpha1, alpha2: self.alpha2, alpha3: self.alpha3, beta: self.beta }
    }
}

/// One averaged setup of the `setups` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetupRow {
    pub material: Material,
    pub region: Region,
    pub setup: i64,
    pub n_repetitions: i64,
    pub r2: f64,
    pub r2_cod: f64,
    pub rms_n: f64,
    pub peak_force_n: f64,
    pub peak_deformation_mm: f64,
    pub energy_measured_j: f64,
    pub energy_fitted_j: f64,
}

impl SetupRow {
    fn new(x: &SetupResult) -> Self {
        SetupRow {
            material: x.material.clone(),
            region: x.region,
            setup: x.setup as i64,
            n_repetitions: x.n_repetitions as i64,
            r2: x.r2_pearson,
            r2_cod: x.r2_cod,
            rms_n: x.rms_n,
            peak_force_n: x.peak_force_n,
            peak_deformation_mm: x.peak_deformation_mm,
            energy_measured_j: x.energy_measured_j,
            energy_fitted_j: x.energy_fitted_j,
        }
    }
}

/// Energy loss of one step (RF-k + FF-k) of the `energy` table (MODEL.md 12.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnergyRow {
    pub material: Material,
    pub setup: i64,
    pub measured_j: f64,
    pub fitted_j: f64,
}

impl EnergyRow {
    fn new(x: &StepEnergy) -> Self {
        EnergyRow {
            material: x.material.clone(),
            setup: x.setup as i64,
            measured_j: x.measured_j,
            fitted_j: x.fitted_j,
        }
    }
}

/// Stage `fit_contact`.
pub struct FitContact;

impl Stage<super::StudyConfig> for FitContact {
    fn name(&self) -> &'static str {
        "fit_contact"
    }
    fn version(&self) -> &'static str {
        "3"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["ingest_instron"]
    }
    fn preflight(&self, _study: &Study, config: &super::StudyConfig) -> Result<()> {
        // Fit in memory before anything is written, so that a non-physical law
        // stops the study with nothing stored (the fit takes well under a second).
        let mut recs = Vec::new();
        for src in sources(config)? {
            recs.extend(read_entries(&src.dir, src.entries)?);
        }
        let reps: Vec<Repetition<'_>> = recs.iter().map(|r| r.repetition()).collect();
        fit_checked(&reps, config).map(|_| ())
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let curves = read_curves(ctx.input("ingest_instron")?)?;
        let reps: Vec<Repetition<'_>> = curves.iter().map(|c| c.repetition()).collect();
        let (report, averaged) = fit_checked(&reps, config)?;
        let params = Table::from_rows(&report.fits.iter().map(ParameterRow::new).collect::<Vec<_>>())?
            .with_meta("units", "alpha1 N/mm, alpha2 N/mm^2, alpha3 N/mm^3, beta N s/mm^2, rms N")
            .with_meta(
                "r2",
                "squared Pearson correlation of measured and fitted force (MODEL.md 12.4); r2_cod = 1 - SSres/SStot",
            );
        ctx.out.write_table("parameters", &params)?;
        let setups: Vec<SetupRow> = report.setups.iter().map(SetupRow::new).collect();
        ctx.out.write_table("setups", &Table::from_rows(&setups)?)?;
        let energy: Vec<EnergyRow> = report.steps.iter().map(EnergyRow::new).collect();
        ctx.out.write_table("energy", &Table::from_rows(&energy)?)?;
        // The paired test material < reference of the energy loss per step (MODEL.md 12.5).
        let reference = &config.solve.reference;
        let tests: Vec<serde_json::Value> = report
            .versus_reference
            .iter()
            .map(|c| {
                let pairs = step_pairs(&report.steps, &c.material, reference);
                let test = |j: fn(&StepEnergy) -> f64| {
                    let (m, r): (Vec<f64>, Vec<f64>) = pairs.iter().map(|&(s, c)| (j(s), j(c))).unzip();
                    paired_t_test(&m, &r)
                };
                serde_json::json!({
                    "material": c.material, "reference": reference,
                    "energy_test_measured": test(|x| x.measured_j), "energy_test_fitted": test(|x| x.fitted_j),
                })
            })
            .collect();
        ctx.out.write_json("summary", &serde_json::json!({ "report": report, "energy_tests": tests }))?;
        if !report.fits.is_empty() {
            write_fig5(ctx, &report, &averaged)?;
        }
        ctx.note("table2", report.table2_markdown());
        Ok(())
    }
}

/// The fit of the study's materials, refused when a law is not physical or fits
/// badly (errors name the material, the region and the recordings' manifest).
fn fit_checked<'a>(
    reps: &[Repetition<'a>],
    config: &super::StudyConfig,
) -> Result<(ContactFitReport, Vec<AveragedSetup>)> {
    let cfg = &config.fit_contact;
    let order = config.used_materials();
    let (report, averaged) = fit_contact(reps, &cfg.options(), &order, Some(&config.solve.reference))?;
    if let Some((f, why)) = report.first_unusable(cfg.min_r2, cfg.law_range_mm) {
        let manifest = config
            .material(&f.material)?
            .instron_dir
            .as_ref()
            .map(|d| d.join("manifest.toml").display().to_string())
            .unwrap_or_default();
        anyhow::bail!(
            "material `{}`, region {}: the Eq. 1 fit of the recordings listed in {manifest} is not usable: {why} \
             (fitted α1 = {:.4}, α2 = {:.4}, α3 = {:.4}, β = {:.4})",
            f.material.as_str(),
            f.region.as_str(),
            f.fit.params.alpha1,
            f.fit.params.alpha2,
            f.fit.params.alpha3,
            f.fit.params.beta
        );
    }
    Ok((report, averaged))
}

/// Fig. 5: measured vs fitted force–deformation, RF-1, every fitted material.
fn write_fig5(ctx: &mut RunCtx<'_>, report: &ContactFitReport, averaged: &[AveragedSetup]) -> Result<()> {
    let curves: Vec<FitCurve> = averaged
        .iter()
        .filter(|a| a.region == Region::Rf && a.setup == 1)
        .filter_map(|a| report.params(&a.material, a.region).map(|p| FitCurve::from_averaged(a, &p)))
        .collect();
    let tmp = ctx.out.tmp_dir().join("fig5.svg.part");
    let title = "RF-1: measured vs Eq. 1 fit";
    // Name what was fitted, so that an empty figure says which recordings lacked RF-1.
    let fitted = || {
        let mut m: Vec<String> = averaged.iter().map(|a| format!("{} {}-{}", a.material, a.region, a.setup)).collect();
        m.dedup();
        m.join(", ")
    };
    plot_fit_svg(&tmp, title, &curves, (720, 480))
        .with_context(|| format!("Fig. 5 needs a fitted RF-1 recording; the recordings fitted are: {}", fitted()))?;
    let svg = std::fs::read(&tmp).context("reading the rendered Fig. 5")?;
    std::fs::remove_file(&tmp)?;
    ctx.out.write_bytes("fig5.svg", &svg, None)?;
    ctx.out.write_bytes("fig5.png", &render_fit_png(title, &curves, (720, 480))?, None)?;
    Ok(())
}

/// The rows of the fit_contact artifact's `parameters` table.
pub fn parameter_rows(fit: &Artifact) -> Result<Vec<ParameterRow>> {
    fit.table("parameters")?.rows()
}

/// (RF, FF) Eq. 1 parameters of a material from the fit_contact artifact.
pub fn fitted_parameters(fit: &Artifact, material: &str) -> Result<(Eq1Params, Eq1Params)> {
    let rows = parameter_rows(fit)?;
    let find = |region: Region| {
        rows.iter()
            .find(|r| r.material.as_str() == material && r.region == region)
            .map(ParameterRow::params)
            .ok_or_else(|| anyhow!("fit_contact has no {material}/{} parameters", region.as_str()))
    };
    Ok((find(Region::Rf)?, find(Region::Ff)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    #[test]
    fn fit_tables_round_trip_with_their_columns() {
        let p = ParameterRow {
            material: Material::soft(),
            region: Region::Ff,
            n_setups: 10,
            n_samples: 1234,
            r2: 0.99,
            r2_cod: 0.98,
            alpha1: 1.0,
            alpha2: 2.0,
            alpha3: 3.0,
            beta: 0.1,
            se_alpha1: 0.01,
            se_alpha2: 0.02,
            se_alpha3: 0.03,
            se_beta: 0.001,
            rms_n: 5.0,
            setup_weighted_alpha1: 1.1,
            setup_weighted_alpha2: 2.1,
            setup_weighted_alpha3: 3.1,
            setup_weighted_beta: 0.11,
        };
        assert_round_trip(std::slice::from_ref(&p));
        assert_eq!(
            Table::from_rows(&[p]).unwrap().names(),
            [
                "material",
                "region",
                "n_setups",
                "n_samples",
                "r2",
                "r2_cod",
                "alpha1",
                "alpha2",
                "alpha3",
                "beta",
                "se_alpha1",
                "se_alpha2",
                "se_alpha3",
                "se_beta",
                "rms_n",
                "setup_weighted_alpha1",
                "setup_weighted_alpha2",
                "setup_weighted_alpha3",
                "setup_weighted_beta"
            ]
        );
        assert_round_trip(&[SetupRow {
            material: Material::control(),
            region: Region::Rf,
            setup: 3,
            n_repetitions: 20,
            r2: 0.9,
            r2_cod: 0.8,
            rms_n: 4.0,
            peak_force_n: 1000.0,
            peak_deformation_mm: 6.0,
            energy_measured_j: 1.5,
            energy_fitted_j: 1.4,
        }]);
        assert_round_trip(&[EnergyRow { material: Material::soft(), setup: 1, measured_j: 2.0, fitted_j: 1.9 }]);
    }
}
