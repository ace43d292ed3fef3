//! Calibration of the virtual midsole (run on demand):
//! `cargo test --release --test instron_calibration -- --ignored --nocapture`.
//!
//! The loop used to obtain `CAL_*` in `src/contact/generator.rs`: generate the
//! synthetic test in memory (seed 20190), fit Eq. 1, then move the virtual
//! elastic coefficients by (P Tab. 2 − fitted), scale both viscous terms by
//! β_Tab.2/β_fit; repeat. Prints each iteration and the final constants.
//! `CAL_GAIN` (default 1; 1.3 used) raises the β update to a power; the
//! overrides below set the hysteresis of the starting point, and `CAL_ENERGY=1`
//! moves the rearfoot μ_low towards the energy targets (tried: saturates at
//! μ_low = 0.9 with SOFT still short, so the per-region search below was done
//! by hand instead).
//!
//! Energy-loss search (the shipped constants come from run C; all with
//! `CAL_GAIN=1.3 CAL_ITERS=6 MU=0.04`, measured energy per step SOFT / CONTROL,
//! paired change, worst R²):
//!
//! | run | μ_low, x_low SOFT RF / FF | CONTROL RF / FF | SOFT J | CONTROL J | change % | R² |
//! |---|---|---|---|---|---|---|
//! | (μ = 0.06, none) | – | – | 5.29 | 6.73 | −20.7 ± 2.4 | 0.996 |
//! | (μ = 0, none) | – | – | 5.71 | 7.05 | −18.4 ± 2.1 | 0.9995 |
//! | A | 0.8, 6 / 0.6, 1.5 | 0.6, 4 / 0.4, 1.5 | 6.15 | 7.21 | −11.1 ± 10.1 | 0.993 (SOFT-RF β +9 %) |
//! | B | 0.8, 5 / 0.6, 1.5 | 0.8, 4 / 0.6, 1.5 | 5.95 | 7.38 | −17.6 ± 5.3 | 0.994 |
//! | C | 0.8, 5.5 / 0.7, 2 | 0.8, 4 / 0.6, 1.5 | 6.10 | 7.38 | −14.5 ± 8.2 | 0.994 |
//!
//! Reproduce C from the shipped constants with `CAL_ITERS=0`; from the
//! pre-energy constants with the overrides `MU=0.04 MU_LOW_SOFT_RF=0.8
//! X_LOW_SOFT_RF=5.5 MU_LOW_SOFT_FF=0.7 X_LOW_SOFT_FF=2 MU_LOW_CONTROL_RF=0.8
//! X_LOW_CONTROL_RF=4 MU_LOW_CONTROL_FF=0.6 X_LOW_CONTROL_FF=1.5`.
//!
//! With `CAL_MU=1` the rate-independent hysteresis μ of each material is also
//! scaled by (E_target/E_measured)², E_target = 6.2 J SOFT / 7.5 J CONTROL
//! (MODEL.md 11). That variant was tried and rejected: the fit projects most of
//! the μ-hysteresis onto β, so raising μ raises the fitted β, the loop lowers the
//! viscous terms, and the measured energy hardly moves while R² falls below 0.99.

use midsole::contact::Eq1Params;
use midsole::contact::fit::{ContactFitReport, FitOptions, fit_contact};
use midsole::contact::generator::{VirtualMaterial, generate_in_memory_with};
use midsole::ingest::recording::{Material, Region, Repetition};

fn target(m: &Material, r: Region) -> Eq1Params {
    let (rf, ff) = midsole::contact::law::paper_tab2(m.as_str()).expect("a paper material");
    if r == Region::Rf { rf } else { ff }
}

fn idx(m: &Material, r: Region) -> usize {
    2 * usize::from(m.as_str() == "control") + r as usize
}

fn paper_four() -> [Material; 4] {
    [Material::soft(), Material::soft(), Material::control(), Material::control()]
}

fn run(mats: &[VirtualMaterial; 4]) -> ContactFitReport {
    let data = generate_in_memory_with(20190, &|m, r| mats[idx(m, r)]);
    let reps: Vec<Repetition<'_>> = data
        .iter()
        .map(|(e, c)| Repetition {
            material: &e.material,
            region: e.region,
            setup: e.setup,
            repetition: e.repetition,
            source: &e.file,
            t_s: &c.t_s,
            d_mm: &c.d_mm,
            f_n: &c.f_n,
        })
        .collect();
    let order = [Material::soft(), Material::control()];
    fit_contact(&reps, &FitOptions::default(), &order, Some(&order[1])).unwrap().0
}

fn env_f(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|s| s.parse().ok())
}

