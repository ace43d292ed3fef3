//! The browser check of `support/browser.rs` on small pages written with the
//! report's own document model: it passes a page whose figures (among them an
//! animated stride SVG of `report::animation`) all load, and it names every
//! missing or broken image, missing link target and empty figure of a page that
//! has them. The report of a real study is checked in `tests/study_quick.rs`.

#[path = "support/browser.rs"]
mod browser;

use midsole::model::multibody::Multibody;
use midsole::model::params::{ModelDefaults, NX};
use midsole::model::symmetry::mirror_state;
use midsole::report::animation::{AnimationOptions, StrideMotion, stride_svg};
use midsole::report::doc::Document;

const SMALL_SVG: &str = r#"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20"><rect width="40" height="20" fill="teal"/></svg>"#;

/// An animated stride of a made-up periodic motion (legs in antiphase, one foot loaded).
fn stride() -> String {
    let (n, t) = (20, 0.35);
    let mut half: Vec<[f64; NX]> = (0..n)
        .map(|i| {
            let ph = std::f64::consts::PI * i as f64 / n as f64;
            let mut x = [0.0; NX];
            x[0] = 3.5 * t * i as f64 / n as f64;
            x[1] = 0.95;
            x[3] = 0.4 * ph.cos();
            x[6] = -0.4 * ph.cos();
            x[4] = -0.4;
            x[7] = -0.4;
            x
        })
        .collect();
    let mut last = mirror_state(&half[0]);
    last[0] += 3.5 * t;
    half.push(last);
    let fy: Vec<f64> = (0..=n).map(|i| 1500.0 * (std::f64::consts::PI * i as f64 / n as f64).sin()).collect();
    let zero = vec![0.0; n + 1];
    let cop = vec![0.05; n + 1];
    let mb = Multibody::new(&ModelDefaults::builtin().default_model(
        1.8,
        75.0,
        midsole::contact::law::paper_tab2("soft").unwrap(),
    ));
    let panel = |label: &str| StrideMotion {
        label: label.into(),
        model: mb,
        half: &half,
        duration: t,
        grf: [[&zero, &fy], [&zero, &zero]],
        cop_x: [&cop, &cop],
        body_weight: 75.0 * 9.81,
    };
    stride_svg("test stride", &[panel("a"), panel("b")], &AnimationOptions::default()).unwrap()
}

#[test]
fn a_page_whose_figures_load_passes_and_its_screenshot_is_laptop_wide() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("small.svg"), SMALL_SVG).unwrap();
    std::fs::write(dir.path().join("stride.svg"), stride()).unwrap();
    let mut d = Document::new("clean");
    d.h(2, "Figures");
    d.figure("small.svg", "a small SVG");
    d.figure("stride.svg", "an animated stride");
    std::fs::write(dir.path().join("page.html"), d.to_html()).unwrap();
    let c = browser::check_page(dir.path(), "page.html");
    assert!(c.is_clean(), "{c:?}");
    assert_eq!(c.images, 2, "{c:?}");
    assert!(c.height > 300, "{c:?}");
    let png = dir.path().join("page.png");
    browser::screenshot(dir.path(), "page.html", c.height, &png);
}

#[test]
fn missing_and_broken_figures_and_link_targets_are_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("small.svg"), SMALL_SVG).unwrap();
    std::fs::write(dir.path().join("broken.svg"), "<svg this is not XML").unwrap();
    let mut d = Document::new("broken");
    d.figure("small.svg", "loads");
    d.figure("missing.svg", "absent file");
    d.figure("broken.svg", "not an image");
    let html = d.to_html().replace(
        "</body>",
        "<p><a href=\"small.svg\">ok</a> <a href=\"absent.html#x\">gone</a> <a href=\"#nowhere\">anchor</a> \
         <a href=\"mailto:someone@example.invalid\">mail</a></p><figure><figcaption>empty</figcaption></figure></body>",
    );
    std::fs::write(dir.path().join("page.html"), html).unwrap();
    let c = browser::check_page(dir.path(), "page.html");
    assert!(!c.is_clean());
    assert_eq!(c.broken_images, ["missing.svg", "broken.svg"], "{c:?}");
    assert_eq!(c.missing_files, ["missing.svg", "absent.html#x"], "{c:?}");
    assert_eq!(c.missing_anchors, ["#nowhere"], "{c:?}");
    assert_eq!(c.empty_figures, 1, "{c:?}");
    assert_eq!(c.images, 1, "{c:?}");
}
