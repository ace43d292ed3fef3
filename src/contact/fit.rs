//! Identification of P Eq. 1 from Instron measurements (MODEL.md 12.4, 12.5).
//!
//! Processing, per material × region × setup:
//! 1. **Tare and onset** of each repetition: the force baseline is the mean of the
//!    first [`FitOptions::baseline_s`] of the record; the load onset is found as
//!    the (linearly interpolated) first crossing of baseline + `onset_fraction`·F_max
//!    and moved back to the *programmed* onset by the known haversine rise time to
//!    that fraction ([`LoadSetup::time_to_fraction`]; MODEL.md 12.4 proposal
//!    "aligned at the programmed load onset"). Crossing a 5 % threshold is far
//!    above the sensor noise, and the back-shift removes the dependence of the
//!    crossing time on F_max and t_load. Force and deformation are then tared with
//!    their means over the samples before the onset.
//! 2. **Averaging** sample by sample in time: every repetition is interpolated
//!    linearly onto one grid τ_k = k·Δt relative to its onset (Δt = the finest
//!    native sample interval of the setup) over the time span all repetitions
//!    cover, and the 20 are averaged.
//! 3. **Deformation rate** δ̇ from the averaged deformation with a Savitzky–Golay
//!    differentiator (local cubic least-squares polynomial over ±`sg_half_window_s`,
//!    shifted one-sided windows at the ends). Argument: it is a zero-phase FIR low
//!    pass and a differentiator in one, it reproduces cubic trends exactly (so it
//!    does not flatten the haversine peak the way a moving average does), its
//!    window is set in time and hence the same for 1 and 2 kHz records, and it
//!    needs no start-up transient handling at the record ends.
//! 4. **Fit** per material × region: the samples 0 ≤ τ ≤ t_unload of all setups
//!    are pooled and P Eq. 1 is fitted by ordinary linear least squares with the
//!    regressors [δ, δ², δ³, δ·δ̇], no intercept, solved by an SVD of the
//!    column-scaled design matrix (MODEL.md 12.4). Equal weight per sample is the
//!    primary result; equal weight per setup is reported as the alternative.
//! 5. **Energy loss** per setup: the closed trapezoid loop area of the averaged
//!    (δ, F) curve over the whole averaged window (MODEL.md 12.5), for the
//!    measured force and for the fitted Eq. 1 force on the measured δ(t); RF-k and
//!    FF-k are added to one "step" per setup k, summarised per material.

use crate::contact::energy::{dissipation_j, loop_area_trapezoid_j};
use crate::contact::law::Eq1Params;
use crate::contact::protocol::LoadSetup;
use crate::ingest::recording::{Material, N_SETUPS, Region, Repetition};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Units of the Eq. 1 parameters in regressor order (MODEL.md 1).
pub const PARAM_UNITS: [&str; 4] = ["N/mm", "N/mm²", "N/mm³", "N·s/mm²"];
/// Names of the Eq. 1 parameters in regressor order.
pub const PARAM_NAMES: [&str; 4] = ["alpha1", "alpha2", "alpha3", "beta"];

/// Processing choices of MODEL.md 12.4 that no source specifies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitOptions {
    /// Onset threshold as a fraction of the setup's F_max.
    pub onset_fraction: f64,
    /// Length of the record start used for the preliminary force baseline [s].
    pub baseline_s: f64,
    /// Gap between the end of the tare window and the detected onset [s].
    pub tare_guard_s: f64,
    /// Half width of the Savitzky–Golay window [s].
    pub sg_half_window_s: f64,
    /// Polynomial order of the Savitzky–Golay differentiator.
    pub sg_order: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            onset_fraction: 0.05,
            baseline_s: 0.005,
            tare_guard_s: 0.001,
            sg_half_window_s: 0.003,
            sg_order: 3,
        }
    }
}

