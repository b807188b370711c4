//! Each misbehaviour of an FMU in a worker ends in a typed error naming
//! the FMU, how the worker died, the FMI call and time, and the FMU's last
//! messages; a well-behaved FMU gives exactly the in-process values.

mod common;

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use fmu_worker::{Death, IsolatedSimulator, IsolationOptions, WorkerCommand, WorkerError};
use simulator::{SimError, Simulator, StepOutcome};

/// The fault is armed through the environment, which workers inherit:
/// tests that start workers take turns.
static ENV_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn env_lock() -> std::sync::MutexGuard<'static, ()> {
    ENV_LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

fn isolation() -> IsolationOptions {
    IsolationOptions {
        forward_output: false,
        ..IsolationOptions::new(WorkerCommand::binary(env!(
            "CARGO_BIN_EXE_tclrl-fmu-worker"
        )))
    }
}

fn md(fmu: &Path) -> fmi2::ModelDescription {
    fmi2::FmuArchive::read(fmu)
        .unwrap()
        .model_description()
        .clone()
}

/// Run steps of u = 1 until the simulator fails; the worker error.
fn run_until_failure(sim: &mut IsolatedSimulator) -> (WorkerError, String) {
    let (u, x) = (
        sim.variables().lookup("u").unwrap(),
        sim.variables().lookup("x").unwrap(),
    );
    sim.initialize(0.0).unwrap();
    let mut out = [0.0];
    for _ in 0..100 {
        let r = sim
            .set(&[u], &[1.0])
            .and_then(|()| sim.step(0.5))
            .and_then(|_| sim.get(&[x], &mut out));
        if let Err(e) = r {
            let text = error_text::chain(&e);
            let SimError::Simulation {
                source: Some(s), ..
            } = e
            else {
                panic!("not a worker failure: {text}")
            };
            let w = *s.downcast::<WorkerError>().expect("a WorkerError");
            return (w, text);
        }
    }
    panic!("the fixture did not misbehave");
}

fn faulty(fault: &str, at: u32, options: &IsolationOptions) -> (WorkerError, String) {
    let dir = tempfile::tempdir().unwrap();
    let fmu = common::faulty_fmu(dir.path());
    // The worker inherits the environment: the fault is armed for it only
    // (this process never loads the library).
    std::env::set_var("FAULTY_FMU_FAULT", fault);
    std::env::set_var("FAULTY_FMU_AT_STEP", at.to_string());
    let mut sim = IsolatedSimulator::spawn(&fmu, &md(&fmu), options).unwrap();
    std::env::remove_var("FAULTY_FMU_FAULT");
    run_until_failure(&mut sim)
}

fn assert_died(e: &WorkerError, want: impl Fn(&Death) -> bool, time: f64) {
    let WorkerError::Died {
        fmu,
        death,
        call,
        time: t,
        log,
        ..
    } = e
    else {
        panic!("{e:?}")
    };
    assert!(want(death), "{death:?}");
    assert!(
        fmu.contains("Faulty") && fmu.contains("faulty.fmu"),
        "{fmu}"
    );
    assert_eq!(call, "fmi2DoStep", "{e}");
    assert_eq!(*t, time, "{e}");
    assert!(
        log.iter().any(|l| l.contains("about to misbehave")),
        "the FMU's last log message is in the report: {log:?}"
    );
    assert!(
        log.iter().any(|l| l.contains("faulty fixture: step")),
        "what the FMU printed is in the report: {log:?}"
    );
}

