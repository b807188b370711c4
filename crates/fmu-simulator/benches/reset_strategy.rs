//! Cost of one episode restart by each reset strategy on the two exported
//! models (the feeder: 21 states, 312 variables; CartPole: 4 states): a
//! snapshot restore (`fmi2SetFMUstate`), `fmi2Reset` + start values +
//! initialisation, and re-instantiation + start values + initialisation.
//! The start values are those an environment file sets (feeder: the RPL
//! parameters and the 20 `tclN.u`; CartPole: four parameters).

use std::path::Path;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use fmu_simulator::FmuSimulator;
use simulator::{Simulator, VarId};

fn export(file: &str, class: &str, dir: &Path) -> Arc<fmi2::Fmu> {
    let out = dir.join(format!("{class}.fmu"));
    let source = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(file);
    modelica_fmu::export(&source, class, &out, &fmu_codegen::BuildOptions::default()).unwrap();
    Arc::new(fmi2::Fmu::open(&out).unwrap())
}

fn strategies(c: &mut Criterion, label: &str, fmu: Arc<fmi2::Fmu>, starts: &[(&str, f64)]) {
    let mut sim = FmuSimulator::new(fmu).unwrap();
    let mut ids: Vec<VarId> = Vec::new();
    let mut values = Vec::new();
    for (pattern, v) in starts {
        for id in sim.variables().expand(pattern) {
            ids.push(id);
            values.push(*v);
        }
    }
    sim.set(&ids, &values).unwrap();
    sim.initialize(0.0).unwrap();
    sim.save_snapshot().unwrap();
    let mut g = c.benchmark_group(format!("reset_strategy/{label}"));
    g.bench_function("snapshot", |b| b.iter(|| sim.restore_snapshot().unwrap()));
    g.bench_function("reset", |b| {
        b.iter(|| {
            sim.reset().unwrap();
            sim.set(&ids, &values).unwrap();
            sim.initialize(0.0).unwrap();
        })
    });
    g.bench_function("reinstantiate", |b| {
        b.iter(|| {
            sim.reinstantiate().unwrap();
            sim.set(&ids, &values).unwrap();
            sim.initialize(0.0).unwrap();
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let feeder = export("modelica/TCLGrid.mo", "TCLGrid.Feeder", dir.path());
    strategies(
        c,
        "feeder",
        feeder,
        &[
            ("P_ref_height", 1.2),
            ("P_ref_step", 0.0),
            ("t_ref_step", 0.0),
            ("tcl*.u", 0.5),
        ],
    );
    let cartpole = export("examples/cartpole/CartPole.mo", "CartPole", dir.path());
    strategies(
        c,
        "cartpole",
        cartpole,
        &[
            ("m_cart", 10.0),
            ("m_pole", 1.0),
            ("theta_0", 1.4835298641951802),
            ("theta_dot_0", 0.0),
        ],
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
