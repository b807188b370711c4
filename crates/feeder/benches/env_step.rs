//! Per-step cost of the general environment path: expression evaluation
//! (the feeder's reward, done and metric), name lookup (done once per run,
//! measured to show it is off the hot path), and a whole `Env::step` on the
//! native feeder against the bare model step it wraps.

use agent::expr::Parsed;
use agent::Env;
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use feeder::feeder_env;
use simulator::Simulator;
use tcl_model::{Feeder, FeederParams, NativeFeeder};

fn expressions(c: &mut Criterion) {
    let names = ["P_ref", "P_total", "overshoot_limit", "reward_scale"];
    let bind = |src: &str| {
        Parsed::parse(src)
            .unwrap()
            .bind(|n| names.iter().position(|k| *k == n).ok_or_else(String::new))
            .unwrap()
    };
    let values = [1.2, 1.31, 1.0, 1000.0];
    let mut g = c.benchmark_group("expression_eval");
    for (label, src) in [
        (
            "reward",
            "-reward_scale * (P_total - P_ref) * (P_total - P_ref)",
        ),
        ("done", "P_total > P_ref + overshoot_limit"),
        ("metric", "(P_total - P_ref)^2"),
        (
            "cartpole_done",
            "abs(P_total) > 2.4 || abs(P_ref - pi/2) > 12*pi/180",
        ),
    ] {
        let mut e = bind(src);
        g.bench_function(label, |b| b.iter(|| black_box(e.eval(black_box(&values)))));
    }
    g.finish();
}

fn lookup(c: &mut Criterion) {
    let sim = NativeFeeder::new(20);
    let t = sim.variables().clone();
    let mut g = c.benchmark_group("name_lookup");
    g.bench_function("exact", |b| {
        b.iter(|| t.lookup(black_box("tcl17.theta")).unwrap())
    });
    g.bench_function("glob_tcl*.u", |b| b.iter(|| t.expand(black_box("tcl*.u"))));
    g.finish();
}

fn env_step(c: &mut Criterion) {
    let spec = feeder_env();
    let mut env = Env::from_spec(NativeFeeder::new(20), &spec).unwrap();
    env.set_training(true);
    let mut steps = 0;
    let mut seed = 0;
    env.reset(seed).unwrap();
    let mut g = c.benchmark_group("step");
    g.bench_function("env_native_feeder", |b| {
        b.iter(|| {
            if steps == 200 {
                seed += 1;
                env.reset(seed).unwrap();
                steps = 0;
            }
            steps += 1;
            black_box(env.step(steps % 5).unwrap())
        })
    });
    let mut f = Feeder::new(FeederParams::default());
    f.record_events(false);
    f.reset(Some(0)).unwrap();
    let mut steps = 0;
    let mut seed = 0;
    g.bench_function("bare_feeder", |b| {
        b.iter(|| {
            if steps == 200 {
                seed += 1;
                f.reset(Some(seed)).unwrap();
                steps = 0;
            }
            steps += 1;
            f.set_k([0.1, 0.5, 1.0, 2.0, 7.0][steps % 5]).unwrap();
            f.advance(1.0).unwrap();
            black_box(f.outputs())
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = expressions, lookup, env_step
}
criterion_main!(benches);