/// Errors of the fit, naming the recording or the data set concerned.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("{origin}: setup {setup} does not exist for region {region} (P Tab. 1 has 1..=10)")]
    UnknownSetup { origin: String, region: Region, setup: u32 },
    #[error("{origin}: time, deformation and force have different lengths ({nt}, {nd}, {nf})")]
    Length { origin: String, nt: usize, nd: usize, nf: usize },
    #[error("{origin}: the force never reaches the onset threshold {threshold_n:.1} N")]
    NoOnset { origin: String, threshold_n: f64 },
    #[error(
        "{origin}: only {found} samples before the load onset at t = {onset_s:.4} s; at least {needed} needed to tare"
    )]
    NoBaseline { origin: String, onset_s: f64, found: usize, needed: usize },
    #[error("{origin}: record ends at t = {end_s:.4} s, before the end of the programmed pulse at {needed_s:.4} s")]
    Truncated { origin: String, end_s: f64, needed_s: f64 },
    #[error("{what}: {n} samples are too few for the fit")]
    TooFew { what: String, n: usize },
    #[error("{what}: the regressors [δ, δ², δ³, δδ̇] are rank deficient (singular value ratio {ratio:e})")]
    RankDeficient { what: String, ratio: f64 },
    #[error("no recordings for {material} {region}")]
    Missing { material: Material, region: Region },
}

/// Averaged curves of one setup (MODEL.md 12.4, P Fig. 3), times relative to the
/// programmed onset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AveragedSetup {
    pub material: Material,
    pub region: Region,
    pub setup: u32,
    pub n_repetitions: usize,
    /// Sample interval of the common grid [s].
    pub dt_s: f64,
    pub t_s: Vec<f64>,
    pub d_mm: Vec<f64>,
    pub f_n: Vec<f64>,
    /// Savitzky–Golay rate of `d_mm` [mm/s].
    pub ddot_mm_s: Vec<f64>,
    /// Standard deviation of the detected onsets relative to the record start [s]
    /// (diagnostic of the trigger jitter that the alignment removed).
    pub onset_sd_s: f64,
}

impl AveragedSetup {
    /// Index range of the fit window 0 ≤ τ ≤ t_unload.
    pub fn fit_range(&self, setup: &LoadSetup) -> std::ops::Range<usize> {
        let lo = self.t_s.partition_point(|&t| t < -1e-12);
        let hi = self.t_s.partition_point(|&t| t <= setup.t_unload_s + 1e-12);
        lo..hi
    }
}

/// Least-squares result for P Eq. 1 (one row of a Table 2-like table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Eq1Fit {
    pub params: Eq1Params,
    /// Standard errors in regressor order, units [`PARAM_UNITS`].
    pub std_errors: [f64; 4],
    /// Squared Pearson correlation of measured and fitted force (P's R²).
    pub r2_pearson: f64,
    /// Coefficient of determination 1 − SS_res/SS_tot (about the mean).
    pub r2_cod: f64,
    /// Root-mean-square residual [N].
    pub rms_n: f64,
    pub n_samples: usize,
}

/// Pooled fit of one material and region (MODEL.md 12.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegionFit {
    pub material: Material,
    pub region: Region,
    pub n_setups: usize,
    /// Equal weight per sample (primary).
    pub fit: Eq1Fit,
    /// Equal weight per setup (alternative of MODEL.md 12.4).
    pub fit_setup_weighted: Eq1Fit,
}

/// Fit quality and energy loss of one setup under its region's pooled fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetupResult {
    pub material: Material,
    pub region: Region,
    pub setup: u32,
    pub n_repetitions: usize,
    pub n_samples: usize,
    pub r2_pearson: f64,
    pub r2_cod: f64,
    pub rms_n: f64,
    pub peak_force_n: f64,
    pub peak_deformation_mm: f64,
    /// ∮F dδ of the averaged measured loop [J] (MODEL.md 12.5).
    pub energy_measured_j: f64,
    /// ∮F dδ of the fitted Eq. 1 force along the measured δ(t) [J].
    pub energy_fitted_j: f64,
    /// Dissipation form 10⁻³ Σ β δ δ̇² h of the fitted law [J] (MODEL.md 6.8).
    pub energy_fitted_dissipation_j: f64,
}

/// RF-k + FF-k energy loss of one material for setup k (one "step", MODEL.md 12.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepEnergy {
    pub material: Material,
    pub setup: u32,
    pub measured_j: f64,
    pub fitted_j: f64,
}

