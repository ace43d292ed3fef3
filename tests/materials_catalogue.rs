//! The material catalogue end to end (issue 13): a study names its materials
//! and reference; bad catalogue entries and Instron manifests stop the study
//! with a message naming the material, region and file, and nothing is written;
//! adding a material to a finished study solves only its problems; a new
//! description changes no key; the demo study's report lists every material.

mod common;

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn midsole(store: &Path, args: &[&str]) -> (bool, String, String) {
    common::midsole_in_store(store, args)
}

/// A copy of the repository's catalogue in `dir/catalogue` whose recording
/// folders are absolute paths into the repository (so entries can be edited).
fn catalogue_copy(dir: &Path) -> PathBuf {
    let cat = dir.join("catalogue");
    std::fs::create_dir_all(&cat).unwrap();
    let data = repo().join("data/materials");
    for name in ["soft", "control", "demo-foam"] {
        let text = std::fs::read_to_string(data.join(format!("{name}.toml"))).unwrap();
        let text = text
            .replace("dir = \"../instron\"", &format!("dir = \"{}\"", repo().join("data/instron").display()))
            .replace("dir = \"demo-foam/instron\"", &format!("dir = \"{}\"", data.join("demo-foam/instron").display()));
        std::fs::write(cat.join(format!("{name}.toml")), text).unwrap();
    }
    cat
}

/// A study file in `dir` on subject 1 (N = 50, 3 runners, W = 100) with the given
/// `[solve]` lines and extra sections.
fn study(dir: &Path, catalogue: &Path, solve: &str, extra: &str) -> PathBuf {
    study_named(dir, "study.toml", catalogue, solve, extra)
}

fn study_named(dir: &Path, file: &str, catalogue: &Path, solve: &str, extra: &str) -> PathBuf {
    let data = repo().join("../shared/data").canonicalize().expect("../shared/data");
    let text = format!(
        "[study]\nname = \"cat\"\ncatalogue = \"{}\"\n\n[tracking]\ndata_dir = \"{}\"\nsubjects = [1]\nnodes = 50\n\n\
         [cohort]\nseed = 2019\nrandomized_per_subject = 2\n\n[solve]\nweights = [100.0]\n{solve}\n{extra}",
        catalogue.display(),
        data.display()
    );
    let p = dir.join(file);
    std::fs::write(&p, text).unwrap();
    p
}

/// Stage folders of a store (anything written by a run).
fn written(store: &Path) -> Vec<String> {
    match std::fs::read_dir(store) {
        Err(_) => vec![],
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .filter(|e| {
                e.path().is_dir() && std::fs::read_dir(e.path()).map(|mut d| d.next().is_some()).unwrap_or(false)
            })
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect(),
    }
}

/// Run a study that must be refused; returns the error text.
fn refused(store: &Path, study: &Path) -> String {
    let (ok, out, err) = midsole(store, &["run", "--study", study.to_str().unwrap()]);
    assert!(!ok, "the study should be refused:\n{out}\n{err}");
    assert!(written(store).is_empty(), "a refused study wrote {:?}:\n{err}", written(store));
    err
}

/// A manifest in `dir/rec` listing the demo material's recordings under `name`,
/// without the entries `skip` rejects; returns the folder.
fn manifest_copy(dir: &Path, name: &str, skip: impl Fn(&str) -> bool) -> PathBuf {
    let src = repo().join("data/materials/demo-foam/instron");
    let text = std::fs::read_to_string(src.join("manifest.toml")).unwrap();
    let rec = dir.join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    let mut out = String::from("description = \"test copy\"\n");
    for block in text.split("\n[[recording]]").skip(1) {
        if skip(block) {
            continue;
        }
        let block = block
            .replace("file = \"", &format!("file = \"{}/", src.display()))
            .replace("demo-foam\"", &format!("{name}\""));
        out.push_str("\n[[recording]]");
        out.push_str(&block);
    }
    std::fs::write(rec.join("manifest.toml"), out).unwrap();
    rec
}

