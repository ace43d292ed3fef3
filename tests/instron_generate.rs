//! Regenerates the shipped synthetic data set (run on demand):
//! `MIDSOLE_GEN_INSTRON=1 cargo test --release --test instron_generate -- --ignored`
//! (the same as `midsole gen-instron --seed 20190` once the CLI wires it).

use midsole::contact::generator::generate_instron;
use std::path::Path;

/// Seed of the shipped files in data/instron.
const SEED: u64 = 20190;

#[test]
#[ignore]
fn regenerate_shipped_data() {
    if std::env::var("MIDSOLE_GEN_INSTRON").is_err() {
        eprintln!("set MIDSOLE_GEN_INSTRON=1 to overwrite data/instron");
        return;
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/instron");
    let t = std::time::Instant::now();
    let s = generate_instron(&dir, SEED).unwrap();
    eprintln!("{s:?} in {:.2?}", t.elapsed());
}

/// The generator is deterministic per seed and writes both formats.
#[test]
fn generator_is_deterministic() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let sa = generate_instron(a.path(), 7).unwrap();
    let sb = generate_instron(b.path(), 7).unwrap();
    assert_eq!(sa.n_files, 800);
    assert_eq!(sa.n_bluehill, 400);
    assert_eq!(sa.n_wavematrix, 400);
    assert_eq!(sa.bytes, sb.bytes);
    for f in ["manifest.toml", "soft/soft_rf01_r01.csv", "control/control_ff10_r20.csv"] {
        assert_eq!(std::fs::read(a.path().join(f)).unwrap(), std::fs::read(b.path().join(f)).unwrap(), "{f}");
    }
    let c = tempfile::tempdir().unwrap();
    generate_instron(c.path(), 8).unwrap();
    assert_ne!(
        std::fs::read(a.path().join("soft/soft_rf01_r01.csv")).unwrap(),
        std::fs::read(c.path().join("soft/soft_rf01_r01.csv")).unwrap()
    );
}
