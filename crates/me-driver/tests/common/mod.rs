//! Builds the C test models of `tests/fixtures/me_models.c` (and fmi2's
//! first-order fixture, which has both interfaces) into FMUs at test time.
#![allow(dead_code)]

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

use zip::write::SimpleFileOptions;

/// The models of `me_models.c`, by model identifier.
pub const MODELS: [&str; 6] = [
    "decay",
    "bouncing_ball",
    "stair",
    "stiff",
    "terminate",
    "threshold",
];

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn build_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        tempfile::Builder::new()
            .prefix("me-driver-fixtures-")
            .tempdir()
            .unwrap()
    })
    .path()
}

fn compile(source: &Path, defines: &[String], out: &Path) {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let output = Command::new(&cc)
        .args(["-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall"])
        .args(defines)
        .arg("-o")
        .arg(out)
        .arg(source)
        .arg("-lm")
        .output()
        .unwrap_or_else(|e| panic!("cannot run C compiler {cc}: {e}"));
    assert!(
        output.status.success(),
        "compiling {} failed:\n{}",
        source.display(),
        String::from_utf8_lossy(&output.stderr)
    );
}

fn zip_fmu(path: &Path, xml: &[u8], identifier: &str, library: &Path, source: (&str, &Path)) {
    let file = std::fs::File::create(path).unwrap();
    let mut zip = zip::ZipWriter::new(file);
    let options = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("modelDescription.xml", options).unwrap();
    zip.write_all(xml).unwrap();
    zip.start_file(format!("binaries/linux64/{identifier}.so"), options)
        .unwrap();
    zip.write_all(&std::fs::read(library).unwrap()).unwrap();
    zip.start_file(format!("sources/{}", source.0), options)
        .unwrap();
    zip.write_all(&std::fs::read(source.1).unwrap()).unwrap();
    zip.finish().unwrap();
}

/// The FMU of one model of `me_models.c` (built once per test process).
pub fn model_fmu(identifier: &str) -> PathBuf {
    model_fmu_variant(identifier, &[])
}

/// One model of `me_models.c` built with extra `-D` defines (its
/// misbehaving variants), once per test process and set of defines.
pub fn model_fmu_variant(identifier: &str, defines: &[&str]) -> PathBuf {
    static BUILT: OnceLock<Mutex<HashMap<String, PathBuf>>> = OnceLock::new();
    let mut built = BUILT
        .get_or_init(|| Mutex::new(HashMap::new()))
        .lock()
        .unwrap();
    let key = std::iter::once(identifier)
        .chain(defines.iter().copied())
        .collect::<Vec<_>>()
        .join(" ");
    if let Some(p) = built.get(&key) {
        return p.clone();
    }
    let source = fixtures().join("me_models.c");
    // One directory per build: the library's file name is the identifier.
    let dir = build_dir().join(format!("build-{}", built.len()));
    std::fs::create_dir_all(&dir).unwrap();
    let so = dir.join(format!("{identifier}.so"));
    let mut flags = vec![format!("-DMODEL_{}", identifier.to_uppercase())];
    flags.extend(defines.iter().map(|d| format!("-D{d}")));
    compile(&source, &flags, &so);
    let xml = std::fs::read(fixtures().join(format!("{identifier}.xml"))).unwrap();
    let fmu = dir.join(format!("{identifier}.fmu"));
    zip_fmu(&fmu, &xml, identifier, &so, ("me_models.c", &source));
    built.insert(key, fmu.clone());
    fmu
}

/// fmi2's first-order fixture (der(x) = -k x + u, CS with RK4 and ME).
pub fn first_order_fmu() -> PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT
        .get_or_init(|| {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fmi2/tests/fixtures");
            let source = dir.join("first_order.c");
            let so = build_dir().join("first_order.so");
            compile(&source, &[], &so);
            let xml = std::fs::read(dir.join("first_order.xml")).unwrap();
            let fmu = build_dir().join("first_order.fmu");
            zip_fmu(&fmu, &xml, "first_order", &so, ("first_order.c", &source));
            fmu
        })
        .clone()
}

/// fmi2's simulation loop on a Model Exchange driver of the FMU at `fmu`
/// (the table, if any, as its inputs), every row kept: what
/// `fmu_worker::simulate_fmu` does in process.
pub fn simulate(
    fmu: impl AsRef<Path>,
    spec: fmi2::SimulationSpec,
    inputs: Option<fmi2::InputTable>,
    driver: me_driver::DriverOptions,
) -> Result<fmi2::SimulationResult, fmi2::SimulationError> {
    let fmu = fmi2::Fmu::open(fmu)?;
    let plan = fmi2::SimulationPlan::with_inputs(fmu.model_description(), &spec, inputs)?;
    let mut driver = me_driver::ModelExchangeDriver::instantiate(
        &fmu,
        plan.instance_name(),
        plan.instance_options(None, None),
        driver,
    )?;
    let mut rows = fmi2::simulation::Collect::default();
    let summary = fmi2::simulation::run(&mut driver, &plan, &mut rows)?;
    Ok(rows.into_result(summary))
}
