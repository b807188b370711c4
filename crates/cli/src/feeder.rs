//! `tclrl export`, and keeping `fmus/Feeder.fmu` in step with
//! `modelica/TCLGrid.mo`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

/// The model the experiments run on.
pub const FEEDER_SOURCE: &str = "modelica/TCLGrid.mo";
pub const FEEDER_CLASS: &str = "TCLGrid.Feeder";
pub const FEEDER_FMU: &str = "fmus/Feeder.fmu";

#[derive(Args)]
pub struct ExportArgs {
    /// Modelica source file.
    pub file: PathBuf,
    /// Class to export (e.g. TCLGrid.Feeder).
    #[arg(long)]
    pub model: String,
    /// Output FMU (default: fmus/<model>.fmu; with --param, e.g.
    /// fmus/<model>_n200.fmu).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Structural parameter fixed at export, e.g. --param n=200 (the number
    /// of TCLs of TCLGrid.Feeder); repeatable.
    #[arg(long = "param", value_parser = parse_structural)]
    pub params: Vec<(String, i64)>,
}

/// `NAME=INTEGER`.
fn parse_structural(s: &str) -> Result<(String, i64), String> {
    let (name, value) = crate::parse_assignment(s)?;
    let v = value
        .parse::<i64>()
        .map_err(|_| format!("`{s}`: a structural parameter needs an Integer value"))?;
    Ok((name, v))
}

pub fn export(args: &ExportArgs) -> Result<()> {
    let mut structural = modelica_fmu::StructuralParameters::new();
    for (name, value) in &args.params {
        if structural.insert(name.clone(), *value).is_some() {
            anyhow::bail!("--param {name} is given twice");
        }
    }
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| modelica_fmu::default_output_path_with(&args.model, &structural));
    let started = Instant::now();
    let report = modelica_fmu::export_with(
        &args.file,
        &args.model,
        &structural,
        &out,
        &fmu_codegen::BuildOptions::default(),
    )
    .with_context(|| format!("exporting {} from {}", args.model, args.file.display()))?;
    println!(
        "wrote {} ({} states, {} event indicators, {} variables, guid {}) in {:.2} s (C compiler {:.2} s)",
        out.display(),
        report.build.n_states,
        report.build.n_event_indicators,
        report.build.n_variables,
        report.build.guid,
        started.elapsed().as_secs_f64(),
        report.build.compile_seconds
    );
    Ok(())
}

/// The project root: the current directory if it holds the feeder model,
/// else the workspace this binary was built from.
pub fn project_root() -> PathBuf {
    if Path::new(FEEDER_SOURCE).exists() {
        return PathBuf::from(".");
    }
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    if built_from.join(FEEDER_SOURCE).exists() {
        return built_from;
    }
    PathBuf::from(".")
}

/// Path of the feeder FMU, exported afresh from the Modelica source when it
/// is missing or older than the source.
pub fn ensure_feeder_fmu(quiet: bool) -> Result<PathBuf> {
    let root = project_root();
    let source = root.join(FEEDER_SOURCE);
    let fmu = root.join(FEEDER_FMU);
    if !source.exists() {
        anyhow::bail!(
            "cannot find {} (run tclrl from the repository root, or pass --fmu)",
            FEEDER_SOURCE
        );
    }
    let stale = match (modified(&fmu), modified(&source)) {
        (Some(f), Some(s)) => f < s,
        _ => true,
    };
    if stale {
        let started = Instant::now();
        modelica_fmu::export(
            &source,
            FEEDER_CLASS,
            &fmu,
            &fmu_codegen::BuildOptions::default(),
        )
        .with_context(|| format!("exporting {FEEDER_CLASS} from {}", source.display()))?;
        if !quiet {
            eprintln!(
                "exported {} from {} in {:.2} s",
                fmu.display(),
                source.display(),
                started.elapsed().as_secs_f64()
            );
        }
    }
    Ok(fmu)
}

fn modified(path: &Path) -> Option<std::time::SystemTime> {
    std::fs::metadata(path).ok()?.modified().ok()
}