/// Exploration overrides: `<FIELD>_<MATERIAL>` (e.g. `PHI_C_SOFT`, `MU_LOW_CONTROL`)
/// or `<FIELD>_<MATERIAL>_<REGION>` or `<FIELD>` for all, for the fields mu_low, x_low, mu;
/// `KV_SHARE_<MATERIAL>` moves that fraction of the Prony branch's damping
/// (k_m τ) into the Kelvin–Voigt term c.
fn apply_overrides(v: &mut VirtualMaterial, m: &Material, r: Region) {
    let tag = m.label();
    let rtag = if r == Region::Rf { "RF" } else { "FF" };
    let get =
        |f: &str| env_f(&format!("{f}_{tag}_{rtag}")).or_else(|| env_f(&format!("{f}_{tag}"))).or_else(|| env_f(f));
    if let Some(x) = get("MU_LOW") {
        v.mu_low = x;
    }
    if let Some(x) = get("X_LOW") {
        v.x_low = x;
    }
    if let Some(x) = get("MU") {
        v.mu = x;
    }
    if let Some(x) = get("KV_SHARE") {
        v.c += x * v.k_m * v.tau;
        v.k_m *= 1.0 - x;
    }
}

#[test]
#[ignore]
fn calibration_loop() {
    let iters: usize = std::env::var("CAL_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(6);
    let mut mats: [VirtualMaterial; 4] = paper_four()
        .iter()
        .zip([Region::Rf, Region::Ff, Region::Rf, Region::Ff])
        .map(|(m, r)| VirtualMaterial::calibrated(m, r).expect("calibrated"))
        .collect::<Vec<_>>()
        .try_into()
        .unwrap();
    for (k, m) in paper_four().iter().enumerate() {
        apply_overrides(&mut mats[k], m, if k % 2 == 0 { Region::Rf } else { Region::Ff });
    }
    let gain = env_f("CAL_GAIN").unwrap_or(1.0);
    for it in 0..=iters {
        let rep = run(&mats);
        eprintln!("iteration {it}\n{}", rep.table2_markdown());
        for e in &rep.energy {
            eprintln!(
                "{}: measured {:.2} ± {:.2} J, fitted {:.2} ± {:.2} J",
                e.material, e.measured_mean_j, e.measured_sd_j, e.fitted_mean_j, e.fitted_sd_j
            );
        }
        eprintln!("{:?}", rep.versus_reference);
        if it == iters {
            break;
        }
        for f in &rep.fits {
            let t = target(&f.material, f.region);
            let p = f.fit.params;
            let v = &mut mats[idx(&f.material, f.region)];
            v.k1 += t.alpha1 - p.alpha1;
            v.k2 += t.alpha2 - p.alpha2;
            v.k3 += t.alpha3 - p.alpha3;
            // hysteresis that the fit projects onto β makes β_fit respond less than
            // proportionally to the viscous terms: a gain > 1 converges faster
            let sc = (t.beta / p.beta).powf(gain);
            v.c *= sc;
            v.k_m *= sc;
        }
        // CAL_ENERGY=1: move the rearfoot's small-deformation hysteresis μ_low
        // towards the measured energy targets (6.2 J SOFT, 7.5 J CONTROL)
        for e in rep.energy.iter().filter(|_| std::env::var("CAL_ENERGY").is_ok()) {
            let et = if e.material == Material::soft() { 6.2 } else { 7.5 };
            let v = &mut mats[idx(&e.material, Region::Rf)];
            v.mu_low = (v.mu_low + env_f("CAL_EGAIN").unwrap_or(1.5) * (et - e.measured_mean_j) / et).clamp(0.0, 0.9);
            eprintln!("{}: mu_low(RF) -> {:.4}", e.material, v.mu_low);
        }
        for e in rep.energy.iter().filter(|_| std::env::var("CAL_MU").is_ok()) {
            let et = if e.material == Material::soft() { 6.2 } else { 7.5 };
            let g = (et / e.measured_mean_j).powi(2);
            for r in Region::ALL {
                let v = &mut mats[idx(&e.material, r)];
                v.mu = (v.mu * g).clamp(0.0, 0.3);
            }
        }
    }
    for (k, name) in ["CAL_SOFT_RF", "CAL_SOFT_FF", "CAL_CONTROL_RF", "CAL_CONTROL_FF"].iter().enumerate() {
        let v = &mats[k];
        eprintln!(
            "pub const {name}: [f64; 9] = [{:.4}, {:.4}, {:.5}, {:.3e}, {:.4}, {:.5}, {:.4}, {:.4}, {}];",
            v.k1, v.k2, v.k3, v.k5, v.mu, v.c, v.k_m, v.mu_low, v.x_low
        );
    }
}
