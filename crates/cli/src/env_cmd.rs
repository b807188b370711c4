//! `tclrl env template` and `tclrl env check`, and what every `--env` run
//! needs: reading an environment file and resolving its model (an FMU, a
//! Modelica source exported on demand and cached, or the native feeder).

use std::path::{Path, PathBuf};

use agent::EnvSpec;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
pub use env_model::Model;

use crate::isolation::IsolationArgs;
use crate::simulate::BackendKind;

/// A commented environment file: `tclrl env template`.
pub const TEMPLATE: &str = include_str!("env_template.toml");

#[derive(Subcommand)]
pub enum EnvCommand {
    /// Print a commented environment file to start from.
    Template,
    /// Check an environment file against its model (or --fmu) before any run.
    Check(CheckArgs),
}

#[derive(Args)]
pub struct CheckArgs {
    /// The environment file.
    pub file: PathBuf,
    /// Check against this FMU instead of the file's model.
    #[arg(long)]
    pub fmu: Option<PathBuf>,
    /// The FMU's interface, overriding the file's `interface`.
    #[arg(long, value_enum)]
    pub interface: Option<crate::InterfaceArg>,
    #[command(flatten)]
    pub isolation: IsolationArgs,
}

/// Read and parse an environment file (unknown keys are errors).
pub fn load(path: &Path) -> Result<(String, EnvSpec)> {
    let text = infile::read_to_string(path, infile::SETTINGS)?;
    let spec = EnvSpec::from_toml(&text)
        .with_context(|| format!("{}: not a valid environment file", path.display()))?;
    Ok((text, spec))
}

/// This binary's size and modification time: a rebuilt exporter exports
/// cached Modelica sources again.
pub fn exporter_id() -> Vec<u8> {
    let mut id = Vec::new();
    if let Some(meta) = std::env::current_exe()
        .ok()
        .and_then(|p| std::fs::metadata(p).ok())
    {
        id.extend(meta.len().to_le_bytes());
        if let Ok(m) = meta.modified() {
            id.extend(format!("{m:?}").as_bytes());
        }
    }
    id
}

/// The FMU at `path` through `interface`: in worker processes when
/// `isolation` says so (its model description read from the archive,
/// nothing of its code loaded here), else opened here through the unpack
/// cache. Its warnings are summarised in one line unless `quiet`.
pub fn fmu_model(
    path: &Path,
    interface: Option<agent::FmuInterface>,
    isolation: &IsolationArgs,
    quiet: bool,
) -> Result<Model, env_model::ModelError> {
    let open_err = |source| env_model::ModelError::Open {
        path: path.to_path_buf(),
        source: Box::new(source),
    };
    let archive = fmi2::FmuArchive::read(path).map_err(open_err)?;
    crate::fmu_warnings::summarise(path, archive.warnings(), quiet);
    let md = archive.model_description().clone();
    match isolation
        .decide(&md)
        .map_err(|e| env_model::ModelError::Isolation(e.into()))?
    {
        Some(options) => {
            crate::cache::prepare_for_workers(path).map_err(open_err)?;
            Model::isolated_fmu(path, md, interface, options)
        }
        None => {
            let fmu =
                fmi2::Fmu::open_with(path, &crate::cache::open_options()).map_err(open_err)?;
            Model::from_fmu(fmu, path, interface)
        }
    }
}

/// What `model` is, for a run's fingerprint.
pub fn model_identity(model: &Model) -> Result<agent::SimulatorIdentity> {
    match (model.fmu_path(), model.model_description()) {
        (Some(path), Some(md)) => crate::experiments::fmu_identity(path, md),
        _ => Ok(crate::experiments::native_identity(::feeder::PAPER_TCLS)),
    }
}

