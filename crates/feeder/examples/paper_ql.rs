//! The paper's Q-learning experiment on the native feeder (stochastic, RPL
//! 1.2, 1 s, 5 x (100 + 50) episodes) with the competing approach and the
//! baseline, for the seeds given on the command line.
//!
//! `cargo run --release -p agent --example paper_ql -- [--deterministic] [--ql-only] [--threads N] [--out DIR] SEED...`

use std::path::PathBuf;
use std::time::Instant;

use agent::{NoProgress, RunContext};
use feeder::{run_train, InitMode, TrainConfig};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

fn factory() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(NativeFeeder::new(20)))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut threads = 2;
    let mut out: Option<PathBuf> = None;
    let mut seeds = Vec::new();
    let mut cfg = TrainConfig::default();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--deterministic" => cfg.env.init = InitMode::Deterministic,
            "--ql-only" => {
                cfg.competing.enabled = false;
                cfg.baseline = false;
            }
            "--threads" => threads = args.next().ok_or("--threads N")?.parse()?,
            "--out" => out = Some(args.next().ok_or("--out DIR")?.into()),
            s => seeds.push(s.parse::<u64>()?),
        }
    }
    if seeds.is_empty() {
        seeds.push(0);
    }
    for seed in seeds {
        let cfg = TrainConfig {
            seed,
            ..cfg.clone()
        };
        let dir = out.as_ref().map(|d| d.join(format!("seed{seed}")));
        let ctx = RunContext {
            factory: &factory,
            threads,
            out_dir: dir.as_deref(),
            simulator: agent::SimulatorIdentity::new("example"),
            mode: agent::Mode::Overwrite,
            force: false,
            progress: &NoProgress,
        };
        let t = Instant::now();
        let s = run_train(&cfg, &ctx)?;
        let Some(c) = s.competing.as_ref() else {
            println!(
                "seed {seed}: QL test median {:.5}, {} episodes in {:.3} s",
                s.test.median,
                s.episodes,
                t.elapsed().as_secs_f64()
            );
            continue;
        };
        println!(
            "seed {seed}: QL test median {:.5} | baseline median {:.5} | best k = {} median {:.5} (select {:.5}) | ratio {:.3} | {} episodes in {:.3} s",
            s.test.median,
            s.baseline.map_or(f64::NAN, |b| b.median),
            c.best_k,
            c.test.median,
            c.per_k.iter().find(|k| k.k == c.best_k).map_or(f64::NAN, |k| k.stats.median),
            s.ratio_to_competing.unwrap_or(f64::NAN),
            s.episodes,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