// The environment variables are per process: the tests that arm faults
// run one after the other in this one test.
#[test]
fn each_misbehaviour_ends_in_a_typed_error_naming_the_call_the_time_and_the_last_messages() {
    let _env = env_lock();
    let (e, text) = faulty("segv", 3, &isolation());
    assert_died(
        &e,
        |d| {
            matches!(
                d,
                Death::Signal {
                    number: 11,
                    name: "SIGSEGV"
                }
            )
        },
        1.0,
    );
    assert!(
        text.contains("SIGSEGV") && text.contains("fmi2DoStep") && text.contains("t = 1"),
        "{text}"
    );

    let (e, _) = faulty("exit0", 2, &isolation());
    assert_died(&e, |d| *d == Death::Exited { code: 0 }, 0.5);

    let (e, _) = faulty("badlog", 1, &isolation());
    assert_died(&e, |d| matches!(d, Death::Signal { .. }), 0.0);

    let started = Instant::now();
    let options = IsolationOptions {
        step_timeout: Some(Duration::from_millis(500)),
        ..isolation()
    };
    let (e, text) = faulty("hang", 4, &options);
    assert_died(
        &e,
        |d| matches!(d, Death::TimedOut { after } if *after == Duration::from_millis(500)),
        1.5,
    );
    assert!(text.contains("step timeout of 0.5 s"), "{text}");
    assert!(started.elapsed() < Duration::from_secs(20));

    // After a failure the simulator refuses at once.
    let dir = tempfile::tempdir().unwrap();
    let fmu = common::faulty_fmu(dir.path());
    std::env::set_var("FAULTY_FMU_FAULT", "segv");
    std::env::set_var("FAULTY_FMU_AT_STEP", "1");
    let mut sim = IsolatedSimulator::spawn(&fmu, &md(&fmu), &isolation()).unwrap();
    std::env::remove_var("FAULTY_FMU_FAULT");
    run_until_failure(&mut sim);
    let e = sim.step(0.5).unwrap_err();
    assert!(error_text::chain(&e).contains("no longer available"), "{e}");
}

#[test]
fn an_isolated_fmu_gives_the_in_process_values_bit_for_bit() {
    let _env = env_lock();
    let dir = tempfile::tempdir().unwrap();
    let fmu_path = common::faulty_fmu(dir.path());
    let fmu = Arc::new(fmi2::Fmu::open(&fmu_path).unwrap());
    let mut local = fmu_simulator::FmuSimulator::new(fmu).unwrap();
    let mut remote = IsolatedSimulator::spawn(&fmu_path, &md(&fmu_path), &isolation()).unwrap();
    assert_ne!(remote.worker_pid(), std::process::id());
    let sims: [&mut dyn Simulator; 2] = [&mut local, &mut remote];
    let mut traces = Vec::new();
    for sim in sims {
        let u = sim.variables().lookup("u").unwrap();
        let x = sim.variables().lookup("x").unwrap();
        let mut trace = Vec::new();
        let mut out = [0.0];
        sim.initialize(0.0).unwrap();
        sim.save_snapshot().unwrap();
        for episode in 0..3 {
            if episode == 1 {
                sim.restore_snapshot().unwrap();
            } else if episode == 2 {
                sim.reset().unwrap();
                sim.initialize(0.0).unwrap();
            }
            sim.get(&[x], &mut out).unwrap();
            trace.push((sim.time(), out[0]));
            for k in 0..50 {
                sim.set(&[u], &[(k as f64 * 0.37).sin() * (1 + episode) as f64])
                    .unwrap();
                assert_eq!(sim.step(0.1).unwrap(), StepOutcome::Continue);
                sim.get(&[x], &mut out).unwrap();
                trace.push((sim.time(), out[0]));
            }
        }
        sim.reinstantiate().unwrap();
        sim.initialize(0.0).unwrap();
        sim.get(&[x], &mut out).unwrap();
        trace.push((sim.time(), out[0]));
        // An error of the model comes back as the same error.
        let e = sim
            .set(&[x], &[1.0])
            .and_then(|()| sim.step(0.1))
            .unwrap_err();
        trace.push((f64::NAN, error_text::chain(&e).len() as f64));
        traces.push(trace);
    }
    let (a, b) = (&traces[0], &traces[1]);
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        assert!(
            p.0.to_bits() == q.0.to_bits() && p.1.to_bits() == q.1.to_bits(),
            "{p:?} vs {q:?}"
        );
    }
}

#[test]
fn a_worker_that_cannot_start_is_a_spawn_error() {
    let _env = env_lock();
    let dir = tempfile::tempdir().unwrap();
    let fmu = common::faulty_fmu(dir.path());
    let options = IsolationOptions::new(WorkerCommand::binary("/nonexistent/tclrl-fmu-worker"));
    let e = IsolatedSimulator::spawn(&fmu, &md(&fmu), &options)
        .err()
        .unwrap();
    assert!(matches!(e, WorkerError::Spawn { .. }), "{e}");
    // A worker that cannot open the FMU says why.
    let missing = dir.path().join("gone.fmu");
    std::fs::copy(&fmu, &missing).unwrap();
    let description = md(&missing);
    std::fs::remove_file(&missing).unwrap();
    let e = IsolatedSimulator::spawn(&missing, &description, &isolation())
        .err()
        .unwrap();
    assert!(e.to_string().contains("gone.fmu"), "{e}");
}
