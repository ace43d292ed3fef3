//! Eq. 1 identification: exact recovery, standard errors, the whole pipeline on
//! Eq. 1 data, and the shipped synthetic data set.

use midsole::contact::fit::{FitOptions, fit_contact, least_squares_eq1};
use midsole::contact::generator::{Machine, Sampling, Scale, VirtualMaterial, simulate};
use midsole::contact::{Eq1Params, LoadSetup};
use midsole::ingest::instron::read_dataset;
use midsole::ingest::recording::{Material, Region, Repetition};
use midsole::report::fit_plot::{FitCurve, plot_fit_png, plot_fit_svg, render_fit_png};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;
use std::path::Path;

/// δ(t), δ̇(t) of a smooth loading/unloading loop (two haversines).
fn loop_path(n: usize, amp: f64, t_load: f64, t_end: f64) -> (Vec<f64>, Vec<f64>) {
    let mut d = Vec::with_capacity(n);
    let mut v = Vec::with_capacity(n);
    for i in 0..n {
        let t = t_end * i as f64 / (n - 1) as f64;
        let (x, dx) = if t <= t_load {
            let th = PI * t / t_load;
            (amp * 0.5 * (1.0 - th.cos()), amp * 0.5 * th.sin() * PI / t_load)
        } else {
            let th = PI * (t - t_load) / (t_end - t_load);
            (amp * 0.5 * (1.0 + th.cos()), -amp * 0.5 * th.sin() * PI / (t_end - t_load))
        };
        d.push(x);
        v.push(dx);
    }
    (d, v)
}

fn pooled(p: &Eq1Params) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut d, mut v) = (Vec::new(), Vec::new());
    for (amp, tl, te) in [(9.0, 0.035, 0.095), (14.0, 0.035, 0.095), (16.0, 0.1, 0.2), (20.0, 0.026, 0.071)] {
        let (a, b) = loop_path(200, amp, tl, te);
        d.extend(a);
        v.extend(b);
    }
    let f = d.iter().zip(&v).map(|(&x, &y)| p.force(x, y)).collect();
    (d, v, f)
}

#[test]
fn exact_recovery_without_noise() {
    for p in
        [Eq1Params::PAPER_SOFT_RF, Eq1Params::PAPER_SOFT_FF, Eq1Params::PAPER_CONTROL_RF, Eq1Params::PAPER_CONTROL_FF]
    {
        let (d, v, f) = pooled(&p);
        let fit = least_squares_eq1("exact", &d, &v, &f, None).unwrap();
        for (got, want) in fit.params.as_array().iter().zip(p.as_array()) {
            assert!(((got - want) / want).abs() < 1e-6, "{got} vs {want}");
        }
        assert!(fit.r2_pearson > 1.0 - 1e-12 && fit.r2_cod > 1.0 - 1e-12);
        assert!(fit.rms_n < 1e-8 * 1000.0);
    }
}

#[test]
fn noisy_recovery_within_standard_errors() {
    let p = Eq1Params::PAPER_CONTROL_RF;
    let (d, v, f0) = pooled(&p);
    let noise = Normal::new(0.0, 25.0).unwrap();
    let mut inside2 = 0;
    let trials = 200;
    for seed in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let f: Vec<f64> = f0.iter().map(|x| x + noise.sample(&mut rng)).collect();
        let fit = least_squares_eq1("noisy", &d, &v, &f, None).unwrap();
        let z: Vec<f64> = fit
            .params
            .as_array()
            .iter()
            .zip(p.as_array())
            .zip(fit.std_errors)
            .map(|((g, w), se)| (g - w) / se)
            .collect();
        assert!(z.iter().all(|z| z.abs() < 4.0), "seed {seed}: z = {z:?}");
        if seed == 0 {
            assert!(z.iter().all(|z| z.abs() < 3.0), "z = {z:?}");
            assert!((fit.rms_n - 25.0).abs() < 2.0, "rms {}", fit.rms_n);
        }
        inside2 += usize::from(z[3].abs() < 2.0);
    }
    // the standard errors are right: about 95 % of the β estimates within 2 SE
    let frac = inside2 as f64 / trials as f64;
    assert!((0.90..=0.99).contains(&frac), "coverage {frac}");
}

