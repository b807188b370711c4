//! `tclrl baseline`, `sweep`, `train` and `reproduce`: settings from a TOML
//! config (every field of the agent's config structs), overridden by flags.

use std::path::{Path, PathBuf};
use std::time::Duration;

use agent::{Progress, RunContext, SimulatorFactory};
use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{de::DeserializeOwned, Serialize};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

use crate::simulate::BackendKind;

#[derive(Args)]
pub struct ExperimentArgs {
    /// The feeder's simulator (default native). With --env: `fmu` runs the
    /// feeder's environment file on fmus/Feeder.fmu.
    #[arg(long, value_enum)]
    pub backend: Option<BackendKind>,
    /// FMU to run: the feeder FMU for --backend fmu (default: fmus/Feeder.fmu,
    /// re-exported if stale), or, with --env, any FMU of the file's interface
    /// in place of the file's model.
    #[arg(long)]
    pub fmu: Option<PathBuf>,
    /// Number of TCLs of the native feeder (default 20, the paper's). The
    /// reference powers and power bins of the settings, given for 20 TCLs,
    /// scale with it (as they do with an FMU exported with --param n=...).
    #[arg(long, conflicts_with = "env", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub tcls: Option<u32>,
    /// An environment file (any FMU as an environment; see `tclrl env template`).
    /// Its [train], [sweep], [baseline] and [qlearning] tables hold the settings.
    #[arg(long, conflicts_with = "config")]
    pub env: Option<PathBuf>,
    /// With --env: the FMU's interface, overriding the file's `interface`
    /// (default: Co-Simulation when the FMU has it, else Model Exchange,
    /// stepped by tclrl's integrator).
    #[arg(long, value_enum, requires = "env")]
    pub interface: Option<crate::InterfaceArg>,
    /// TOML file with the feeder run's settings (see --print-config for every field).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Master seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (0 = one per core). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Output directory (default: results/<command>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub run_dir: RunDirArgs,
    /// Any config field, as a dotted key and a TOML value:
    /// --set env.dt=5 --set env.init='"deterministic"' --set repeats=2
    #[arg(long = "set", value_parser = crate::parse_assignment)]
    pub set: Vec<(String, String)>,
    /// Print the fully resolved config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// No progress bars or summary on stdout.
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub isolation: crate::isolation::IsolationArgs,
}

#[derive(Args)]
pub struct ReproduceArgs {
    #[arg(long, value_enum, default_value_t = BackendKind::Fmu)]
    pub backend: BackendKind,
    /// Feeder FMU for --backend fmu (default: fmus/Feeder.fmu, re-exported if stale).
    #[arg(long)]
    pub fmu: Option<PathBuf>,
    #[arg(long, default_value = "results/paper")]
    pub out: PathBuf,
    /// The same experiments with far fewer episodes (for CI).
    #[arg(long)]
    pub quick: bool,
    #[arg(long, default_value_t = 2020)]
    pub seed: u64,
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[command(flatten)]
    pub run_dir: RunDirArgs,
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub isolation: crate::isolation::IsolationArgs,
}

/// How a command treats what its `--out` holds: the same three flags on
/// every command that writes a run directory.
#[derive(Args)]
pub struct RunDirArgs {
    /// Continue the run found in --out: every episode it finished is
    /// reused (only if it is the very same run: configuration, seeds,
    /// model and tclrl version; otherwise the differences are shown).
    #[arg(long, conflicts_with = "overwrite")]
    pub resume: bool,
    /// Replace what --out holds (another run, or files not made by tclrl).
    #[arg(long)]
    pub overwrite: bool,
    /// Run even when the run's size (steps, memory) looks absurd.
    #[arg(long)]
    pub force: bool,
}

