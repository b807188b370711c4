//! `tclrl env template` and `tclrl env check`, and what every `--env` run
//! needs: reading an environment file and resolving its model with
//! env-model's resolver under the CLI's flags.

use std::path::{Path, PathBuf};

use agent::EnvSpec;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
pub use env_model::{Model, ModelResolver};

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

/// The CLI's model resolver: the user cache, this build's exporter, the
/// project the current directory is in, and the isolation flags' policy.
pub fn resolver(isolation: &IsolationArgs, quiet: bool) -> Result<ModelResolver> {
    Ok(ModelResolver {
        project: env_model::checkout::project_root(),
        quiet,
        ..ModelResolver::new(isolation.policy()?)
    })
}

/// The feeder's FMU (the project's `fmus/Feeder.fmu`, else the built-in
/// source's export in the user cache).
pub fn feeder_fmu(quiet: bool) -> Result<PathBuf> {
    Ok(resolver(&IsolationArgs::default(), quiet)?.feeder_fmu()?)
}

/// `--backend` in env-model's terms.
pub fn backend(kind: BackendKind) -> env_model::Backend {
    match kind {
        BackendKind::Native => env_model::Backend::Native,
        BackendKind::Fmu => env_model::Backend::Fmu,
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
    backend_kind: Option<BackendKind>,
    quiet: bool,
    isolation: &IsolationArgs,
) -> Result<Model> {
    let label = env_path.display().to_string();
    let request = env_model::EnvRequest {
        label: &label,
        base_dir: &env_model::base_dir(env_path),
        fmu_override,
        backend: backend_kind.map(backend),
    };
    Ok(resolver(isolation, quiet)?.resolve(spec, &request)?)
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
