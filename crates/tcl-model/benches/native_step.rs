//! Per-step cost of the native feeder: `advance(1.0)` on the 20-TCL feeder,
//! constant RPL 1.2, restarting every 200 steps (one episode) so the state
//! stays representative.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use tcl_model::{Feeder, FeederParams};

fn bench_step(c: &mut Criterion, name: &str, k: f64, seed: Option<u64>, log: bool) {
    let mut f = Feeder::new(FeederParams::default());
    f.record_events(log);
    f.reset(seed).unwrap();
    f.set_k(k).unwrap();
    let mut steps = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            if steps == 200 {
                f.reset(seed).unwrap();
                f.set_k(k).unwrap();
                steps = 0;
            }
            f.advance(black_box(1.0)).unwrap();
            steps += 1;
            black_box(f.outputs())
        })
    });
}

fn native_step(c: &mut Criterion) {
    bench_step(c, "native_step/k=2", 2.0, None, false);
    bench_step(c, "native_step/k=0", 0.0, None, false);
    bench_step(c, "native_step/k=7", 7.0, None, false);
    bench_step(c, "native_step/k=2 stochastic", 2.0, Some(7), false);
    bench_step(c, "native_step/k=2 with event log", 2.0, None, true);
}

criterion_group!(benches, native_step);
criterion_main!(benches);
