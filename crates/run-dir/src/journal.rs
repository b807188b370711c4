//! [`Journal`]: many small partial results of one run, one JSON line each,
//! appended as they are finished.
//!
//! A resumed run must reuse exactly what the interrupted one finished, no
//! more (a torn line), nothing of another run (another digest) and nothing
//! edited since. The file is `{"fingerprint":"<digest>"}` then one
//! `{"k":<key>,"v":<value>,"h":"<hash>"}` line per entry, the hash a SHA-256
//! of digest, key and value; reading stops at the first line that does not
//! parse, which can only be the last one a killed process was writing, and
//! skips (and counts) lines whose hash does not match. Appends go through a
//! buffer flushed at least every [`FLUSH_INTERVAL`] and whenever the journal
//! is flushed or dropped, so a run that fails with an error keeps every
//! entry, and one killed outright loses at most the last fraction of a
//! second.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use serde_json::value::RawValue;

use crate::{content_hash, io_err, RunDirError};

/// Longest time an appended entry waits in the buffer.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(100);

#[derive(Serialize, Deserialize)]
struct Header {
    fingerprint: String,
}

#[derive(Serialize, Deserialize)]
struct Line<'a> {
    k: u64,
    #[serde(borrow)]
    v: &'a RawValue,
    #[serde(default)]
    h: Option<String>,
}

fn line_hash(digest: &str, k: u64, v: &RawValue) -> String {
    content_hash(&[
        digest.as_bytes(),
        k.to_string().as_bytes(),
        v.get().as_bytes(),
    ])
}

/// Whether `line` is a journal's header line (whichever run's).
pub(crate) fn is_header(line: &str) -> bool {
    serde_json::from_str::<Header>(line.trim_end()).is_ok()
}

struct Writer {
    out: BufWriter<File>,
    last_flush: Instant,
}

/// An append-only journal of one run's partial results, keyed by `u64`
/// (see the module docs). Shared by worker threads (`record` takes `&self`).
pub struct Journal<T> {
    path: PathBuf,
    digest: String,
    loaded: BTreeMap<u64, T>,
    rejected: usize,
    writer: Mutex<Writer>,
}

impl<T> std::fmt::Debug for Journal<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Journal")
            .field("path", &self.path)
            .field("reused", &self.loaded.len())
            .finish()
    }
}

fn header_line(digest: &str) -> Vec<u8> {
    let mut line = serde_json::to_vec(&Header {
        fingerprint: digest.to_string(),
    })
    .expect("a header always serialises");
    line.push(b'\n');
    line
}

/// The entries of `path` stored under `digest` (none if the file is missing,
/// not a regular file or another run's), up to the first line that does not
/// parse, and how many lines were skipped for a hash that does not match.
fn read_entries<T: DeserializeOwned>(
    path: &Path,
    digest: &str,
) -> Result<(BTreeMap<u64, T>, usize), RunDirError> {
    let mut entries = BTreeMap::new();
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_file() => {}
        Ok(_) => return Ok((entries, 0)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok((entries, 0)),
        Err(e) => return Err(io_err(path)(e)),
    }
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok((entries, 0)),
        Err(e) => return Err(io_err(path)(e)),
    };
    let mut lines = BufReader::new(file).lines();
    let ours = match lines.next() {
        Some(Ok(h)) => serde_json::from_str::<Header>(&h).is_ok_and(|h| h.fingerprint == digest),
        _ => false,
    };
    let mut rejected = 0;
    if !ours {
        return Ok((entries, rejected));
    }
    for line in lines {
        let Ok(line) = line else { break };
        let Ok(e) = serde_json::from_str::<Line>(&line) else {
            break;
        };
        if e.h.as_deref() != Some(&line_hash(digest, e.k, e.v)) {
            rejected += 1;
            continue;
        }
        match serde_json::from_str::<T>(e.v.get()) {
            Ok(v) => {
                entries.insert(e.k, v);
            }
            Err(_) => rejected += 1,
        }
    }
    Ok((entries, rejected))
}

impl<T: Serialize + DeserializeOwned> Journal<T> {
    /// Open `path` for the run of `digest`; see [`crate::RunDir::journal`].
    pub(crate) fn open(path: &Path, digest: &str, reuse: bool) -> Result<Journal<T>, RunDirError> {
        let (loaded, rejected) = if reuse {
            read_entries(path, digest)?
        } else {
            (BTreeMap::new(), 0)
        };
        // Rewrite the file with exactly what is kept (a torn tail or another
        // run's entries must not stay in front of new appends).
        let mut bytes = header_line(digest);
        for (k, v) in &loaded {
            append_line(&mut bytes, digest, *k, v, path)?;
        }
        outfile::write_atomic(path, &bytes)?;
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(io_err(path))?;
        Ok(Journal {
            path: path.to_path_buf(),
            digest: digest.to_string(),
            loaded,
            rejected,
            writer: Mutex::new(Writer {
                out: BufWriter::new(file),
                last_flush: Instant::now(),
            }),
        })
    }

    /// The entry `key` left by the interrupted run being resumed.
    pub fn get(&self, key: u64) -> Option<&T> {
        self.loaded.get(&key)
    }