/// The whole pipeline (onset alignment, averaging, Savitzky–Golay rate, pooled
/// fit) on force-controlled Eq. 1 material: recovers the law to the
/// discretisation bias (< 1 %).
#[test]
fn pipeline_recovers_eq1_material() {
    let p = Eq1Params::PAPER_SOFT_RF;
    let vm = VirtualMaterial::from_eq1(&p);
    let machine = Machine { servo_hz: 5e3, servo_zeta: 1.0, ..Machine::default() };
    let mut curves = Vec::new();
    for setup in LoadSetup::all(Region::Rf) {
        for rep in 0..3u32 {
            let pre = 0.012 + 0.001 * f64::from(rep) + 0.00013;
            let r = simulate(&vm, &machine, &setup, Scale::ONE, Sampling { dt: 5e-4, pre, post: 0.02 });
            let t: Vec<f64> = r.t_s.iter().map(|t| t + pre + 3.0).collect();
            curves.push((setup.id, rep + 1, t, r.x_mm, r.f_n));
        }
    }
    let soft = Material::soft();
    let reps: Vec<Repetition<'_>> = curves
        .iter()
        .map(|(s, r, t, d, f)| Repetition {
            material: &soft,
            region: Region::Rf,
            setup: *s,
            repetition: *r,
            source: "mem",
            t_s: t,
            d_mm: d,
            f_n: f,
        })
        .collect();
    let (rep, avg) = fit_contact(
        &reps,
        &FitOptions::default(),
        &[Material::soft(), Material::control()],
        Some(&Material::control()),
    )
    .unwrap();
    let got = rep.params(&Material::soft(), Region::Rf).unwrap();
    for (g, w) in got.as_array().iter().zip(p.as_array()) {
        assert!(((g - w) / w).abs() < 0.01, "{got:?}");
    }
    assert!(rep.fits[0].fit.r2_pearson > 0.9999);
    assert_eq!(avg.len(), 10);
    assert!(avg.iter().all(|a| a.n_repetitions == 3 && a.onset_sd_s > 5e-4));
}

fn data_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/instron")
}

/// The shipped synthetic files, read in both formats and fitted, give a Table
/// 2-like result near P Tab. 2 with R² ≥ 0.985 and SOFT losing less energy, by
/// about as much as P measured.
#[test]
fn shipped_files_fit_like_table2() {
    let t0 = std::time::Instant::now();
    let recs = read_dataset(&data_dir()).unwrap();
    assert_eq!(recs.len(), 800);
    let t_read = t0.elapsed();
    let reps: Vec<Repetition<'_>> = recs.iter().map(|r| r.repetition()).collect();
    let (rep, avg) = fit_contact(
        &reps,
        &FitOptions::default(),
        &[Material::soft(), Material::control()],
        Some(&Material::control()),
    )
    .unwrap();
    eprintln!("read {:.2?}, fit {:.2?}\n{}", t_read, t0.elapsed() - t_read, rep.table2_markdown());
    for e in &rep.energy {
        eprintln!(
            "{}: measured {:.2} ± {:.2} J, fitted {:.2} ± {:.2} J (n = {})",
            e.material, e.measured_mean_j, e.measured_sd_j, e.fitted_mean_j, e.fitted_sd_j, e.n
        );
    }
    eprintln!("{:?}", rep.versus_reference);
    let paper = |m: &Material, r| {
        let (rf, ff) = midsole::contact::law::paper_tab2(m.as_str()).unwrap();
        if r == Region::Rf { rf } else { ff }
    };
    assert_eq!(rep.fits.len(), 4);
    for f in &rep.fits {
        assert!(f.fit.r2_pearson >= 0.98 && f.fit.r2_cod >= 0.98, "{f:?}");
        let (g, w) = (f.fit.params, paper(&f.material, f.region));
        assert!((g.alpha1 / w.alpha1 - 1.0).abs() < 0.1, "{f:?}");
        assert!((g.alpha2 - w.alpha2).abs() < 0.1 * w.alpha2.abs().max(3.0), "{f:?}");
        assert!((g.alpha3 / w.alpha3 - 1.0).abs() < 0.1, "{f:?}");
        assert!((g.beta / w.beta - 1.0).abs() < 0.1, "{f:?}");
    }
    assert!(rep.setups.iter().all(|s| s.n_repetitions == 20 && s.r2_pearson > 0.95));
    let e = |m| rep.energy.iter().find(|e| e.material == m).unwrap();
    assert!(e(Material::soft()).measured_mean_j < e(Material::control()).measured_mean_j);
    assert!(e(Material::soft()).fitted_mean_j < e(Material::control()).fitted_mean_j);
    let pc = rep.versus_reference.first().unwrap();
    assert!(pc.n == 10 && pc.measured_mean_pct < -5.0);
    // calibrated to the measured energy losses of MODEL.md 11 (P: 6.2 ± 2.4 J
    // SOFT, 7.5 ± 3.2 J CONTROL, −14.9 ± 8.1 %); shipped: 6.10, 7.38 J, −14.5 ± 8.2 %
    assert!(rep.fits.iter().all(|f| f.fit.r2_pearson >= 0.985));
    assert!((e(Material::soft()).measured_mean_j / 6.2 - 1.0).abs() < 0.05, "{:?}", rep.energy);
    assert!((e(Material::control()).measured_mean_j / 7.5 - 1.0).abs() < 0.05, "{:?}", rep.energy);
    assert!((pc.measured_mean_pct + 14.9).abs() < 3.0 && pc.measured_sd_pct > 4.0, "{pc:?}");
    // Fig. 5: RF-1 of both materials
    let curves: Vec<FitCurve> = avg
        .iter()
        .filter(|a| a.region == Region::Rf && a.setup == 1)
        .map(|a| FitCurve::from_averaged(a, &rep.params(&a.material, a.region).unwrap()))
        .collect();
    assert_eq!(curves.len(), 2);
    let out = std::env::var_os("MIDSOLE_FIG5_OUT").map(std::path::PathBuf::from);
    let dir = tempfile::tempdir().unwrap();
    let path = out.unwrap_or_else(|| dir.path().join("fig5.svg"));
    plot_fit_svg(&path, "RF-1: measured vs fitted (P Eq. 1)", &curves, (800, 560)).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("SOFT-RF-1 fitted") && svg.contains("<polyline"));
    let png = render_fit_png("RF-1: measured vs fitted (P Eq. 1)", &curves, (800, 560)).unwrap();
    if let Some(p) = std::env::var_os("MIDSOLE_FIG5_OUT") {
        std::fs::write(std::path::PathBuf::from(p).with_extension("png"), &png).unwrap();
    }
    let (w, h, rgb) = decode_png(&png);
    assert_eq!((w, h), (800, 560));
    assert!(rgb.chunks(3).filter(|px| px.iter().any(|&c| c < 250)).count() > 4000);
}

