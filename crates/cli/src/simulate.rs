//! `tclrl simulate`: the feeder on either backend, one CSV row per
//! communication point.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ::feeder::{FeederSimulator, Sample};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use fmu_simulator::FmuSimulator;
use outfile::AtomicFile;
use simulator::Simulator;
use tcl_model::NativeFeeder;

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The Rust-native reference model.
    Native,
    /// The exported FMU, through the fmi2 importer.
    Fmu,
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BackendKind::Native => "native",
            BackendKind::Fmu => "fmu",
        })
    }
}

#[derive(Args)]
pub struct SimulateArgs {
    #[arg(long, value_enum, default_value_t = BackendKind::Native)]
    pub backend: BackendKind,
    /// Feeder FMU (default: fmus/Feeder.fmu, exported from modelica/TCLGrid.mo if stale).
    #[arg(long)]
    pub fmu: Option<PathBuf>,
    /// Number of TCLs of the native feeder (default 20; the FMU backend takes
    /// its size from the FMU, e.g. one exported with --param n=200).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub tcls: Option<u32>,
    /// Stop time, s.
    #[arg(long)]
    pub stop: f64,
    /// Communication step, s.
    #[arg(long)]
    pub step: f64,
    /// Constant controller gain k_in.
    #[arg(long, conflicts_with = "k_schedule")]
    pub k: Option<f64>,
    /// CSV with the columns `time,k_in` (zero-order hold: the row with the latest time <= t applies).
    #[arg(long)]
    pub k_schedule: Option<PathBuf>,
    /// Draw every tcl[N].u from U[0, 1) with --seed.
    #[arg(long, requires = "seed")]
    pub stochastic: bool,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Parameter values, e.g. --set P_ref_height=1.1 --set tcl[3].C=2.5 (or tcl3.C=2.5)
    #[arg(long = "set", value_parser = crate::parse_assignment)]
    pub set: Vec<(String, String)>,
    /// Also write theta_1..n and on_1..n.
    #[arg(long)]
    pub with_temperatures: bool,
    /// Run even when the run's size (steps, CSV bytes) looks absurd.
    #[arg(long)]
    pub force: bool,
    /// Output CSV (streamed to a hidden temporary file, renamed into place
    /// when the run completes).
    #[arg(long)]
    pub out: PathBuf,
}

/// Zero-order-hold schedule of k_in: the second column of a CSV file whose
/// first column is the time, through the importer's input table (the one
/// `tclrl fmu simulate --input-file` uses).
pub struct KSchedule {
    table: fmi2::InputTable,
}

impl KSchedule {
    pub fn constant(k: f64) -> Result<Self> {
        if !k.is_finite() {
            bail!("--k must be a finite number, got {k}");
        }
        let table = fmi2::InputTable::new(vec!["k_in".into()], vec![(0.0, vec![k])])?;
        Ok(Self { table })
    }

    /// A schedule file: a time column and one column named `k_in` (a file
    /// with another column would otherwise be read as k silently).
    pub fn from_csv(path: &Path) -> Result<Self> {
        let table = fmi2::InputTable::from_csv_path(path)?;
        if table.names() != ["k_in"] {
            let found = table.names().join(",");
            let hint = match table.names() {
                [one] => did_you_mean::hint(one, ["k_in"]),
                _ => String::new(),
            };
            bail!(
                "{}: a k-schedule has a time column and one column `k_in`; its columns after the \
                 time are `{found}`{hint}",
                path.display()
            );
        }
        Ok(Self { table })
    }

    /// The value in force at `t` (the first value before the first row).
    pub fn at(&self, t: f64) -> f64 {
        self.table.value_at(0, t, fmi2::Interpolation::Hold)
    }
}

