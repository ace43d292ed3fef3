//! Parser tests for both Instron export layouts and every bad-input case.

use midsole::ingest::instron::{
    InstronError, InstronFormat, decode_export, parse_instron_csv, parse_manifest, read_dataset, read_instron_csv,
};
use std::path::Path;

fn parse(text: &str) -> Result<(midsole::ingest::instron::InstronCurve, InstronFormat), InstronError> {
    parse_instron_csv(text, Path::new("test/rep01.csv"))
}

const BLUEHILL: &str = "\"Test name\",\"SOFT RF-1\"\n\"Sample rate\",\"2000 Hz\"\n\n\"Time (s)\",\"Extension (mm)\",\"Load (N)\"\n\"0.0000\",\"0.000\",\"0.0\"\n\"0.0005\",\"0.100\",\"12.5\"\n\"0.0010\",\"0.400\",\"60.0\"\n\"0.0015\",\"0.200\",\"20.0\"\n";

#[test]
fn bluehill_inline_units() {
    let (c, f) = parse(BLUEHILL).unwrap();
    assert_eq!(f, InstronFormat::Bluehill);
    assert_eq!(c.t_s, vec![0.0, 0.0005, 0.001, 0.0015]);
    assert_eq!(c.d_mm, vec![0.0, 0.1, 0.4, 0.2]);
    assert_eq!(c.f_n, vec![0.0, 12.5, 60.0, 20.0]);
}

#[test]
fn bluehill_units_row_ms_and_micrometres() {
    let text = "\"Test name\",\"x\"\n\"Time\",\"Extension\",\"Load\"\n\"(ms)\",\"(µm)\",\"(kN)\"\n0,0,0\n1,250,0.5\n2,500,1.25\n";
    let (c, f) = parse(text).unwrap();
    assert_eq!(f, InstronFormat::Bluehill);
    assert_eq!(c.t_s, vec![0.0, 0.001, 0.002]);
    assert!((c.d_mm[2] - 0.5).abs() < 1e-12);
    assert!((c.f_n[1] - 500.0).abs() < 1e-9 && (c.f_n[2] - 1250.0).abs() < 1e-9);
}

#[test]
fn wavematrix_kn_and_sign_normalisation() {
    let text = "Test Name:,midsole\nSample Rate:,1000 Hz\n\nTotal Time (s),Elapsed Cycles,Position(8800 (0,1):Position) (mm),Load(8800 (0,1):Load) (kN)\n12.000,3,-12.500,-0.0001\n12.001,3,-13.500,-0.9000\n12.002,3,-14.500,-1.8000\n12.003,3,-13.000,-0.5000\n";
    let (c, f) = parse(text).unwrap();
    assert_eq!(f, InstronFormat::WaveMatrix);
    assert_eq!(c.t_s, vec![12.0, 12.001, 12.002, 12.003]);
    // compression positive: position negated (offset kept), load negated and ×1000
    assert_eq!(c.d_mm, vec![12.5, 13.5, 14.5, 13.0]);
    assert!((c.f_n[2] - 1800.0).abs() < 1e-9 && (c.f_n[0] - 0.1).abs() < 1e-12);
    // positive compression stays positive (and no column is flipped twice)
    let (b, _) = parse(BLUEHILL).unwrap();
    assert!(b.f_n.iter().all(|&x| x >= 0.0));
}

#[test]
fn metres_and_time_columns_chosen_by_keyword() {
    // "Total Time" wins over "Cycle Time"; extra columns are ignored
    let text = "Cycle Time (s),Total Time (s),Strain (%),Displacement (m),Force (N)\n0,5.0,0,0,0\n0.1,5.1,1,0.002,100\n0.2,5.2,2,0.001,50\n";
    let (c, _) = parse(text).unwrap();
    assert_eq!(c.t_s, vec![5.0, 5.1, 5.2]);
    assert_eq!(c.d_mm, vec![0.0, 2.0, 1.0]);
}

fn assert_at(err: InstronError, line: usize, needle: &str) {
    let msg = err.to_string();
    assert!(msg.starts_with(&format!("test/rep01.csv:{line}:")), "{msg}");
    assert_eq!(err.line(), Some(line));
    assert_eq!(err.path(), Path::new("test/rep01.csv"));
    assert!(msg.contains(needle), "{msg} lacks {needle}");
}

#[test]
fn missing_column() {
    let text = "\"Test name\",\"x\"\n\"Time (s)\",\"Extension (mm)\",\"Strain (%)\"\n0,0,0\n";
    let e = parse(text).unwrap_err();
    assert!(matches!(e, InstronError::MissingColumn { .. }));
    assert_at(e, 2, "no load column");
}

