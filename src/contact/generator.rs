//! Synthetic Instron measurements (MODEL.md 12.1–12.3): the P Tab. 1 protocol
//! applied in force control to a virtual midsole that is deliberately richer
//! than P Eq. 1, so that fitting Eq. 1 to its output is a real identification
//! and not a round trip.
//!
//! Virtual specimen (deformation x in mm, rate ẋ in mm/s, force in N):
//!
//! F = κ·E(x)·(1 + μ(x)·tanh(ẋ/v_h)) + c·x·ẋ + s,   ṡ = k_m·x·ẋ − s/τ,
//! μ(x) = μ + μ_low·e^{−x/x_low}
//!
//! * E(x) = k1 x + k2 x² + k3 x³ + k5 x⁵ — nonlinear foam elasticity with a
//!   densification (stiffening) term k5 x⁵ that Eq. 1 cannot represent;
//! * μ(x)·tanh(ẋ/v_h) — rate-independent (quasi-static) foam hysteresis: the
//!   loading branch lies above the unloading branch at any speed, by a fraction
//!   μ of the elastic force plus an extra μ_low at small deformation (the
//!   cell-wall buckling zone), fading over x_low; μ(x) < 1, so the specimen
//!   returns to zero at zero force;
//! * c·x·ẋ — Kelvin–Voigt damping of the Eq. 1 form;
//! * s — one Prony (Maxwell) branch whose stiffness grows with deformation
//!   (k_m·x) and which relaxes with time constant τ: dashpot-like (k_m τ x ẋ) for
//!   slow loading, spring-like for fast loading, i.e. rate-dependent hysteresis;
//! * κ — a per-repetition stiffness factor: ±1 % scatter times an
//!   amplitude-dependent settling 1 + σ_s·(F_max/F_ref)·e^{−(r−1)/r_s} (the first
//!   repetitions of a heavy setup are stiffer until the foam has settled).
//!
//! The machine: the programmed haversine force of MODEL.md 12.3 passes a
//! second-order servo (natural frequency f_s, damping ζ_s) before it acts on the
//! specimen; the recorded position adds the frame compliance F/k_frame, a slow
//! linear drift and white noise; the load cell adds white noise, 50 Hz hum and a
//! small offset. Time is integrated with the backward (implicit) Euler method,
//! which is L-stable for the stiff limit x → 0 where the damping vanishes and the
//! specimen follows the load quasi-statically; the internal step is 1/50 of the
//! output sample interval (10–20 µs, three orders below τ and the load times).
//!
//! Calibration (see [`VirtualMaterial::calibrated`]) was done by measurement:
//! generate, fit Eq. 1 with [`crate::contact::fit`], compare with P Tab. 2 and
//! the energy losses of MODEL.md 11, adjust, repeat.

