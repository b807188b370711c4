//! Whether an FMU runs in worker processes of its own (crash isolation,
//! the `fmu-worker` crate): asked for, refused, or by default for FMUs
//! that tclrl's exporter did not make.

use std::path::Path;
use std::time::Duration;

use fmu_worker::{IsolationOptions, WorkerCommand};

use crate::ModelError;

/// When FMUs are isolated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Isolate {
    /// FMUs whose `generationTool` is not tclrl's exporter (any FMU can
    /// claim it, so this guards against accidents, not malice).
    #[default]
    Foreign,
    Always,
    Never,
}

/// How a front end isolates FMUs: when, and how to start a worker.
#[derive(Debug, Clone, Default)]
pub struct IsolationPolicy {
    pub isolate: Isolate,
    /// Longest time one exchange with a worker may take.
    pub step_timeout: Option<Duration>,
    /// How to start a worker (the CLI: itself, `tclrl __fmu-worker`; the
    /// Python module: `python -m tclrl._worker`). `None`: no worker can be
    /// started, so an FMU to isolate is an error.
    pub worker: Option<WorkerCommand>,
}

/// Whether `md` was exported by tclrl's own exporter (its generationTool).
pub fn is_ours(md: &fmi2::ModelDescription) -> bool {
    md.generation_tool
        .as_deref()
        .is_some_and(|t| t.starts_with("tclrl "))
}

impl IsolationPolicy {
    /// No isolation.
    pub fn in_process() -> Self {
        IsolationPolicy {
            isolate: Isolate::Never,
            ..IsolationPolicy::default()
        }
    }

    /// Every FMU isolated in workers of `worker` (or of `$TCLRL_FMU_WORKER`
    /// when set), no timeout.
    pub fn always(worker: WorkerCommand) -> Self {
        let worker = match std::env::var_os(WorkerCommand::ENV).filter(|p| !p.is_empty()) {
            Some(p) => WorkerCommand::binary(p),
            None => worker,
        };
        IsolationPolicy {
            isolate: Isolate::Always,
            step_timeout: None,
            worker: Some(worker),
        }
    }

    /// How to isolate the FMU described by `md` (workers opening it through
    /// the unpack cache at `unpack_cache`), or `None` to run it in process.
    pub fn decide(
        &self,
        md: &fmi2::ModelDescription,
        unpack_cache: &Path,
    ) -> Result<Option<IsolationOptions>, ModelError> {
        let isolate = match self.isolate {
            Isolate::Always => true,
            Isolate::Never => false,
            Isolate::Foreign => !is_ours(md),
        };
        if !isolate {
            return Ok(None);
        }
        let command = self.worker.clone().ok_or(ModelError::NoWorker)?;
        Ok(Some(IsolationOptions {
            command,
            step_timeout: self.step_timeout,
            unpack_cache: Some(unpack_cache.to_path_buf()),
            forward_output: true,
        }))
    }
}
