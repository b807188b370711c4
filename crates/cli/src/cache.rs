//! The user cache (`$TCLRL_CACHE_DIR`, else `$XDG_CACHE_HOME/tclrl`, else
//! `~/.cache/tclrl`): unpacked FMUs (`unpacked/`, one directory per
//! archive's SHA-256, see `fmi2::unpack_cache`), FMUs exported from
//! Modelica sources (`fmus/`: environment files' models, and the feeder of
//! an installed `tclrl` run outside the project), the feeder source built
//! into the binary (`sources/`, see `env_model::embedded_feeder_fmu`); and `tclrl cache dir|clean`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;

#[derive(Subcommand)]
pub enum CacheCommand {
    /// Print the cache directory.
    Dir,
    /// Remove everything cached that no running tclrl is using: unpacked
    /// FMUs, exported FMUs.
    Clean,
}

/// The cache directory (see the module docs; the same as the Python
/// module's).
pub fn cache_dir() -> PathBuf {
    env_model::cache_dir()
}

/// Where FMUs are unpacked.
pub fn unpack_dir() -> PathBuf {
    cache_dir().join("unpacked")
}

/// How every FMU is opened: through the unpack cache.
pub fn open_options() -> fmi2::OpenOptions {
    fmi2::OpenOptions {
        unpack_cache: Some(unpack_dir()),
        ..fmi2::OpenOptions::default()
    }
}

/// Open an FMU (loading its code) through the unpack cache.
pub fn open_fmu(path: &Path) -> Result<fmi2::Fmu> {
    fmi2::Fmu::open_with(path, &open_options())
        .with_context(|| format!("opening {}", path.display()))
}

fn remove_files_in(dir: &Path, removed: &mut usize, bytes: &mut u64) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", dir.display())),
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.is_file() {
            *bytes += e.metadata().map(|m| m.len()).unwrap_or(0);
            std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
            *removed += 1;
        }
    }
    Ok(())
}

pub fn run(cmd: CacheCommand) -> Result<()> {
    match cmd {
        CacheCommand::Dir => {
            println!("{}", cache_dir().display());
            Ok(())
        }
        CacheCommand::Clean => {
            let report = fmi2::unpack_cache::clean(&unpack_dir())
                .with_context(|| format!("cleaning {}", unpack_dir().display()))?;
            let (mut exported, mut bytes) = (0, report.bytes);
            // An exported FMU in use stays valid: a loaded library and an
            // open archive outlive their file's removal.
            for sub in ["fmus", "feeder"] {
                remove_files_in(&cache_dir().join(sub), &mut exported, &mut bytes)?;
            }
            println!(
                "removed {} unpacked FMU(s) and {exported} exported file(s) ({:.1} MiB) from {}",
                report.removed.len(),
                bytes as f64 / (1 << 20) as f64,
                cache_dir().display()
            );
            for p in &report.in_use {
                println!("kept {} (in use by a running tclrl)", p.display());
            }
            Ok(())
        }
    }
}