use crate::contact::law::Eq1Params;
use crate::contact::protocol::LoadSetup;
use crate::ingest::instron::{InstronCurve, InstronFormat, Manifest, ManifestEntry, write_bluehill, write_wavematrix};
use crate::ingest::recording::{Material, N_REPETITIONS, Region};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Parameters of the virtual midsole of one material and region (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualMaterial {
    /// Elastic coefficients [N/mm, N/mm², N/mm³].
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    /// Densification coefficient [N/mm⁵].
    pub k5: f64,
    /// Rate-independent hysteresis amplitude μ [–] and its smoothing rate v_h [mm/s].
    pub mu: f64,
    pub v_h: f64,
    /// Kelvin–Voigt damping c [N·s/mm²].
    pub c: f64,
    /// Prony branch stiffness per mm of deformation k_m [N/mm²] and relaxation time τ [s].
    pub k_m: f64,
    pub tau: f64,
    /// Extra rate-independent hysteresis at small deformation: μ(x) = μ + μ_low·e^{−x/x_low}
    /// ([–], [mm]; μ_low = 0 switches it off).
    pub mu_low: f64,
    pub x_low: f64,
}

impl VirtualMaterial {
    /// Elastic force κ·E(x) [N] and its derivative [N/mm].
    #[inline]
    fn elastic(&self, kappa: f64, x: f64) -> (f64, f64) {
        let x2 = x * x;
        let e = x * (self.k1 + x * (self.k2 + x * (self.k3 + self.k5 * x2)));
        let de = self.k1 + x * (2.0 * self.k2 + x * (3.0 * self.k3 + 5.0 * self.k5 * x2));
        (kappa * e, kappa * de)
    }

    /// Rate-independent hysteresis amplitude μ(x) and its derivative [1/mm].
    #[inline]
    fn mu_of(&self, x: f64) -> (f64, f64) {
        if self.mu_low == 0.0 {
            return (self.mu, 0.0);
        }
        let e = (-x / self.x_low).exp();
        (self.mu + self.mu_low * e, -self.mu_low / self.x_low * e)
    }

    /// Material state after one implicit Euler step of length `h` [s] from
    /// (x_n, s_n) under the applied force `f` [N] at the new time. Returns (x, s).
    ///
    /// Solves g(x) = κE(x)(1 + μ(x) tanh r) + c x (x − x_n)/h + (s_n + k_m x (x − x_n))/(1 + h/τ) − f = 0,
    /// r = (x − x_n)/(h v_h), by Newton's method safeguarded with bisection on a
    /// bracket; x ≥ 0 (the stamp cannot pull the midsole).
    fn step(&self, scale: Scale, xn: f64, sn: f64, f: f64, h: f64, guess: f64) -> (f64, f64) {
        let Scale { kappa, damp } = scale;
        let relax = 1.0 / (1.0 + h / self.tau);
        let c_h = damp * self.c / h;
        let km = damp * self.k_m * relax;
        let g = |x: f64| -> (f64, f64) {
            let (e, de) = self.elastic(kappa, x);
            let r = (x - xn) / (h * self.v_h);
            let th = r.tanh();
            let (mu, dmu) = self.mu_of(x);
            let val = e * (1.0 + mu * th) + (c_h + km) * x * (x - xn) + sn * relax - f;
            let der = de * (1.0 + mu * th)
                + e * dmu * th
                + e * mu * (1.0 - th * th) / (h * self.v_h)
                + (c_h + km) * (2.0 * x - xn);
            (val, der)
        };
        let s_of = |x: f64| (sn + km / relax * x * (x - xn)) * relax;
        let (g0, _) = g(0.0);
        if g0 >= 0.0 {
            return (0.0, s_of(0.0));
        }
        // bracket [lo, hi] with g(lo) < 0 < g(hi)
        let mut lo = 0.0;
        let mut hi = (2.0 * xn).max(1.0);
        while g(hi).0 <= 0.0 {
            lo = hi;
            hi *= 2.0;
        }
        let mut x = guess.clamp(lo, hi);
        for _ in 0..100 {
            let (v, d) = g(x);
            if v < 0.0 {
                lo = x;
            } else {
                hi = x;
            }
            let mut xn1 = x - v / d;
            if d.is_nan() || d <= 0.0 || xn1 <= lo || xn1 >= hi {
                xn1 = 0.5 * (lo + hi);
            }
            if (xn1 - x).abs() < 1e-13 * (1.0 + x) || hi - lo < 1e-13 {
                x = xn1;
                break;
            }
            x = xn1;
        }
        (x, s_of(x))
    }
}

/// The testing machine and its sensors (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// Servo natural frequency [Hz] and damping ratio [–] of the force loop.
    pub servo_hz: f64,
    pub servo_zeta: f64,
    /// Load-frame and stamp stiffness [N/mm] in series with the specimen.
    pub k_frame: f64,
    /// Load-cell white noise [N] and 50 Hz hum amplitude [N].
    pub noise_f: f64,
    pub hum_f: f64,
    /// Standard deviation of a per-repetition load offset [N].
    pub offset_f: f64,
    /// Position white noise [mm] and per-repetition drift-rate SD [mm/s].
    pub noise_d: f64,
    pub drift_d: f64,
}

impl Default for Machine {
    /// A servo-hydraulic frame with a ±5 kN load cell: 150 Hz force-loop
    /// bandwidth, 25 kN/mm frame, 0.6 N / 3 µm noise (0.01 % of range).
    fn default() -> Self {
        Machine {
            servo_hz: 150.0,
            servo_zeta: 0.9,
            k_frame: 25_000.0,
            noise_f: 0.6,
            hum_f: 0.4,
            offset_f: 0.5,
            noise_d: 0.003,
            drift_d: 0.02,
        }
    }
}

/// Noise-free response of the virtual specimen to one setup: samples at the
/// output interval `dt` [s] from −`pre` to `t_unload + post` [s] (time 0 = the
/// programmed onset).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Response {
    pub t_s: Vec<f64>,
    /// Specimen deformation [mm].
    pub x_mm: Vec<f64>,
    /// Force acting on the specimen (servo output) [N].
    pub f_n: Vec<f64>,
}

/// Per-repetition scaling of the virtual material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// Factor of the elastic law.
    pub kappa: f64,
    /// Factor of the viscous terms (Kelvin–Voigt and the Prony branch).
    pub damp: f64,
}

impl Scale {
    /// The material as calibrated.
    pub const ONE: Scale = Scale { kappa: 1.0, damp: 1.0 };
}