#[test]
fn unknown_unit() {
    let text = "\"Time (s)\",\"Extension (mm)\",\"Load (psi)\"\n0,0,0\n";
    let e = parse(text).unwrap_err();
    assert!(matches!(e, InstronError::UnknownUnit { .. }));
    assert_at(e, 1, "'psi'");
    // a units row with an unknown unit names the units row
    let text = "Time,Extension,Load\n(s),(furlong),(N)\n0,0,0\n";
    assert_at(parse(text).unwrap_err(), 2, "'furlong'");
}

#[test]
fn non_numeric_cell() {
    let text = BLUEHILL.replace("\"0.400\"", "\"0,4x\"");
    let e = parse(&text).unwrap_err();
    assert!(matches!(e, InstronError::NonNumeric { .. }));
    assert_at(e, 7, "deformation cell");
    // a short row is a missing (non-numeric) cell too
    let text = BLUEHILL.replace("\"0.0010\",\"0.400\",\"60.0\"", "\"0.0010\",\"0.400\"");
    let e = parse(&text).unwrap_err();
    assert!(matches!(e, InstronError::ShortRow { found: 2, expected: 3, .. }), "{e}");
    assert_at(e, 7, "the line is incomplete");
}

#[test]
fn nan_cell() {
    let text = BLUEHILL.replace("\"12.5\"", "\"NaN\"");
    let e = parse(&text).unwrap_err();
    assert!(matches!(e, InstronError::NotFinite { .. }));
    assert_at(e, 6, "not finite");
}

#[test]
fn empty_file() {
    let e = parse("").unwrap_err();
    assert!(matches!(e, InstronError::Empty { .. }));
    assert!(e.to_string().starts_with("test/rep01.csv: "), "{e}");
    assert!(matches!(parse("\n  \n").unwrap_err(), InstronError::Empty { .. }));
    // header without data
    let e = parse("\"Time (s)\",\"Extension (mm)\",\"Load (N)\"\n").unwrap_err();
    assert!(matches!(e, InstronError::NoData { .. }));
    assert_at(e, 1, "no data");
}

#[test]
fn time_going_backwards() {
    let text = BLUEHILL.replace("\"0.0015\"", "\"0.0008\"");
    let e = parse(&text).unwrap_err();
    assert!(matches!(e, InstronError::TimeBackwards { .. }));
    assert_at(e, 8, "backwards");
}

#[test]
fn manifest_rejects_unknown_fields_and_bad_entries() {
    let p = Path::new("data/manifest.toml");
    let ok = "[[recording]]\nfile = \"a.csv\"\nmaterial = \"soft\"\nregion = \"rf\"\nsetup = 1\nrepetition = 1\n";
    assert_eq!(parse_manifest(ok, p).unwrap().recordings.len(), 1);
    let e = parse_manifest(&ok.replace("setup = 1", "setup = 1\nshoe = \"x\""), p).unwrap_err();
    assert!(e.to_string().starts_with("data/manifest.toml:"), "{e}");
    assert!(e.to_string().contains("shoe"), "{e}");
    // A material name that cannot be one (whether the catalogue has it is the stage's check).
    let e = parse_manifest(&ok.replace("\"soft\"", "\"Boost!\""), p).unwrap_err();
    assert_eq!(e.line(), Some(1), "{e}");
    assert!(e.to_string().contains("not a material name"), "{e}");
    let two = format!("{ok}\n{}", ok.replace("a.csv", "b.csv").replace("setup = 1", "setup = 11"));
    let e = parse_manifest(&two, p).unwrap_err();
    assert_eq!(e.line(), Some(8), "{e}");
    assert!(e.to_string().contains("setup 11"), "{e}");
    let dup = format!("{ok}\n{}", ok.replace("a.csv", "b.csv"));
    assert!(parse_manifest(&dup, p).unwrap_err().to_string().contains("listed twice"));
}

#[test]
fn dataset_error_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("manifest.toml"),
        "[[recording]]\nfile = \"x.csv\"\nmaterial = \"control\"\nregion = \"ff\"\nsetup = 2\nrepetition = 1\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("x.csv"), BLUEHILL.replace("\"60.0\"", "\"abc\"")).unwrap();
    let before: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(e.to_string().contains("x.csv:7:"), "{e}");
    // the reader writes nothing
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), before.len());
}

// ---- plausibility (issue 17 item 4) ------------------------------------------------

#[test]
fn a_last_line_cut_inside_a_number_is_an_error() {
    // the export stops inside the load value of the last row, without a line break
    let cut = BLUEHILL.strip_suffix("0\"\n").unwrap();
    let e = parse(cut).unwrap_err();
    assert!(matches!(e, InstronError::CutLine { .. }), "{e}");
    assert_at(e, 8, "cut off");
    // cut inside the deformation cell: fewer cells than the header
    let cut = BLUEHILL.strip_suffix(",\"20.0\"\n").unwrap();
    assert_at(parse(cut).unwrap_err(), 8, "cut off");
    // cut after the decimal point
    let cut = "Time (s),Extension (mm),Load (N)\n0.0000,0.000,0.0\n0.0005,0.100,12.5\n0.0010,0.400,60.";
    assert!(matches!(parse(cut).unwrap_err(), InstronError::CutLine { line: 4, .. }));
    // a complete last line without a line break is fine
    assert_eq!(parse(BLUEHILL.trim_end()).unwrap().0.t_s.len(), 4);
}