/// `--stop` and `--step`: finite and positive, each named with its value.
fn check_times(args: &SimulateArgs) -> Result<()> {
    for (flag, x) in [("--stop", args.stop), ("--step", args.step)] {
        if !crate::positive(x) {
            bail!("{flag} must be a positive number, got {x}");
        }
    }
    Ok(())
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    check_times(args)?;
    let schedule = match (&args.k_schedule, args.k) {
        (Some(path), _) => KSchedule::from_csv(path)?,
        (None, k) => KSchedule::constant(k.unwrap_or(0.0))?,
    };
    let fmu_path = match (args.backend, &args.fmu) {
        (BackendKind::Fmu, None) => Some(crate::env_cmd::feeder_fmu(false)?),
        (_, fmu) => fmu.clone(),
    };
    let mut inputs = Vec::new();
    if let Some(p) = &args.k_schedule {
        inputs.push(("--k-schedule", p.as_path()));
    }
    if let Some(p) = &fmu_path {
        inputs.push(("the FMU", p.as_path()));
    }
    infile::check_outputs(&inputs, &[("--out", args.out.as_path())])?;
    let fmu = match (args.backend, &fmu_path) {
        (BackendKind::Fmu, Some(p)) => {
            let fmu = crate::cache::open_fmu(p)?;
            env_model::warnings::summarise(p, fmu.model_description_warnings(), false);
            Some(fmu)
        }
        _ => None,
    };
    if args.tcls.is_some() && args.backend == BackendKind::Fmu {
        bail!("--tcls is for the native backend; the FMU backend takes its number of TCLs from the FMU (export one with --param n=...)");
    }
    match fmu {
        None => {
            let n = args.tcls.map_or(20, |n| n as usize);
            simulate_on(FeederSimulator::new(NativeFeeder::new(n))?, args, &schedule)
        }
        Some(fmu) => {
            let sim = FmuSimulator::with_interface(
                Arc::new(fmu),
                Some(fmi2::Interface::CoSimulation),
                Default::default(),
            )?;
            simulate_on(FeederSimulator::new(sim)?, args, &schedule)
        }
    }
}

/// The run of `args` on `feeder`, streamed into `--out`.
fn simulate_on<S: Simulator>(
    mut feeder: FeederSimulator<S>,
    args: &SimulateArgs,
    schedule: &KSchedule,
) -> Result<()> {
    for (name, value) in &args.set {
        let v: f64 = match value.as_str() {
            "true" => 1.0,
            "false" => 0.0,
            s => s
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite())
                .with_context(|| format!("--set {name}={value}: not a finite number"))?,
        };
        feeder.set_parameter(name, v)?;
    }
    let seed = if args.stochastic { args.seed } else { None };
    feeder.reset(seed)?;
    let n = feeder.n_tcl();

    let mut header = vec![
        "time".to_string(),
        "P_total".into(),
        "P_ref".into(),
        "v".into(),
    ];
    if args.with_temperatures {
        header.extend((1..=n).map(|i| format!("theta_{i}")));
        header.extend((1..=n).map(|i| format!("on_{i}")));
    }
    let grid = fmi2::TimeGrid::new(0.0, args.stop, args.step);
    // A span too long for its step is first refused as the size it means
    // (saturating: 1e300 steps are still counted as many, not wrapped).
    let steps = grid
        .as_ref()
        .map_or((args.stop / args.step).ceil() as u64, |g| g.n_steps);
    crate::run_size::check(
        &crate::run_size::RunSize {
            start: 0.0,
            stop: args.stop,
            step: args.step,
            steps,
            rows: steps.saturating_add(1),
            columns: header.len() as u64 - 1,
        },
        args.force,
        "--stop",
        "--step",
    )?;
    let grid = grid?;
    let mut writer = csv::Writer::from_writer(AtomicFile::create(&args.out)?);
    writer.write_record(&header)?;
    let mut row = Vec::with_capacity(header.len());
    ::feeder::simulate(
        &mut feeder,
        &grid,
        |t| schedule.at(t),
        args.with_temperatures,
        |sample: Sample<'_>| -> Result<()> {
            let y = sample.outputs;
            row.clear();
            row.extend([fmt(sample.time), fmt(y.p_total), fmt(y.p_ref), fmt(y.v)]);
            if let Some((theta, on)) = sample.tcls {
                row.extend(theta.iter().map(|x| fmt(*x)));
                row.extend(on.iter().map(|b| u8::from(*b).to_string()));
            }
            writer
                .write_record(&row)
                .with_context(|| format!("writing {}", args.out.display()))
        },
    )?;
    let file = writer
        .into_inner()
        .map_err(|e| anyhow::anyhow!("writing {}: {}", args.out.display(), e.error()))?;
    file.commit()?;
    Ok(())
}

/// Shortest representation that round-trips.
pub fn fmt(x: f64) -> String {
    format!("{x:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_holds_the_latest_value_at_or_before_t() {
        let table = fmi2::InputTable::new(
            vec!["k_in".into()],
            vec![(0.0, vec![1.0]), (1.0, vec![2.0]), (2.0, vec![7.0])],
        )
        .unwrap();
        let s = KSchedule { table };
        assert_eq!(s.at(0.0), 1.0);
        assert_eq!(s.at(0.999), 1.0);
        assert_eq!(s.at(1.0), 2.0);
        assert_eq!(s.at(5.0), 7.0);
        assert_eq!(s.at(-1.0), 1.0);
    }
}