/// Sampling of one simulated repetition [s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Output interval.
    pub dt: f64,
    /// Recorded time before the load onset.
    pub pre: f64,
    /// Recorded time after the unloading.
    pub post: f64,
}

/// Integrates the specimen under the servo-filtered haversine load of `setup`
/// (module docs), with the material scaled by `scale`.
pub fn simulate(
    mat: &VirtualMaterial,
    machine: &Machine,
    setup: &LoadSetup,
    scale: Scale,
    sampling: Sampling,
) -> Response {
    let Sampling { dt, pre, post } = sampling;
    const SUB: usize = 50;
    let h = dt / SUB as f64;
    let n_out = ((pre + setup.t_unload_s + post) / dt).round() as usize + 1;
    let mut out =
        Response { t_s: Vec::with_capacity(n_out), x_mm: Vec::with_capacity(n_out), f_n: Vec::with_capacity(n_out) };
    let w = 2.0 * std::f64::consts::PI * machine.servo_hz;
    let z = machine.servo_zeta;
    let (mut fa, mut va) = (0.0_f64, 0.0_f64);
    let (mut x, mut s, mut dx) = (0.0_f64, 0.0_f64, 0.0_f64);
    let t0 = -pre;
    out.t_s.push(t0);
    out.x_mm.push(0.0);
    out.f_n.push(0.0);
    for k in 1..n_out {
        for j in 1..=SUB {
            let t = t0 + ((k - 1) * SUB + j) as f64 * h;
            let fc = setup.force(t);
            // implicit Euler on F̈ = ω²(F_c − F) − 2ζωḞ
            va = (va + h * w * w * (fc - fa)) / (1.0 + 2.0 * z * w * h + w * w * h * h);
            fa += h * va;
            let (xn1, sn1) = mat.step(scale, x, s, fa, h, x + dx);
            dx = xn1 - x;
            x = xn1;
            s = sn1;
        }
        out.t_s.push(t0 + k as f64 * dt);
        out.x_mm.push(x);
        out.f_n.push(fa);
    }
    out
}

impl VirtualMaterial {
    /// A virtual material that is exactly P Eq. 1 with parameters `p` (no
    /// densification, no rate-independent hysteresis, no Prony branch).
    pub fn from_eq1(p: &Eq1Params) -> Self {
        VirtualMaterial {
            k1: p.alpha1,
            k2: p.alpha2,
            k3: p.alpha3,
            k5: 0.0,
            mu: 0.0,
            v_h: 1.0,
            c: p.beta,
            k_m: 0.0,
            tau: 1.0,
            mu_low: 0.0,
            x_low: 1.0,
        }
    }

    /// The calibrated virtual materials of the paper's SOFT and CONTROL (module
    /// docs, "Calibration"); `None` for any other material.
    pub fn calibrated(material: &Material, region: Region) -> Option<Self> {
        let [k1, k2, k3, k5, mu, c, k_m, mu_low, x_low] = match (material.as_str(), region) {
            ("soft", Region::Rf) => CAL_SOFT_RF,
            ("soft", Region::Ff) => CAL_SOFT_FF,
            ("control", Region::Rf) => CAL_CONTROL_RF,
            ("control", Region::Ff) => CAL_CONTROL_FF,
            _ => return None,
        };
        Some(VirtualMaterial { k1, k2, k3, k5, mu, v_h: V_H, c, k_m, tau: TAU, mu_low, x_low })
    }
}

/// A virtual specimen: a material and the virtual midsoles of its two regions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VirtualSpecimen {
    pub material: Material,
    pub rf: VirtualMaterial,
    pub ff: VirtualMaterial,
}

impl VirtualSpecimen {
    pub fn region(&self, r: Region) -> &VirtualMaterial {
        match r {
            Region::Rf => &self.rf,
            Region::Ff => &self.ff,
        }
    }

    /// The calibrated stand-ins of the paper's SOFT and CONTROL, in that order.
    pub fn paper() -> Vec<VirtualSpecimen> {
        [Material::soft(), Material::control()]
            .into_iter()
            .map(|m| VirtualSpecimen {
                rf: VirtualMaterial::calibrated(&m, Region::Rf).expect("calibrated"),
                ff: VirtualMaterial::calibrated(&m, Region::Ff).expect("calibrated"),
                material: m,
            })
            .collect()
    }
}

/// A virtual-material description file (`midsole gen-instron --virtual FILE`):
/// a material that exists only as the parameters of the module docs' virtual
/// specimen, from which a complete synthetic Instron test is generated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualFile {
    /// Material name written into the manifest (a catalogue name).
    pub name: Material,
    pub description: String,
    /// Repetitions per setup (P Sec. 2.1.1: 20).
    #[serde(default = "default_repetitions")]
    pub repetitions: u32,
    pub rf: VirtualMaterial,
    pub ff: VirtualMaterial,
}