/// The model of `spec` (read from `env_path`): `--fmu` first, then
/// `--backend fmu` for the feeder's file (the project's feeder FMU), then
/// the file's `fmu`, `modelica` or `simulator`; FMUs isolated as
/// `isolation` says.
pub fn resolve_model(
    env_path: &Path,
    spec: &EnvSpec,
    fmu_override: Option<&Path>,
    backend: Option<BackendKind>,
    quiet: bool,
    isolation: &IsolationArgs,
) -> Result<Model> {
    let open_fmu = |p: &Path, interface| fmu_model(p, interface, isolation, quiet);
    let feeder_fmu = || {
        crate::feeder::ensure_feeder_fmu(quiet)
            .map_err(|e| env_model::ModelError::FeederFmu(e.into()))
    };
    let label = env_path.display().to_string();
    let id = exporter_id();
    Ok(env_model::resolve(
        spec,
        &env_model::Resolve {
            label: &label,
            base_dir: &env_model::base_dir(env_path),
            fmu_override,
            backend: backend.map(|b| match b {
                BackendKind::Native => env_model::Backend::Native,
                BackendKind::Fmu => env_model::Backend::Fmu,
            }),
            feeder_fmu: &feeder_fmu,
            exporter_id: &id,
            quiet,
            open_fmu: &open_fmu,
        },
    )?)
}

pub fn run(cmd: EnvCommand) -> Result<()> {
    match cmd {
        EnvCommand::Template => {
            print!("{TEMPLATE}");
            Ok(())
        }
        EnvCommand::Check(args) => check(&args),
    }
}

fn check(args: &CheckArgs) -> Result<()> {
    let (_, mut spec) = load(&args.file)?;
    if let Some(i) = args.interface {
        spec.interface = Some(match i {
            crate::InterfaceArg::Me => agent::FmuInterface::Me,
            crate::InterfaceArg::Cs => agent::FmuInterface::Cs,
        });
    }
    let model = resolve_model(
        &args.file,
        &spec,
        args.fmu.as_deref(),
        None,
        false,
        &args.isolation,
    )?;
    let vars = model.variables();
    let problems = agent::check::check(&spec, &vars);
    if !problems.is_empty() {
        for p in &problems {
            eprintln!("{}: {p}", args.file.display());
        }
        bail!(
            "{}: {} problem{} against {}",
            args.file.display(),
            problems.len(),
            if problems.len() == 1 { "" } else { "s" },
            model.describe()
        );
    }
    // Compile against a live instance: reports the reset strategy and
    // anything only an instance can tell.
    let describe = model.describe();
    let factory = model.into_factory();
    let sim = factory().with_context(|| format!("instantiating {describe}"))?;
    let caps = sim.capabilities();
    let env = agent::Env::from_spec(sim, &spec)
        .with_context(|| format!("{}: against {describe}", args.file.display()))?;
    let c = env.compiled();
    println!(
        "{}: ok against {describe}\n  {} actions over {}, {} steps of {} s, reads {} variables\n  observations: {}\n  reset strategy: {} (capabilities: snapshot {}, reset {}, one instance per process {})",
        args.file.display(),
        c.n_actions(),
        spec.action
            .iter()
            .map(|a| a.variable.as_str())
            .collect::<Vec<_>>()
            .join(" x "),
        c.n_steps(),
        spec.time.step,
        c.read_names().len(),
        spec.observation
            .iter()
            .map(|o| o.variable.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        env.reset_strategy(),
        caps.snapshot,
        caps.reset,
        caps.one_instance_per_process
    );
    // The Q table as far as the file tells (check() refused what cannot
    // be allocated); train's size guard refuses a large one unless --force.
    let states = spec.known_states().unwrap_or(u64::MAX);
    let entries = states.saturating_mul(c.n_actions() as u64);
    let bins = || spec.observation.iter().filter_map(|o| o.bins.as_ref());
    let bound = if bins().any(|b| b.max_bins().is_none()) {
        "at least "
    } else if bins().any(|b| b.needs_history()) {
        "up to "
    } else {
        ""
    };
    println!(
        "  Q table: {bound}{states} states x {} actions = {entries} entries ({:.1} MiB per agent)",
        c.n_actions(),
        (entries.saturating_mul(agent::QTABLE_ENTRY_BYTES)) as f64 / (1u64 << 20) as f64
    );
    if entries > agent::MAX_QTABLE_ENTRIES {
        eprintln!(
            "warning: {}: a Q table of {entries} entries is beyond the limit of {:.0e}: `tclrl train` refuses it unless --force",
            args.file.display(),
            agent::MAX_QTABLE_ENTRIES as f64
        );
    }
    Ok(())
}
