//! The worker's side: [`worker_main`] connects to the parent, opens the FMU
//! and serves its requests until the connection closes.
//!
//! The worker hosts an [`FmuSimulator`] (the very code that runs an FMU in
//! process) or runs fmi2's simulation loop, so an isolated run makes the
//! same FMI calls with the same values as one in process. Its stdout and
//! stderr belong to the FMU; the protocol only uses the socket.

use std::ffi::OsString;
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::os::fd::AsFd;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fmi2::simulation::{OutputColumn, RecorderError};
use fmi2::{
    Fmi2Error, Fmu, InstanceOptions, LogRecord, OpenOptions, Recorder, SimulationEnd,
    SimulationPlan, SimulationSpec,
};
use fmu_simulator::{FmuSimulator, SimulatorHooks};
use me_driver::DriverOptions;
use simulator::{SimError, Simulator, StepOutcome, VarId};

use crate::black_box::{self, BlackBox, SharedBlackBox};
use crate::output::{cut_to, MAX_LINE};
use crate::protocol::{self, Drive, Op, RemoteError, Reply, Request, WireValue};
use crate::simulate::run_in_process;

/// Why a worker stopped serving before its parent closed the connection
/// (printed on its stderr: the parent then reports the worker's exit).
#[derive(Debug, thiserror::Error)]
enum ServeError {
    #[error("black box")]
    BlackBox(#[source] std::io::Error),
    #[error("{}", .socket.display())]
    Connect {
        socket: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cloning the socket")]
    CloneSocket(#[source] std::io::Error),
    #[error("reading the request")]
    ReadRequest(#[source] std::io::Error),
    #[error("unexpected first request {0}")]
    UnexpectedRequest(String),
    #[error("answering the parent")]
    Reply(#[source] std::io::Error),
}

/// Opening the FMU in the worker failed.
#[derive(Debug, thiserror::Error)]
#[error("opening {}", .path.display())]
struct OpenError {
    path: PathBuf,
    #[source]
    source: Fmi2Error,
}

/// The parent's end of the socket, shared by the main loop, the FMU's log
/// messages and (in `fmu simulate`) the call trace.
struct Sink {
    out: BufWriter<UnixStream>,
    buf: Vec<u8>,
    last_flush: Instant,
}

type SharedSink = Arc<Mutex<Sink>>;

impl Sink {
    fn send(&mut self, reply: &Reply) -> std::io::Result<()> {
        protocol::send(&mut self.out, reply, &mut self.buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.last_flush = Instant::now();
        self.out.flush()
    }
}

fn lock(sink: &SharedSink) -> std::sync::MutexGuard<'_, Sink> {
    sink.lock().unwrap_or_else(|p| p.into_inner())
}

/// Serve one parent: `args` ends with the socket path; standard input is
/// the black box. Returns when the parent closes the connection.
pub fn worker_main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    let Some(socket) = args.into_iter().last().map(PathBuf::from) else {
        eprintln!("tclrl FMU worker: usage: <socket path> (started by tclrl, not by hand)");
        return ExitCode::from(2);
    };
    match serve(&socket) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tclrl FMU worker: {}", error_text::chain(&e));
            ExitCode::from(2)
        }
    }
}

/// End when the parent is gone (its socket may stay open in a hung FMU
/// call, or the FMU may loop forever without reading it), with whatever
/// the FMU forked: the worker's whole process group.
fn watch_parent() {
    let parent = std::os::unix::process::parent_id();
    let _ = std::thread::Builder::new()
        .name("parent-watchdog".into())
        .spawn(move || loop {
            std::thread::sleep(Duration::from_millis(250));
            if std::os::unix::process::parent_id() != parent {
                crate::group::end_own_group();
            }
        });
}

fn serve(socket: &Path) -> Result<(), ServeError> {
    let black_box: File = std::io::stdin()
        .as_fd()
        .try_clone_to_owned()
        .map(File::from)
        .map_err(ServeError::BlackBox)?;
    let stream = UnixStream::connect(socket).map_err(|source| ServeError::Connect {
        socket: socket.to_path_buf(),
        source,
    })?;
    watch_parent();
    let mut reader = BufReader::new(stream.try_clone().map_err(ServeError::CloneSocket)?);
    let sink: SharedSink = Arc::new(Mutex::new(Sink {
        out: BufWriter::with_capacity(64 << 10, stream),
        buf: Vec::new(),
        last_flush: Instant::now(),
    }));
    let mut rbuf = Vec::new();
    let first: Option<Request> =
        protocol::recv(&mut reader, &mut rbuf).map_err(ServeError::ReadRequest)?;
    match first {
        None => Ok(()),
        Some(Request::Open {
            fmu,
            unpack_cache,
            drive,
        }) => serve_simulator(
            &fmu,
            unpack_cache,
            &drive,
            &mut reader,
            &sink,
            black_box,
            &mut rbuf,
        ),
        Some(Request::Simulate {
            fmu,
            unpack_cache,
            spec,
            driver,
            trace_calls,
        }) => serve_simulation(
            &fmu,
            unpack_cache,
            &spec,
            &driver,
            trace_calls,
            &sink,
            black_box,
        ),
        Some(Request::SmokeTest {
            fmu,
            unpack_cache,
            steps,
        }) => serve_smoke_test(&fmu, unpack_cache, steps, &sink, black_box),
        Some(other) => Err(ServeError::UnexpectedRequest(format!("{other:?}"))),
    }
}

/// The FMU's log messages, sent at once (they must survive a crash that
/// follows them), each cut to [`MAX_LINE`] bytes.
fn message_handler(sink: &SharedSink) -> fmi2::MessageHandler {
    let sink = sink.clone();
    Arc::new(move |r: &LogRecord| {
        let level = match r.status {
            fmi2::Fmi2Status::Ok | fmi2::Fmi2Status::Pending => 3,
            fmi2::Fmi2Status::Warning | fmi2::Fmi2Status::Discard => 2,
            _ => 1,
        };
        let (message, cut) = cut_to(&r.message, MAX_LINE);
        let mut s = lock(&sink);
        let _ = s.send(&Reply::Log {
            level,
            instance: cut_to(&r.instance_name, 256).0,
            category: cut_to(&r.category, 256).0,
            message,
            cut,
        });
        let _ = s.flush();
    })
}

fn open(fmu: &Path, unpack_cache: Option<PathBuf>) -> Result<Fmu, OpenError> {
    Fmu::open_with(
        fmu,
        &OpenOptions {
            unpack_cache,
            ..OpenOptions::default()
        },
    )
    .map_err(|source| OpenError {
        path: fmu.to_path_buf(),
        source,
    })
}

/// Tells the parent the request failed before it could be served.
fn fail_open(sink: &SharedSink, e: &(dyn std::error::Error + 'static)) -> Result<(), ServeError> {
    let mut s = lock(sink);
    let _ = s.send(&Reply::SimulationFailed(RemoteError::new(e)));
    let _ = s.flush();
    Ok(())
}

fn serve_simulator(
    path: &Path,
    unpack_cache: Option<PathBuf>,
    drive: &Drive,
    reader: &mut BufReader<UnixStream>,
    sink: &SharedSink,
    black_box: File,
    rbuf: &mut Vec<u8>,
) -> Result<(), ServeError> {
    let fmu = match open(path, unpack_cache) {
        Ok(f) => f,
        Err(e) => return fail_open(sink, &e),
    };
    let mut black_box = BlackBox::new(black_box);
    let hooks = SimulatorHooks {
        call: Some(Box::new(move |call: &'static str, time: f64| {
            black_box.entering(call, time)
        })),
        messages: Some(message_handler(sink)),
    };
    let mut sim = match FmuSimulator::with_interface_and_hooks(
        Arc::new(fmu),
        drive.interface,
        drive.driver.clone(),
        hooks,
    ) {
        Ok(s) => s,
        Err(e) => return fail_open(sink, &e),
    };
    {
        let mut s = lock(sink);
        s.send(&Reply::Opened).map_err(ServeError::Reply)?;
        s.flush().map_err(ServeError::Reply)?;
    }
    let mut ids: Vec<VarId> = Vec::new();
    let mut values: Vec<f64> = Vec::new();
    loop {
        let req: Option<Request> = match protocol::recv(reader, rbuf) {
            Ok(r) => r,
            // The parent is gone or closed the connection: done.
            Err(_) => return Ok(()),
        };
        let Some(Request::Batch { ops, get }) = req else {
            return Ok(());
        };
        let reply = run_batch(&mut sim, &ops, get.as_deref(), &mut ids, &mut values);
        let mut s = lock(sink);
        if s.send(&reply).and_then(|()| s.flush()).is_err() {
            return Ok(());
        }
    }
}

fn run_batch(
    sim: &mut FmuSimulator,
    ops: &[Op],
    get: Option<&[u32]>,
    ids: &mut Vec<VarId>,
    values: &mut Vec<f64>,
) -> Reply {
    let fail = |i: usize, sim: &FmuSimulator, e: &SimError| Reply::Failed {
        op: i as u32,
        time: sim.time(),
        error: e.into(),
    };
    let n = sim.variables().len();
    let mut terminated = false;
    for (i, op) in ops.iter().enumerate() {
        let r = match op {
            Op::Set { ids: raw, values } => match checked_ids(raw, n, ids) {
                Ok(()) => sim.set(ids, values),
                Err(e) => Err(e),
            },
            Op::Initialize { start_time } => sim.initialize(*start_time),
            Op::Step { h } => sim.step(*h).map(|o| {
                terminated = o == StepOutcome::Terminated;
            }),
            Op::Reset => sim.reset(),
            Op::Reinstantiate => sim.reinstantiate(),
            Op::SaveSnapshot => sim.save_snapshot(),
            Op::RestoreSnapshot => sim.restore_snapshot(),
        };
        if let Err(e) = r {
            return fail(i, sim, &e);
        }
    }
    let mut out = Vec::new();
    if let Some(raw) = get {
        if let Err(e) = checked_ids(raw, n, ids) {
            return fail(ops.len(), sim, &e);
        }
        values.clear();
        values.resize(ids.len(), 0.0);
        if let Err(e) = sim.get(ids, values) {
            return fail(ops.len(), sim, &e);
        }
        out = values.clone();
    }
    Reply::Done {
        time: sim.time(),
        terminated,
        values: out,
    }
}

/// Ids from the wire, each checked against the table's size.
fn checked_ids(raw: &[u32], n: usize, ids: &mut Vec<VarId>) -> Result<(), SimError> {
    ids.clear();
    for &i in raw {
        if i as usize >= n {
            return Err(SimError::Other(format!(
                "variable id {i} out of range (0..{n})"
            )));
        }
        ids.push(VarId(i));
    }
    Ok(())
}

/// Sends rows (buffered, flushed at least every [`FLUSH_EVERY`]).
struct RowSender {
    sink: SharedSink,
    columns: Vec<String>,
    values: Vec<WireValue>,
}

/// Longest time rows or trace lines wait in the worker's buffer.
const FLUSH_EVERY: Duration = Duration::from_millis(50);

impl Recorder for RowSender {
    fn start(&mut self, columns: &[OutputColumn]) -> Result<(), RecorderError> {
        self.columns = columns.iter().map(|c| c.name.clone()).collect();
        Ok(())
    }

    fn record(&mut self, time: f64, values: &[fmi2::Value]) -> Result<(), RecorderError> {
        self.values.clear();
        self.values.extend(values.iter().map(WireValue::from));
        let mut s = lock(&self.sink);
        let reply = Reply::Row {
            time,
            values: std::mem::take(&mut self.values),
        };
        s.send(&reply)?;
        if let Reply::Row { values, .. } = reply {
            self.values = values;
        }
        if s.last_flush.elapsed() >= FLUSH_EVERY {
            s.flush()?;
        }
        Ok(())
    }

    fn non_finite(&mut self, column: &OutputColumn, time: f64, value: f64) {
        let index = self
            .columns
            .iter()
            .position(|c| *c == column.name)
            .unwrap_or(0);
        let mut s = lock(&self.sink);
        let _ = s.send(&Reply::NonFinite {
            column: index as u32,
            time,
            value,
        });
    }
}

/// How the call trace goes to the parent.
#[derive(Clone, Copy, PartialEq)]
enum TraceTo {
    /// Only heartbeats, at most every [`FLUSH_EVERY`] (they keep the
    /// parent's step timeout from expiring between rows).
    Heartbeats,
    /// Every line, flushed at least every [`FLUSH_EVERY`].
    Buffered,
    /// Every line, flushed at once (the smoke test: each call must reach
    /// the parent before the next one may crash).
    EachAtOnce,
}

/// The call logger of a worker: after every FMI call the black box notes
/// it (a crash is then in the call after it, unless a stepper named the
/// next one) and the parent gets the trace line or a heartbeat.
fn call_logger(
    sink: &SharedSink,
    black_box: SharedBlackBox,
    start_time: f64,
    to: TraceTo,
) -> fmi2::CallLogger {
    let sink = sink.clone();
    let mut last_sent = Instant::now();
    // The communication time of the next call: the start, then the end of
    // the last step done.
    let mut time = start_time;
    Box::new(move |line: &str| {
        if let Some(t) = time_after_step(line) {
            time = t;
        }
        black_box::lock(&black_box).traced(line, time);
        if to != TraceTo::Heartbeats || last_sent.elapsed() >= FLUSH_EVERY {
            let mut s = lock(&sink);
            let msg = match to {
                TraceTo::Heartbeats => Reply::Heartbeat,
                _ => Reply::Trace(line.to_string()),
            };
            let _ = s.send(&msg);
            if to == TraceTo::EachAtOnce || s.last_flush.elapsed() >= FLUSH_EVERY {
                let _ = s.flush();
            }
            last_sent = Instant::now();
        }
    })
}

/// The time a traced `fmi2DoStep` call stepped to (its communication point
/// plus its step size).
fn time_after_step(line: &str) -> Option<f64> {
    let rest = line.strip_prefix("fmi2DoStep(currentCommunicationPoint=")?;
    let (current, rest) = rest.split_once(',')?;
    let step = rest
        .trim_start()
        .strip_prefix("communicationStepSize=")?
        .split(',')
        .next()?;
    Some(current.parse::<f64>().ok()? + step.parse::<f64>().ok()?)
}

fn serve_simulation(
    path: &Path,
    unpack_cache: Option<PathBuf>,
    spec: &SimulationSpec,
    driver: &DriverOptions,
    trace_calls: bool,
    sink: &SharedSink,
    black_box: File,
) -> Result<(), ServeError> {
    let fmu = match open(path, unpack_cache) {
        Ok(f) => f,
        Err(e) => return fail_open(sink, &e),
    };
    let black_box = BlackBox::shared(black_box);
    let plan = match SimulationPlan::new(fmu.model_description(), spec) {
        Ok(p) => p,
        Err(e) => return fail_open(sink, &e),
    };
    let to = if trace_calls {
        TraceTo::Buffered
    } else {
        TraceTo::Heartbeats
    };
    let call_logger = call_logger(sink, black_box.clone(), spec.start_time.unwrap_or(0.0), to);
    let instance_options = plan.instance_options(Some(call_logger), Some(message_handler(sink)));
    let mut rows = RowSender {
        sink: sink.clone(),
        columns: Vec::new(),
        values: Vec::new(),
    };
    let result = run_in_process(
        &fmu,
        &plan,
        driver,
        instance_options,
        &mut rows,
        Some(&black_box),
    );
    drop(fmu);
    let reply = match result {
        Ok(summary) => Reply::Finished {
            terminated_at: match summary.end {
                SimulationEnd::Terminated { time } => Some(time),
                SimulationEnd::StopTime => None,
            },
            steps: summary.steps,
            rows: summary.rows,
            last_time: summary.last_time,
        },
        Err(e) => Reply::SimulationFailed(RemoteError::new(&e)),
    };
    let mut s = lock(sink);
    s.send(&reply).map_err(ServeError::Reply)?;
    s.flush().map_err(ServeError::Reply)
}

/// `fmu validate --run` in the worker: fmi2's smoke test, each call's
/// trace line sent as it is made.
fn serve_smoke_test(
    path: &Path,
    unpack_cache: Option<PathBuf>,
    steps: u64,
    sink: &SharedSink,
    black_box: File,
) -> Result<(), ServeError> {
    let fmu = match open(path, unpack_cache) {
        Ok(f) => f,
        Err(e) => return fail_open(sink, &e),
    };
    let black_box = BlackBox::shared(black_box);
    let start = fmu
        .model_description()
        .default_experiment
        .and_then(|d| d.start_time)
        .unwrap_or(0.0);
    // The smoke test's first call.
    black_box::lock(&black_box).entering("fmi2Instantiate", start);
    let options = InstanceOptions {
        call_logger: Some(call_logger(
            sink,
            black_box.clone(),
            start,
            TraceTo::EachAtOnce,
        )),
        message_handler: Some(message_handler(sink)),
        ..InstanceOptions::default()
    };
    let report = fmi2::smoke_test_fmu(&fmu, steps, options);
    drop(fmu);
    let mut s = lock(sink);
    s.send(&Reply::SmokeTestDone {
        failure: report.failure,
    })
    .map_err(ServeError::Reply)?;
    s.flush().map_err(ServeError::Reply)
}

#[cfg(test)]
mod tests {
    use super::time_after_step;

    #[test]
    fn the_time_of_a_crash_in_a_simulation_is_the_end_of_the_last_step_done() {
        let line = "fmi2DoStep(currentCommunicationPoint=0.75, communicationStepSize=0.25, \
                    noSetFMUStatePriorToCurrentPoint=fmi2True) -> fmi2OK";
        assert_eq!(time_after_step(line), Some(1.0));
        assert_eq!(
            time_after_step("fmi2GetReal(vr=[1], nvr=1, value=[0.5]) -> fmi2OK"),
            None
        );
    }
}