fn default_repetitions() -> u32 {
    N_REPETITIONS
}

impl VirtualFile {
    pub fn load(path: &Path) -> Result<VirtualFile, GenError> {
        let text = std::fs::read_to_string(path).map_err(|err| GenError::Io { path: path.to_path_buf(), err })?;
        let v: VirtualFile = toml::from_str(&text)
            .map_err(|e| GenError::Spec { path: path.to_path_buf(), message: e.to_string().trim().to_string() })?;
        if v.repetitions == 0 {
            return Err(GenError::Spec { path: path.to_path_buf(), message: "repetitions must be at least 1".into() });
        }
        Ok(v)
    }
    pub fn specimen(&self) -> VirtualSpecimen {
        VirtualSpecimen { material: self.name.clone(), rf: self.rf, ff: self.ff }
    }
}

/// Smoothing rate of the rate-independent hysteresis [mm/s].
pub const V_H: f64 = 5.0;
/// Relaxation time of the Prony branch [s].
pub const TAU: f64 = 0.015;
/// Calibrated [k1, k2, k3, k5, μ, c, k_m, μ_low, x_low] per material and region.
///
/// How they were chosen (two rounds, both by measurement with
/// `tests/instron_calibration.rs`, seed 20190):
///
/// 1. Parameters: start from P Tab. 2 for (k1, k2, k3); k5 so that the
///    densification adds ≈ 1 % of the force at the elastic deformation of 2000 N
///    (≈ 3 % at 200 % load); the Eq. 1 damping β split 60/40 between the
///    Kelvin–Voigt term c and the Prony branch (k_m τ), τ = 15 ms (between the
///    rearfoot and forefoot load times, so the branch is neither a pure spring
///    nor a pure dashpot). Loop: elastic coefficients moved by (Tab. 2 − fitted),
///    c and k_m scaled by (β_Tab.2/β_fit)^1.3. With μ = 0.06 and no μ_low this
///    gave parameters within 1–3 % and R² ≈ 0.996, but measured energy losses of
///    only 5.29 J SOFT vs 6.73 J CONTROL per step (−20.7 %; P: 6.2 ± 2.4 vs
///    7.5 ± 3.2 J, −14.9 ± 8.1 %).
/// 2. Energy loss. Measured findings: hysteresis ∝ E(x)·sign(ẋ) (the μ term) is
///    projected by the fit onto βδδ̇ *more* than fully (it is largest where δ is
///    large, as is δδ̇), so with β pinned at Tab. 2 it lowers the measured loss
///    (μ = 0 gives 5.71/7.05 J, R² ≈ 0.9998); a series creep element (tried,
///    removed) behaves the same way. Hysteresis concentrated at small
///    deformation, μ_low·e^{−x/x_low}, is barely seen by βδδ̇ (which vanishes at
///    δ → 0) and adds loss that Eq. 1 does not capture; it also adds relatively
///    more to the light setups, which spreads the per-setup SOFT/CONTROL ratios
///    (P's SD of 8.1 %). SOFT needs the wider zone (x_low 5.5 vs 4 mm rearfoot,
///    2 vs 1.5 mm forefoot) since it is the softer foam with the smaller force at
///    a given deformation; the forefoot zones are narrow because the slow
///    forefoot loops project friction strongly onto β. μ lowered to 0.04. Hand
///    search over (μ_low, x_low) per material and region with six loop
///    iterations each (recorded in the calibration test's docs), then the loop
///    above for the remaining coefficients.
///
/// Measured outcome (`tests/instron_fit.rs`): fitted parameters within 4.5 % of
/// P Tab. 2 (SOFT-RF β +4.3 %: its friction alone projects ≈ Tab. 2's β, so the
/// viscous terms went almost to zero), R² 0.994–0.998; energy loss 6.10 ± 2.02 J
/// SOFT vs 7.38 ± 3.09 J CONTROL per step, paired change −14.5 ± 8.2 %.
pub const CAL_SOFT_RF: [f64; 9] = [32.1749, 2.8207, 0.10429, 4.2e-5, 0.04, 0.00371, 0.1647, 0.8, 5.5];
pub const CAL_SOFT_FF: [f64; 9] = [115.3924, -6.6237, 1.56541, 6.0e-4, 0.04, 0.04587, 2.0384, 0.7, 2.0];
pub const CAL_CONTROL_RF: [f64; 9] = [54.1676, 3.0476, 0.21033, 1.2e-4, 0.04, 0.02519, 1.1216, 0.8, 4.0];
pub const CAL_CONTROL_FF: [f64; 9] = [122.3400, -4.9558, 1.99021, 9.0e-4, 0.04, 0.13508, 6.0009, 0.6, 1.5];