/// Mean ± SD (n − 1) over the steps of one material.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnergySummary {
    pub material: Material,
    pub n: usize,
    pub measured_mean_j: f64,
    pub measured_sd_j: f64,
    pub fitted_mean_j: f64,
    pub fitted_sd_j: f64,
}

/// The (`material`, `reference`) steps of the same setup, in the order of the
/// material's steps (setup order as [`fit_contact`] builds them): the pairs of
/// the paired comparisons of the energy loss (MODEL.md 12.5; the paper's pair is
/// SOFT vs CONTROL).
pub fn step_pairs<'a>(
    steps: &'a [StepEnergy],
    material: &Material,
    reference: &Material,
) -> Vec<(&'a StepEnergy, &'a StepEnergy)> {
    steps
        .iter()
        .filter(|s| &s.material == material)
        .filter_map(|s| steps.iter().find(|c| &c.material == reference && c.setup == s.setup).map(|c| (s, c)))
        .collect()
}

/// Paired relative change of the step energy loss of a material against the
/// reference, 100·(material − reference)/reference per setup, mean ± SD [%].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedChange {
    pub material: Material,
    pub reference: Material,
    pub n: usize,
    pub measured_mean_pct: f64,
    pub measured_sd_pct: f64,
    pub fitted_mean_pct: f64,
    pub fitted_sd_pct: f64,
}

/// The whole identification: Table 2-like fits, per-setup quality, energies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactFitReport {
    pub options: FitOptions,
    pub fits: Vec<RegionFit>,
    pub setups: Vec<SetupResult>,
    pub steps: Vec<StepEnergy>,
    pub energy: Vec<EnergySummary>,
    /// Every fitted material other than the reference against it, where both
    /// have the same setups.
    pub versus_reference: Vec<PairedChange>,
}

impl ContactFitReport {
    /// The first fit that is not usable, with why: R² (P's squared Pearson
    /// correlation, MODEL.md 12.4) below `min_r2`, or a law that is not physical
    /// over 0–`range_mm` ([`Eq1Params::check_physical`]).
    pub fn first_unusable(&self, min_r2: f64, range_mm: f64) -> Option<(&RegionFit, String)> {
        self.fits.iter().find_map(|f| {
            let why = if f.fit.r2_pearson.is_nan() || f.fit.r2_pearson < min_r2 {
                Some(format!("R² = {:.4} is below `fit_contact.min_r2` = {min_r2}", f.fit.r2_pearson))
            } else {
                f.fit.params.check_physical(range_mm).err()
            };
            why.map(|w| (f, w))
        })
    }

    /// The fitted parameters of one material and region (equal weight per sample).
    pub fn params(&self, material: &Material, region: Region) -> Option<Eq1Params> {
        self.fits.iter().find(|f| &f.material == material && f.region == region).map(|f| f.fit.params)
    }

    /// A P Tab. 2-like Markdown table with standard errors, units and both R².
    pub fn table2_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str("| set | R² (Pearson) | R² (1−SSres/SStot) | α1 [N/mm] | α2 [N/mm²] | α3 [N/mm³] | β [N·s/mm²] | RMS [N] | n |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|\n");
        for f in &self.fits {
            let p = f.fit.params.as_array();
            let e = f.fit.std_errors;
            s.push_str(&format!(
                "| {}-{} | {:.4} | {:.4} | {:.2} ± {:.2} | {:.3} ± {:.3} | {:.4} ± {:.4} | {:.4} ± {:.4} | {:.1} | {} |\n",
                f.material.label(),
                f.region.label(),
                f.fit.r2_pearson,
                f.fit.r2_cod,
                p[0],
                e[0],
                p[1],
                e[1],
                p[2],
                e[2],
                p[3],
                e[3],
                f.fit.rms_n,
                f.fit.n_samples
            ));
        }
        s
    }
}

// ---- Savitzky–Golay differentiator -------------------------------------------

