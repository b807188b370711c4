//! `reproduce` on an exported feeder FMU, for timing (the CLI's
//! `tclrl reproduce` does the same with its own FMU handling).
//!
//! `cargo run --release -p paper --example reproduce_fmu -- FMU [--quick] [--threads N] [--seed S] OUT_DIR`

use std::path::PathBuf;
use std::sync::Arc;

use agent::NoProgress;
use fmu_simulator::FmuSimulator;
use paper::{reproduce, ReproduceOptions};
use simulator::{SimError, Simulator};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut opts = ReproduceOptions {
        quick: false,
        seed: 0,
        threads: 2,
        out_dir: PathBuf::from("reproduce-fmu"),
        backend: "fmu".into(),
        mode: agent::Mode::Fresh,
        force: false,
        simulator: agent::SimulatorIdentity::new("fmu"),
    };
    let mut args = std::env::args().skip(1);
    let fmu_path = PathBuf::from(
        args.next()
            .ok_or("usage: reproduce_fmu FMU [options] OUT_DIR")?,
    );
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => opts.quick = true,
            "--resume" => opts.mode = agent::Mode::Resume,
            "--threads" => opts.threads = args.next().ok_or("--threads N")?.parse()?,
            "--seed" => opts.seed = args.next().ok_or("--seed S")?.parse()?,
            dir => opts.out_dir = PathBuf::from(dir),
        }
    }
    let fmu = Arc::new(fmi2::Fmu::open(&fmu_path)?);
    let factory = move || -> Result<Box<dyn Simulator>, SimError> {
        Ok(Box::new(FmuSimulator::new(fmu.clone())?))
    };
    let s = reproduce(&opts, &factory, &NoProgress)?;
    let episodes: usize = s.experiments.iter().map(|e| e.episodes).sum();
    println!(
        "{} mode on {}: {} episodes in {:.2} s; report: {}",
        if s.quick { "quick" } else { "full" },
        fmu_path.display(),
        episodes,
        s.total_wall_time_s,
        s.report.display()
    );
    Ok(())
}