/// Output sample interval per region [s]: 2 kHz for the fast rearfoot pulses,
/// 1 kHz for the forefoot (≥ 35 samples over the shortest rise either way).
pub fn sample_interval(region: Region) -> f64 {
    match region {
        Region::Rf => 5e-4,
        Region::Ff => 1e-3,
    }
}
/// Quiet time recorded before the programmed onset [s] (plus up to
/// [`TRIGGER_JITTER_S`]) and after the end of the pulse.
pub const PRE_S: f64 = 0.015;
pub const POST_S: f64 = 0.025;
pub const TRIGGER_JITTER_S: f64 = 0.005;
/// Per-repetition stiffness scatter (SD) and damping scatter (SD).
pub const KAPPA_SD: f64 = 0.01;
pub const DAMP_SD: f64 = 0.02;
/// Settling: first-repetition stiffness excess at the default load, and its decay (repetitions).
pub const SETTLE_AMP: f64 = 0.03;
pub const SETTLE_REPS: f64 = 4.0;

/// Stiffness factor of repetition `rep` (from 1) of `setup` before scatter:
/// 1 + SETTLE_AMP·(F_max/F_default)·e^{−(rep−1)/SETTLE_REPS}.
pub fn settling(setup: &LoadSetup, rep: u32) -> f64 {
    let f_default = LoadSetup::get(setup.region, 1).map(|s| s.f_max_n).unwrap_or(setup.f_max_n);
    1.0 + SETTLE_AMP * setup.f_max_n / f_default * (-(f64::from(rep) - 1.0) / SETTLE_REPS).exp()
}

/// One synthetic measurement: the recorded curve (as the machine reports it,
/// before any format's sign convention) and its time offset within the test.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticRecord {
    /// Time from the start of the record [s], deformation incl. frame compliance
    /// and drift [mm], load-cell force [N].
    pub curve: InstronCurve,
    /// Programmed onset, relative to the record start [s].
    pub onset_s: f64,
}

/// Generates repetition `rep` of `setup` for the virtual material `vm` with the
/// RNG `rng` (module docs).
pub fn synthesize_with<R: Rng>(
    vm: &VirtualMaterial,
    setup: &LoadSetup,
    rep: u32,
    machine: &Machine,
    rng: &mut R,
) -> SyntheticRecord {
    let gauss = |rng: &mut R| -> f64 { StandardNormal.sample(rng) };
    let kappa = settling(setup, rep) * (1.0 + KAPPA_SD * gauss(rng));
    let damp = 1.0 + DAMP_SD * gauss(rng);
    let drift = machine.drift_d * gauss(rng);
    let offset = machine.offset_f * gauss(rng);
    let pre = PRE_S + TRIGGER_JITTER_S * rng.random::<f64>();
    let phase = std::f64::consts::TAU * rng.random::<f64>();
    let dt = sample_interval(setup.region);
    let resp = simulate(vm, machine, setup, Scale { kappa, damp }, Sampling { dt, pre, post: POST_S });
    let n = resp.t_s.len();
    let mut curve =
        InstronCurve { t_s: Vec::with_capacity(n), d_mm: Vec::with_capacity(n), f_n: Vec::with_capacity(n) };
    for i in 0..n {
        let t = resp.t_s[i] + pre;
        let f = resp.f_n[i];
        let d = resp.x_mm[i] + f / machine.k_frame + drift * t + machine.noise_d * gauss(rng);
        let fm = f
            + offset
            + machine.hum_f * (std::f64::consts::TAU * 50.0 * t + phase).sin()
            + machine.noise_f * gauss(rng);
        curve.t_s.push(t);
        curve.d_mm.push(d);
        curve.f_n.push(fm);
    }
    SyntheticRecord { curve, onset_s: pre }
}

/// Result of [`generate_instron`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub out_dir: PathBuf,
    pub seed: u64,
    pub n_files: usize,
    pub n_bluehill: usize,
    pub n_wavematrix: usize,
    pub n_samples: usize,
    pub bytes: u64,
}

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{}: {err}", path.display())]
    Io { path: PathBuf, err: std::io::Error },
    #[error("manifest: {0}")]
    Toml(#[from] toml::ser::Error),
    #[error("{}: {message}", path.display())]
    Spec { path: PathBuf, message: String },
}

