//! Regenerates the shipped synthetic data set (run on demand):
//! `MIDSOLE_GEN_INSTRON=1 cargo test --release --test instron_generate -- --ignored`
//! (the same as `midsole gen-instron --seed 20190` once the CLI wires it).

use midsole::contact::generator::{generate_in_memory, generate_instron};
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
    // another seed gives other noise (in memory: same streams as the files)
    let (m7, m8) = (generate_in_memory(7), generate_in_memory(8));
    assert_eq!(m7[0].0, m8[0].0);
    assert_ne!(m7[0].1, m8[0].1);
}
