//! Parse time of a large (2500 variables, ~750 KB) model description, the
//! size a real exporter produces for a feeder model.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use fmi2::ModelDescription;

fn parse(c: &mut Criterion) {
    let xml = common::generated_model_description(2500);
    let mut group = c.benchmark_group("parse_model_description");
    group.throughput(Throughput::Bytes(xml.len() as u64));
    group.bench_function("2500_variables", |b| {
        b.iter(|| {
            let md = ModelDescription::parse(black_box(xml.as_bytes())).unwrap();
            black_box(md.model_variables.len())
        })
    });
    group.finish();
}

criterion_group!(benches, parse);
criterion_main!(benches);