/// The file format of a setup: odd setups Bluehill (units in a row of their own
/// for setups 3 and 7), even setups WaveMatrix, so every material and region has
/// both formats.
pub fn format_of(setup: u32) -> (InstronFormat, bool) {
    if setup % 2 == 1 {
        (InstronFormat::Bluehill, setup == 3 || setup == 7)
    } else {
        (InstronFormat::WaveMatrix, false)
    }
}

/// One recording of the synthetic test, with the random stream that is its own.
struct PlannedRecording {
    material: Material,
    /// Index of the material in the generated set.
    index: usize,
    region: Region,
    setup: LoadSetup,
    repetition: u32,
    rng: ChaCha8Rng,
}

impl PlannedRecording {
    /// File name, e.g. `soft_rf01_r01.csv`.
    fn file_name(&self) -> String {
        format!("{}_{}{:02}_r{:02}.csv", self.material.as_str(), self.region.as_str(), self.setup.id, self.repetition)
    }

    /// Its manifest entry; the file path is relative to the data folder, e.g.
    /// `soft/soft_rf01_r01.csv`.
    fn entry(&self) -> ManifestEntry {
        ManifestEntry {
            file: format!("{}/{}", self.material.as_str(), self.file_name()),
            material: self.material.clone(),
            region: self.region,
            setup: self.setup.id,
            repetition: self.repetition,
        }
    }
}

/// Every recording of a synthetic test of `materials` in file order (material,
/// region, setup, repetition), each with ChaCha8 seeded by `seed` on stream id =
/// file index. [`generate_instron`] and [`generate_in_memory_with`] both draw
/// from this one enumeration so that the files and the in-memory curves share
/// their noise.
fn planned_recordings(seed: u64, materials: &[Material], repetitions: u32) -> Vec<PlannedRecording> {
    let mut out = Vec::new();
    let mut stream = 0u64;
    for (index, material) in materials.iter().enumerate() {
        for region in Region::ALL {
            for setup in LoadSetup::all(region) {
                for repetition in 1..=repetitions {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    rng.set_stream(stream);
                    stream += 1;
                    out.push(PlannedRecording { material: material.clone(), index, region, setup, repetition, rng });
                }
            }
        }
    }
    out
}

/// Generates the full synthetic test of the paper's two materials (2 materials
/// × 2 regions × 10 setups × 20 repetitions) into `out_dir`: the CSV files under
/// `soft/` and `control/`, `manifest.toml` and `README.md`. Deterministic for a
/// given `seed`: every file has its own ChaCha8 stream (stream id = file index).
pub fn generate_instron(out_dir: &Path, seed: u64) -> Result<Summary, GenError> {
    let description = format!(
        "Synthetic stand-ins for the Instron midsole tests of Dorschky et al. (2019), generated by `midsole gen-instron --seed {seed}`."
    );
    let summary = write_test(out_dir, seed, &VirtualSpecimen::paper(), N_REPETITIONS, description, "")?;
    let rpath = out_dir.join("README.md");
    std::fs::write(&rpath, readme(seed, &summary)).map_err(|err| GenError::Io { path: rpath.clone(), err })?;
    Ok(summary)
}

/// Generates the synthetic test of the virtual material described by `spec`
/// (read from `spec_path`) into `out_dir`, as [`generate_instron`] does for the
/// paper's materials: `<name>/` with the CSV files, `manifest.toml`, `README.md`.
pub fn generate_virtual(out_dir: &Path, seed: u64, spec: &VirtualFile, spec_path: &Path) -> Result<Summary, GenError> {
    let description = format!(
        "SYNTHETIC recordings of the virtual material `{}` ({}), generated by `midsole gen-instron --virtual {} --seed {seed}`; not measurements.",
        spec.name.as_str(),
        spec.description,
        spec_path.display()
    );
    let note = format!("synthetic virtual material from {}", spec_path.display());
    let summary = write_test(out_dir, seed, &[spec.specimen()], spec.repetitions, description.clone(), &note)?;
    let rpath = out_dir.join("README.md");
    let text = format!(
        "# Synthetic Instron recordings of `{name}`\n\n**These files are synthetic, not measurements.** {description}\n\n\
         Contents: {n} files ({b} Bluehill-style, odd setups; {w} WaveMatrix-style, even setups), {ns} samples;\n\
         2 regions × 10 setups (P Tab. 1) × {reps} repetitions, made like the stand-ins in `data/instron` (see\n\
         `src/contact/generator.rs`) from the virtual-material parameters in the description file.\n",
        name = spec.name.as_str(),
        n = summary.n_files,
        b = summary.n_bluehill,
        w = summary.n_wavematrix,
        ns = summary.n_samples,
        reps = spec.repetitions,
    );
    std::fs::write(&rpath, text).map_err(|err| GenError::Io { path: rpath.clone(), err })?;
    Ok(summary)
}

