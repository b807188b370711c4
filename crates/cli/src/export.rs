//! `tclrl export`: a Modelica class to an FMU at a path of the user's.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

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
    if let Some(root) = env_model::checkout::project_root() {
        env_model::checkout::record_export(
            &root,
            &args.file,
            &args.model,
            &structural,
            &out,
            &env_model::ExporterIdentity::of_this_build(),
        )
        .with_context(|| format!("recording the export key of {}", out.display()))?;
    }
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
