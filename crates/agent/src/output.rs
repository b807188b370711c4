//! Output files, all written atomically through the `outfile` crate: a
//! temporary file in the same directory, flushed and synced, then renamed
//! over the target. A run that stops halfway leaves at most a hidden
//! `.<name>.tmp-*` file, never a truncated file under the real name; special
//! files (devices, FIFOs) are refused, never replaced. An experiment's files
//! go through its run directory ([`Outputs`] of a `run_dir::RunDir`), which
//! records each, so that a later `--overwrite` removes exactly those.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::AgentError;

/// Write `bytes` to `path` atomically (see the `outfile` crate: temporary
/// sibling + rename, regular files only).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AgentError> {
    Ok(outfile::write_atomic(path, bytes)?)
}

/// Where output files go: a run directory, which records each in its
/// manifest, or plain [`Files`] (outputs outside any run directory).
pub trait Outputs: Sync {
    /// Write `bytes` to `path` atomically.
    fn write(&self, path: &Path, bytes: &[u8]) -> Result<(), AgentError>;
    /// Write `path` atomically by a writer that insists on a path of its
    /// own: `fill` writes the temporary it is given, completely.
    fn write_via(
        &self,
        path: &Path,
        fill: &mut dyn FnMut(&Path) -> Result<(), AgentError>,
    ) -> Result<(), AgentError>;
}

/// Plain output files (atomic, regular files only), recorded nowhere.
#[derive(Debug, Clone, Copy, Default)]
pub struct Files;

impl Outputs for Files {
    fn write(&self, path: &Path, bytes: &[u8]) -> Result<(), AgentError> {
        write_atomic(path, bytes)
    }
    fn write_via(
        &self,
        path: &Path,
        fill: &mut dyn FnMut(&Path) -> Result<(), AgentError>,
    ) -> Result<(), AgentError> {
        // An error drops `file`, which removes the temporary.
        let file = outfile::AtomicFile::create(path)?;
        fill(file.temp_path())?;
        Ok(file.commit()?)
    }
}

impl Outputs for run_dir::RunDir {
    fn write(&self, path: &Path, bytes: &[u8]) -> Result<(), AgentError> {
        Ok(run_dir::RunDir::write(self, path, bytes)?)
    }
    fn write_via(
        &self,
        path: &Path,
        fill: &mut dyn FnMut(&Path) -> Result<(), AgentError>,
    ) -> Result<(), AgentError> {
        let file = self.create(path)?;
        fill(file.temp_path())?;
        Ok(file.commit()?)
    }
}

/// Serialise rows as CSV (header from the field names) and write atomically.
pub fn write_csv<T: Serialize>(
    out: &dyn Outputs,
    path: &Path,
    rows: &[T],
) -> Result<(), AgentError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(|e| AgentError::format(path, e))?;
    }
    let bytes = w.into_inner().map_err(|e| AgentError::format(path, e))?;
    out.write(path, &bytes)
}

/// Write a table with a dynamic header (e.g. one column per action).
pub fn write_csv_records(
    out: &dyn Outputs,
    path: &Path,
    header: &[String],
    rows: &[Vec<String>],
) -> Result<(), AgentError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(header)
        .map_err(|e| AgentError::format(path, e))?;
    for r in rows {
        w.write_record(r).map_err(|e| AgentError::format(path, e))?;
    }
    let bytes = w.into_inner().map_err(|e| AgentError::format(path, e))?;
    out.write(path, &bytes)
}

/// Read rows written by [`write_csv`].
pub fn read_csv<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, AgentError> {
    let mut r = csv::Reader::from_path(path).map_err(|e| AgentError::format(path, e))?;
    r.deserialize()
        .collect::<Result<Vec<T>, _>>()
        .map_err(|e| AgentError::format(path, e))
}

pub fn write_json<T: Serialize>(
    out: &dyn Outputs,
    path: &Path,
    value: &T,
) -> Result<(), AgentError> {
    let mut s = serde_json::to_string_pretty(value).map_err(|e| AgentError::format(path, e))?;
    s.push('\n');
    out.write(path, s.as_bytes())
}

pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, AgentError> {
    let s = std::fs::read_to_string(path).map_err(|e| AgentError::io(path, e))?;
    serde_json::from_str(&s).map_err(|e| AgentError::format(path, e))
}

/// TOML text of a config (what `config.toml` holds).
pub fn to_toml<T: Serialize>(value: &T) -> Result<String, AgentError> {
    toml::to_string(value).map_err(|e| AgentError::format(Path::new("config.toml"), e))
}

/// One row of `episodes.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Training repeat (0 for experiments without repeats).
    pub repeat: usize,
    /// `baseline`, `sweep`, `select`, `evaluate`, `history`, `train` or `test`.
    pub phase: String,
    /// Episode index within (repeat, phase[, k]).
    pub episode: usize,
    /// Episode MSE of (APL - RPL).
    pub mse: f64,
    /// Control steps taken (`length / dt` unless terminated early).
    pub steps: usize,
    /// Seed of the episode's stochastic initialisation.
    pub seed: u64,
    /// Constant gain, for constant-k phases; empty for Q-learning phases.
    pub k: Option<f64>,
    /// Ended early by overshoot (`APL > RPL + 1`).
    pub terminated: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write_json(&Files, &p, &vec![1, 2, 3]).unwrap();
        write_json(&Files, &p, &vec![4]).unwrap();
        let back: Vec<i32> = read_json(&p).unwrap();
        assert_eq!(back, vec![4]);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, vec!["a.json".to_string()]);
    }

    #[test]
    fn failed_write_leaves_neither_target_nor_temp() {
        let dir = tempfile::tempdir().unwrap();
        // The target is a non-empty directory: rename must fail.
        let p = dir.path().join("out.csv");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("keep"), b"x").unwrap();
        assert!(write_atomic(&p, b"data").is_err());
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, vec!["out.csv".to_string()]);
        assert!(p.is_dir());
    }

    #[test]
    fn episode_records_round_trip_through_csv() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("episodes.csv");
        let rows = vec![
            EpisodeRecord {
                repeat: 0,
                phase: "sweep".into(),
                episode: 1,
                mse: 0.1 + 0.2,
                steps: 200,
                seed: u64::MAX,
                k: Some(0.5),
                terminated: false,
            },
            EpisodeRecord {
                repeat: 2,
                phase: "test".into(),
                episode: 0,
                mse: 1e-17,
                steps: 3,
                seed: 7,
                k: None,
                terminated: true,
            },
        ];
        write_csv(&Files, &p, &rows).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.starts_with("repeat,phase,episode,mse,steps,seed,k,terminated\n"));
        assert_eq!(read_csv::<EpisodeRecord>(&p).unwrap(), rows);
    }
}