/// Writes the CSV files and the manifest of a synthetic test of `specimens`.
fn write_test(
    out_dir: &Path,
    seed: u64,
    specimens: &[VirtualSpecimen],
    repetitions: u32,
    description: String,
    note: &str,
) -> Result<Summary, GenError> {
    let machine = Machine::default();
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |err| GenError::Io { path, err }
    };
    let mut manifest = Manifest { description, recordings: Vec::new() };
    let mut summary = Summary {
        out_dir: out_dir.to_path_buf(),
        seed,
        n_files: 0,
        n_bluehill: 0,
        n_wavematrix: 0,
        n_samples: 0,
        bytes: 0,
    };
    for sp in specimens {
        let dir = out_dir.join(sp.material.as_str());
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    }
    let materials: Vec<Material> = specimens.iter().map(|s| s.material.clone()).collect();
    let note = if note.is_empty() { String::new() } else { format!("; {note}") };
    for mut planned in planned_recordings(seed, &materials, repetitions) {
        let (region, setup, rep) = (planned.region, planned.setup, planned.repetition);
        let material = planned.material.clone();
        let vm = specimens[planned.index].region(region);
        let rec = synthesize_with(vm, &setup, rep, &machine, &mut planned.rng);
        let entry = planned.entry();
        let meta = vec![
            ("Test name", format!("midsole {} {} repetition {rep}", material.label(), setup.name())),
            ("Specimen", format!("{} shoe, {}", material.label(), region_name(region))),
            ("Sample rate", format!("{:.0} Hz", 1.0 / sample_interval(region))),
            (
                "Programme",
                format!(
                    "haversine {:.0} N peak at {:.0} ms, zero at {:.0} ms",
                    setup.f_max_n,
                    setup.t_load_s * 1e3,
                    setup.t_unload_s * 1e3
                ),
            ),
            ("Note", format!("synthetic, midsole gen-instron --seed {seed}{note}")),
        ];
        let (format, units_row) = format_of(setup.id);
        let text = match format {
            InstronFormat::Bluehill => {
                summary.n_bluehill += 1;
                write_bluehill(&meta, &rec.curve, units_row)
            }
            InstronFormat::WaveMatrix => {
                summary.n_wavematrix += 1;
                // WaveMatrix counts time over the whole test: 2 s per cycle
                let mut c = rec.curve.clone();
                let t0 = 0.5 + 2.0 * f64::from(rep - 1);
                c.t_s.iter_mut().for_each(|t| *t += t0);
                write_wavematrix(&meta, &c, -12.5, rep)
            }
        };
        let path = out_dir.join(&entry.file);
        std::fs::write(&path, &text).map_err(io(&path))?;
        summary.n_files += 1;
        summary.n_samples += rec.curve.t_s.len();
        summary.bytes += text.len() as u64;
        manifest.recordings.push(entry);
    }
    let mpath = out_dir.join("manifest.toml");
    let mtext = format!(
        "# Instron recordings: one [[recording]] per CSV file (path relative to this folder).\n{}",
        toml::to_string(&manifest)?
    );
    std::fs::write(&mpath, &mtext).map_err(io(&mpath))?;
    summary.bytes += (mtext.len()) as u64;
    Ok(summary)
}

/// The same synthetic test as [`generate_instron`] (same seed, same streams),
/// kept in memory and without the file formats' rounding and sign conventions.
pub fn generate_in_memory(seed: u64) -> Vec<(ManifestEntry, InstronCurve)> {
    generate_in_memory_with(seed, &|m, r| VirtualMaterial::calibrated(m, r).expect("the paper's materials"))
}

/// [`generate_in_memory`] with the virtual materials given by `materials` (for the calibration).
pub fn generate_in_memory_with(
    seed: u64,
    materials: &dyn Fn(&Material, Region) -> VirtualMaterial,
) -> Vec<(ManifestEntry, InstronCurve)> {
    let machine = Machine::default();
    planned_recordings(seed, &[Material::soft(), Material::control()], N_REPETITIONS)
        .into_iter()
        .map(|mut planned| {
            let entry = planned.entry();
            let rec = synthesize_with(
                &materials(&planned.material, planned.region),
                &planned.setup,
                planned.repetition,
                &machine,
                &mut planned.rng,
            );
            (entry, rec.curve)
        })
        .collect()
}

fn region_name(r: Region) -> &'static str {
    match r {
        Region::Rf => "rearfoot",
        Region::Ff => "forefoot",
    }
}

