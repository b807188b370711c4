//! Export the feeder FMU fresh from `modelica/TCLGrid.mo`, once per test binary.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub fn feeder_fmu() -> &'static Path {
    static FMU: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, path) = FMU.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let out = dir.path().join("Feeder.fmu");
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../modelica/TCLGrid.mo");
        modelica_fmu::export(
            &source,
            "TCLGrid.Feeder",
            &out,
            &fmu_codegen::BuildOptions::default(),
        )
        .expect("exporting TCLGrid.Feeder");
        (dir, out)
    });
    path
}
