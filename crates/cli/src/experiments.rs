//! `tclrl baseline`, `sweep`, `train` and `reproduce`.

use anyhow::{bail, Result};
use clap::Args;

#[derive(Args)]
pub struct ExperimentArgs {}

#[derive(Args)]
pub struct ReproduceArgs {}

pub fn baseline(_: &ExperimentArgs) -> Result<()> {
    bail!("not wired yet")
}
pub fn sweep(_: &ExperimentArgs) -> Result<()> {
    bail!("not wired yet")
}
pub fn train(_: &ExperimentArgs) -> Result<()> {
    bail!("not wired yet")
}
pub fn reproduce(_: &ReproduceArgs) -> Result<()> {
    bail!("not wired yet")
}
