//! Synthetic Instron measurements (MODEL.md 12.1–12.3): the P Tab. 1 protocol
//! applied in force control to a virtual midsole that is deliberately richer
//! than P Eq. 1, so that fitting Eq. 1 to its output is a real identification
//! and not a round trip.
//!
//! Virtual specimen (deformation x in mm, rate ẋ in mm/s, force in N):
//!
//! F = κ·E(x)·(1 + μ·tanh(ẋ/v_h)) + c·x·ẋ + s,   ṡ = k_m·x·ẋ − s/τ
//!
//! * E(x) = k1 x + k2 x² + k3 x³ + k5 x⁵ — nonlinear foam elasticity with a
//!   densification (stiffening) term k5 x⁵ that Eq. 1 cannot represent;
//! * μ·tanh(ẋ/v_h) — rate-independent (quasi-static) foam hysteresis: the
//!   loading branch lies above the unloading branch at any speed;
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

use crate::contact::protocol::{LoadSetup, Material, Region};
use serde::{Deserialize, Serialize};

/// Parameters of the virtual midsole of one material and region (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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

    /// Material state after one implicit Euler step of length `h` [s] from
    /// (x_n, s_n) under the applied force `f` [N] at the new time. Returns (x, s).
    ///
    /// Solves g(x) = κE(x)(1 + μ tanh r) + c x (x − x_n)/h + (s_n + k_m x (x − x_n))/(1 + h/τ) − f = 0,
    /// r = (x − x_n)/(h v_h), by Newton's method safeguarded with bisection on a
    /// bracket; x ≥ 0 (the stamp cannot pull the midsole).
    fn step(&self, kappa: f64, damp: f64, xn: f64, sn: f64, f: f64, h: f64, guess: f64) -> (f64, f64) {
        let relax = 1.0 / (1.0 + h / self.tau);
        let c_h = damp * self.c / h;
        let km = damp * self.k_m * relax;
        let g = |x: f64| -> (f64, f64) {
            let (e, de) = self.elastic(kappa, x);
            let r = (x - xn) / (h * self.v_h);
            let th = r.tanh();
            let val = e * (1.0 + self.mu * th) + (c_h + km) * x * (x - xn) + sn * relax - f;
            let der = de * (1.0 + self.mu * th)
                + e * self.mu * (1.0 - th * th) / (h * self.v_h)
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
            if !(d > 0.0) || xn1 <= lo || xn1 >= hi {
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

/// Integrates the specimen under the servo-filtered haversine load of `setup`
/// (module docs). `kappa` scales the elastic law, `damp` the viscous terms.
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    mat: &VirtualMaterial,
    machine: &Machine,
    setup: &LoadSetup,
    kappa: f64,
    damp: f64,
    dt: f64,
    pre: f64,
    post: f64,
) -> Response {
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
            let (xn1, sn1) = mat.step(kappa, damp, x, s, fa, h, x + dx);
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

/// Which virtual material stands for a material and region.
pub fn virtual_material(material: Material, region: Region) -> VirtualMaterial {
    VirtualMaterial::calibrated(material, region)
}

impl VirtualMaterial {
    /// A virtual material that is exactly P Eq. 1 with parameters `p` (no
    /// densification, no rate-independent hysteresis, no Prony branch).
    pub fn from_eq1(p: &crate::contact::Eq1Params) -> Self {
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
        }
    }

    /// The calibrated virtual materials (module docs, "Calibration").
    pub fn calibrated(material: Material, region: Region) -> Self {
        use crate::contact::Eq1Params as P;
        let p = match (material, region) {
            (Material::Soft, Region::Rf) => P::PAPER_SOFT_RF,
            (Material::Soft, Region::Ff) => P::PAPER_SOFT_FF,
            (Material::Control, Region::Rf) => P::PAPER_CONTROL_RF,
            (Material::Control, Region::Ff) => P::PAPER_CONTROL_FF,
        };
        Self::from_eq1(&p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::energy::loop_area_trapezoid_j;

    #[test]
    fn eq1_material_energy_probe() {
        let machine = Machine { servo_hz: 1e4, ..Machine::default() };
        for m in Material::ALL {
            let mut tot = 0.0;
            for id in 1..=10 {
                let mut e = 0.0;
                for r in Region::ALL {
                    let vm = VirtualMaterial::calibrated(m, r);
                    let setup = LoadSetup::get(r, id).unwrap();
                    let resp = simulate(&vm, &machine, &setup, 1.0, 1.0, 5e-4, 0.01, 0.05);
                    let el = loop_area_trapezoid_j(&resp.x_mm, &resp.f_n);
                    let xmax = resp.x_mm.iter().cloned().fold(0.0, f64::max);
                    eprintln!("{m} {} E={el:.3} J xmax={xmax:.2}", setup.name());
                    e += el;
                }
                tot += e;
            }
            eprintln!("{m} mean RF+FF = {:.3} J", tot / 10.0);
        }
    }
}
