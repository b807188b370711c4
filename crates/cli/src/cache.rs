//! The user cache (`$TCLRL_CACHE_DIR`, else `$XDG_CACHE_HOME/tclrl`, else
//! `~/.cache/tclrl`; its layout is documented in env-model's `cache`
//! module: `unpacked/`, `fmus/`, `sources/`), and `tclrl cache dir|clean`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;

#[derive(Subcommand)]
pub enum CacheCommand {
    /// Print the cache directory.
    Dir,
    /// Remove what tclrl cached that no running tclrl is using: unpacked
    /// FMUs, exported FMUs, the built-in feeder's source. Files tclrl did
    /// not write are left alone (and listed).
    Clean,
}

/// The cache directory (see the module docs; the same as the Python
/// module's).
pub fn cache_dir() -> PathBuf {
    env_model::cache_dir()
}

/// Where FMUs are unpacked.
pub fn unpack_dir() -> PathBuf {
    env_model::unpack_dir()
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

/// Unpacks (or verifies, and repairs) the FMU's cache entry in this
/// process before isolated workers use it: a damaged entry is then
/// reported here, where the log goes to stderr (a worker's goes nowhere).
pub fn prepare_for_workers(path: &Path) -> Result<(), fmi2::Fmi2Error> {
    fmi2::unpack_cache::prepare(path, &unpack_dir(), &open_options()).map(drop)
}

/// At most this many paths are named per line of what was left.
const NAMED: usize = 3;

pub fn run(cmd: CacheCommand) -> Result<()> {
    match cmd {
        CacheCommand::Dir => {
            println!("{}", cache_dir().display());
            Ok(())
        }
        CacheCommand::Clean => {
            let root = cache_dir();
            let unpacked = fmi2::unpack_cache::clean(&unpack_dir())
                .with_context(|| format!("cleaning {}", unpack_dir().display()))?;
            let exports = env_model::clean_exports(&root)?;
            println!(
                "removed {} unpacked FMU(s) and {} exported file(s) ({:.1} MiB) from {}",
                unpacked.removed.len(),
                exports.removed.len(),
                (unpacked.bytes + exports.bytes) as f64 / (1 << 20) as f64,
                root.display()
            );
            for p in &unpacked.in_use {
                println!("kept {} (in use by a running tclrl)", p.display());
            }
            let foreign: Vec<&PathBuf> = unpacked.foreign.iter().chain(&exports.foreign).collect();
            if !foreign.is_empty() {
                let named: Vec<String> = foreign
                    .iter()
                    .take(NAMED)
                    .map(|p| p.display().to_string())
                    .collect();
                let more = foreign.len().saturating_sub(NAMED);
                println!(
                    "left {} file(s) tclrl did not write: {}{}",
                    foreign.len(),
                    named.join(", "),
                    if more > 0 {
                        format!(" and {more} more")
                    } else {
                        String::new()
                    }
                );
            }
            Ok(())
        }
    }
}
