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

/// The project this run is in: the current directory or the nearest of its
/// ancestors holding the feeder model (`modelica/TCLGrid.mo`). Never the
/// directory the binary was built from: an installed binary run elsewhere
/// has no project and uses the user cache.
pub fn project_root() -> Option<PathBuf> {
    let cwd = std::env::current_dir().ok()?;
    cwd.ancestors()
        .find(|d| d.join(FEEDER_SOURCE).is_file())
        .map(Path::to_path_buf)
}

/// Path of the feeder FMU. Inside the project: `fmus/Feeder.fmu`, exported
/// afresh from `modelica/TCLGrid.mo` when it is missing, older than the
/// source or made by another exporter version. Outside: the user cache's
/// export of the source built into this binary (see
/// [`env_model::embedded_feeder_fmu`]), keyed by the source and the binary.
pub fn ensure_feeder_fmu(quiet: bool) -> Result<PathBuf> {
    let Some(root) = project_root() else {
        return cached_embedded_feeder(quiet);
    };
    let source = root.join(FEEDER_SOURCE);
    let fmu = root.join(FEEDER_FMU);
    let exporter = fmu_codegen::BuildOptions::default().generation_tool;
    let stale = match (modified(&fmu), modified(&source)) {
        (Some(f), Some(s)) => f < s || generation_tool(&fmu).as_deref() != Some(exporter.as_str()),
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

/// The exporter recorded in an FMU (`None` if it cannot be read).
fn generation_tool(fmu: &Path) -> Option<String> {
    fmi2::FmuArchive::read(fmu)
        .ok()?
        .model_description()
        .generation_tool
        .clone()
}

/// The feeder source built into this binary, exported into the user cache
/// once (the Python module's [`env_model::embedded_feeder_fmu`]).
fn cached_embedded_feeder(quiet: bool) -> Result<PathBuf> {
    Ok(env_model::embedded_feeder_fmu(
        &crate::env_cmd::exporter_id(),
        quiet,
    )?)
}

fn modified(path: &Path) -> Option<std::time::SystemTime> {
    std::fs::metadata(path).ok()?.modified().ok()
}
