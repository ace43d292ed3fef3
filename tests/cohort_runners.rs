//! Virtual runners (MODEL.md 4.1-4.2, 9): segments, randomisation statistics,
//! per-runner streams, study design.

use midsole::cohort::design::{self, DesignError, StudyDesign};
use midsole::cohort::{
    CohortError, CohortOptions, ParamList, RunnerId, SeeSlackRule, build_cohort, runner_muscles, runner_seed,
};
use midsole::ingest::fukuchi::{FIGSHARE_DOI, Participant, TrackingLocation};
use midsole::model::{ModelDefaults, MuscleParams};
use std::path::PathBuf;

fn data_dir() -> PathBuf {
    std::env::var_os("MIDSOLE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data")))
}

fn person(subject: u32, h: f64, m: f64) -> Participant {
    Participant {
        subject,
        age: None,
        height_m: h,
        mass_kg: m,
        gender: None,
        foot_strike_right_35: None,
        foot_strike_left_35: None,
    }
}

/// MODEL.md 4.2: (segment, mass, inertia, com x, com y, length).
#[test]
fn segment_tables_of_model_4_2() {
    let d = ModelDefaults::builtin();
    let c = build_cohort(&[person(1, 1.80, 75.0), person(2, 1.752, 70.0)], &d, &CohortOptions::default()).unwrap();
    let check = |runner: &str, table: &[(&str, f64, f64, f64, f64, f64)]| {
        let mut worst = 0.0f64;
        for &(seg, m, i, cx, cy, l) in table {
            let r = c.segments.iter().find(|s| s.runner == runner && s.segment == seg).unwrap();
            assert!((r.mass - m).abs() < 1e-9, "{runner} {seg} mass {}", r.mass);
            assert!((r.inertia - i).abs() < 1e-6, "{runner} {seg} inertia {}", r.inertia);
            assert!(
                (r.com_x - cx).abs() < 1e-6 && (r.com_y - cy).abs() < 1e-6,
                "{runner} {seg} com {} {}",
                r.com_x,
                r.com_y
            );
            assert!((r.length - l).abs() < 1e-9, "{runner} {seg} length {}", r.length);
            worst = worst.max((r.inertia - i).abs()).max((r.com_y - cy).abs());
        }
        if runner.ends_with("M00") {
            println!("{runner}: worst |Δ| vs MODEL.md 4.2 (6-digit table) = {worst:.2e}");
        }
    };
    let t180 = [
        ("hat", 50.85, 3.177718, 0.0, 0.315504, 0.504),
        ("thigh", 7.5, 0.152175, 0.0, -0.190953, 0.441),
        ("shank", 3.4875, 0.062365, 0.0, -0.191732, 0.4428),
        ("foot", 1.0875, 0.018367, 0.0768, -0.0351, 0.2736),
    ];
    let t1752 = [
        ("hat", 47.46, 2.80980, 0.0, 0.307091, 0.28 * 1.752),
        ("thigh", 7.0, 0.134556, 0.0, -0.185861, 0.42924),
        ("shank", 3.255, 0.055145, 0.0, -0.186620, 0.430992),
        ("foot", 1.015, 0.016241, 0.073152, -0.0351, 0.266304),
    ];
    // every model of a subject has the same segments
    for k in 0..10 {
        check(&format!("S001-M{k:02}"), &t180);
        check(&format!("S002-M{k:02}"), &t1752);
    }
    let total: f64 = c
        .segments
        .iter()
        .filter(|s| s.runner == "S001-M03")
        .map(|s| if s.segment == "hat" { s.mass } else { 2.0 * s.mass })
        .sum();
    assert!((total - 75.0).abs() < 1e-9);
}

fn drawn(defaults: &[MuscleParams], opts: &CohortOptions, n: u32) -> Vec<Vec<MuscleParams>> {
    (1..=n).map(|model| runner_muscles(defaults, RunnerId { subject: 1, model }, opts).unwrap().0).collect()
}