    /// How many entries were reused.
    pub fn reused(&self) -> usize {
        self.loaded.len()
    }

    /// How many entries were not reused because they changed since they
    /// were written (their hash does not match).
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// Append one entry (flushed within [`FLUSH_INTERVAL`]).
    pub fn record(&self, key: u64, value: &T) -> Result<(), RunDirError> {
        let mut line = Vec::with_capacity(64);
        append_line(&mut line, &self.digest, key, value, &self.path)?;
        let mut w = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        w.out.write_all(&line).map_err(io_err(&self.path))?;
        if w.last_flush.elapsed() >= FLUSH_INTERVAL {
            w.out.flush().map_err(io_err(&self.path))?;
            w.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Write out everything appended so far.
    pub fn flush(&self) -> Result<(), RunDirError> {
        let mut w = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        w.out.flush().map_err(io_err(&self.path))?;
        w.last_flush = Instant::now();
        Ok(())
    }
}

fn append_line<T: Serialize>(
    buf: &mut Vec<u8>,
    digest: &str,
    k: u64,
    v: &T,
    path: &Path,
) -> Result<(), RunDirError> {
    let format = |e: serde_json::Error| RunDirError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let v = serde_json::value::to_raw_value(v).map_err(format)?;
    let line = Line {
        k,
        h: Some(line_hash(digest, k, &v)),
        v: &v,
    };
    serde_json::to_writer(&mut *buf, &line).map_err(format)?;
    buf.push(b'\n');
    Ok(())
}

impl<T> Drop for Journal<T> {
    fn drop(&mut self) {
        let w = self.writer.get_mut().unwrap_or_else(|p| p.into_inner());
        let _ = w.out.flush();
    }
}

#[cfg(test)]
mod tests {
    use crate::{Fingerprint, Mode, RunDir, SimulatorIdentity};

    fn fp(seed: u64) -> Fingerprint {
        Fingerprint {
            tool: "tclrl 0.1.0".into(),
            experiment: "sweep".into(),
            simulator: SimulatorIdentity::new("native-feeder"),
            config: format!("seed = {seed}\n"),
        }
    }

    #[test]
    fn entries_survive_a_reopen_only_when_resuming_the_same_run() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap();
        let j = run.journal::<Vec<f64>>("grid", false).unwrap();
        j.record(3, &vec![1.0, f64::MAX]).unwrap();
        j.record(0, &vec![0.1]).unwrap();
        drop(j);
        let again = run.journal::<Vec<f64>>("grid", true).unwrap();
        assert_eq!(again.reused(), 2);
        assert_eq!(again.get(3), Some(&vec![1.0, f64::MAX]));
        drop(again);
        let fresh = run.journal::<Vec<f64>>("grid", false).unwrap();
        assert_eq!(fresh.reused(), 0);
        drop(fresh);
        let after_fresh = run.journal::<Vec<f64>>("grid", true).unwrap();
        assert_eq!(
            after_fresh.reused(),
            0,
            "a fresh open forgets the old entries"
        );
    }

    #[test]
    fn a_torn_last_line_and_another_runs_journal_are_not_reused() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap();
        let j = run.journal::<u32>("grid", false).unwrap();
        for k in 0..3 {
            j.record(k, &(k as u32 * 10)).unwrap();
        }
        drop(j);
        let path = d.path().join("partial/grid.jsonl");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"k\":3,\"v\":3");
        std::fs::write(&path, &text).unwrap();
        let j = run.journal::<u32>("grid", true).unwrap();
        assert_eq!(j.reused(), 3);
        assert_eq!(j.get(3), None);
        j.record(3, &30).unwrap();
        drop(j);
        let j = run.journal::<u32>("grid", true).unwrap();
        assert_eq!(
            j.get(3),
            Some(&30),
            "appends after a torn tail are readable"
        );
        drop(j);
        drop(run);
        // The same file under another run's digest is ignored.
        let other = RunDir::open(d.path(), &fp(2), Mode::Overwrite).unwrap();
        std::fs::create_dir_all(d.path().join("partial")).unwrap();
        std::fs::write(&path, text).unwrap();
        assert_eq!(other.journal::<u32>("grid", true).unwrap().reused(), 0);
    }

    #[test]
    fn an_edited_line_is_not_reused_and_the_rest_are() {
        let d = tempfile::tempdir().unwrap();
        let run = RunDir::open(d.path(), &fp(1), Mode::Fresh).unwrap();
        let j = run.journal::<f64>("grid", false).unwrap();
        for k in 0..3 {
            j.record(k, &(k as f64 + 0.5)).unwrap();
        }
        drop(j);
        let path = d.path().join("partial/grid.jsonl");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("\"v\":1.5"), "{text}");
        std::fs::write(&path, text.replace("\"v\":1.5", "\"v\":0.001")).unwrap();
        let j = run.journal::<f64>("grid", true).unwrap();
        assert_eq!((j.reused(), j.rejected()), (2, 1));
        assert_eq!(j.get(1), None);
        assert_eq!(j.get(2), Some(&2.5));
    }
}
