//! Wall time of the paper's Q-learning experiment (5 x (100 + 50) episodes x
//! 200 steps, stochastic, native feeder) on 2 worker threads, without and
//! with the competing approach and baseline.

use agent::{NoProgress, RunContext};
use criterion::{criterion_group, criterion_main, Criterion};
use feeder::{run_train, TrainConfig};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

fn feeder() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(NativeFeeder::new(20)))
}

fn bench(c: &mut Criterion) {
    let ctx = RunContext {
        factory: &feeder,
        threads: 2,
        out_dir: None,
        simulator: agent::SimulatorIdentity::new("native-feeder"),
        mode: agent::Mode::Fresh,
        force: false,
        progress: &NoProgress,
    };
    let mut ql_only = TrainConfig::default();
    ql_only.competing.enabled = false;
    ql_only.baseline = false;
    let mut g = c.benchmark_group("paper_ql_2_threads");
    g.sample_size(10);
    g.bench_function("5x(100+50)", |b| {
        b.iter(|| run_train(&ql_only, &ctx).unwrap())
    });
    g.bench_function("5x(100+50)+competing+baseline", |b| {
        b.iter(|| run_train(&TrainConfig::default(), &ctx).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