#[test]
fn catalogue_and_manifest_errors_name_what_is_wrong_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("artifacts");
    let cat = catalogue_copy(tmp.path());

    // An unknown material in the study: file, line, key and the catalogue's names.
    let s = study(tmp.path(), &cat, "materials = [\"soft\", \"eva\"]\nreference = \"soft\"", "");
    let e = refused(&store, &s);
    assert!(e.contains("study.toml") && e.contains("line 16") && e.contains("solve.materials"), "{e}");
    assert!(e.contains("unknown material `eva`") && e.contains("control, demo-foam, soft"), "{e}");

    // A reference that is not compared.
    let s = study(tmp.path(), &cat, "materials = [\"soft\", \"control\"]\nreference = \"demo-foam\"", "");
    let e = refused(&store, &s);
    assert!(e.contains("solve.reference") && e.contains("not one of the compared materials"), "{e}");

    // A non-physical explicit law in a catalogue entry (β < 0).
    let bad = std::fs::read_to_string(cat.join("soft.toml")).unwrap().replace("beta = 0.15", "beta = -0.15");
    std::fs::write(cat.join("softer.toml"), bad).unwrap();
    let s = study(tmp.path(), &cat, "materials = [\"softer\", \"control\"]\nreference = \"control\"", "");
    let e = refused(&store, &s);
    assert!(e.contains("softer.toml") && e.contains("`softer`, region ff") && e.contains("β"), "{e}");
    std::fs::remove_file(cat.join("softer.toml")).unwrap();

    // A manifest that names a material the catalogue does not have: manifest and line.
    let rec = manifest_copy(tmp.path(), "myfoam", |_| false);
    let text = std::fs::read_to_string(rec.join("manifest.toml")).unwrap();
    let k = text.match_indices("myfoam").nth(7).unwrap().0;
    std::fs::write(rec.join("manifest.toml"), format!("{}eva{}", &text[..k], &text[k + 6..])).unwrap();
    let entry = format!("description = \"a user's foam\"\n[instron]\ndir = \"{}\"\n", rec.display());
    std::fs::write(cat.join("myfoam.toml"), &entry).unwrap();
    let s = study(tmp.path(), &cat, "materials = [\"myfoam\", \"control\"]\nreference = \"control\"", "");
    let e = refused(&store, &s);
    assert!(e.contains(&rec.join("manifest.toml").display().to_string()), "{e}");
    assert!(e.contains("unknown material `eva`") && e.contains("manifest.toml:"), "{e}");

    // A setup missing for a material: material, region, setup and manifest.
    manifest_copy(tmp.path(), "myfoam", |b| b.contains("region = \"ff\"") && b.contains("setup = 3\n"));
    let e = refused(&store, &s);
    assert!(e.contains("material `myfoam`") && e.contains("region ff setups 3"), "{e}");
    assert!(e.contains(&rec.join("manifest.toml").display().to_string()), "{e}");

    // A region missing altogether.
    manifest_copy(tmp.path(), "myfoam", |b| b.contains("region = \"rf\""));
    let e = refused(&store, &s);
    assert!(e.contains("material `myfoam`") && e.contains("region rf (no recordings)"), "{e}");

    // A fit below the R² floor stops the study before anything is written.
    manifest_copy(tmp.path(), "myfoam", |_| false);
    let s = study(
        tmp.path(),
        &cat,
        "materials = [\"myfoam\", \"control\"]\nreference = \"control\"",
        "[fit_contact]\nmin_r2 = 0.9999\n",
    );
    let e = refused(&store, &s);
    assert!(e.contains("material `myfoam`, region rf") && e.contains("min_r2"), "{e}");
    assert!(e.contains(&rec.join("manifest.toml").display().to_string()), "{e}");
}

#[test]
fn adding_a_material_solves_only_its_problems() {
    let tmp = tempfile::tempdir().unwrap();
    let store = tmp.path().join("artifacts");
    let cat = catalogue_copy(tmp.path());
    let two =
        study_named(tmp.path(), "two.toml", &cat, "materials = [\"soft\", \"control\"]\nreference = \"control\"", "");
    let (ok, out, err) = midsole(&store, &["run", "--study", two.to_str().unwrap()]);
    assert!(ok, "{out}\n{err}");
    // 1 generic guess + 3 runners × 2 materials
    assert!(out.contains("items: solved 7, reused 0"), "{out}");

    // The third material, through the shipped demo study (pipeline/materials-demo.toml,
    // the repository's catalogue): only its 3 problems are solved.
    let (ok, out, err) = midsole(&store, &["run", "--study", "pipeline/materials-demo.toml"]);
    assert!(ok, "{out}\n{err}");
    assert!(out.contains("items: solved 3, reused 7"), "{out}");
    assert!(out.contains("(DEMO-FOAM vs CONTROL)") && out.contains("(SOFT vs CONTROL)"), "{out}");
    let report = out.lines().find_map(|l| l.strip_prefix("report: ")).expect("report line");
    let html = std::fs::read_to_string(report).unwrap();
    for label in ["SOFT", "CONTROL", "DEMO-FOAM"] {
        assert!(html.contains(label), "report lacks {label}");
    }
    assert!(html.contains("Materials compared") && html.contains("materials_laws.svg"));
    assert!(Path::new(report).with_file_name("materials_laws.svg").is_file());

    // The same three materials from the copied catalogue: the same keys, nothing runs.
    let three = study_named(
        tmp.path(),
        "three.toml",
        &cat,
        "materials = [\"soft\", \"control\", \"demo-foam\"]\nreference = \"control\"",
        "",
    );
    let (ok, out, err) = midsole(&store, &["run", "--study", three.to_str().unwrap()]);
    assert!(ok && out.contains("ran 0, reused 10"), "{out}\n{err}");

    // A new description changes no key: nothing runs.
    let p = cat.join("demo-foam.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, text.replace("DEMO (synthetic)", "Demo, described anew")).unwrap();
    let (ok, out, err) = midsole(&store, &["run", "--study", three.to_str().unwrap()]);
    assert!(ok && out.contains("ran 0, reused 10"), "{out}\n{err}");

    // Removing a material reruns nothing: the two-material study's artifacts are all there.
    let (ok, out, err) = midsole(&store, &["run", "--study", two.to_str().unwrap()]);
    assert!(ok && out.contains("ran 0, reused 10"), "{out}\n{err}");

    // New explicit parameters for a material re-solve that material only (CONTROL: the
    // generic guesses are solved with `guess_material`, SOFT, whose change would re-solve all).
    let p = cat.join("control.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, text.replace("alpha1 = 42.28", "alpha1 = 43.0")).unwrap();
    let (ok, out, err) = midsole(&store, &["run", "--study", three.to_str().unwrap()]);
    assert!(ok, "{out}\n{err}");
    assert!(out.contains("items: solved 3, reused 7"), "{out}");
}
