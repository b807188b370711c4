//! `tclrl simulate`: the feeder on either backend, one CSV row per
//! communication point.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use fmu_backend::FmuBackend;
use tcl_model::{Backend, BackendError, Feeder, FeederParams};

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
    /// CSV with columns `time,k_in` (zero-order hold: the row with the latest time <= t applies).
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
    #[arg(long)]
    pub out: PathBuf,
}

/// A backend of either kind, with the extra read access `simulate` needs.
pub enum AnyBackend {
    Native(Box<Feeder>),
    Fmu(Box<FmuBackend>),
}

impl AnyBackend {
    /// The backend of `kind`; the native one with `n_tcl` TCLs (default 20).
    pub fn open(kind: BackendKind, fmu: Option<&fmi2::Fmu>, n_tcl: Option<usize>) -> Result<Self> {
        if n_tcl.is_some() && kind == BackendKind::Fmu {
            bail!("--tcls is for the native backend; the FMU backend takes its number of TCLs from the FMU (export one with --param n=...)");
        }
        Ok(match kind {
            BackendKind::Native => AnyBackend::Native(Box::new(Feeder::new(FeederParams::new(
                n_tcl.unwrap_or(20),
            )))),
            BackendKind::Fmu => {
                let fmu = fmu.context("the FMU backend needs an FMU")?;
                AnyBackend::Fmu(Box::new(FmuBackend::new(fmu)?))
            }
        })
    }

    pub fn backend(&mut self) -> &mut dyn Backend {
        match self {
            AnyBackend::Native(b) => b.as_mut(),
            AnyBackend::Fmu(b) => b.as_mut(),
        }
    }

    fn temperatures(&mut self) -> Result<(Vec<f64>, Vec<bool>), BackendError> {
        match self {
            AnyBackend::Native(b) => Ok((b.theta().to_vec(), b.on().to_vec())),
            AnyBackend::Fmu(b) => Ok((b.temperatures()?, b.switch_states()?)),
        }
    }
}

/// Open the FMU for `--backend fmu`: the given path, or the project's feeder.
pub fn open_fmu(kind: BackendKind, path: Option<&Path>, quiet: bool) -> Result<Option<fmi2::Fmu>> {
    if kind != BackendKind::Fmu {
        return Ok(None);
    }
    let path = match path {
        Some(p) => p.to_path_buf(),
        None => crate::feeder::ensure_feeder_fmu(quiet)?,
    };
    let fmu = crate::cache::open_fmu(&path)?;
    crate::fmu_warnings::summarise(&path, fmu.model_description_warnings(), quiet);
    Ok(Some(fmu))
}

/// Zero-order-hold schedule of k_in: the second column of a CSV file whose
/// first column is the time, through the importer's input table (the one
/// `tclrl fmu simulate --input-file` uses).
pub struct KSchedule {
    table: fmi2::InputTable,
}

impl KSchedule {
    pub fn constant(k: f64) -> Self {
        let table = fmi2::InputTable::new(vec!["k_in".into()], vec![(0.0, vec![k])])
            .expect("one finite row");
        Self { table }
    }

    pub fn from_csv(path: &Path) -> Result<Self> {
        Ok(Self {
            table: fmi2::InputTable::from_csv_path(path)?,
        })
    }

    /// The value in force at `t` (the first value before the first row).
    pub fn at(&self, t: f64) -> f64 {
        self.table.value_at(0, t, fmi2::Interpolation::Hold)
    }
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    if !crate::positive(args.step) || !crate::positive(args.stop) {
        bail!("--stop and --step must be positive");
    }
    let schedule = match (&args.k_schedule, args.k) {
        (Some(path), _) => KSchedule::from_csv(path)?,
        (None, k) => KSchedule::constant(k.unwrap_or(0.0)),
    };
    let fmu = open_fmu(args.backend, args.fmu.as_deref(), false)?;
    let mut any = AnyBackend::open(args.backend, fmu.as_ref(), args.tcls.map(|n| n as usize))?;
    for (name, value) in &args.set {
        let v: f64 = match value.as_str() {
            "true" => 1.0,
            "false" => 0.0,
            s => s
                .parse()
                .with_context(|| format!("--set {name}={value}: not a number"))?,
        };
        any.backend().set_parameter(name, v)?;
    }
    let seed = if args.stochastic { args.seed } else { None };
    any.backend().reset(seed)?;
    let n = any.backend().n_tcl();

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
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.write_record(&header)?;
    let n_steps = (args.stop / args.step - 1e-9).ceil() as usize;
    let mut t = 0.0;
    for i in 0..=n_steps {
        let y = any.backend().outputs()?;
        let mut row = vec![fmt(t), fmt(y.p_total), fmt(y.p_ref), fmt(y.v)];
        if args.with_temperatures {
            let (theta, on) = any.temperatures()?;
            row.extend(theta.iter().map(|x| fmt(*x)));
            row.extend(on.iter().map(|b| u8::from(*b).to_string()));
        }
        writer.write_record(&row)?;
        if i == n_steps {
            break;
        }
        let h = args.step.min(args.stop - t);
        any.backend().set_k(schedule.at(t))?;
        any.backend().advance(h)?;
        t = args.step * (i + 1) as f64;
        t = t.min(args.stop);
    }
    let bytes = writer.into_inner().context("writing CSV")?;
    crate::write_atomically(&args.out, &bytes)?;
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
