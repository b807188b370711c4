//! Export the feeder FMU fresh from `modelica/TCLGrid.mo`, once per size per
//! test binary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// The 20-TCL feeder (the model's default size).
#[allow(dead_code)]
pub fn feeder_fmu() -> PathBuf {
    feeder_fmu_of(20)
}

/// The feeder exported with `n` TCLs (`--param n=...`).
pub fn feeder_fmu_of(n: i64) -> PathBuf {
    fmu_of("TCLGrid.Feeder", n)
}

/// `class` of `modelica/TCLGrid.mo` (`TCLGrid.Feeder`, `TCLGrid.TapFeeder`)
/// exported with `n` TCLs.
pub fn fmu_of(class: &str, n: i64) -> PathBuf {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    static BUILT: Mutex<BTreeMap<(String, i64), PathBuf>> = Mutex::new(BTreeMap::new());
    let dir = DIR.get_or_init(|| tempfile::tempdir().expect("temp dir"));
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    let key = (class.to_string(), n);
    if let Some(p) = built.get(&key) {
        return p.clone();
    }
    let out = dir.path().join(format!("{class}_n{n}.fmu"));
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../modelica/TCLGrid.mo");
    modelica_fmu::export_with(
        &source,
        class,
        &BTreeMap::from([("n".to_string(), n)]),
        &out,
        &fmu_codegen::BuildOptions::default(),
    )
    .unwrap_or_else(|e| panic!("exporting {class}: {e}"));
    built.insert(key, out.clone());
    out
}
