//! A page opened in headless Debian Chromium (issue 16): which images did not
//! load, which local link targets and figure files are missing, and a full-page
//! screenshot. Used by `tests/report_browser.rs` and `tests/study_quick.rs`.
//!
//! The check runs in the browser itself: a copy of the page with a small script
//! added records, after the `load` event, every `<img>` that has no decoded size
//! (`naturalWidth == 0`: missing, or not a valid image), every `<figure>` without
//! an image, every in-page anchor without its target, every local reference
//! (`img/src`, `object/data`, `a/href`, `link/href`, `source/src`) and the page
//! height; `--dump-dom` prints the DOM with that record. Local file references are
//! then checked on disk (a script in a `file://` page cannot see the file system).

use std::path::{Path, PathBuf};
use std::process::Command;

/// Laptop width of the screenshot (issue 16).
pub const WIDTH: u32 = 1366;

/// What the browser found wrong on a page.
#[derive(Debug, Default, PartialEq)]
pub struct PageCheck {
    /// `src` of images that did not load or decode.
    pub broken_images: Vec<String>,
    /// Local references (`src`, `data`, `href`) whose file does not exist.
    pub missing_files: Vec<String>,
    /// `#id` links whose target element does not exist.
    pub missing_anchors: Vec<String>,
    /// Figures without any image.
    pub empty_figures: usize,
    /// Images that loaded.
    pub images: usize,
    /// Document height at [`WIDTH`] [px].
    pub height: u32,
}

impl PageCheck {
    pub fn is_clean(&self) -> bool {
        self.broken_images.is_empty()
            && self.missing_files.is_empty()
            && self.missing_anchors.is_empty()
            && self.empty_figures == 0
    }
}

/// Debian's chromium; the test setup (`scripts/setup.sh`) installs it.
pub fn chromium() -> PathBuf {
    let p = PathBuf::from("/usr/bin/chromium");
    assert!(p.exists(), "chromium is not installed: run `make setup` (scripts/setup.sh installs it)");
    p
}

/// Chromium with the flags of a sandbox-free, network-quiet headless run, a fresh profile.
fn browser(profile: &Path) -> Command {
    let mut c = Command::new(chromium());
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .env_remove("DISPLAY");
    c
}

const CHECK_SCRIPT: &str = r#"<script>
window.addEventListener('load', function () {
  var r = { broken: [], images: 0, empty_figures: 0, anchors: [], refs: [] };
  document.querySelectorAll('img').forEach(function (i) {
    if (i.complete && i.naturalWidth > 0) { r.images++; } else { r.broken.push(i.getAttribute('src') || ''); }
  });
  document.querySelectorAll('figure').forEach(function (f) {
    if (!f.querySelector('img, object, svg')) { r.empty_figures++; }
  });
  var attrs = [['img', 'src'], ['object', 'data'], ['a', 'href'], ['link', 'href'], ['source', 'src']];
  attrs.forEach(function (ta) {
    document.querySelectorAll(ta[0] + '[' + ta[1] + ']').forEach(function (e) {
      var v = e.getAttribute(ta[1]);
      if (v.charAt(0) === '#') {
        if (v.length > 1 && !document.getElementById(decodeURIComponent(v.slice(1)))) { r.anchors.push(v); }
      } else { r.refs.push(v); }
    });
  });
  r.height = Math.ceil(document.documentElement.scrollHeight);
  document.documentElement.setAttribute('data-page-check', JSON.stringify(r));
});
</script>"#;

fn unescape(s: &str) -> String {
    s.replace("&quot;", "\"").replace("&lt;", "<").replace("&gt;", ">").replace("&#39;", "'").replace("&amp;", "&")
}

/// Whether a reference leaves this folder's files (a URL with a scheme).
fn is_remote(r: &str) -> bool {
    r.split_once(':').is_some_and(|(scheme, _)| {
        !scheme.is_empty() && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
    })
}

/// Open `dir/page` in Chromium at laptop width and check what it shows.
pub fn check_page(dir: &Path, page: &str) -> PageCheck {
    let html = std::fs::read_to_string(dir.join(page)).unwrap_or_else(|e| panic!("{page}: {e}"));
    let with_script = match html.rfind("</body>") {
        Some(i) => format!("{}{CHECK_SCRIPT}{}", &html[..i], &html[i..]),
        None => format!("{html}{CHECK_SCRIPT}"),
    };
    // beside the page, so that relative references resolve as they do for the page
    let check = dir.join(format!(".check-{page}"));
    std::fs::write(&check, with_script).unwrap();
    let profile = tempfile::tempdir().unwrap();
    let out = browser(profile.path())
        .args([&format!("--window-size={WIDTH},900"), "--virtual-time-budget=5000", "--dump-dom"])
        .arg(format!("file://{}", check.canonicalize().unwrap().display()))
        .output()
        .expect("start chromium");
    let _ = std::fs::remove_file(&check);
    let dom = String::from_utf8_lossy(&out.stdout);
    let start = dom.find("data-page-check=\"").unwrap_or_else(|| {
        panic!(
            "chromium did not run the page check ({}):\n{}\n{}",
            out.status,
            &dom[..dom.len().min(2000)],
            String::from_utf8_lossy(&out.stderr)
        )
    }) + "data-page-check=\"".len();
    let end = start + dom[start..].find('"').expect("attribute closes");
    let r: serde_json::Value = serde_json::from_str(&unescape(&dom[start..end])).expect("page check JSON");
    let strings =
        |k: &str| -> Vec<String> { r[k].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect() };
    let missing_files = strings("refs")
        .into_iter()
        .filter(|x| !is_remote(x))
        .filter(|x| {
            let file = x.split(['#', '?']).next().unwrap_or_default();
            !file.is_empty() && !dir.join(file).exists()
        })
        .collect();
    PageCheck {
        broken_images: strings("broken"),
        missing_files,
        missing_anchors: strings("anchors"),
        empty_figures: r["empty_figures"].as_u64().unwrap() as usize,
        images: r["images"].as_u64().unwrap() as usize,
        height: r["height"].as_u64().unwrap() as u32,
    }
}

/// A full-page screenshot of `dir/page` at [`WIDTH`] × `height` into `png`.
pub fn screenshot(dir: &Path, page: &str, height: u32, png: &Path) {
    let profile = tempfile::tempdir().unwrap();
    let _ = std::fs::remove_file(png);
    let out = browser(profile.path())
        .args([&format!("--window-size={WIDTH},{height}"), "--virtual-time-budget=2000"])
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}", dir.join(page).canonicalize().unwrap().display()))
        .output()
        .expect("start chromium");
    let bytes = std::fs::read(png)
        .unwrap_or_else(|e| panic!("no screenshot {} ({e}): {}", png.display(), String::from_utf8_lossy(&out.stderr)));
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{} is not a PNG", png.display());
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    assert_eq!(w, WIDTH, "screenshot width");
}