/// Savitzky–Golay first derivative of `y` sampled at interval `dt`: at every
/// sample, the slope at that sample of the least-squares polynomial of degree
/// `order` through the 2·`half`+1 samples of the window centred on it, or of the
/// first/last 2·`half`+1 samples near the ends. Reproduces polynomials of degree
/// ≤ `order` exactly (up to rounding). Returns an empty vector for empty input;
/// when `y` is shorter than a window the window shrinks to the whole series.
pub fn savgol_derivative(y: &[f64], dt: f64, half: usize, order: usize) -> Vec<f64> {
    let n = y.len();
    if n == 0 {
        return Vec::new();
    }
    let width = (2 * half + 1).min(n);
    let order = order.min(width - 1);
    let half_eff = (width - 1) / 2;
    let mut out = vec![0.0; n];
    // interior weights are the same everywhere: compute once
    let centre = sg_weights(width, half_eff, order);
    for (i, o) in out.iter_mut().enumerate() {
        let (start, pos) = if i < half_eff {
            (0, i)
        } else if i + half_eff >= n {
            (n - width, i - (n - width))
        } else {
            (i - half_eff, half_eff)
        };
        let acc: f64 = if pos == half_eff && width == 2 * half_eff + 1 {
            centre.iter().zip(&y[start..start + width]).map(|(w, v)| w * v).sum()
        } else {
            sg_weights(width, pos, order).iter().zip(&y[start..start + width]).map(|(w, v)| w * v).sum()
        };
        *o = acc / dt;
    }
    out
}

/// Weights w_k (k = 0..width) with Σ w_k y_k = p'(0) for the least-squares
/// polynomial p of degree `order` through (k − pos, y_k), unit sample interval.
fn sg_weights(width: usize, pos: usize, order: usize) -> Vec<f64> {
    let v = DMatrix::from_fn(width, order + 1, |k, p| (k as f64 - pos as f64).powi(p as i32));
    let vtv = v.transpose() * &v;
    // the derivative at 0 is coefficient 1: weights = e₁ᵀ (VᵀV)⁻¹ Vᵀ
    let inv = vtv.try_inverse().unwrap_or_else(|| DMatrix::zeros(order + 1, order + 1));
    let row = inv.row(1.min(order)) * v.transpose();
    if order == 0 {
        return vec![0.0; width];
    }
    row.iter().copied().collect()
}

// ---- least squares --------------------------------------------------------------

/// Ordinary (or weighted) linear least squares for P Eq. 1 with the regressors
/// [δ, δ², δ³, δ·δ̇] and no intercept (MODEL.md 12.4), by an SVD of the design
/// matrix with unit-norm columns. Standard errors from σ̂²(XᵀWX)⁻¹ with
/// σ̂² = Σw r²/(n − 4) (weights normalised to mean 1). `weights` = `None` gives
/// equal weight per sample. `what` names the data in errors.
pub fn least_squares_eq1(
    what: &str,
    delta: &[f64],
    ddot: &[f64],
    force: &[f64],
    weights: Option<&[f64]>,
) -> Result<Eq1Fit, FitError> {
    let n = delta.len().min(ddot.len()).min(force.len());
    if n <= 4 {
        return Err(FitError::TooFew { what: what.to_string(), n });
    }
    let mean_w = weights.map(|w| w[..n].iter().sum::<f64>() / n as f64).unwrap_or(1.0);
    let sw = |i: usize| weights.map(|w| (w[i] / mean_w).sqrt()).unwrap_or(1.0);
    let mut x = DMatrix::<f64>::zeros(n, 4);
    let mut b = DVector::<f64>::zeros(n);
    for i in 0..n {
        let d = delta[i];
        let s = sw(i);
        x[(i, 0)] = s * d;
        x[(i, 1)] = s * d * d;
        x[(i, 2)] = s * d * d * d;
        x[(i, 3)] = s * d * ddot[i];
        b[i] = s * force[i];
    }
    let mut scale = [0.0; 4];
    for (j, sc) in scale.iter_mut().enumerate() {
        let norm = x.column(j).norm();
        *sc = if norm > 0.0 { norm } else { 1.0 };
        x.column_mut(j).scale_mut(1.0 / *sc);
    }
    let svd = x.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    let ratio = if smax > 0.0 { smin / smax } else { 0.0 };
    // NaN-safe: a NaN ratio (non-finite data) is rejected as well
    if ratio.is_nan() || ratio <= 1e-12 {
        return Err(FitError::RankDeficient { what: what.to_string(), ratio });
    }
    let (u, vt) = (svd.u.as_ref().expect("u computed"), svd.v_t.as_ref().expect("v computed"));
    let utb = u.transpose() * &b;
    let mut theta_s = DVector::<f64>::zeros(4);
    for k in 0..4 {
        theta_s += vt.row(k).transpose() * (utb[k] / svd.singular_values[k]);
    }
    let theta: Vec<f64> = (0..4).map(|j| theta_s[j] / scale[j]).collect();
    let params = Eq1Params::from_array([theta[0], theta[1], theta[2], theta[3]]);
    // residuals and R² on the (weighted) data
    let mut ss_res = 0.0;
    let mut sum_w = 0.0;
    let (mut sf, mut sfh, mut sff, mut shh, mut sfhh) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let w = sw(i) * sw(i);
        let fh = params.force(delta[i], ddot[i]);
        let f = force[i];
        ss_res += w * (f - fh) * (f - fh);
        sum_w += w;
        sf += w * f;
        sfh += w * fh;
        sff += w * f * f;
        shh += w * fh * fh;
        sfhh += w * f * fh;
    }
    let mf = sf / sum_w;
    let mh = sfh / sum_w;
    let cov_fh = sfhh / sum_w - mf * mh;
    let var_f = sff / sum_w - mf * mf;
    let var_h = shh / sum_w - mh * mh;
    let r2_pearson = cov_fh * cov_fh / (var_f * var_h);
    let r2_cod = 1.0 - ss_res / (var_f * sum_w);
    let sigma2 = ss_res / (n as f64 - 4.0);
    // (XᵀX)⁻¹ in scaled coordinates = V Σ⁻² Vᵀ
    let mut std_errors = [0.0; 4];
    for (j, se) in std_errors.iter_mut().enumerate() {
        let mut c = 0.0;
        for k in 0..4 {
            let v = vt[(k, j)];
            c += v * v / (svd.singular_values[k] * svd.singular_values[k]);
        }
        *se = (sigma2 * c).sqrt() / scale[j];
    }
    Ok(Eq1Fit { params, std_errors, r2_pearson, r2_cod, rms_n: (ss_res / sum_w).sqrt(), n_samples: n })
}

