//! Calibration of the virtual midsole (run on demand):
//! `cargo test --release --test instron_calibration -- --ignored --nocapture`.
//!
//! The loop used to obtain `CAL_*` in `src/contact/generator.rs`: generate the
//! synthetic test in memory (seed 20190), fit Eq. 1, then move the virtual
//! elastic coefficients by (P Tab. 2 − fitted), scale both viscous terms by
//! β_Tab.2/β_fit; repeat. Prints each iteration and the final constants.
//! With `CAL_MU=1` the rate-independent hysteresis μ of each material is also
//! scaled by (E_target/E_measured)², E_target = 6.2 J SOFT / 7.5 J CONTROL
//! (MODEL.md 11). That variant was tried and rejected: the fit projects most of
//! the μ-hysteresis onto β, so raising μ raises the fitted β, the loop lowers the
//! viscous terms, and the measured energy hardly moves while R² falls below 0.99.

use midsole::contact::fit::{ContactFitReport, FitOptions, Repetition, fit_contact};
use midsole::contact::generator::{VirtualMaterial, generate_in_memory_with};
use midsole::contact::{Eq1Params, Material, Region};

fn target(m: Material, r: Region) -> Eq1Params {
    match (m, r) {
        (Material::Soft, Region::Rf) => Eq1Params::PAPER_SOFT_RF,
        (Material::Soft, Region::Ff) => Eq1Params::PAPER_SOFT_FF,
        (Material::Control, Region::Rf) => Eq1Params::PAPER_CONTROL_RF,
        (Material::Control, Region::Ff) => Eq1Params::PAPER_CONTROL_FF,
    }
}

fn idx(m: Material, r: Region) -> usize {
    2 * (m as usize) + r as usize
}

fn run(mats: &[VirtualMaterial; 4]) -> ContactFitReport {
    let data = generate_in_memory_with(20190, &|m, r| mats[idx(m, r)]);
    let reps: Vec<Repetition<'_>> = data
        .iter()
        .map(|(e, c)| Repetition {
            material: e.material,
            region: e.region,
            setup: e.setup,
            repetition: e.repetition,
            source: &e.file,
            t_s: &c.t_s,
            d_mm: &c.d_mm,
            f_n: &c.f_n,
        })
        .collect();
    fit_contact(&reps, &FitOptions::default()).unwrap().0
}

#[test]
#[ignore]
fn calibration_loop() {
    let iters: usize = std::env::var("CAL_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(6);
    let mut mats = [Material::Soft, Material::Soft, Material::Control, Material::Control]
        .iter()
        .zip([Region::Rf, Region::Ff, Region::Rf, Region::Ff])
        .map(|(&m, r)| VirtualMaterial::calibrated(m, r))
        .collect::<Vec<_>>()
        .try_into()
        .unwrap();
    for it in 0..=iters {
        let rep = run(&mats);
        eprintln!("iteration {it}\n{}", rep.table2_markdown());
        for e in &rep.energy {
            eprintln!(
                "{}: measured {:.2} ± {:.2} J, fitted {:.2} ± {:.2} J",
                e.material, e.measured_mean_j, e.measured_sd_j, e.fitted_mean_j, e.fitted_sd_j
            );
        }
        eprintln!("{:?}", rep.soft_vs_control);
        if it == iters {
            break;
        }
        for f in &rep.fits {
            let t = target(f.material, f.region);
            let p = f.fit.params;
            let v = &mut mats[idx(f.material, f.region)];
            v.k1 += t.alpha1 - p.alpha1;
            v.k2 += t.alpha2 - p.alpha2;
            v.k3 += t.alpha3 - p.alpha3;
            let sc = t.beta / p.beta;
            v.c *= sc;
            v.k_m *= sc;
        }
        for e in rep.energy.iter().filter(|_| std::env::var("CAL_MU").is_ok()) {
            let et = if e.material == Material::Soft { 6.2 } else { 7.5 };
            let g = (et / e.measured_mean_j).powi(2);
            for r in Region::ALL {
                let v = &mut mats[idx(e.material, r)];
                v.mu = (v.mu * g).clamp(0.0, 0.3);
            }
        }
    }
    for (k, name) in ["CAL_SOFT_RF", "CAL_SOFT_FF", "CAL_CONTROL_RF", "CAL_CONTROL_FF"].iter().enumerate() {
        let v = &mats[k];
        eprintln!(
            "pub const {name}: [f64; 7] = [{:.4}, {:.4}, {:.5}, {:.3e}, {:.4}, {:.5}, {:.4}];",
            v.k1, v.k2, v.k3, v.k5, v.mu, v.c, v.k_m
        );
    }
}
