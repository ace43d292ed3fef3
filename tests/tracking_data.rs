//! Tracking data: shared-data reader, figshare-layout reader, preparation
//! (MODEL.md 8.4) against the reference table, conventions, bad input.

use midsole::ingest::fukuchi::{
    self, FIGSHARE_DOI, FigshareOptions, FootStrike, FukuchiError, G, HalfCycleData, N_HALF_SAMPLES,
    TRACKING_VARIABLES, TrackingLocation, TrackingSource,
};
use midsole::ingest::tracking::{self, TrackingError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn data_dir() -> PathBuf {
    std::env::var_os("MIDSOLE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")))
}

fn reference_dir() -> PathBuf {
    std::env::var_os("MIDSOLE_REFERENCE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference")))
}

fn load(subject: u32) -> HalfCycleData {
    fukuchi::load_half_cycle(&data_dir(), subject, &FigshareOptions::default()).expect("shared tracking data")
}

#[test]
fn reference_rbds001_n100_mirrored_floored() {
    let data = load(1);
    assert!(matches!(data.source, TrackingSource::TrackingCsv { .. }));
    let t0 = std::time::Instant::now();
    let table = tracking::prepare(&data, 100).unwrap();
    let dt = t0.elapsed();
    let path = reference_dir().join("tracking_RBDS001runT35_N100_mirror_floored.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("node,phase,variable,mean,var_floored"));
    let refs: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(refs.len(), table.rows.len());
    assert_eq!(table.rows.len(), 1000);
    let (mut e_mean, mut e_var, mut e_phase) = (0.0f64, 0.0f64, 0.0f64);
    for (r, row) in refs.iter().zip(&table.rows) {
        assert_eq!(r[0].parse::<usize>().unwrap(), row.node);
        assert_eq!(r[2], row.variable);
        e_phase = e_phase.max((r[1].parse::<f64>().unwrap() - row.phase).abs());
        e_mean = e_mean.max((r[3].parse::<f64>().unwrap() - row.mean).abs());
        e_var = e_var.max((r[4].parse::<f64>().unwrap() - row.var).abs());
    }
    println!(
        "reference match: max |Δmean| = {e_mean:.3e}, max |Δvar| = {e_var:.3e}, max |Δphase| = {e_phase:.3e}, prepare {dt:?}"
    );
    assert!(e_mean <= 1e-9 && e_var <= 1e-9 && e_phase <= 1e-12);
}

#[test]
fn resampling_at_the_sample_grid_is_identity_and_floor_only_raises() {
    let data = load(2);
    let t = tracking::prepare(&data, N_HALF_SAMPLES).unwrap();
    for s in &data.signals {
        let (m, v) = t.series(&s.name).unwrap();
        assert_eq!(m, s.mean, "{}", s.name);
        for (a, b) in v.iter().zip(&s.var) {
            assert!(a >= b, "{}: floor lowered a variance", s.name);
        }
    }
    // N = 200: node i sits at sample i/4; the last one continues into the mirror partner.
    let t = tracking::prepare(&data, 200).unwrap();
    let (m, _) = t.series("hip_flexion_r").unwrap();
    let r = &data.signal("hip_flexion_r").unwrap().mean;
    let l = &data.signal("hip_flexion_l").unwrap().mean;
    assert!((m[14] - 0.5 * (r[3] + r[4])).abs() < 1e-15);
    assert!((m[7] - 0.25 * r[1] - 0.75 * r[2]).abs() < 1e-15);
    assert!((m[199] - 0.25 * r[49] - 0.75 * l[0]).abs() < 1e-15);
}

#[test]
fn conventions_of_the_three_subjects() {
    for s in 1..=3 {
        let d = load(s);
        let c = tracking::check_conventions(&d).unwrap();
        println!("S{s:03}: {c:?}");
        // vertical GRF peak 2-3 BW in mid-stance (between 20 % and 80 % of contact)
        assert!((2.0..=3.0).contains(&c.grf_y_r_peak), "S{s:03} peak {}", c.grf_y_r_peak);
        let contact = c.contact_samples as f64 / N_HALF_SAMPLES as f64;
        assert!(c.grf_y_r_peak_phase > 0.2 * contact && c.grf_y_r_peak_phase < 0.8 * contact);
        assert!((0.55..=0.75).contains(&contact), "contact fraction {contact}");
        // knee flexed (negative) in mid-stance and in swing
        let kr = &d.signal("knee_angle_r").unwrap().mean;
        let kl = &d.signal("knee_angle_l").unwrap().mean;
        let k_peak = (c.grf_y_r_peak_phase * N_HALF_SAMPLES as f64).round() as usize;
        assert!(kr[k_peak] < -0.4, "S{s:03} mid-stance knee {}", kr[k_peak]);
        assert!(kr[..c.contact_samples].iter().sum::<f64>() < 0.0);
        assert!(kl.iter().copied().fold(f64::INFINITY, f64::min) < -1.5, "swing knee flexion");
        assert!(c.knee_max < 0.1);
        // hip flexed at heel strike
        assert!(c.hip_r_at_hs > 0.3);
        // left GRF exactly zero over the half cycle, braking first
        assert_eq!(c.grf_l_max_abs, 0.0);
        assert!(c.grf_x_r_early < 0.0);
        // the prepared table keeps these properties
        let t = tracking::prepare(&d, 100).unwrap();
        let (gy, _) = t.series("GRF_y_r").unwrap();
        let peak = gy.iter().copied().fold(0.0, f64::max);
        assert!((2.0..=3.0).contains(&peak));
        // left GRF zero up to the last node, which is interpolated half-way into the mirrored
        // continuation: the right heel-strike sample (left heel strike ends the half cycle)
        let (gl, vl) = t.series("GRF_y_l").unwrap();
        let gr0 = d.signal("GRF_y_r").unwrap().mean[0];
        assert!(gl[..99].iter().all(|&v| v == 0.0));
        assert!((gl[99] - 0.5 * gr0).abs() < 1e-15 && gr0 > 0.001);
        assert!(
            vl[..99].iter().all(|&v| (v - 0.1 * tracking::GRF_VAR_MIN).abs() < 1e-18),
            "left GRF var floored to 4e-5"
        );
    }
}

#[test]
fn convention_check_rejects_flipped_knee_and_degrees() {
    let mut d = load(1);
    for s in d.signals.iter_mut().filter(|s| s.name.starts_with("knee")) {
        s.mean.iter_mut().for_each(|v| *v = -*v);
    }
    let e = tracking::check_conventions(&d).unwrap_err();
    assert!(matches!(e, TrackingError::Convention { .. }) && e.to_string().contains("knee"), "{e}");
    let mut d = load(1);
    for s in d.signals.iter_mut().filter(|s| s.name.starts_with("hip")) {
        s.mean.iter_mut().for_each(|v| *v = v.to_degrees());
    }
    assert!(tracking::check_conventions(&d).unwrap_err().to_string().contains("rad"));
    let mut d = load(1);
    let m = 62.0 * G;
    d.signals.iter_mut().filter(|s| s.name == "GRF_y_r").for_each(|s| s.mean.iter_mut().for_each(|v| *v *= m));
    assert!(tracking::check_conventions(&d).unwrap_err().to_string().contains("BW"));
}

#[test]
fn participant_tables() {
    let dir = data_dir();
    let info = fukuchi::read_rbds_info(&dir.join("fukuchi2017/RBDSinfo.txt")).unwrap();
    let csv = fukuchi::read_subjects_csv(&dir.join("fukuchi2017/subjects.csv")).unwrap();
    assert_eq!(info.len(), 28);
    assert_eq!(info, csv);
    let p1 = &info[0];
    assert_eq!((p1.subject, p1.height_m, p1.mass_kg), (1, 1.81, 62.0));
    assert_eq!(p1.foot_strike_right_35, Some(FootStrike::Forefoot));
    let n = info.len() as f64;
    let mean_h = info.iter().map(|p| p.height_m).sum::<f64>() / n;
    let sd_h = (info.iter().map(|p| (p.height_m - mean_h).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let mean_m = info.iter().map(|p| p.mass_kg).sum::<f64>() / n;
    // data README 1.4: 175.96 ± 6.80 cm, 69.64 kg, 19 right rearfoot strikers
    assert!((mean_h - 1.7596).abs() < 5e-5 && (sd_h - 0.0680).abs() < 5e-5, "{mean_h} {sd_h}");
    assert!((mean_m - 69.64).abs() < 5e-3);
    assert_eq!(info.iter().filter(|p| p.foot_strike_right_35 == Some(FootStrike::Rearfoot)).count(), 19);
    assert_eq!(info.iter().filter(|p| p.foot_strike_left_35 == Some(FootStrike::Forefoot)).count(), 5);
    // the extended revision agrees for subjects 1-28
    let ext = fukuchi::read_rbds_info(&dir.join("fukuchi2017/RBDSinfo_39subjects.txt")).unwrap();
    assert_eq!(ext.len(), 39);
    assert_eq!(&ext[..28], &info[..]);
    // tracking/subjects.csv agrees with the participant table (README 2.5)
    let ts = fukuchi::read_tracking_subjects(&dir.join("tracking/subjects.csv")).unwrap();
    assert_eq!(ts.len(), 3);
    for t in &ts {
        let p = &info[t.subject as usize - 1];
        assert_eq!((t.height_m, t.mass_kg), (p.height_m, p.mass_kg));
        assert_eq!((t.foot_strike_right, t.foot_strike_left), (p.foot_strike_right_35, p.foot_strike_left_35));
        assert_eq!((t.n_samples, t.is_symmetric), (50, true));
        assert_eq!(t.events, vec![("R_HS".to_string(), 1), ("L_HS".to_string(), 51)]);
    }
}

// ---- bad input ------------------------------------------------------------------

fn shared_csv_lines() -> Vec<String> {
    std::fs::read_to_string(fukuchi::tracking_csv_path(&data_dir(), 1)).unwrap().lines().map(String::from).collect()
}

fn write_lines(dir: &Path, lines: &[String]) -> PathBuf {
    let p = dir.join("RBDS001runT35.csv");
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
    p
}

#[test]
fn parser_errors_name_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let lines = shared_csv_lines();
    assert_eq!(lines.len(), 501);

    // missing variable: drop all GRF_y_l rows
    let l: Vec<String> = lines.iter().filter(|l| !l.contains(",GRF_y_l,")).cloned().collect();
    let p = write_lines(tmp.path(), &l);
    let e = fukuchi::read_tracking_csv(&p, 1).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, FukuchiError::Parse { line: 452, .. }), "{msg}");
    assert!(msg.contains(&p.display().to_string()) && msg.contains("GRF_y_l") && msg.contains("missing"), "{msg}");

    // wrong sample count: drop sample 17 of knee_angle_r (file line 69)
    let mut l = lines.clone();
    assert!(l[68].starts_with("17,34,knee_angle_r,"));
    l.remove(68);
    let p = write_lines(tmp.path(), &l);
    let msg = fukuchi::read_tracking_csv(&p, 1).unwrap_err().to_string();
    assert!(
        msg.contains(&format!("{}:100:", p.display())) && msg.contains("49 samples") && msg.contains("[17]"),
        "{msg}"
    );

    // non-numeric mean on file line 123
    let mut l = lines.clone();
    let mut f: Vec<String> = l[122].split(',').map(String::from).collect();
    f[5] = "0.1x".into();
    l[122] = f.join(",");
    let p = write_lines(tmp.path(), &l);
    let msg = fukuchi::read_tracking_csv(&p, 1).unwrap_err().to_string();
    assert!(msg.contains(&format!("{}:123:", p.display())) && msg.contains("`mean`") && msg.contains("0.1x"), "{msg}");

    // wrong unit on line 2
    let mut l = lines.clone();
    l[1] = l[1].replace(",rad,", ",deg,");
    let p = write_lines(tmp.path(), &l);
    let msg = fukuchi::read_tracking_csv(&p, 1).unwrap_err().to_string();
    assert!(msg.contains(":2:") && msg.contains("deg"), "{msg}");

    // duplicate sample
    let mut l = lines.clone();
    l[3] = l[2].clone();
    let p = write_lines(tmp.path(), &l);
    let msg = fukuchi::read_tracking_csv(&p, 1).unwrap_err().to_string();
    assert!(msg.contains(":4:") && msg.contains("twice"), "{msg}");

    // missing column
    let mut l = lines.clone();
    l[0] = l[0].replacen(",mean,var", ",mean,variance", 1);
    let p = write_lines(tmp.path(), &l);
    let msg = fukuchi::read_tracking_csv(&p, 1).unwrap_err().to_string();
    assert!(msg.contains(":1:") && msg.contains("`var`"), "{msg}");
}

