//! `--isolate`, `--in-process`, `--step-timeout`: the flags of env-model's
//! isolation policy (whether an FMU runs in a worker process of its own).

use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use env_model::{Isolate, IsolationPolicy};
use fmu_worker::{IsolationOptions, WorkerCommand};

/// The hidden subcommand with which `tclrl` serves as its own worker.
pub const WORKER_SUBCOMMAND: &str = "__fmu-worker";

#[derive(Args, Clone, Debug, Default)]
pub struct IsolationArgs {
    /// Run each FMU instance in a worker process of its own: a crash, an
    /// exit or a hang of the FMU becomes an error naming the FMU, the FMI
    /// call, the time and its last messages, and an experiment keeps its
    /// finished episodes for --resume. The default for FMUs not exported
    /// by tclrl (see README, Security).
    #[arg(long, conflicts_with = "in_process")]
    pub isolate: bool,
    /// Run the FMU in this process even when it is not one of tclrl's.
    #[arg(long)]
    pub in_process: bool,
    /// With isolation, the longest time one exchange with the FMU (a step,
    /// an initialisation, a reset) may take; past it the worker is killed
    /// and the run fails naming the call. Implies --isolate.
    #[arg(long, value_name = "SECONDS", conflicts_with = "in_process")]
    pub step_timeout: Option<f64>,
}

impl IsolationArgs {
    /// Whether any of the flags was given.
    pub fn given(&self) -> bool {
        self.isolate || self.in_process || self.step_timeout.is_some()
    }

    /// The policy of the flags: isolated when asked for (`--isolate`,
    /// `--step-timeout`), never with `--in-process`, else by default for
    /// FMUs that are not ours; workers are this executable.
    pub fn policy(&self) -> Result<IsolationPolicy> {
        let step_timeout = match self.step_timeout {
            None => None,
            Some(s) if s > 0.0 && s.is_finite() => Some(
                Duration::try_from_secs_f64(s).with_context(|| format!("--step-timeout {s}"))?,
            ),
            Some(s) => bail!("--step-timeout needs a number of seconds > 0, not {s}"),
        };
        let isolate = if self.isolate || step_timeout.is_some() {
            Isolate::Always
        } else if self.in_process {
            Isolate::Never
        } else {
            Isolate::Foreign
        };
        let worker = WorkerCommand::this_executable(&[WORKER_SUBCOMMAND])
            .context("finding the tclrl executable to run FMU workers")?;
        Ok(IsolationPolicy {
            isolate,
            step_timeout,
            worker: Some(worker),
        })
    }

    /// Isolation for the FMU described by `md` (see [`Self::policy`]), or
    /// `None` to run it in process.
    pub fn decide(&self, md: &fmi2::ModelDescription) -> Result<Option<IsolationOptions>> {
        Ok(self.policy()?.decide(md, &crate::cache::unpack_dir())?)
    }
}