// ---- averaging --------------------------------------------------------------------

/// Tares, aligns at the programmed onset and averages the repetitions of one
/// setup (steps 1–3 of the module docs). All `reps` must belong to `setup`.
pub fn average_setup(
    setup: &LoadSetup,
    material: Material,
    reps: &[Repetition<'_>],
    opts: &FitOptions,
) -> Result<AveragedSetup, FitError> {
    struct Aligned<'a> {
        t_on: f64,
        f0: f64,
        d0: f64,
        rep: &'a Repetition<'a>,
    }
    let mut aligned = Vec::with_capacity(reps.len());
    let mut dt = f64::INFINITY;
    for rep in reps {
        let src = || rep.source.to_string();
        let (t, d, f) = (rep.t_s, rep.d_mm, rep.f_n);
        if t.len() != d.len() || t.len() != f.len() {
            return Err(FitError::Length { origin: src(), nt: t.len(), nd: d.len(), nf: f.len() });
        }
        if t.len() < 2 {
            return Err(FitError::NoOnset { origin: src(), threshold_n: f64::NAN });
        }
        let mut ints: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        ints.sort_by(f64::total_cmp);
        dt = dt.min(ints[ints.len() / 2]);
        // preliminary baseline over the record start
        let nb = t.partition_point(|&x| x < t[0] + opts.baseline_s).max(1);
        let fb = f[..nb].iter().sum::<f64>() / nb as f64;
        let thr = fb + opts.onset_fraction * setup.f_max_n;
        let i = f.iter().position(|&x| x >= thr).ok_or(FitError::NoOnset { origin: src(), threshold_n: thr })?;
        if i == 0 {
            return Err(FitError::NoBaseline { origin: src(), onset_s: t[0], found: 0, needed: 3 });
        }
        let tc = t[i - 1] + (thr - f[i - 1]) / (f[i] - f[i - 1]) * (t[i] - t[i - 1]);
        let t_on = tc - setup.time_to_fraction(opts.onset_fraction);
        let nt = t.partition_point(|&x| x < t_on - opts.tare_guard_s);
        if nt < 3 {
            return Err(FitError::NoBaseline { origin: src(), onset_s: t_on, found: nt, needed: 3 });
        }
        let end = t[t.len() - 1];
        if end < t_on + setup.t_unload_s {
            return Err(FitError::Truncated { origin: src(), end_s: end, needed_s: t_on + setup.t_unload_s });
        }
        let f0 = f[..nt].iter().sum::<f64>() / nt as f64;
        let d0 = d[..nt].iter().sum::<f64>() / nt as f64;
        aligned.push(Aligned { t_on, f0, d0, rep });
    }
    if aligned.is_empty() {
        return Err(FitError::Missing { material, region: setup.region });
    }
    let start = aligned.iter().map(|a| a.rep.t_s[0] - a.t_on).fold(f64::NEG_INFINITY, f64::max);
    let end = aligned.iter().map(|a| a.rep.t_s[a.rep.t_s.len() - 1] - a.t_on).fold(f64::INFINITY, f64::min);
    let k0 = (start / dt - 1e-9).ceil() as i64;
    let k1 = (end / dt + 1e-9).floor() as i64;
    let grid: Vec<f64> = (k0..=k1).map(|k| k as f64 * dt).collect();
    let m = grid.len();
    let mut d_sum = vec![0.0; m];
    let mut f_sum = vec![0.0; m];
    for a in &aligned {
        let (t, d, f) = (a.rep.t_s, a.rep.d_mm, a.rep.f_n);
        let mut j = 0;
        for (k, &tau) in grid.iter().enumerate() {
            let tt = tau + a.t_on;
            while j + 2 < t.len() && t[j + 1] < tt {
                j += 1;
            }
            let w = ((tt - t[j]) / (t[j + 1] - t[j])).clamp(0.0, 1.0);
            d_sum[k] += d[j] + w * (d[j + 1] - d[j]) - a.d0;
            f_sum[k] += f[j] + w * (f[j + 1] - f[j]) - a.f0;
        }
    }
    let nr = aligned.len() as f64;
    let d_mm: Vec<f64> = d_sum.iter().map(|x| x / nr).collect();
    let f_n: Vec<f64> = f_sum.iter().map(|x| x / nr).collect();
    let half = (opts.sg_half_window_s / dt).round().max(1.0) as usize;
    let ddot_mm_s = savgol_derivative(&d_mm, dt, half, opts.sg_order);
    let rel: Vec<f64> = aligned.iter().map(|a| a.t_on - a.rep.t_s[0]).collect();
    let mr = rel.iter().sum::<f64>() / nr;
    let onset_sd_s =
        if rel.len() > 1 { (rel.iter().map(|x| (x - mr).powi(2)).sum::<f64>() / (nr - 1.0)).sqrt() } else { 0.0 };
    Ok(AveragedSetup {
        material,
        region: setup.region,
        setup: setup.id,
        n_repetitions: aligned.len(),
        dt_s: dt,
        t_s: grid,
        d_mm,
        f_n,
        ddot_mm_s,
        onset_sd_s,
    })
}