#[test]
fn missing_dataset_says_what_where_and_doi() {
    let tmp = tempfile::tempdir().unwrap();
    let e = fukuchi::load_half_cycle(tmp.path(), 7, &FigshareOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, FukuchiError::Missing { .. }));
    assert!(msg.contains("subject 7") && msg.contains(FIGSHARE_DOI), "{msg}");
    assert!(msg.contains(&tmp.path().join("tracking/RBDS007runT35.csv").display().to_string()), "{msg}");
    assert!(msg.contains("RBDS007processed.txt") && msg.contains("RBDS007runT35forces.txt"), "{msg}");
    let msg = fukuchi::read_participants(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("RBDSinfo.txt") && msg.contains(FIGSHARE_DOI), "{msg}");
}

// ---- figshare layout on a self-written fixture ------------------------------------

/// Known curves of the fixture, p in % of each side's own cycle (processed.txt units:
/// degrees, N/kg; knee flexion positive). `side` 0 = R, 1 = L (L slightly different).
fn curve(side: usize, var: &str, p: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * p / 100.0;
    let o = side as f64;
    match var {
        "hipAngZ" => 10.0 + 30.0 * w.cos() + o,
        "kneeAngZ" => 40.0 - 35.0 * w.cos() + 2.0 * o,
        "ankleAngZ" => 15.0 * w.sin() - o,
        "grfX" if p < 35.0 => -3.0 * (2.0 * std::f64::consts::PI * p / 35.0).sin() * (1.0 + 0.1 * o),
        "grfY" if p < 35.0 => 25.0 * (std::f64::consts::PI * p / 35.0).sin() * (1.0 + 0.1 * o),
        "grfX" | "grfY" => f64::NAN,
        _ => 0.0,
    }
}

