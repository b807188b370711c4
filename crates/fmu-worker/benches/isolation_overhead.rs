//! What isolation costs (docs/benchmarks.md, "Crash isolation"): the same
//! FMU driven through `simulator::Simulator` in process
//! (`fmu_simulator::FmuSimulator`) and in a worker process
//! (`IsolatedSimulator`), in paired rounds (in process, isolated, isolated,
//! in process, ...: the machine is shared and noisy), medians reported.
//!
//! * **step**: an episode's step as the environments make it: set the
//!   action, step, read the observation (one round trip when isolated);
//! * **reset (snapshot)**: restore the saved state and read the
//!   observation, the reset of every episode of an FMU that can save state;
//! * **reset (fmi2Reset)**: reset, initialise and read;
//! * **spawn**: start a worker, open the FMU in it and instantiate.
//!
//! Two FMUs: the exported 20-TCL feeder (1 s steps with event location,
//! the paper's control step) and the misbehaving fixture in its
//! well-behaved mode (der(x) = u - x, 10 Euler substeps: almost no work,
//! so its numbers are the bare cost of the round trip).
//!
//! ```text
//! cargo bench -p fmu-worker --bench isolation_overhead
//! TCLRL_ISOLATION_ROUNDS=9 cargo bench -p fmu-worker --bench isolation_overhead
//! ```

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use fmu_worker::{IsolatedSimulator, IsolationOptions, WorkerCommand};
use simulator::{Simulator, StepOutcome, VarId};

/// The model and its input, output and communication step.
struct Case {
    name: &'static str,
    fmu: std::path::PathBuf,
    input: &'static str,
    input_value: f64,
    output: &'static str,
    dt: f64,
    steps_per_episode: usize,
    steps: usize,
    resets: usize,
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn ids(sim: &dyn Simulator, case: &Case) -> (VarId, VarId) {
    (
        sim.variables().lookup(case.input).unwrap(),
        sim.variables().lookup(case.output).unwrap(),
    )
}

/// Seconds per step over `case.steps` steps, restarting every episode.
fn steps(sim: &mut dyn Simulator, case: &Case) -> f64 {
    let (u, y) = ids(sim, case);
    let mut out = [0.0];
    sim.restore_snapshot().unwrap();
    let started = Instant::now();
    for k in 0..case.steps {
        if k > 0 && k % case.steps_per_episode == 0 {
            sim.restore_snapshot().unwrap();
        }
        sim.set(&[u], &[case.input_value]).unwrap();
        assert_eq!(sim.step(case.dt).unwrap(), StepOutcome::Continue);
        sim.get(&[y], &mut out).unwrap();
        std::hint::black_box(out[0]);
    }
    started.elapsed().as_secs_f64() / case.steps as f64
}

/// Seconds per snapshot reset (with the read of the observation).
fn snapshot_resets(sim: &mut dyn Simulator, case: &Case) -> f64 {
    let (_, y) = ids(sim, case);
    let mut out = [0.0];
    let started = Instant::now();
    for _ in 0..case.resets {
        sim.restore_snapshot().unwrap();
        sim.get(&[y], &mut out).unwrap();
        std::hint::black_box(out[0]);
    }
    started.elapsed().as_secs_f64() / case.resets as f64
}

/// Seconds per fmi2Reset + initialisation (with the read).
fn fmi_resets(sim: &mut dyn Simulator, case: &Case) -> f64 {
    let (_, y) = ids(sim, case);
    let mut out = [0.0];
    let n = case.resets / 5;
    let started = Instant::now();
    for _ in 0..n {
        sim.reset().unwrap();
        sim.initialize(0.0).unwrap();
        sim.get(&[y], &mut out).unwrap();
        std::hint::black_box(out[0]);
    }
    let per = started.elapsed().as_secs_f64() / n as f64;
    sim.save_snapshot().unwrap();
    per
}

fn prepared(sim: &mut dyn Simulator) {
    sim.initialize(0.0).unwrap();
    sim.save_snapshot().unwrap();
}

fn main() {
    // `cargo bench` passes --bench; nothing else is taken.
    let rounds: usize = std::env::var("TCLRL_ISOLATION_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let dir = tempfile::tempdir().unwrap();
    let feeder = dir.path().join("Feeder.fmu");
    modelica_fmu::export(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../modelica/TCLGrid.mo"),
        "TCLGrid.Feeder",
        &feeder,
        &fmu_codegen::BuildOptions::default(),
    )
    .unwrap();
    let cases = [
        Case {
            name: "feeder (20 TCLs, 1 s steps)",
            fmu: feeder,
            input: "k_in",
            input_value: 2.0,
            output: "P_total",
            dt: 1.0,
            steps_per_episode: 200,
            steps: 2000,
            resets: 1000,
        },
        Case {
            name: "fixture (1 state)",
            fmu: common::faulty_fmu(dir.path()),
            input: "u",
            input_value: 1.0,
            output: "x",
            dt: 0.1,
            steps_per_episode: 200,
            steps: 20000,
            resets: 5000,
        },
    ];
    let options = IsolationOptions {
        forward_output: false,
        unpack_cache: Some(dir.path().join("unpacked")),
        ..IsolationOptions::new(WorkerCommand::binary(env!(
            "CARGO_BIN_EXE_tclrl-fmu-worker"
        )))
    };
    println!("median of {rounds} paired rounds (µs; isolated / in process)");
    for case in &cases {
        let md = fmi2::FmuArchive::read(&case.fmu)
            .unwrap()
            .model_description()
            .clone();
        let fmu = Arc::new(fmi2::Fmu::open(&case.fmu).unwrap());
        let mut local = fmu_simulator::FmuSimulator::new(fmu).unwrap();
        let mut remote = IsolatedSimulator::spawn(&case.fmu, &md, &options).unwrap();
        prepared(&mut local);
        prepared(&mut remote);
        type Measure = fn(&mut dyn Simulator, &Case) -> f64;
        let measures: [(&str, Measure); 3] = [
            ("step", steps),
            ("reset (snapshot)", snapshot_resets),
            ("reset (fmi2Reset)", fmi_resets),
        ];
        for (what, measure) in measures {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for r in 0..rounds {
                if r % 2 == 0 {
                    a.push(measure(&mut local, case));
                    b.push(measure(&mut remote, case));
                } else {
                    b.push(measure(&mut remote, case));
                    a.push(measure(&mut local, case));
                }
            }
            let (a, b) = (median(a) * 1e6, median(b) * 1e6);
            println!(
                "{:<28} {what:<18} in process {a:>9.2}  isolated {b:>9.2}  +{:>8.2} µs  x{:.2}",
                case.name,
                b - a,
                b / a
            );
        }
        let spawns: Vec<f64> = (0..rounds)
            .map(|_| {
                let started = Instant::now();
                let sim = IsolatedSimulator::spawn(&case.fmu, &md, &options).unwrap();
                let t = started.elapsed().as_secs_f64();
                drop(sim);
                t
            })
            .collect();
        println!(
            "{:<28} {:<18} isolated {:>9.0} µs (worker start, open, instantiate)",
            case.name,
            "spawn",
            median(spawns) * 1e6
        );
    }
}