impl RunDirArgs {
    /// The run-directory mode of `--resume` / `--overwrite`.
    fn mode(&self) -> agent::Mode {
        match (self.resume, self.overwrite) {
            (true, _) => agent::Mode::Resume,
            (_, true) => agent::Mode::Overwrite,
            _ => agent::Mode::Fresh,
        }
    }
}

/// Prints notes (what a resume reuses, a clamped thread count) when the
/// progress bars are off.
struct Quiet;

impl Progress for Quiet {
    fn start(&self, _label: &str, _total: u64) {}
    fn inc(&self, _n: u64) {}
    fn finish(&self) {}
    fn note(&self, message: &str) {
        eprintln!("note: {message}");
    }
}

#[derive(Args)]
pub struct SensitivityArgs {
    #[arg(long, default_value = "results/sensitivity")]
    pub out: PathBuf,
    /// The paper's quick-mode episode counts (for CI).
    #[arg(long)]
    pub quick: bool,
    #[arg(long, default_value_t = 2020)]
    pub seed: u64,
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[command(flatten)]
    pub run_dir: RunDirArgs,
    #[arg(long, short)]
    pub quiet: bool,
}

/// Progress bars with episodes/s and ETA.
struct Bars {
    bar: std::sync::Mutex<Option<ProgressBar>>,
}

impl Bars {
    fn new() -> Self {
        Self {
            bar: std::sync::Mutex::new(None),
        }
    }
}

impl Progress for Bars {
    fn start(&self, label: &str, total: u64) {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>14} [{bar:30}] {pos}/{len} episodes {per_sec} ETA {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        bar.enable_steady_tick(Duration::from_millis(200));
        if let Some(old) = self.bar.lock().expect("progress lock").replace(bar) {
            old.finish_and_clear();
        }
    }
    fn inc(&self, n: u64) {
        if let Some(bar) = self.bar.lock().expect("progress lock").as_ref() {
            bar.inc(n);
        }
    }
    fn finish(&self) {
        if let Some(bar) = self.bar.lock().expect("progress lock").take() {
            bar.finish_and_clear();
        }
    }
    fn note(&self, message: &str) {
        match self.bar.lock().expect("progress lock").as_ref() {
            Some(bar) => bar.suspend(|| eprintln!("note: {message}")),
            None => eprintln!("note: {message}"),
        }
    }
}

/// The feeder's simulator on `kind` (one instance per worker: the native
/// model with `n_tcl` TCLs, or an instance of the FMU, opened once, in
/// process or isolated) and its identity.
pub fn feeder_model(
    kind: BackendKind,
    fmu_path: Option<&Path>,
    n_tcl: usize,
    quiet: bool,
    isolation: &crate::isolation::IsolationArgs,
) -> Result<(Box<SimulatorFactory>, agent::SimulatorIdentity)> {
    let model = crate::env_cmd::resolver(isolation, quiet)?.feeder(
        crate::env_cmd::backend(kind),
        fmu_path,
        n_tcl,
    )?;
    let identity = model.identity()?;
    Ok((model.into_factory(), identity))
}

/// Config = defaults <- TOML file <- `--set` overrides <- `--seed`.
fn resolve_config<C: Serialize + DeserializeOwned + Default>(args: &ExperimentArgs) -> Result<C> {
    let value: toml::Value = match &args.config {
        Some(path) => {
            let text = infile::read_to_string(path, infile::SETTINGS)?;
            // Parse into the typed config first so unknown fields are reported.
            let typed: C = toml::from_str(&text)
                .with_context(|| format!("{}: invalid config", path.display()))?;
            toml::Value::try_from(typed)?
        }
        None => toml::Value::try_from(C::default())?,
    };
    apply_overrides(value, args)
}

/// `--set` and `--seed` on top of a parsed config.
fn apply_overrides<C: DeserializeOwned>(
    mut value: toml::Value,
    args: &ExperimentArgs,
) -> Result<C> {
    for (key, raw) in &args.set {
        set_dotted(&mut value, key, parse_toml_value(raw))?;
    }
    if let Some(seed) = args.seed {
        set_dotted(&mut value, "seed", toml::Value::Integer(seed as i64))?;
    }
    let text = toml::to_string(&value)?;
    toml::from_str(&text).context("invalid settings (from --set)")
}