const BLOCK: [&str; 24] = [
    "hipAngX",
    "hipAngY",
    "hipAngZ",
    "kneeAngX",
    "kneeAngY",
    "kneeAngZ",
    "ankleAngX",
    "ankleAngY",
    "ankleAngZ",
    "hipMomX",
    "hipMomY",
    "hipMomZ",
    "kneeMomX",
    "kneeMomY",
    "kneeMomZ",
    "ankleMomX",
    "ankleMomY",
    "ankleMomZ",
    "grfX",
    "grfY",
    "grfZ",
    "hipPow",
    "kneePow",
    "anklePow",
];

fn write_processed(path: &Path) {
    let mut cols: Vec<(String, usize, &str, &str)> = Vec::new();
    for (side, s) in ["R", "L"].iter().enumerate() {
        for sp in ["25", "35", "45"] {
            for v in BLOCK {
                cols.push((format!("{s}{v}{sp}"), side, v, sp));
            }
        }
    }
    // data README 3.2 order: R25 R35 R45 L25 L35 L45
    let mut text = String::from("PercGcycle");
    for c in &cols {
        write!(text, "\t{}", c.0).unwrap();
    }
    text.push('\n');
    for p in 0..=100 {
        write!(text, "{p}").unwrap();
        for (_, side, v, sp) in &cols {
            // other speeds get distinct values so that a wrong speed lookup is visible
            let x = if *sp == "35" { curve(*side, v, p as f64) } else { 1000.0 };
            if x.is_nan() { text.push_str("\tNaN") } else { write!(text, "\t{x}").unwrap() }
        }
        text.push('\n');
    }
    assert_eq!(cols.len() + 1, 145);
    std::fs::write(path, text).unwrap();
}

