//! `tclrl fmu info | simulate | validate`: any FMI 2.0 FMU (Co-Simulation
//! or Model Exchange).

mod info;
mod simulate;
mod validate;

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;

pub use simulate::FmuSimulateArgs;

#[derive(Subcommand)]
pub enum FmuCommand {
    /// Describe an FMU: version, kind, generator, platforms, variables.
    /// Reads the archive only; the FMU's code is not loaded.
    Info {
        /// The FMU file.
        fmu: PathBuf,
    },
    /// Step an FMU with fixed communication steps and write its outputs.
    Simulate(Box<FmuSimulateArgs>),
    /// Check an FMU against the FMI 2.0 rules (like fmpy's validate_fmu):
    /// one line per problem with its line in modelDescription.xml. Reads
    /// the archive only, unless --run.
    Validate {
        /// The FMU file.
        fmu: PathBuf,
        /// Also load the FMU and run one instance through its life cycle
        /// (instantiate, initialise, a few steps, reset, initialise again,
        /// a step, terminate, free), printing each call's status. Runs the
        /// FMU's code.
        #[arg(long)]
        run: bool,
        /// Communication steps of the --run cycle before the reset.
        #[arg(long, default_value_t = 3, requires = "run")]
        steps: u64,
        /// How --run runs the FMU: in a worker process (the default for
        /// FMUs not exported by tclrl), as `fmu simulate` does.
        #[command(flatten)]
        isolation: crate::isolation::IsolationArgs,
    },
}

impl FmuCommand {
    /// Whether the FMU's own log messages should be shown (`--debug-logging`).
    pub fn shows_fmu_messages(&self) -> bool {
        matches!(self, FmuCommand::Simulate(args) if args.debug_logging.is_some())
    }
}

pub fn run(cmd: FmuCommand) -> Result<()> {
    match cmd {
        FmuCommand::Info { fmu } => {
            let archive = fmi2::FmuArchive::read(&fmu)
                .with_context(|| format!("reading {}", fmu.display()))?;
            print!("{}", info::info(&archive));
            for p in archive.warnings() {
                eprintln!("warning: {}", env_model::warnings::located(&fmu, p));
            }
            Ok(())
        }
        FmuCommand::Simulate(args) => simulate::run(&args),
        FmuCommand::Validate {
            fmu,
            run,
            steps,
            isolation,
        } => validate::run(&fmu, run, steps, &isolation),
    }
}
