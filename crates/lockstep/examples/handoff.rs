//! The hand-off latencies of a [`lockstep::Crew`] of two shares, each job
//! a fixed busy wait (a stand-in for an FMU step), with a gap between jobs
//! (a stand-in for Python's part of a training loop). Not a test: timings
//! depend on the machine and its load (docs/benchmarks.md, section i).
//!
//!     cargo run --release -p lockstep --example handoff [WORK_US [GAP_US [JOBS]]]

use std::time::{Duration, Instant};

/// When one share's job started and ended.
#[derive(Default)]
struct Record {
    starts: Vec<Instant>,
    ends: Vec<Instant>,
}

fn busy_for(d: Duration) {
    let t = Instant::now();
    while t.elapsed() < d {
        std::hint::spin_loop();
    }
}

fn job(r: &mut Record, work: &Duration) {
    r.starts.push(Instant::now());
    busy_for(*work);
    r.ends.push(Instant::now());
}

fn percentiles(name: &str, mut v: Vec<f64>) {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q) as usize];
    println!(
        "{name:<32} mean {mean:6.2}  p10 {:6.2}  p50 {:6.2}  p90 {:6.2}  p99 {:6.2}  p99.9 {:7.2} µs",
        at(0.1),
        at(0.5),
        at(0.9),
        at(0.99),
        at(0.999)
    );
}

fn main() {
    let arg = |i: usize, default: u64| {
        std::env::args()
            .nth(i)
            .and_then(|a| a.parse().ok())
            .unwrap_or(default)
    };
    let work = Duration::from_micros(arg(1, 14));
    let gap = Duration::from_micros(arg(2, 2));
    let jobs = arg(3, 20_000) as usize;
    let mut crew = lockstep::Crew::new(vec![Record::default(), Record::default()], job, "handoff")
        .expect("two threads");
    let (mut posted, mut returned) = (Vec::with_capacity(jobs), Vec::with_capacity(jobs));
    let t = Instant::now();
    for _ in 0..jobs {
        posted.push(Instant::now());
        crew.run(work);
        returned.push(Instant::now());
        busy_for(gap);
    }
    let per_job = t.elapsed().as_secs_f64() * 1e6 / jobs as f64;
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    let ideal = (work + gap).as_secs_f64() * 1e6;
    println!("{per_job:.2} µs per job ({work:?} of work on each share + {gap:?} gap: ideal {ideal:.2} µs)");
    let shares = crew.shares();
    let (own, worker) = (&shares[0], &shares[1]);
    percentiles(
        "caller starts its share after",
        (0..jobs).map(|i| us(own.starts[i] - posted[i])).collect(),
    );
    percentiles(
        "worker starts its share after",
        (0..jobs)
            .map(|i| us(worker.starts[i] - posted[i]))
            .collect(),
    );
    percentiles(
        "worker's job took",
        (0..jobs)
            .map(|i| us(worker.ends[i] - worker.starts[i]))
            .collect(),
    );
    percentiles(
        "caller returns after last end",
        (0..jobs)
            .map(|i| us(returned[i] - own.ends[i].max(worker.ends[i])))
            .collect(),
    );
}