/// Decodes a PNG into (width, height, RGB bytes).
fn decode_png(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Fig. 5 as PNG: decodes, has the requested size, is not blank, and its text
/// is drawn with the bundled font (a render with a title differs from one
/// without, in the caption band only).
#[test]
fn fig5_png_decodes_with_text() {
    let p = Eq1Params::PAPER_SOFT_RF;
    let (d, v) = loop_path(300, 16.0, 0.035, 0.095);
    let fitted: Vec<f64> = d.iter().zip(&v).map(|(&x, &y)| p.force(x, y)).collect();
    let measured: Vec<f64> = fitted.iter().enumerate().map(|(i, f)| f + 20.0 * ((i as f64) * 0.7).sin()).collect();
    let curves = vec![FitCurve { label: "SOFT-RF-1".into(), d_mm: d, f_measured_n: measured, f_fitted_n: fitted }];
    let size = (720, 480);
    let with_title = render_fit_png("RF-1: measured vs fitted (P Eq. 1)", &curves, size).unwrap();
    assert_eq!(&with_title[..8], b"\x89PNG\r\n\x1a\n");
    let (w, h, rgb) = decode_png(&with_title);
    assert_eq!((w, h), size);
    let n_px = (w * h) as usize;
    let non_white = rgb.chunks(3).filter(|px| px.iter().any(|&c| c < 250)).count();
    let frac = non_white as f64 / n_px as f64;
    assert!(frac > 0.01 && frac < 0.5, "non-white fraction {frac}");
    let mean = rgb.iter().map(|&c| f64::from(c)).sum::<f64>() / rgb.len() as f64;
    let var = rgb.iter().map(|&c| (f64::from(c) - mean).powi(2)).sum::<f64>() / rgb.len() as f64;
    assert!(var > 100.0, "pixel variance {var}");
    // colour: the curve colour (0, 90, 170) appears
    assert!(rgb.chunks(3).any(|px| px[2] > 150 && px[0] < 40), "no blue pixels");
    // text: the caption is drawn below the 12-px margin as glyphs, i.e. many
    // consecutive rows with dark pixels (rows 16–26 at 20 px); without a caption
    // that band holds only the plot frame (one row) and a tick label
    let (_, _, untitled) = decode_png(&render_fit_png("", &curves, size).unwrap());
    let text_rows = |img: &[u8]| {
        (12..28usize)
            .filter(|&y| {
                let row = &img[3 * w as usize * y..3 * w as usize * (y + 1)];
                row.chunks(3).filter(|px| px.iter().all(|&c| c < 160)).count() > 20
            })
            .count()
    };
    assert!(text_rows(&rgb) >= 8, "caption rows {}", text_rows(&rgb));
    assert!(text_rows(&untitled) <= 2, "untitled rows {}", text_rows(&untitled));
    let differ = rgb.chunks(3).zip(untitled.chunks(3)).filter(|(a, b)| a != b).count();
    assert!(differ > 1000, "{differ} pixels differ");
    // the axis labels are drawn in both renders: dark pixels left of the plot area
    let left_dark = |img: &[u8]| {
        (0..h as usize)
            .flat_map(|y| (0..30usize).map(move |x| 3 * (y * w as usize + x)))
            .filter(|&i| img[i..i + 3].iter().all(|&c| c < 128))
            .count()
    };
    assert!(left_dark(&untitled) > 50, "y label pixels {}", left_dark(&untitled));
    // the file variant writes the same bytes
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fig5.png");
    plot_fit_png(&path, "RF-1: measured vs fitted (P Eq. 1)", &curves, size).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), with_title);
}
