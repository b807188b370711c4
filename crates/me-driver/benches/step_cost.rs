//! Per-communication-step cost of the same model (fmi2's first-order
//! fixture, der(x) = -k x + u, which exports both interfaces) through
//! Co-Simulation (the FMU's own RK4, 10 substeps per step) and through
//! Model Exchange with our driver (BDF and Tsit45 at rtol 1e-6), 1000
//! steps of 0.01 s from x = 0 with u = 1 (x = 1 - e^-t). Each sample is a
//! whole run on a freshly initialised instance (set-up not timed).
//!
//!     cargo bench -p me-driver --bench step_cost
//!
//! fmpy's ME loop on the same FMU: scripts/bench/me_fmpy.py.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use fmi2::{Fmu, Interface, Stepper};
use me_driver::{AnyInstance, DriverOptions, Method};

const STEPS: u64 = 1000;
const H: f64 = 0.01;

fn ready(fmu: &Fmu, interface: Interface, method: Method) -> AnyInstance {
    let mut inst = AnyInstance::instantiate(
        fmu,
        Some(interface),
        "bench",
        fmi2::InstanceOptions::default(),
        DriverOptions {
            method,
            relative_tolerance: Some(1e-6),
            ..DriverOptions::default()
        },
    )
    .unwrap();
    inst.set_value("x0", &fmi2::Value::Real(0.0)).unwrap();
    inst.setup_experiment(Some(1e-6), 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    let u = inst.model_description().model_variables[4].value_reference;
    inst.set_real(&[u], &[1.0]).unwrap();
    inst.exit_initialization_mode().unwrap();
    inst
}

fn run(inst: &mut AnyInstance) -> f64 {
    let mut x = [0.0];
    for i in 0..STEPS {
        let _ = inst.step(i as f64 * H, H).unwrap();
        inst.get_real(&[0], &mut x).unwrap();
    }
    x[0]
}

fn step_cost(c: &mut Criterion) {
    let fmu = Fmu::open(common::first_order_fmu()).unwrap();
    let mut g = c.benchmark_group("first_order_1000_steps");
    g.throughput(Throughput::Elements(STEPS));
    for (name, interface, method) in [
        ("cs_fmu_rk4", Interface::CoSimulation, Method::Bdf),
        ("me_bdf", Interface::ModelExchange, Method::Bdf),
        ("me_tsit45", Interface::ModelExchange, Method::Tsit45),
    ] {
        let x = run(&mut ready(&fmu, interface, method));
        assert!(
            (x - (1.0 - (-10.0f64).exp())).abs() < 1e-4,
            "{name}: x(10) = {x}"
        );
        g.bench_function(name, |b| {
            b.iter_batched(
                || ready(&fmu, interface, method),
                |mut inst| run(&mut inst),
                BatchSize::PerIteration,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, step_cost);
criterion_main!(benches);
