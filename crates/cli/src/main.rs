//! `tclrl`: thin command-line glue over the workspace's libraries.

mod cache;
mod env_cmd;
mod experiments;
mod export;
mod fmu_cmd;
mod isolation;
mod run_size;
mod simulate;

use anyhow::Result;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "tclrl",
    version,
    about = "FMI 2.0 co-simulation harness and the TCL Q-learning study"
)]
struct Cli {
    /// More log output (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Export a Modelica model to an FMI 2.0 FMU (Co-Simulation and Model Exchange).
    Export(export::ExportArgs),
    /// Inspect or simulate any FMI 2.0 FMU (Co-Simulation or Model Exchange).
    #[command(subcommand)]
    Fmu(fmu_cmd::FmuCommand),
    /// Simulate the feeder on the native or the FMU backend.
    Simulate(simulate::SimulateArgs),
    /// Constant-action baseline (the uncontrolled feeder, k = 0) over M episodes.
    Baseline(experiments::ExperimentArgs),
    /// Constant actions (k for the feeder) over a list of values, M episodes each.
    Sweep(experiments::ExperimentArgs),
    /// Q-learning: R repeats of E training + T greedy test episodes.
    Train(experiments::ExperimentArgs),
    /// The paper end to end: export, every experiment, report.md.
    Reproduce(experiments::ReproduceArgs),
    /// How much our modelling choices matter: Tables 1-2 and the main
    /// Q-learning case under variants of them (native backend), sensitivity.md.
    Sensitivity(experiments::SensitivityArgs),
    /// Environment files: a commented template, and checks against a model.
    #[command(subcommand)]
    Env(env_cmd::EnvCommand),
    /// The cache of unpacked and exported FMUs: dir, list, clean.
    #[command(subcommand)]
    Cache(cache::CacheCommand),
}

fn main() -> std::process::ExitCode {
    // `tclrl __fmu-worker SOCKET`: this executable as an FMU isolation
    // worker (started by tclrl itself, see the fmu-worker crate).
    let mut args = std::env::args_os().skip(1);
    if args
        .next()
        .is_some_and(|a| a == isolation::WORKER_SUBCOMMAND)
    {
        return fmu_worker::worker_main(args);
    }
    let cli = parse_cli();
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    let mut logger =
        env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(level));
    logger.format_timestamp(None);
    if matches!(&cli.command, Command::Fmu(cmd) if cmd.shows_fmu_messages()) && cli.verbose < 2 {
        // `fmu simulate --debug-logging`: the FMU's messages (target
        // fmi2::fmu, info and above) on stderr.
        logger.filter_module("fmi2::fmu", log::LevelFilter::Info);
    }
    logger.init();
    match run(cli.command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_text::chain(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The command line, every option that takes a value accepting one that
/// looks like a negative number (`--step -0.1`): the command's own check
/// then says what is wrong with it ("--step must be a positive number, got
/// -0.1") instead of clap's "unexpected argument '-0' found".
fn parse_cli() -> Cli {
    fn negative_numbers_as_values(cmd: clap::Command) -> clap::Command {
        cmd.mut_args(|a| {
            if !a.get_action().takes_values() {
                a
            } else if a.get_value_parser().type_id() == std::any::TypeId::of::<f64>() {
                // clap's negative numbers leave out `-1e-6`: a real number
                // option takes whatever follows it, and parses it.
                a.allow_hyphen_values(true)
            } else {
                a.allow_negative_numbers(true)
            }
        })
        .mut_subcommands(negative_numbers_as_values)
    }
    let matches = negative_numbers_as_values(Cli::command()).get_matches();
    Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Export(args) => export::export(&args),
        Command::Fmu(cmd) => fmu_cmd::run(cmd),
        Command::Simulate(args) => simulate::run(&args),
        Command::Baseline(args) => experiments::baseline(&args),
        Command::Sweep(args) => experiments::sweep(&args),
        Command::Train(args) => experiments::train(&args),
        Command::Reproduce(args) => experiments::reproduce(&args),
        Command::Sensitivity(args) => experiments::sensitivity(&args),
        Command::Env(cmd) => env_cmd::run(cmd),
        Command::Cache(cmd) => cache::run(cmd),
    }
}

/// A finite, strictly positive number (false for NaN).
pub(crate) fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// `--interface me|cs`: which FMI interface of an FMU to drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum InterfaceArg {
    /// Model Exchange: tclrl's integrator steps the model's equations.
    Me,
    /// Co-Simulation: the FMU's own solver steps it.
    Cs,
}

impl InterfaceArg {
    pub(crate) fn interface(self) -> fmi2::Interface {
        match self {
            InterfaceArg::Me => fmi2::Interface::ModelExchange,
            InterfaceArg::Cs => fmi2::Interface::CoSimulation,
        }
    }
}

/// Parse `NAME=VALUE`.
pub(crate) fn parse_assignment(s: &str) -> Result<(String, String), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("expected NAME=VALUE, got `{s}`"))?;
    if name.trim().is_empty() {
        return Err(format!("empty name in `{s}`"));
    }
    Ok((name.trim().to_string(), value.trim().to_string()))
}