/// Averages every setup found in `reps`, grouped and sorted by
/// (material, region, setup).
pub fn average_all(reps: &[Repetition<'_>], opts: &FitOptions) -> Result<Vec<AveragedSetup>, FitError> {
    let mut groups: BTreeMap<(&Material, Region, u32), Vec<Repetition<'_>>> = BTreeMap::new();
    for r in reps {
        groups.entry((r.material, r.region, r.setup)).or_default().push(*r);
    }
    let mut out = Vec::with_capacity(groups.len());
    for ((material, region, id), mut g) in groups {
        g.sort_by_key(|r| r.repetition);
        let setup = LoadSetup::get(region, id).ok_or_else(|| FitError::UnknownSetup {
            origin: g[0].source.to_string(),
            region,
            setup: id,
        })?;
        out.push(average_setup(&setup, material.clone(), &g, opts)?);
    }
    Ok(out)
}

// ---- the whole identification ----------------------------------------------------

/// The materials of `avg` in the order of `order` (then any others by name).
fn materials_in(avg: &[AveragedSetup], order: &[Material]) -> Vec<Material> {
    let mut found: Vec<Material> = avg.iter().map(|a| a.material.clone()).collect();
    found.sort();
    found.dedup();
    let rank = |m: &Material| order.iter().position(|o| o == m).unwrap_or(order.len());
    found.sort_by_key(|m| rank(m));
    found
}

/// Fits P Eq. 1 per material × region to averaged setups and evaluates every
/// setup (steps 4–5 of the module docs). Materials are reported in `order` and
/// compared with `reference` when given.
pub fn fit_averaged(
    avg: &[AveragedSetup],
    opts: &FitOptions,
    order: &[Material],
    reference: Option<&Material>,
) -> Result<ContactFitReport, FitError> {
    let materials = materials_in(avg, order);
    let mut fits = Vec::new();
    let mut setups = Vec::new();
    for material in materials.iter().cloned() {
        for region in Region::ALL {
            let group: Vec<&AveragedSetup> =
                avg.iter().filter(|a| a.material == material && a.region == region).collect();
            if group.is_empty() {
                continue;
            }
            let (mut d, mut v, mut f, mut w) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for a in &group {
                let setup = LoadSetup::get(region, a.setup).ok_or_else(|| FitError::UnknownSetup {
                    origin: format!("{material} {region}"),
                    region,
                    setup: a.setup,
                })?;
                let r = a.fit_range(&setup);
                let ns = r.len().max(1) as f64;
                d.extend_from_slice(&a.d_mm[r.clone()]);
                v.extend_from_slice(&a.ddot_mm_s[r.clone()]);
                f.extend_from_slice(&a.f_n[r.clone()]);
                w.extend(std::iter::repeat_n(1.0 / ns, r.len()));
            }
            let what = format!("{material}-{region}");
            let fit = least_squares_eq1(&what, &d, &v, &f, None)?;
            let fit_setup_weighted = least_squares_eq1(&what, &d, &v, &f, Some(&w))?;
            for a in &group {
                let setup = LoadSetup::get(region, a.setup).expect("checked above");
                setups.push(evaluate_setup(a, &setup, &fit.params));
            }
            fits.push(RegionFit { material: material.clone(), region, n_setups: group.len(), fit, fit_setup_weighted });
        }
    }
    let mut steps = Vec::new();
    for material in &materials {
        for id in 1..=N_SETUPS {
            let rf = setups.iter().find(|s| &s.material == material && s.region == Region::Rf && s.setup == id);
            let ff = setups.iter().find(|s| &s.material == material && s.region == Region::Ff && s.setup == id);
            if let (Some(rf), Some(ff)) = (rf, ff) {
                steps.push(StepEnergy {
                    material: material.clone(),
                    setup: id,
                    measured_j: rf.energy_measured_j + ff.energy_measured_j,
                    fitted_j: rf.energy_fitted_j + ff.energy_fitted_j,
                });
            }
        }
    }
    let energy = materials
        .iter()
        .filter_map(|m| {
            let meas: Vec<f64> = steps.iter().filter(|s| &s.material == m).map(|s| s.measured_j).collect();
            let fitd: Vec<f64> = steps.iter().filter(|s| &s.material == m).map(|s| s.fitted_j).collect();
            if meas.is_empty() {
                return None;
            }
            let (mm, ms) = mean_sd(&meas);
            let (fm, fs) = mean_sd(&fitd);
            Some(EnergySummary {
                material: m.clone(),
                n: meas.len(),
                measured_mean_j: mm,
                measured_sd_j: ms,
                fitted_mean_j: fm,
                fitted_sd_j: fs,
            })
        })
        .collect();
    let mut versus_reference = Vec::new();
    for material in materials.iter().filter(|m| reference.is_some_and(|r| r != *m)) {
        let reference = reference.expect("filtered above");
        let (mut pm, mut pf) = (Vec::new(), Vec::new());
        for (s, c) in step_pairs(&steps, material, reference) {
            pm.push(100.0 * (s.measured_j - c.measured_j) / c.measured_j);
            pf.push(100.0 * (s.fitted_j - c.fitted_j) / c.fitted_j);
        }
        if pm.is_empty() {
            continue;
        }
        let (a, b) = mean_sd(&pm);
        let (c, d) = mean_sd(&pf);
        versus_reference.push(PairedChange {
            material: material.clone(),
            reference: reference.clone(),
            n: pm.len(),
            measured_mean_pct: a,
            measured_sd_pct: b,
            fitted_mean_pct: c,
            fitted_sd_pct: d,
        });
    }
    Ok(ContactFitReport { options: *opts, fits, setups, steps, energy, versus_reference })
}

/// Averages and fits in one call: the `fit_contact` stage's computation.
pub fn fit_contact(
    reps: &[Repetition<'_>],
    opts: &FitOptions,
    order: &[Material],
    reference: Option<&Material>,
) -> Result<(ContactFitReport, Vec<AveragedSetup>), FitError> {
    let avg = average_all(reps, opts)?;
    let report = fit_averaged(&avg, opts, order, reference)?;
    Ok((report, avg))
}

/// Fit quality of one setup under `p` and its energy losses.
fn evaluate_setup(a: &AveragedSetup, setup: &LoadSetup, p: &Eq1Params) -> SetupResult {
    let r = a.fit_range(setup);
    let fitted: Vec<f64> = a.d_mm.iter().zip(&a.ddot_mm_s).map(|(&d, &v)| p.force(d, v)).collect();
    let (r2p, r2c, rms) = quality(&a.f_n[r.clone()], &fitted[r.clone()]);
    SetupResult {
        material: a.material.clone(),
        region: a.region,
        setup: a.setup,
        n_repetitions: a.n_repetitions,
        n_samples: r.len(),
        r2_pearson: r2p,
        r2_cod: r2c,
        rms_n: rms,
        peak_force_n: a.f_n.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        peak_deformation_mm: a.d_mm.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        energy_measured_j: loop_area_trapezoid_j(&a.d_mm, &a.f_n),
        energy_fitted_j: loop_area_trapezoid_j(&a.d_mm, &fitted),
        energy_fitted_dissipation_j: dissipation_j(p.beta, &a.d_mm, &a.ddot_mm_s, a.dt_s),
    }
}

/// (R² Pearson, R² 1 − SS_res/SS_tot, RMS) of `fitted` against `measured`.
fn quality(measured: &[f64], fitted: &[f64]) -> (f64, f64, f64) {
    let n = measured.len() as f64;
    if measured.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mf = measured.iter().sum::<f64>() / n;
    let mh = fitted.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy, mut ssr) = (0.0, 0.0, 0.0, 0.0);
    for (f, h) in measured.iter().zip(fitted) {
        sxy += (f - mf) * (h - mh);
        sxx += (f - mf) * (f - mf);
        syy += (h - mh) * (h - mh);
        ssr += (f - h) * (f - h);
    }
    (sxy * sxy / (sxx * syy), 1.0 - ssr / sxx, (ssr / n).sqrt())
}

/// Mean and sample standard deviation (n − 1; 0 for one value).
fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let sd = if x.len() > 1 { (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    (m, sd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_pair_by_setup_in_soft_order() {
        let s = |material: Material, setup, j| StepEnergy { material, setup, measured_j: j, fitted_j: -j };
        let (soft, control) = (Material::soft(), Material::control());
        let steps =
            [s(soft.clone(), 1, 1.0), s(soft.clone(), 2, 2.0), s(control.clone(), 2, 5.0), s(control.clone(), 1, 4.0)];
        let p: Vec<(u32, f64, f64)> =
            step_pairs(&steps, &soft, &control).iter().map(|(a, b)| (a.setup, a.measured_j, b.measured_j)).collect();
        assert_eq!(p, [(1, 1.0, 4.0), (2, 2.0, 5.0)]);
        assert!(step_pairs(&steps[..2], &soft, &control).is_empty());
    }

    #[test]
    fn savgol_exact_on_cubics() {
        let dt = 5e-4;
        let y: Vec<f64> = (0..101)
            .map(|i| {
                let t = i as f64 * dt;
                3.0 + 2.0 * t - 40.0 * t * t + 900.0 * t * t * t
            })
            .collect();
        let d = savgol_derivative(&y, dt, 6, 3);
        for (i, v) in d.iter().enumerate() {
            let t = i as f64 * dt;
            let exact = 2.0 - 80.0 * t + 2700.0 * t * t;
            assert!((v - exact).abs() < 1e-8 * (1.0 + exact.abs()), "{i}: {v} vs {exact}");
        }
    }
}
