//! Helpers of the end-to-end tests: run the `tclrl` binary, export the feeder
//! FMU fresh into a temp dir, read CSV outputs.

#![allow(dead_code)]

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
