//! One experiment's run: its context and, when it writes outputs, its
//! [`RunDir`] (fingerprint, lock, partial results), through which every
//! finished episode is kept for a resume.

use run_dir::{Fingerprint, Journal, Loaded, Mode, RunDir, TOOL};
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::AgentError;

use super::{ConfigFile, RunContext};

/// The run of one experiment (see the module docs).
pub(crate) struct Run<'a> {
    pub ctx: &'a RunContext<'a>,
    dir: Option<RunDir>,
}

impl<'a> Run<'a> {
    /// Open `ctx.out_dir` for `experiment` with `config` (refused when it
    /// holds another run, unless overwriting; a resume only of the same
    /// run) and write `config.toml`.
    pub fn open(
        ctx: &'a RunContext<'a>,
        experiment: &str,
        config: &dyn ConfigFile,
    ) -> Result<Run<'a>, AgentError> {
        let Some(out) = ctx.out_dir else {
            return Ok(Run { ctx, dir: None });
        };
        let text = config.config_text()?;
        let fingerprint = Fingerprint {
            tool: TOOL.to_string(),
            experiment: experiment.to_string(),
            simulator: ctx.simulator.clone(),
            config: text.clone(),
        };
        let dir = RunDir::open(out, &fingerprint, ctx.mode)?;
        dir.write(&out.join("config.toml"), text.as_bytes())?;
        let run = Run {
            ctx,
            dir: Some(dir),
        };
        for note in run.dir.iter().flat_map(|d| d.notes()) {
            run.note(note);
        }
        Ok(run)
    }

    /// The run directory, through which every output is written (none
    /// without an output directory).
    pub fn dir(&self) -> Option<&RunDir> {
        self.dir.as_ref()
    }

    /// Whether finished parts found in the directory are reused.
    pub fn resuming(&self) -> bool {
        self.dir.is_some() && self.ctx.mode == Mode::Resume
    }

    /// The journal `partial/<name>.jsonl` (none without an output directory).
    pub fn journal<T: Serialize + DeserializeOwned>(
        &self,
        name: &str,
    ) -> Result<Option<Journal<T>>, AgentError> {
        match &self.dir {
            None => Ok(None),
            Some(d) => {
                let j = d.journal(name, self.resuming())?;
                if j.rejected() > 0 {
                    self.note(&format!(
                        "{name}: {} episode(s) changed since they were written, recomputed",
                        j.rejected()
                    ));
                }
                if j.reused() > 0 {
                    self.note(&format!(
                        "{name}: {} finished episode(s) of the interrupted run reused",
                        j.reused()
                    ));
                }
                Ok(Some(j))
            }
        }
    }

    /// The partial result `name` of this very run, when resuming.
    pub fn load<T: DeserializeOwned>(&self, name: &str) -> Result<Option<T>, AgentError> {
        match &self.dir {
            Some(d) if self.resuming() => match d.load_partial(name)? {
                Loaded::Ours(v) => Ok(Some(v)),
                Loaded::Missing => Ok(None),
                Loaded::NotOurs(why) => {
                    self.note(&format!(
                        "{}/{name} {why}: not reused, recomputed",
                        run_dir::PARTIAL_DIR
                    ));
                    Ok(None)
                }
            },
            _ => Ok(None),
        }
    }

    /// Store the partial result `name` (nothing without an output directory).
    pub fn store<T: Serialize>(&self, name: &str, value: &T) -> Result<(), AgentError> {
        match &self.dir {
            Some(d) => Ok(d.store_partial(name, value)?),
            None => Ok(()),
        }
    }

    /// Remove the partial result `name`.
    pub fn remove(&self, name: &str) -> Result<(), AgentError> {
        match &self.dir {
            Some(d) => Ok(d.remove_partial(name)?),
            None => Ok(()),
        }
    }

    /// Tell the user something (prefixed with the output directory).
    pub fn note(&self, message: &str) {
        match self.ctx.out_dir {
            Some(d) => self
                .ctx
                .progress
                .note(&format!("{}: {message}", d.display())),
            None => self.ctx.progress.note(message),
        }
    }

    /// Load `name` when resuming, else compute it and store it.
    pub fn load_or_compute<T, F>(&self, name: &str, compute: F) -> Result<(T, bool), AgentError>
    where
        T: Serialize + DeserializeOwned,
        F: FnOnce() -> Result<T, AgentError>,
    {
        if let Some(v) = self.load(name)? {
            return Ok((v, true));
        }
        let value = compute()?;
        self.store(name, &value)?;
        Ok((value, false))
    }
}
