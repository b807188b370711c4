//! `tclrl env template` and `tclrl env check`, and what every `--env` run
//! needs: reading an environment file and resolving its model (an FMU, a
//! Modelica source exported on demand and cached, or the native feeder).

use std::path::{Path, PathBuf};
use std::time::Instant;

use agent::{EnvSpec, SimulatorFactory};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use sha2::{Digest, Sha256};
use simulator::{SimError, Simulator, VariableTable};
use tcl_model::NativeFeeder;

use crate::simulate::BackendKind;

/// A commented environment file: `tclrl env template`.
pub const TEMPLATE: &str = include_str!("env_template.toml");

/// The built-in models an environment file can name with `simulator = ...`.
pub const BUILT_IN: &[&str] = &["native-feeder"];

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
}

/// The model an environment file runs on.
pub enum Model {
    Native,
    Fmu {
        fmu: fmi2::Fmu,
        path: PathBuf,
        /// `None`: the FMU's default interface.
        interface: Option<fmi2::Interface>,
    },
}

impl Model {
    pub fn describe(&self) -> String {
        match self {
            Model::Native => "the native feeder (simulator = \"native-feeder\")".into(),
            Model::Fmu {
                fmu,
                path,
                interface,
            } => format!(
                "{} ({}, {})",
                fmu.model_description().model_name,
                path.display(),
                interface
                    .or_else(|| fmi2::default_interface(fmu.model_description()))
                    .map_or("no interface".to_string(), |i| i.to_string())
            ),
        }
    }

    pub fn variables(&self) -> VariableTable {
        match self {
            Model::Native => NativeFeeder::new(20).variables().clone(),
            Model::Fmu { fmu, .. } => fmu_backend::variable_table(fmu.model_description()),
        }
    }

    /// One simulator per worker.
    pub fn into_factory(self) -> Box<SimulatorFactory> {
        match self {
            Model::Native => Box::new(|| -> Result<Box<dyn Simulator>, SimError> {
                Ok(Box::new(NativeFeeder::new(20)))
            }),
            Model::Fmu { fmu, interface, .. } => {
                crate::experiments::fmu_factory_with(fmu, interface)
            }
        }
    }
}

/// Read and parse an environment file (unknown keys are errors).
pub fn load(path: &Path) -> Result<(String, EnvSpec)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let spec = EnvSpec::from_toml(&text)
        .with_context(|| format!("{}: not a valid environment file", path.display()))?;
    Ok((text, spec))
}

