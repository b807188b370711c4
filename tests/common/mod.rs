//! Helpers of the end-to-end tests: run the `tclrl` binary, export the feeder
//! FMU fresh into a temp dir, read CSV outputs.

#![allow(dead_code)]

pub mod hostile;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Run `tclrl args...` from the repository root; panics with its stderr if
/// it fails.
pub fn tclrl_ok(args: &[&str]) -> Output {
    let out = tclrl(args);
    assert!(
        out.status.success(),
        "tclrl {} failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn tclrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("running tclrl")
}

/// The feeder FMU, exported once per test binary by `tclrl export`.
pub fn feeder_fmu() -> &'static Path {
    static FMU: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, path) = FMU.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let fmu = dir.path().join("Feeder.fmu");
        tclrl_ok(&[
            "export",
            "modelica/TCLGrid.mo",
            "--model",
            "TCLGrid.Feeder",
            "-o",
            fmu.to_str().unwrap(),
        ]);
        (dir, fmu)
    });
    path
}

/// A CSV file as (header, rows of strings).
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|rec| rec.unwrap().iter().map(String::from).collect())
        .collect();
    (header, rows)
}

/// One numeric column of a CSV file.
pub fn column(path: &Path, name: &str) -> Vec<f64> {
    let (header, rows) = read_csv(path);
    let j = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("{}: no column {name} in {header:?}", path.display()));
    rows.iter().map(|r| r[j].parse().unwrap()).collect()
}

/// The importer's C fixture (`crates/fmi2/tests/fixtures/first_order.c`)
/// compiled with `defines` and packaged with its committed
/// `modelDescription.xml` (edited by `edit`) and its source, as another
/// tool's FMU would be. Returns the FMU's path inside `dir`.
pub fn fixture_fmu(
    dir: &Path,
    name: &str,
    defines: &[&str],
    edit: impl Fn(String) -> String,
) -> PathBuf {
    let fixtures = root().join("crates/fmi2/tests/fixtures");
    let so = dir.join(format!("{name}.so"));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Command::new(cc)
        .args(["-O2", "-shared", "-fPIC"])
        .args(defines)
        .arg("-o")
        .arg(&so)
        .arg(fixtures.join("first_order.c"))
        .arg("-lm")
        .status()
        .expect("running the C compiler");
    assert!(status.success(), "compiling the fixture with {defines:?}");
    let xml = edit(std::fs::read_to_string(fixtures.join("first_order.xml")).unwrap());
    let fmu = dir.join(format!("{name}.fmu"));
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&fmu).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    use std::io::Write as _;
    zip.start_file("modelDescription.xml", opts).unwrap();
    zip.write_all(xml.as_bytes()).unwrap();
    zip.start_file("binaries/linux64/first_order.so", opts)
        .unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.start_file("sources/first_order.c", opts).unwrap();
    zip.write_all(&std::fs::read(fixtures.join("first_order.c")).unwrap())
        .unwrap();
    zip.finish().unwrap();
    fmu
}

/// The misbehaving fixture of the fmu-worker crate, compiled and packaged
/// into `dir` (see `crates/fmu-worker/tests/fixtures/faulty.c` for its
/// faults, armed by `FAULTY_FMU_FAULT` and `FAULTY_FMU_AT_STEP`).
pub fn faulty_fmu(dir: &Path) -> PathBuf {
    let crate_dir = root().join("crates/fmu-worker/tests");
    let so = dir.join("faulty.so");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Command::new(cc)
        .args(["-O1", "-shared", "-fPIC", "-fvisibility=hidden", "-w", "-o"])
        .arg(&so)
        .arg(crate_dir.join("fixtures/faulty.c"))
        .status()
        .unwrap();
    assert!(status.success());
    let common = std::fs::read_to_string(crate_dir.join("common/mod.rs")).unwrap();
    let start = common.find("r#\"").unwrap() + 3;
    let md = &common[start..start + common[start..].find("\"#").unwrap()];
    let fmu = dir.join("faulty.fmu");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&fmu).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    use std::io::Write as _;
    zip.start_file("modelDescription.xml", opts).unwrap();
    zip.write_all(md.as_bytes()).unwrap();
    zip.start_file("binaries/linux64/faulty.so", opts).unwrap();
    zip.write_all(&std::fs::read(&so).unwrap()).unwrap();
    zip.finish().unwrap();
    fmu
}

/// Runs `tclrl args...` with extra environment variables.
pub fn tclrl_env(args: &[&str], env: &[(&str, &Path)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_tclrl"));
    cmd.args(args).current_dir(root());
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("running tclrl")
}