fn parse_toml_value(raw: &str) -> toml::Value {
    // `x = <raw>` as a TOML document; anything that is not a TOML value is a string.
    toml::from_str::<toml::Table>(&format!("x = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("x"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

fn set_dotted(root: &mut toml::Value, key: &str, value: toml::Value) -> Result<()> {
    let mut node = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let table = node
            .as_table_mut()
            .with_context(|| format!("--set {key}: `{}` is not a table", parts[..i].join(".")))?;
        if i + 1 == parts.len() {
            table.insert(part.to_string(), value);
            return Ok(());
        }
        node = table
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    bail!("--set: empty key")
}

fn seed_of(value: &impl Serialize) -> u64 {
    toml::Value::try_from(value)
        .ok()
        .and_then(|v| v.get("seed").and_then(|s| s.as_integer()))
        .unwrap_or(0) as u64
}

fn run_experiment<C, S>(
    args: &ExperimentArgs,
    name: &str,
    run: impl FnOnce(&C, &RunContext) -> Result<S, ::feeder::FeederError>,
    report: impl FnOnce(&S) -> String,
) -> Result<()>
where
    C: Serialize + DeserializeOwned + Default,
{
    let cfg: C = resolve_config(args)?;
    if args.print_config {
        print!("{}", toml::to_string(&cfg)?);
        return Ok(());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("results").join(name));
    let backend = args.backend.unwrap_or(BackendKind::Native);
    if args.tcls.is_some() && backend == BackendKind::Fmu {
        bail!("--tcls is for the native backend; the FMU backend takes its number of TCLs from the FMU (export one with --param n=...)");
    }
    let (factory, simulator) = feeder_model(
        backend,
        args.fmu.as_deref(),
        args.tcls.map_or(20, |n| n as usize),
        args.quiet,
        &args.isolation,
    )?;
    let bars = Bars::new();
    let ctx = RunContext {
        factory: factory.as_ref(),
        simulator,
        threads: args.threads,
        out_dir: Some(&out),
        mode: args.run_dir.mode(),
        force: args.run_dir.force,
        progress: if args.quiet { &Quiet } else { &bars },
    };
    let summary = run(&cfg, &ctx).with_context(|| format!("{name} on the {backend} backend"))?;
    if !args.quiet {
        println!("{}", report(&summary));
        println!(
            "seed {}; outputs in {} (config.toml, episodes.csv, summary.json, figures)",
            seed_of(&cfg),
            out.display()
        );
    }
    Ok(())
}

/// `--env FILE`: the environment file with `--set`/`--seed` applied, run
/// on its model (or `--fmu`).
fn run_env_experiment<S>(
    args: &ExperimentArgs,
    env_path: &Path,
    name: &str,
    run: impl FnOnce(&agent::EnvSpec, &RunContext) -> Result<S, agent::AgentError>,
    report: impl FnOnce(&S) -> String,
) -> Result<()> {
    let (_, typed) = crate::env_cmd::load(env_path)?;
    let mut spec: agent::EnvSpec = apply_overrides(toml::Value::try_from(typed)?, args)?;
    if let Some(i) = args.interface {
        spec.interface = Some(match i {
            crate::InterfaceArg::Me => agent::FmuInterface::Me,
            crate::InterfaceArg::Cs => agent::FmuInterface::Cs,
        });
    }
    if args.print_config {
        print!("{}", toml::to_string(&spec)?);
        return Ok(());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("results").join(name));
    let model = crate::env_cmd::resolve_model(
        env_path,
        &spec,
        args.fmu.as_deref(),
        args.backend,
        args.quiet,
        &args.isolation,
    )?;
    let vars = model.variables();
    let problems = agent::check::check(&spec, &vars);
    if !problems.is_empty() {
        let list: Vec<String> = problems.iter().map(|p| format!("  {p}")).collect();
        bail!(
            "{}: {} problem(s) against {} (see `tclrl env check`):\n{}",
            env_path.display(),
            problems.len(),
            model.describe(),
            list.join("\n")
        );
    }
    let described = model.describe();
    let simulator = model.identity()?;
    let factory = model.into_factory();
    let bars = Bars::new();
    let ctx = RunContext {
        factory: factory.as_ref(),
        simulator,
        threads: args.threads,
        out_dir: Some(&out),
        mode: args.run_dir.mode(),
        force: args.run_dir.force,
        progress: if args.quiet { &Quiet } else { &bars },
    };
    let summary = run(&spec, &ctx)
        .with_context(|| format!("{name} of {} on {described}", env_path.display()))?;
    if !args.quiet {
        println!("{}", report(&summary));
        println!(
            "seed {}; outputs in {} (config.toml, episodes.csv, summary.json, figures)",
            spec.seed,
            out.display()
        );
    }
    Ok(())
}

fn join(values: &[f64]) -> String {
    values
        .iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn sweep_report(s: &agent::SweepSummary) -> String {
    let mut text = format!(
        "{} of {} ({} episodes, {:.2} s, reset strategy {})\n{:>10} {:>10} {:>10} {:>10}   ({})\n",
        s.label,
        s.model,
        s.episodes,
        s.wall_time_s,
        s.reset_strategy,
        "action",
        "median",
        "mean",
        "std",
        s.metric_name
    );
    for k in &s.per_k {
        let a: Vec<String> = k.action.iter().map(|x| x.to_string()).collect();
        text += &format!(
            "{:>10} {:>10.5} {:>10.5} {:>10.5}\n",
            a.join(","),
            k.stats.median,
            k.stats.mean,
            k.stats.std
        );
    }
    if let Some(e) = &s.evaluation {
        text += &format!(
            "best constant action = {} (median on fresh episodes {:.5})\n",
            join(&s.best_action),
            e.stats.median
        );
    }
    text
}

pub fn baseline(args: &ExperimentArgs) -> Result<()> {
    match &args.env {
        Some(e) => run_env_experiment(args, e, "baseline", agent::run_baseline_env, sweep_report),
        None => run_experiment(args, "baseline", ::feeder::run_baseline, sweep_report),
    }
}

pub fn sweep(args: &ExperimentArgs) -> Result<()> {
    match &args.env {
        Some(e) => run_env_experiment(args, e, "sweep", agent::run_sweep_env, sweep_report),
        None => run_experiment(args, "sweep", ::feeder::run_sweep, sweep_report),
    }
}

pub fn train(args: &ExperimentArgs) -> Result<()> {
    match &args.env {
        Some(e) => run_env_experiment(args, e, "train", agent::run_train_env, train_report),
        None => run_experiment(args, "train", ::feeder::run_train, train_report),
    }
}

fn train_report(s: &agent::TrainSummary) -> String {
    {
        let mut text = format!(
            "Q-learning on {}: {} repeats, {} episodes in {:.2} s (reset strategy {})\ntest {}: median {:.5} mean {:.5} std {:.5}\n",
            s.model,
            s.repeats.len(),
            s.episodes,
            s.wall_time_s,
            s.reset_strategy,
            s.metric_name,
            s.test.median,
            s.test.mean,
            s.test.std
        );
        if let Some(b) = &s.baseline {
            text += &format!("baseline action test median {:.5}\n", b.median);
        }
        if let Some(c) = &s.competing {
            text += &format!(
                "competing approach: best constant action = {}, test median {:.5}\n",
                join(&c.best_action),
                c.test.median
            );
        }
        if let Some(r) = s.ratio_to_competing {
            text += &format!("ratio RL / best constant action (medians): {r:.3}\n");
        }
        if let Some(l) = length_report(s) {
            text += &l;
        }
        text
    }
}

/// Steps of the first and last 20 % of training episodes (mean over repeats).
fn length_report(s: &agent::TrainSummary) -> Option<String> {
    let n = s.mean_train_steps.len();
    let k = n / 5;
    if k == 0 {
        return None;
    }
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let first = mean(&s.mean_train_steps[..k]);
    let last = mean(&s.mean_train_steps[n - k..]);
    Some(format!(
        "episode length: first 20 % of training {first:.1} steps, last 20 % {last:.1} ({:.2}x)\n",
        last / first
    ))
}

pub fn reproduce(args: &ReproduceArgs) -> Result<()> {
    let (factory, simulator) = feeder_model(
        args.backend,
        args.fmu.as_deref(),
        ::feeder::PAPER_TCLS,
        args.quiet,
        &args.isolation,
    )?;
    let bars = Bars::new();
    let opts = paper::ReproduceOptions {
        quick: args.quick,
        seed: args.seed,
        threads: args.threads,
        out_dir: args.out.clone(),
        backend: args.backend.to_string(),
        mode: args.run_dir.mode(),
        force: args.run_dir.force,
        simulator,
    };
    let progress: &dyn Progress = if args.quiet { &Quiet } else { &bars };
    let summary = paper::reproduce(&opts, factory.as_ref(), progress)
        .with_context(|| format!("reproducing the paper on the {} backend", args.backend))?;
    if !args.quiet {
        println!(
            "report: {} ({:.1} s)",
            args.out.join("report.md").display(),
            summary.total_wall_time_s
        );
    }
    Ok(())
}

/// `tclrl sensitivity`: always on the native model (two of the variants,
/// `u` re-drawn during a run and the tap changer, exist only there).
pub fn sensitivity(args: &SensitivityArgs) -> Result<()> {
    let n_tcl = ::feeder::PAPER_TCLS;
    let factory =
        move || -> Result<Box<dyn Simulator>, SimError> { Ok(Box::new(NativeFeeder::new(n_tcl))) };
    let bars = Bars::new();
    let opts = paper::SensitivityOptions {
        quick: args.quick,
        seed: args.seed,
        threads: args.threads,
        out_dir: args.out.clone(),
        backend: BackendKind::Native.to_string(),
        mode: args.run_dir.mode(),
        force: args.run_dir.force,
        simulator: env_model::native_identity(n_tcl),
    };
    let progress: &dyn Progress = if args.quiet { &Quiet } else { &bars };
    let summary = paper::sensitivity(&opts, &factory, progress)
        .context("the sensitivity study on the native backend")?;
    if !args.quiet {
        println!(
            "report: {} ({:.1} s)",
            args.out.join("sensitivity.md").display(),
            summary.total_wall_time_s
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_values_are_parsed_as_toml_with_strings_as_fallback() {
        assert_eq!(parse_toml_value("5"), toml::Value::Integer(5));
        assert_eq!(parse_toml_value("0.5"), toml::Value::Float(0.5));
        assert_eq!(parse_toml_value("false"), toml::Value::Boolean(false));
        assert_eq!(
            parse_toml_value("deterministic"),
            toml::Value::String("deterministic".into())
        );
    }

    #[test]
    fn dotted_keys_reach_nested_tables() {
        let mut v = toml::Value::try_from(::feeder::TrainConfig::default()).unwrap();
        set_dotted(&mut v, "env.dt", toml::Value::Float(5.0)).unwrap();
        set_dotted(&mut v, "competing.enabled", toml::Value::Boolean(false)).unwrap();
        let cfg: ::feeder::TrainConfig = toml::from_str(&toml::to_string(&v).unwrap()).unwrap();
        assert_eq!(cfg.env.dt, 5.0);
        assert!(!cfg.competing.enabled);
    }
}