fn readme(seed: u64, s: &Summary) -> String {
    let mut t = String::new();
    t.push_str("# Instron midsole recordings\n\n");
    t.push_str(&format!(
        "**These files are synthetic stand-ins, not measurements.** They were generated by\n`midsole gen-instron --seed {seed}` (`midsole::contact::generator::generate_instron`) because the\nInstron data of Dorschky et al. (2019) are not available. Real exports drop into the same place:\nput the CSV files here (Bluehill or WaveMatrix layout) and list each one in `manifest.toml` with its\nmaterial (`soft`/`control`), region (`rf`/`ff`), setup (1–10, P Tab. 1) and repetition.\n\n"
    ));
    t.push_str(&format!(
        "Contents: {} files ({} Bluehill-style, odd setups; {} WaveMatrix-style, even setups), {} samples;\n2 materials × 2 regions × 10 setups × 20 repetitions; 2 kHz (rearfoot) and 1 kHz (forefoot),\n15–20 ms before the programmed onset and 25 ms after the pulse.\n\n",
        s.n_files, s.n_bluehill, s.n_wavematrix, s.n_samples
    ));
    t.push_str("How they were made (details and calibration in `src/contact/generator.rs`): the P Tab. 1 haversine\nload (MODEL.md 12.3) drives, through a 150 Hz force servo, a virtual midsole richer than P Eq. 1\n(nonlinear elasticity with densification, rate-independent hysteresis that is larger at small\ndeformation, Kelvin–Voigt damping and a relaxing Prony branch), integrated by implicit Euler;\nrecorded with frame compliance, drift, noise, 50 Hz hum, trigger jitter, repetition scatter and\namplitude-dependent settling. Calibrated so that the Eq. 1 fit gives P Tab. 2 within 4.5 %\n(R² 0.994–0.998) and the loop energy loss per step is 6.10 J SOFT vs 7.38 J CONTROL\n(−14.5 ± 8.2 % paired; P: 6.2 vs 7.5 J, −14.9 ± 8.1 %).\n\nVirtual-material parameters [k1 N/mm, k2 N/mm², k3 N/mm³, k5 N/mm⁵, μ, c N·s/mm², k_m N/mm², μ_low, x_low mm]\n(v_h = 5 mm/s, τ = 15 ms):\n\n");
    for sp in VirtualSpecimen::paper() {
        let m = &sp.material;
        for r in Region::ALL {
            let v = sp.region(r);
            t.push_str(&format!(
                "- {}-{}: [{}, {}, {}, {:e}, {}, {}, {}, {}, {}]\n",
                m.label(),
                r.label(),
                v.k1,
                v.k2,
                v.k3,
                v.k5,
                v.mu,
                v.c,
                v.k_m,
                v.mu_low,
                v.x_low
            ));
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With a virtual material that is exactly Eq. 1 and an ideal servo, the
    /// integrated response satisfies Eq. 1 along the path (checks the implicit
    /// Euler solve; the residual is the O(h) time-discretisation error).
    #[test]
    fn eq1_material_follows_eq1() {
        let p = Eq1Params::PAPER_CONTROL_FF;
        let vm = VirtualMaterial::from_eq1(&p);
        let machine = Machine { servo_hz: 5e3, servo_zeta: 1.0, ..Machine::default() };
        let setup = LoadSetup::get(Region::Ff, 1).unwrap();
        let dt = 1e-3;
        let r = simulate(&vm, &machine, &setup, Scale::ONE, Sampling { dt, pre: 0.01, post: 0.02 });
        let mut worst: f64 = 0.0;
        for i in 1..r.t_s.len() - 1 {
            let v = (r.x_mm[i + 1] - r.x_mm[i - 1]) / (2.0 * dt);
            if r.f_n[i] > 100.0 {
                worst = worst.max((p.force(r.x_mm[i], v) - r.f_n[i]).abs() / setup.f_max_n);
            }
        }
        assert!(worst < 5e-3, "worst relative Eq. 1 residual {worst}");
        let peak = r.x_mm.iter().copied().fold(0.0, f64::max);
        // quasi-static elastic deformation at 2000 N is 8.595 mm (MODEL.md 6.6); damping delays, not deepens
        assert!(peak > 8.0 && peak < 8.7, "{peak}");
    }

    #[test]
    fn settling_decays_with_amplitude() {
        let s1 = LoadSetup::get(Region::Rf, 1).unwrap();
        let s7 = LoadSetup::get(Region::Rf, 7).unwrap();
        assert!((settling(&s1, 1) - 1.03).abs() < 1e-12);
        assert!((settling(&s7, 1) - 1.06).abs() < 1e-12);
        assert!(settling(&s1, 20) < 1.001);
    }
}
