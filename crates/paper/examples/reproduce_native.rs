//! `tclrl reproduce` on the native backend, for timing and inspection.
//!
//! `cargo run --release -p paper --example reproduce_native -- [--quick] [--threads N] [--seed S] OUT_DIR`

use std::path::PathBuf;

use agent::NoProgress;
use paper::{reproduce, ReproduceOptions};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

fn factory() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(NativeFeeder::new(20)))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut opts = ReproduceOptions {
        quick: false,
        seed: 0,
        threads: 2,
        out_dir: PathBuf::from("reproduce-native"),
        backend: "native".into(),
        mode: agent::Mode::Fresh,
        force: false,
        simulator: agent::SimulatorIdentity::new("native-feeder"),
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--quick" => opts.quick = true,
            "--resume" => opts.mode = agent::Mode::Resume,
            "--threads" => opts.threads = args.next().ok_or("--threads N")?.parse()?,
            "--seed" => opts.seed = args.next().ok_or("--seed S")?.parse()?,
            dir => opts.out_dir = PathBuf::from(dir),
        }
    }
    let s = reproduce(&opts, &factory, &NoProgress)?;
    let episodes: usize = s.experiments.iter().map(|e| e.episodes).sum();
    println!(
        "{} mode: {} episodes in {:.2} s; report: {}",
        if s.quick { "quick" } else { "full" },
        episodes,
        s.total_wall_time_s,
        s.report.display()
    );
    for v in &s.verdicts {
        println!(
            "[{}] {}: {}",
            if v.holds { "holds" } else { "no" },
            v.finding,
            v.ours
        );
    }
    Ok(())
}
