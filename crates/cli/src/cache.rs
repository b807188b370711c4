//! `tclrl cache dir|list|clean` over the user cache (`$TCLRL_CACHE_DIR`,
//! else `$XDG_CACHE_HOME/tclrl`, else `~/.cache/tclrl`; its layout is
//! documented in env-model's `cache` module: `unpacked/`, `fmus/`,
//! `sources/`), and opening an FMU through its unpack cache.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;

#[derive(Subcommand)]
pub enum CacheCommand {
    /// Print the cache directory.
    Dir,
    /// List what tclrl wrote into the cache (unpacked FMUs, exported FMUs,
    /// the built-in feeder's source), one line each: kind, size, path.
    List,
    /// Remove what tclrl cached that no running tclrl is using: unpacked
    /// FMUs, exported FMUs, the built-in feeder's source. Files tclrl did
    /// not write are left alone (and listed).
    Clean,
}

/// The user cache as every command opens FMUs through it (the paths and
/// options are env-model's).
fn resolver() -> env_model::ModelResolver {
    env_model::ModelResolver::new(env_model::IsolationPolicy::in_process())
}

/// Where FMUs are unpacked.
pub fn unpack_dir() -> PathBuf {
    resolver().unpack_dir()
}

/// Open an FMU (loading its code) through the unpack cache.
pub fn open_fmu(path: &Path) -> Result<fmi2::Fmu> {
    fmi2::Fmu::open_with(path, &resolver().open_options())
        .with_context(|| format!("opening {}", path.display()))
}

/// See [`env_model::ModelResolver::prepare_for_workers`].
pub fn prepare_for_workers(path: &Path) -> Result<(), fmi2::Fmi2Error> {
    resolver().prepare_for_workers(path)
}

/// At most this many paths are named per line of what was left.
const NAMED: usize = 3;

fn mib(bytes: u64) -> f64 {
    bytes as f64 / (1 << 20) as f64
}

pub fn run(cmd: CacheCommand) -> Result<()> {
    let root = env_model::cache_dir();
    match cmd {
        CacheCommand::Dir => println!("{}", root.display()),
        CacheCommand::List => {
            let entries = env_model::cache::list(&root)?;
            for e in &entries {
                println!(
                    "{:<9} {:>10.3} MiB  {}",
                    e.kind,
                    mib(e.bytes),
                    e.path.display()
                );
            }
            println!(
                "{} entr{} ({:.1} MiB) in {}",
                entries.len(),
                if entries.len() == 1 { "y" } else { "ies" },
                mib(entries.iter().map(|e| e.bytes).sum()),
                root.display()
            );
        }
        CacheCommand::Clean => {
            let report = env_model::cache::clean(&root)?;
            println!(
                "removed {} unpacked FMU(s) and {} exported file(s) ({:.1} MiB) from {}",
                report.unpacked.len(),
                report.exports.len(),
                mib(report.bytes),
                root.display()
            );
            for p in &report.in_use {
                println!("kept {} (in use by a running tclrl)", p.display());
            }
            if !report.foreign.is_empty() {
                let named: Vec<String> = report
                    .foreign
                    .iter()
                    .take(NAMED)
                    .map(|p| p.display().to_string())
                    .collect();
                let more = report.foreign.len().saturating_sub(NAMED);
                println!(
                    "left {} file(s) tclrl did not write: {}{}",
                    report.foreign.len(),
                    named.join(", "),
                    if more > 0 {
                        format!(" and {more} more")
                    } else {
                        String::new()
                    }
                );
            }
        }
    }
    Ok(())
}