type Getter = fn(&MuscleParams) -> f64;
const ALL: [(&str, Getter); 16] = [
    ("f_max", |m| m.f_max),
    ("l_opt", |m| m.l_opt),
    ("width", |m| m.width),
    ("l0", |m| m.l0),
    ("arm_hip", |m| m.arms[0]),
    ("arm_knee", |m| m.arms[1]),
    ("arm_ankle", |m| m.arms[2]),
    ("k_pee", |m| m.k_pee),
    ("u_max", |m| m.u_max),
    ("v_max", |m| m.v_max),
    ("t_act", |m| m.t_act),
    ("t_deact", |m| m.t_deact),
    ("g_max", |m| m.g_max),
    ("a_rel", |m| m.a_rel),
    ("l_pee_slack", |m| m.l_pee_slack),
    ("ft", |m| m.ft),
];

/// Mean and SD of every drawn parameter within 4 standard errors of default and
/// 10 % |default|; all others exactly at default; zero arms zero; SEE rule.
fn check_statistics(list: ParamList, see: SeeSlackRule, drawn_names: &[&str]) {
    let defaults = ModelDefaults::builtin().muscles();
    let opts = CohortOptions { params: list, see_rule: see, ..CohortOptions::default() };
    let n = 10_000u32;
    let t0 = std::time::Instant::now();
    let sets = drawn(&defaults, &opts, n);
    let dt = t0.elapsed();
    let nf = n as f64;
    let (mut worst_mean, mut worst_sd) = (0.0f64, 0.0f64);
    let mut n_checked = 0;
    for (mi, d) in defaults.iter().enumerate() {
        for (name, get) in ALL {
            let def = get(d);
            let xs: Vec<f64> = sets.iter().map(|s| get(&s[mi])).collect();
            if def == 0.0 {
                assert!(xs.iter().all(|&x| x == 0.0), "{} {name}: zero default must stay zero", d.name);
                continue;
            }
            if !drawn_names.contains(&name) {
                assert!(xs.iter().all(|&x| x == def), "{} {name}: not drawn, must stay at default", d.name);
                continue;
            }
            let mean = xs.iter().sum::<f64>() / nf;
            let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (nf - 1.0)).sqrt();
            let sigma = 0.1 * def.abs();
            let z_mean = (mean - def) / (sigma / nf.sqrt());
            let z_sd = (sd - sigma) / (sigma / (2.0 * nf).sqrt());
            assert!(z_mean.abs() < 4.0, "{} {name}: mean {mean} vs {def} (z = {z_mean:.2})", d.name);
            assert!(z_sd.abs() < 4.0, "{} {name}: sd {sd} vs {sigma} (z = {z_sd:.2})", d.name);
            worst_mean = worst_mean.max(z_mean.abs());
            worst_sd = worst_sd.max(z_sd.abs());
            n_checked += 1;
        }
        // SEE slack rule (MODEL.md 9)
        for s in &sets {
            let m = &s[mi];
            match see {
                SeeSlackRule::Toolbox => assert!(((m.l0 - m.l_see_slack) - (d.l0 - d.l_see_slack)).abs() < 1e-12),
                SeeSlackRule::Paper => assert!((m.l_see_slack / m.l0 - d.l_see_slack / d.l0).abs() < 1e-12),
            }
            assert!(m.t_deact >= m.t_act && m.c1() >= 0.0);
            assert_eq!(m.name, d.name);
        }
    }
    // independence: correlation of two parameters of one muscle and of one parameter across muscles
    let corr = |a: &dyn Fn(&[MuscleParams]) -> f64, b: &dyn Fn(&[MuscleParams]) -> f64| {
        let xa: Vec<f64> = sets.iter().map(|s| a(s)).collect();
        let xb: Vec<f64> = sets.iter().map(|s| b(s)).collect();
        let ma = xa.iter().sum::<f64>() / nf;
        let mb = xb.iter().sum::<f64>() / nf;
        let cov: f64 = xa.iter().zip(&xb).map(|(a, b)| (a - ma) * (b - mb)).sum();
        let va: f64 = xa.iter().map(|a| (a - ma).powi(2)).sum();
        let vb: f64 = xb.iter().map(|b| (b - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    };
    let r1 = corr(&|s| s[0].f_max, &|s| s[0].l_opt);
    let r2 = corr(&|s| s[3].l0, &|s| s[4].l0);
    assert!(r1.abs() < 4.0 / nf.sqrt() && r2.abs() < 4.0 / nf.sqrt(), "correlations {r1} {r2}");
    println!(
        "{list:?}/{see:?}: {n} draws in {dt:?}, {n_checked} parameters checked, worst |z| mean {worst_mean:.2}, sd {worst_sd:.2}, corr {r1:.4} {r2:.4}"
    );
}

#[test]
fn randomisation_statistics_toolbox() {
    check_statistics(
        ParamList::Toolbox,
        SeeSlackRule::Toolbox,
        &[
            "f_max",
            "l_opt",
            "width",
            "l0",
            "arm_hip",
            "arm_knee",
            "arm_ankle",
            "k_pee",
            "u_max",
            "v_max",
            "t_act",
            "t_deact",
            "g_max",
            "a_rel",
        ],
    );
}

#[test]
fn randomisation_statistics_paper() {
    check_statistics(
        ParamList::Paper,
        SeeSlackRule::Paper,
        &["f_max", "l_opt", "l0", "arm_hip", "arm_knee", "arm_ankle"],
    );
}

#[test]
fn reject_and_redraw_keeps_signs_and_time_constants() {
    // at 50 % SD rejections are frequent; every accepted set must satisfy the constraints
    let defaults = ModelDefaults::builtin().muscles();
    let opts = CohortOptions { relative_sd: 0.5, ..CohortOptions::default() };
    let mut redraws = 0;
    for model in 1..=300 {
        let (set, _, r) = runner_muscles(&defaults, RunnerId { subject: 9, model }, &opts).unwrap();
        redraws += r;
        for (m, d) in set.iter().zip(&defaults) {
            for (name, get) in ALL {
                assert!(get(m).signum() == get(d).signum() || get(d) == 0.0, "{} {name} sign", m.name);
            }
            assert!(m.l_see_slack > 0.0 && m.t_deact >= m.t_act);
        }
    }
    println!("relative_sd 0.5: {redraws} rejected draws over 300 models");
    assert!(redraws > 0);
    // an impossible demand fails with a named error
    let opts = CohortOptions { relative_sd: 5.0, max_redraws: 3, ..CohortOptions::default() };
    let e = runner_muscles(&defaults, RunnerId { subject: 9, model: 1 }, &opts).unwrap_err();
    assert!(matches!(e, CohortError::TooManyRedraws { .. }) && e.to_string().contains("S009-M01"), "{e}");
}

fn json(c: &midsole::cohort::Cohort) -> Vec<u8> {
    serde_json::to_vec(c).unwrap()
}

#[test]
fn streams_are_per_runner() {
    let d = ModelDefaults::builtin();
    let ps = [person(1, 1.81, 62.0), person(2, 1.83, 80.0), person(3, 1.77, 65.4)];
    let opts = CohortOptions::default();
    let a = build_cohort(&ps, &d, &opts).unwrap();
    let b = build_cohort(&ps, &d, &opts).unwrap();
    assert_eq!(json(&a), json(&b), "same seed → identical bytes");
    assert_eq!(a.runners.len(), 30);
    assert_eq!(a.muscles.len(), 240);
    assert_eq!(a.segments.len(), 120);
    assert_eq!(a.runners[0].runner, "S001-M00");
    assert_eq!(a.runners[29].runner, "S003-M09");

    // another seed changes every randomised runner, none of the defaults
    let c = build_cohort(&ps, &d, &CohortOptions { seed: opts.seed + 1, ..opts.clone() }).unwrap();
    for (x, y) in a.muscles.iter().zip(&c.muscles) {
        assert_eq!(x.runner.ends_with("M00"), x == y, "{}", x.runner);
    }

    // model 0 is the default set, models 1..9 differ from it and from each other
    let def = d.muscles();
    assert_eq!(a.muscles_of("S002-M00").unwrap(), def);
    let sets: Vec<Vec<MuscleParams>> = (1..10).map(|k| a.muscles_of(&format!("S002-M{k:02}")).unwrap()).collect();
    for (i, s) in sets.iter().enumerate() {
        assert_ne!(s, &def);
        assert!(sets[i + 1..].iter().all(|t| t != s));
    }
    // seed column
    let r = &a.runners[13];
    assert_eq!(r.seed, hex::encode(runner_seed(opts.seed, RunnerId { subject: r.subject, model: r.model_index })));

    // K = 9 → K = 10 keeps models 0..9
    let k10 = build_cohort(&ps, &d, &CohortOptions { randomized_per_subject: 10, ..opts.clone() }).unwrap();
    assert_eq!(k10.runners.len(), 33);
    for r in &a.runners {
        let same = |x: &str| k10.runners.iter().find(|q| q.runner == x).unwrap() == r;
        assert!(same(&r.runner), "{}", r.runner);
        let mine: Vec<_> = a.muscles.iter().filter(|m| m.runner == r.runner).collect();
        let theirs: Vec<_> = k10.muscles.iter().filter(|m| m.runner == r.runner).collect();
        assert_eq!(mine, theirs, "{}", r.runner);
    }

    // adding a subject (in any order) leaves the others unchanged
    let two = build_cohort(&ps[..2], &d, &opts).unwrap();
    let shuffled = build_cohort(&[ps[2].clone(), ps[0].clone(), ps[1].clone()], &d, &opts).unwrap();
    assert_eq!(json(&shuffled), json(&a));
    assert_eq!(two.runners[..], a.runners[..20]);
    assert_eq!(two.muscles[..], a.muscles[..160]);
    assert_eq!(two.segments[..], a.segments[..80]);

    // option validation
    assert!(matches!(
        build_cohort(&ps, &d, &CohortOptions { randomized_per_subject: 100, ..opts.clone() }),
        Err(CohortError::Options(_))
    ));
    assert!(matches!(build_cohort(&[ps[0].clone(), ps[0].clone()], &d, &opts), Err(CohortError::DuplicateSubject(1))));
}

#[test]
fn study_design_subjects_and_tracking_availability() {
    let dir = data_dir();
    assert_eq!(design::design_subjects(StudyDesign::Default, &dir).unwrap(), vec![1, 2, 3]);
    assert_eq!(design::design_subjects(StudyDesign::Paper, &dir).unwrap(), (1..=28).collect::<Vec<_>>());

    let parts = design::resolve_design(StudyDesign::Default, &dir).unwrap();
    assert_eq!(
        parts.iter().map(|p| (p.subject, p.height_m, p.mass_kg)).collect::<Vec<_>>(),
        vec![(1, 1.81, 62.0), (2, 1.83, 80.0), (3, 1.77, 65.4)]
    );
    let c = build_cohort(&parts, &ModelDefaults::builtin(), &CohortOptions::default()).unwrap();
    assert_eq!(c.runners.len(), 30);

    let locs = design::require_tracking(&dir, &[1, 2, 3]).unwrap();
    assert!(locs.iter().all(|(_, l)| matches!(l, TrackingLocation::Csv(_))));

    let avail = design::tracking_availability(&dir, &[2, 4]);
    assert!(avail[0].location.is_some() && avail[1].location.is_none());

    // the paper design needs the full dataset (unless it has been added to the data folder)
    let paper = design::design_subjects(StudyDesign::Paper, &dir).unwrap();
    let missing: Vec<u32> = design::tracking_availability(&dir, &paper)
        .iter()
        .filter(|a| a.location.is_none())
        .map(|a| a.subject)
        .collect();
    match design::resolve_design(StudyDesign::Paper, &dir) {
        Ok(p) => assert!(missing.is_empty() && p.len() == 28),
        Err(e) => {
            let msg = e.to_string();
            assert!(matches!(e, DesignError::MissingTracking { .. }));
            assert!(
                msg.contains(FIGSHARE_DOI) && msg.contains("RBDS004runT35.csv") && msg.contains("RBDS028processed.txt"),
                "{msg}"
            );
            assert!(msg.contains(&format!("{missing:?}")), "{msg}");
        }
    }
    let e = design::require_tracking(&dir, &[1, 4]).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("[4]") && msg.contains("with tracking data: [1]"), "{msg}");
    assert!(matches!(design::require_tracking(&dir, &[]), Err(DesignError::NoSubjects)));
    let e = design::study_participants(&dir, &[99]).unwrap_err();
    assert!(e.to_string().contains("subject 99"));
}