#[test]
fn values_outside_the_load_cell_and_fixture_range_are_errors() {
    let e = parse(&BLUEHILL.replace("\"60.0\"", "\"1e308\"")).unwrap_err();
    assert!(matches!(e, InstronError::OutOfRange { .. }), "{e}");
    assert_at(e, 7, "load");
    let e = parse(&BLUEHILL.replace("\"0.400\"", "\"150.0\"")).unwrap_err();
    assert_at(e, 7, "deformation 150 mm is outside");
    // 51 kN in kN units
    let text = "Time (s),Extension (mm),Load (kN)\n0,0,0\n0.001,1,51\n0.002,0.5,1\n";
    assert_at(parse(text).unwrap_err(), 3, "outside the physical range");
}

#[test]
fn a_dead_channel_is_an_error() {
    let dead = "\"Time (s)\",\"Extension (mm)\",\"Load (N)\"\n0.0000,0.000,0.0\n0.0005,0.000,12.5\n0.0010,0.000,60.0\n";
    let e = parse(dead).unwrap_err();
    assert!(matches!(e, InstronError::DeadChannel { .. }), "{e}");
    assert_at(e, 1, "deformation channel is constant");
    let dead = "Time (s),Extension (mm),Load (N)\n0,0,3\n1,1,3\n2,2,3\n";
    assert_at(parse(dead).unwrap_err(), 1, "load channel is constant");
}

#[test]
fn the_declared_sample_rate_is_checked() {
    // BLUEHILL declares 2000 Hz (line 2); a dropped sample and a wrong rate
    let gap = BLUEHILL.replace("\"0.0015\"", "\"0.0030\"");
    let e = parse(&gap).unwrap_err();
    assert!(matches!(e, InstronError::SampleRate { .. }), "{e}");
    assert_at(e, 8, "samples are missing");
    let wrong = BLUEHILL.replace("2000 Hz", "1 kHz");
    assert_at(parse(&wrong).unwrap_err(), 2, "2000.0 Hz on average");
    // no declaration: no check
    assert!(parse(&gap.replace("\"Sample rate\",\"2000 Hz\"\n", "")).is_ok());
}

/// BLUEHILL as a German Bluehill saves it: semicolons and decimal commas.
fn german() -> String {
    "\"Testname\";\"SOFT RF-1\"\n\"Sample rate\";\"2000 Hz\"\n\n\"Time (s)\";\"Extension (mm)\";\"Load (N)\"\n\
     0,0000;0,000;0,0\n0,0005;0,100;12,5\n0,0010;0,400;60,0\n0,0015;0,200;20,0\n"
        .to_string()
}

#[test]
fn semicolon_and_decimal_comma_exports_read_as_the_comma_ones() {
    let (de, f) = parse(&german()).unwrap();
    assert_eq!(f, InstronFormat::Bluehill);
    assert_eq!(de, parse(BLUEHILL).unwrap().0);
    // errors still name the line
    assert_at(parse(&german().replace("60,0", "60,x")).unwrap_err(), 7, "load cell '60,x'");
}

#[test]
fn utf16_exports_are_decoded_or_refused_with_what_was_found() {
    let dir = tempfile::tempdir().unwrap();
    let want = parse(BLUEHILL).unwrap().0;
    let units: Vec<u16> = BLUEHILL.encode_utf16().collect();
    let le: Vec<u8> = [0xFF, 0xFE].into_iter().chain(units.iter().flat_map(|u| u.to_le_bytes())).collect();
    let be: Vec<u8> = [0xFE, 0xFF].into_iter().chain(units.iter().flat_map(|u| u.to_be_bytes())).collect();
    for (name, bytes) in [("le.csv", &le), ("be.csv", &be)] {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        assert_eq!(read_instron_csv(&p).unwrap().0, want, "{name}");
    }
    let p = Path::new("x/no-bom.csv");
    let e = decode_export(&le[2..], p).unwrap_err();
    assert!(e.to_string().contains("x/no-bom.csv: UTF-16 text without a byte-order mark"), "{e}");
    let e = decode_export(&le[..le.len() - 1], p).unwrap_err();
    assert!(e.to_string().contains("odd number of bytes"), "{e}");
    // UTF-8 with a byte-order mark
    let bom: Vec<u8> = [0xEF, 0xBB, 0xBF].into_iter().chain(BLUEHILL.bytes()).collect();
    assert_eq!(parse(&decode_export(&bom, p).unwrap()).unwrap().0, want);
}