fn base_dir(env_path: &Path) -> PathBuf {
    env_path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

fn open_fmu(path: &Path, interface: Option<agent::FmuInterface>) -> Result<Model> {
    let fmu = fmi2::Fmu::open(path).with_context(|| format!("opening {}", path.display()))?;
    let interface = interface.map(|i| match i {
        agent::FmuInterface::Cs => fmi2::Interface::CoSimulation,
        agent::FmuInterface::Me => fmi2::Interface::ModelExchange,
    });
    if let Some(i) = interface {
        if !fmu.interfaces().contains(&i) {
            bail!(
                "{}: the FMU has no usable {i} interface (it has: {})",
                path.display(),
                fmu.interfaces()
                    .iter()
                    .map(|i| i.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    Ok(Model::Fmu {
        fmu,
        path: path.to_path_buf(),
        interface,
    })
}

/// The model of `spec` (read from `env_path`): `--fmu` first, then
/// `--backend fmu` for the feeder's file (the project's feeder FMU), then
/// the file's `fmu`, `modelica` or `simulator`.
pub fn resolve_model(
    env_path: &Path,
    spec: &EnvSpec,
    fmu_override: Option<&Path>,
    backend: Option<BackendKind>,
    quiet: bool,
) -> Result<Model> {
    let interface = spec.interface;
    if let Some(p) = fmu_override {
        return open_fmu(p, interface);
    }
    let native_feeder = spec.simulator.as_deref() == Some("native-feeder");
    match backend {
        Some(BackendKind::Fmu) if native_feeder => {
            return open_fmu(&crate::feeder::ensure_feeder_fmu(quiet)?, interface)
        }
        Some(BackendKind::Native) if !native_feeder => bail!(
            "{}: --backend native needs simulator = \"native-feeder\" (the only native model); \
             drop --backend to run the file's model",
            env_path.display()
        ),
        _ => {}
    }
    let dir = base_dir(env_path);
    let sources = [
        spec.fmu.is_some(),
        spec.modelica.is_some(),
        spec.simulator.is_some(),
    ];
    if sources.iter().filter(|&&s| s).count() > 1 {
        bail!(
            "{}: give one of `fmu`, `modelica` and `simulator` (or --fmu)",
            env_path.display()
        );
    }
    if let Some(fmu) = &spec.fmu {
        return open_fmu(&dir.join(fmu), interface);
    }
    if let Some(m) = &spec.modelica {
        let path = cached_export(&dir.join(&m.file), &m.model, quiet)?;
        return open_fmu(&path, interface);
    }
    if interface.is_some() {
        bail!(
            "{}: `interface` (or --interface) chooses an FMU's interface; the file's model \
             is a built-in simulator, not an FMU",
            env_path.display()
        );
    }
    match spec.simulator.as_deref() {
        Some("native-feeder") => Ok(Model::Native),
        Some(other) => bail!(
            "{}: simulator = \"{other}\" is not a built-in model{} (built in: {})",
            env_path.display(),
            did_you_mean::hint(other, BUILT_IN),
            BUILT_IN.join(", ")
        ),
        None => bail!(
            "{}: the file names no model: give `fmu = \"...\"`, `modelica = {{ file = ..., model = ... }}` \
             or `simulator = \"native-feeder\"` (or pass --fmu)",
            env_path.display()
        ),
    }
}

/// Where exported models are cached: `$TCLRL_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/tclrl`, else `~/.cache/tclrl`.
fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("TCLRL_CACHE_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("tclrl");
    }
    match std::env::var_os("HOME") {
        Some(h) => PathBuf::from(h).join(".cache/tclrl"),
        None => std::env::temp_dir().join("tclrl-cache"),
    }
}

/// The FMU of `class` in `source`, exported on first use and again
/// whenever the source or the exporter (this binary) changes: the cache key
/// hashes the source text, the class name and the binary's size and
/// modification time.
pub fn cached_export(source: &Path, class: &str, quiet: bool) -> Result<PathBuf> {
    let text = std::fs::read(source).with_context(|| format!("reading {}", source.display()))?;
    let mut h = Sha256::new();
    h.update(&text);
    h.update(class.as_bytes());
    if let Some(meta) = std::env::current_exe()
        .ok()
        .and_then(|p| std::fs::metadata(p).ok())
    {
        h.update(meta.len().to_le_bytes());
        if let Ok(m) = meta.modified() {
            h.update(format!("{m:?}").as_bytes());
        }
    }
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    let key: String = h.finalize()[..8]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let dir = cache_dir().join("fmus");
    let safe: String = class
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let path = dir.join(format!("{safe}-{key}.fmu"));
    if path.is_file() {
        return Ok(path);
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let tmp = dir.join(format!(".{safe}-{key}.{}.tmp.fmu", std::process::id()));
    let started = Instant::now();
    modelica_fmu::export(source, class, &tmp, &fmu_codegen::BuildOptions::default())
        .with_context(|| format!("exporting {class} from {}", source.display()))?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("moving the FMU to {}", path.display()))?;
    if !quiet {
        eprintln!(
            "exported {class} from {} to {} in {:.2} s",
            source.display(),
            path.display(),
            started.elapsed().as_secs_f64()
        );
    }
    Ok(path)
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
    let model = resolve_model(&args.file, &spec, args.fmu.as_deref(), None, false)?;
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
    Ok(())
}