const MASS: f64 = 70.0;
/// Step amplitudes of vertical and horizontal force [BW]; 12 contacts, 100 rows apart,
/// each 60 rows long, starting after 20 rows of flight.
fn amp_y(j: usize) -> f64 {
    2.5 + 0.1 * ((j % 5) as f64 - 2.0)
}
fn amp_x(j: usize) -> f64 {
    0.3 + 0.02 * ((j * 3 % 7) as f64 - 3.0)
}
const N_CONTACTS: usize = 12;

fn write_forces(path: &Path) {
    let bw = MASS * G;
    let mut text = String::from("Time\tFx\tFy\tFz\tCOPx\tCOPy\tCOPz\tTy\n");
    let mut row = 0usize;
    let mut push = |text: &mut String, fx: f64, fy: f64| {
        row += 1;
        writeln!(text, "{row}\t{fx}\t{fy}\t1.5\t100\t0\t{}\t0", if row % 200 < 100 { 120 } else { -120 }).unwrap();
    };
    for _ in 0..20 {
        push(&mut text, 0.0, 0.0);
    }
    for j in 0..N_CONTACTS {
        for t in 0..100 {
            let (fx, fy) = if t < 60 {
                let a = std::f64::consts::PI * t as f64 / 60.0;
                (-amp_x(j) * bw * (2.0 * a).sin(), amp_y(j) * bw * a.sin())
            } else {
                (0.0, 0.0)
            };
            push(&mut text, fx, fy);
        }
    }
    std::fs::write(path, text).unwrap();
}

fn write_info(path: &Path) {
    let header =
        "Subject\tFileName\tAge\tHeight\tMass\tGender\tDominance\tRFSI25\tRFSI35\tRFSI45\tLFSI25\tLFSI35\tLFSI45";
    let mut text = format!("{header}\n");
    for f in ["static.txt", "runT35forces.txt", "processed.txt"] {
        writeln!(
            text,
            "1\tRBDS001{f}\t30\t180\t{MASS}\tM\tR\tRearfoot\tRearfoot\tMidfoot\tRearfoot\tMidfoot\tForefoot"
        )
        .unwrap();
    }
    std::fs::write(path, text).unwrap();
}

fn sample_var(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)
}

#[test]
fn figshare_layout_fixture() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("fukuchi2017");
    std::fs::create_dir_all(&dir).unwrap();
    write_info(&dir.join("RBDSinfo.txt"));
    write_processed(&dir.join("RBDS001processed.txt"));
    write_forces(&dir.join("RBDS001runT35forces.txt"));

    let parts = fukuchi::read_participants(tmp.path()).unwrap();
    assert_eq!(parts.len(), 1);
    assert_eq!(
        (parts[0].height_m, parts[0].foot_strike_right_35, parts[0].foot_strike_left_35),
        (1.8, Some(FootStrike::Rearfoot), Some(FootStrike::Midfoot))
    );
    assert!(matches!(fukuchi::locate_tracking(tmp.path(), 1), Ok(TrackingLocation::Figshare { .. })));

    let d = fukuchi::load_half_cycle(tmp.path(), 1, &FigshareOptions::default()).unwrap();
    let n_steps = match &d.source {
        TrackingSource::Figshare { n_steps, .. } => *n_steps,
        s => panic!("wrong source {s:?}"),
    };
    assert_eq!(n_steps, N_CONTACTS - 1);
    assert_eq!(d.signals.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), TRACKING_VARIABLES);

    let h = N_HALF_SAMPLES;
    let mut err = 0.0f64;
    for k in 0..h {
        let (pr, pl) = (k as f64, (k + 50) as f64);
        let exp = [
            ("hip_flexion_r", curve(0, "hipAngZ", pr).to_radians()),
            ("knee_angle_r", -curve(0, "kneeAngZ", pr).to_radians()),
            ("ankle_angle_r", curve(0, "ankleAngZ", pr).to_radians()),
            ("hip_flexion_l", curve(1, "hipAngZ", pl).to_radians()),
            ("knee_angle_l", -curve(1, "kneeAngZ", pl).to_radians()),
            ("ankle_angle_l", curve(1, "ankleAngZ", pl).to_radians()),
            ("GRF_x_r", curve(0, "grfX", pr) / G),
            ("GRF_y_r", curve(0, "grfY", pr) / G),
        ];
        for (name, e) in exp {
            let v = d.signal(name).unwrap().mean[k];
            let e = if e.is_nan() { 0.0 } else { e };
            err = err.max((v - e).abs());
        }
        assert_eq!(d.signal("GRF_x_l").unwrap().mean[k], 0.0);
        assert_eq!(d.signal("GRF_y_l").unwrap().mean[k], 0.0);
        for a in ["hip_flexion_r", "knee_angle_l", "ankle_angle_r"] {
            assert_eq!(d.signal(a).unwrap().var[k], 2f64.to_radians().powi(2));
        }
    }
    println!("figshare fixture: max |Δmean| = {err:.3e}");
    assert!(err < 1e-12);

    // GRF variance across steps: contact onset is the first row above 0.05 BW (row 1 of
    // each step), sample k at row 1 + 2k of the 100-row step.
    let steps: Vec<usize> = (0..N_CONTACTS - 1).collect();
    let vy = sample_var(&steps.iter().map(|&j| amp_y(j)).collect::<Vec<_>>());
    let vx = sample_var(&steps.iter().map(|&j| amp_x(j)).collect::<Vec<_>>());
    let mut verr = 0.0f64;
    for k in 0..h {
        let t = (1 + 2 * k) as f64;
        let a = std::f64::consts::PI * t / 60.0;
        let (ey, ex) = if t < 60.0 { (vy * a.sin().powi(2), vx * (2.0 * a).sin().powi(2)) } else { (0.0, 0.0) };
        verr = verr.max((d.signal("GRF_y_r").unwrap().var[k] - ey).abs());
        verr = verr.max((d.signal("GRF_x_r").unwrap().var[k] - ex).abs());
    }
    println!("figshare fixture: max |Δvar GRF| = {verr:.3e} (var amp_y {vy:.4e})");
    assert!(verr < 1e-12);
    assert_eq!(d.signal("GRF_y_l").unwrap().var, vec![0.0; h]);

    // the derived set passes the convention check and prepares like the shared data
    tracking::check_conventions(&d).unwrap();
    let t = tracking::prepare(&d, 100).unwrap();
    assert_eq!(t.rows.len(), 1000);
    let (_, v) = t.series("GRF_y_l").unwrap();
    assert!(v.iter().all(|&x| x == 0.1 * tracking::GRF_VAR_MIN), "{v:?}");

    // a missing column of the requested speed is reported by name
    let text = std::fs::read_to_string(dir.join("RBDS001processed.txt")).unwrap();
    std::fs::write(dir.join("RBDS001processed.txt"), text.replacen("LkneeAngZ35", "LkneeAngZ3_", 1)).unwrap();
    let msg = fukuchi::load_half_cycle(tmp.path(), 1, &FigshareOptions::default()).unwrap_err().to_string();
    assert!(msg.contains("RBDS001processed.txt") && msg.contains("`LkneeAngZ35`"), "{msg}");
}
