//! What parent and worker say to each other over their Unix socket: one
//! frame per message, a little-endian `u32` length then the message in
//! postcard (compact binary serde: exact `f64`s, NaN and infinities
//! included).
//!
//! A simulator session is `Open`, then `Batch`es, each answered by
//! `Done` or `Failed` (with any number of `Log` frames before it). A batch
//! carries every call the proxy could defer (sets, resets, initialisation)
//! and at most one step, then the values to read, so that one step of an
//! episode is one round trip. A simulation session (`fmu simulate`) is
//! `Simulate`, answered by `Row`s, `NonFinite`, `Trace`, `Log` and
//! `Heartbeat` frames and a final `Finished` or `SimulationFailed`. A
//! smoke test (`fmu validate --run`) is `SmokeTest`, answered by a `Trace`
//! per FMI call, `Log` frames and a final `SmokeTestDone` (or
//! `SimulationFailed` when the FMU cannot be opened).

use std::io::{self, Read, Write};
use std::path::PathBuf;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use simulator::SimError;

/// The largest frame accepted (a corrupt length must not allocate
/// gigabytes; frames are read as their bytes arrive, never allocated from
/// the length alone).
pub const MAX_FRAME: usize = 64 << 20;

/// A call the proxy makes on the worker's simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Op {
    Set { ids: Vec<u32>, values: Vec<f64> },
    Initialize { start_time: f64 },
    Step { h: f64 },
    Reset,
    Reinstantiate,
    SaveSnapshot,
    RestoreSnapshot,
}

impl Op {
    /// The simulator method, for messages.
    pub fn name(&self) -> &'static str {
        match self {
            Op::Set { .. } => "set",
            Op::Initialize { .. } => "initialize",
            Op::Step { .. } => "step",
            Op::Reset => "reset",
            Op::Reinstantiate => "reinstantiate",
            Op::SaveSnapshot => "save_snapshot",
            Op::RestoreSnapshot => "restore_snapshot",
        }
    }
}

/// How the worker drives the FMU: its interface (`None`: the FMU's
/// default) and, for Model Exchange, the integrator.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Drive {
    pub interface: Option<fmi2::Interface>,
    pub driver: me_driver::DriverOptions,
}

impl Drive {
    /// `interface` (`None`: the FMU's default) integrated with `driver`.
    pub fn new(interface: Option<fmi2::Interface>, driver: &me_driver::DriverOptions) -> Drive {
        Drive {
            interface,
            driver: driver.clone(),
        }
    }
}

/// An error of the worker's side as it crosses the process boundary: its
/// message and, as its source, what caused it, so that the parent reports
/// it as the same chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RemoteError {
    pub message: String,
    pub cause: Option<Box<RemoteError>>,
}

impl RemoteError {
    /// `e` and its chain of sources.
    pub fn new(e: &(dyn std::error::Error + 'static)) -> RemoteError {
        RemoteError {
            message: e.to_string(),
            cause: e.source().map(|s| Box::new(RemoteError::new(s))),
        }
    }
}

impl std::fmt::Display for RemoteError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for RemoteError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.cause
            .as_deref()
            .map(|c| c as &(dyn std::error::Error + 'static))
    }
}

/// Parent to worker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Request {
    /// Open the FMU (through the unpack cache, if given) and instantiate it.
    Open {
        fmu: PathBuf,
        unpack_cache: Option<PathBuf>,
        drive: Drive,
    },
    /// `ops` in order, then read `get` (if any) into the reply.
    Batch { ops: Vec<Op>, get: Option<Vec<u32>> },
    /// Run fmi2's simulation loop, streaming its rows (and with
    /// `trace_calls` every FMI call's trace line, `--fmi-logging`).
    Simulate {
        fmu: PathBuf,
        unpack_cache: Option<PathBuf>,
        spec: Box<fmi2::SimulationSpec>,
        driver: me_driver::DriverOptions,
        trace_calls: bool,
    },
    /// Run fmi2's life-cycle smoke test (`fmu validate --run`) with
    /// `steps` steps, streaming each call's trace line.
    SmokeTest {
        fmu: PathBuf,
        unpack_cache: Option<PathBuf>,
        steps: u64,
    },
}

/// A [`SimError`] as it crosses the process boundary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum WireError {
    UnknownVariable {
        name: String,
        hint: String,
    },
    InvalidValue {
        name: String,
        value: f64,
        reason: String,
    },
    NonFinite {
        name: String,
        value: f64,
        time: f64,
    },
    Simulation {
        time: f64,
        message: String,
    },
    /// Anything else, as its message.
    Other(String),
}

impl From<&SimError> for WireError {
    fn from(e: &SimError) -> Self {
        match e {
            SimError::UnknownVariable { name, hint } => WireError::UnknownVariable {
                name: name.clone(),
                hint: hint.clone(),
            },
            SimError::InvalidValue {
                name,
                value,
                reason,
            } => WireError::InvalidValue {
                name: name.clone(),
                value: *value,
                reason: reason.clone(),
            },
            SimError::NonFinite { name, value, time } => WireError::NonFinite {
                name: name.clone(),
                value: *value,
                time: *time,
            },
            SimError::Simulation { time, message, .. } => WireError::Simulation {
                time: *time,
                message: message.clone(),
            },
            other => WireError::Other(other.to_string()),
        }
    }
}

impl From<WireError> for SimError {
    fn from(e: WireError) -> Self {
        match e {
            WireError::UnknownVariable { name, hint } => SimError::UnknownVariable { name, hint },
            WireError::InvalidValue {
                name,
                value,
                reason,
            } => SimError::InvalidValue {
                name,
                value,
                reason,
            },
            WireError::NonFinite { name, value, time } => SimError::NonFinite { name, value, time },
            WireError::Simulation { time, message } => SimError::Simulation {
                time,
                message,
                source: None,
            },
            WireError::Other(m) => SimError::Other(m),
        }
    }
}

/// A recorded value of `fmu simulate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum WireValue {
    Real(f64),
    Integer(i32),
    Boolean(bool),
    String(String),
}

impl From<&fmi2::Value> for WireValue {
    fn from(v: &fmi2::Value) -> Self {
        match v {
            fmi2::Value::Real(x) => WireValue::Real(*x),
            fmi2::Value::Integer(x) => WireValue::Integer(*x),
            fmi2::Value::Boolean(x) => WireValue::Boolean(*x),
            fmi2::Value::String(x) => WireValue::String(x.clone()),
        }
    }
}

impl From<WireValue> for fmi2::Value {
    fn from(v: WireValue) -> Self {
        match v {
            WireValue::Real(x) => fmi2::Value::Real(x),
            WireValue::Integer(x) => fmi2::Value::Integer(x),
            WireValue::Boolean(x) => fmi2::Value::Boolean(x),
            WireValue::String(x) => fmi2::Value::String(x),
        }
    }
}

/// Worker to parent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Reply {
    /// The FMU is open and instantiated.
    Opened,
    /// A batch succeeded: the time after it, whether its step (if any)
    /// ended with the model terminating itself, the values read.
    Done {
        time: f64,
        terminated: bool,
        values: Vec<f64>,
    },
    /// Op `op` of the batch failed (the ones before it were done).
    Failed {
        op: u32,
        time: f64,
        error: WireError,
    },
    /// A message the FMU logged (`level` as the `log` crate's, 1 = error),
    /// cut to [`crate::MAX_LINE`] bytes: `cut` more were left out.
    Log {
        level: u8,
        instance: String,
        category: String,
        message: String,
        cut: u64,
    },
    /// `fmu simulate`: one row.
    Row { time: f64, values: Vec<WireValue> },
    /// `fmu simulate`: the first non-finite value of column `column`.
    NonFinite { column: u32, time: f64, value: f64 },
    /// `fmu simulate`: one FMI call's trace line.
    Trace(String),
    /// `fmu simulate`: still working (keeps a step timeout from expiring
    /// during long stretches without rows).
    Heartbeat,
    /// `fmu simulate` ended.
    Finished {
        terminated_at: Option<f64>,
        steps: u64,
        rows: u64,
        last_time: f64,
    },
    /// `fmu simulate` failed (or opening the FMU did).
    SimulationFailed(RemoteError),
    /// The smoke test ran to its end: its first failure, if any.
    SmokeTestDone { failure: Option<String> },
}

/// Encode `msg` as one frame into `buf` (cleared first).
pub fn encode<T: Serialize>(msg: &T, buf: &mut Vec<u8>) -> io::Result<()> {
    buf.clear();
    buf.extend_from_slice(&[0; 4]);
    let mut out = postcard::to_extend(msg, std::mem::take(buf))
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
    let len = u32::try_from(out.len() - 4)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "frame too large"))?;
    out[..4].copy_from_slice(&len.to_le_bytes());
    *buf = out;
    Ok(())
}

/// Write `msg` as one frame (one `write_all` of a prepared buffer).
pub fn send<T: Serialize>(w: &mut impl Write, msg: &T, buf: &mut Vec<u8>) -> io::Result<()> {
    encode(msg, buf)?;
    w.write_all(buf)
}

/// Read one frame into `buf` and decode it; `Ok(None)` at a clean end of
/// the stream (before a frame's first byte).
pub fn recv<T: DeserializeOwned>(r: &mut impl Read, buf: &mut Vec<u8>) -> io::Result<Option<T>> {
    let mut len = [0u8; 4];
    match r.read(&mut len[..1]) {
        Ok(0) => return Ok(None),
        Ok(_) => {}
        Err(e) => return Err(e),
    }
    r.read_exact(&mut len[1..])?;
    let len = u32::from_le_bytes(len) as usize;
    if len > MAX_FRAME {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("frame of {len} bytes is beyond the limit of {MAX_FRAME}"),
        ));
    }
    buf.clear();
    let got = r.take(len as u64).read_to_end(buf)?;
    if got < len {
        return Err(io::ErrorKind::UnexpectedEof.into());
    }
    postcard::from_bytes(buf)
        .map(Some)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_with_exact_floats_nan_and_infinity() {
        let msg = Reply::Done {
            time: 0.1 + 0.2,
            terminated: false,
            values: vec![f64::NAN, f64::INFINITY, -0.0, 1e-308, f64::MAX],
        };
        let mut buf = Vec::new();
        let mut wire = Vec::new();
        send(&mut wire, &msg, &mut buf).unwrap();
        send(&mut wire, &Reply::Opened, &mut buf).unwrap();
        let mut r = &wire[..];
        let back: Reply = recv(&mut r, &mut buf).unwrap().unwrap();
        let Reply::Done { time, values, .. } = back else {
            panic!("{back:?}")
        };
        assert_eq!(time, 0.1 + 0.2);
        assert!(values[0].is_nan());
        assert_eq!(values[1], f64::INFINITY);
        assert!(values[2].is_sign_negative());
        assert_eq!(&values[3..], &[1e-308, f64::MAX]);
        assert_eq!(
            recv::<Reply>(&mut r, &mut buf).unwrap(),
            Some(Reply::Opened)
        );
        assert_eq!(recv::<Reply>(&mut r, &mut buf).unwrap(), None);
    }

    #[test]
    fn a_truncated_or_oversized_frame_is_an_error() {
        let mut buf = Vec::new();
        let mut wire = Vec::new();
        send(&mut wire, &Reply::Trace("fmi2DoStep(...)".into()), &mut buf).unwrap();
        let cut = &wire[..wire.len() - 2];
        assert!(recv::<Reply>(&mut &cut[..], &mut buf).is_err());
        let huge = (MAX_FRAME as u32 + 1).to_le_bytes();
        assert!(recv::<Reply>(&mut &huge[..], &mut buf).is_err());
        let four_gb = u32::MAX.to_le_bytes();
        assert!(recv::<Reply>(&mut &four_gb[..], &mut buf).is_err());
    }

    #[test]
    fn a_length_prefix_alone_allocates_nothing() {
        let mut wire = (MAX_FRAME as u32).to_le_bytes().to_vec();
        wire.extend_from_slice(b"only a few bytes");
        let mut buf = Vec::new();
        let e = recv::<Reply>(&mut &wire[..], &mut buf).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::UnexpectedEof);
        assert!(buf.capacity() < 1 << 20, "{} bytes", buf.capacity());
    }

    #[test]
    fn a_simulation_spec_crosses_the_boundary_as_it_is() {
        let request = Request::Simulate {
            fmu: "m.fmu".into(),
            unpack_cache: Some("/cache".into()),
            spec: Box::new(fmi2::SimulationSpec {
                interface: Some(fmi2::Interface::ModelExchange),
                stop_time: Some(0.1 + 0.2),
                start_values: vec![("k".into(), "0.7".into())],
                input_file: Some("u.csv".into()),
                interpolation: fmi2::Interpolation::Linear,
                timeout: Some(std::time::Duration::from_millis(1500)),
                debug_logging: Some(Vec::new()),
                instance_name: Some("tclrl".into()),
                ..Default::default()
            }),
            driver: me_driver::DriverOptions {
                method: me_driver::Method::Tsit45,
                absolute_tolerance: Some(1e-9),
                ..Default::default()
            },
            trace_calls: true,
        };
        let (mut buf, mut wire) = (Vec::new(), Vec::new());
        send(&mut wire, &request, &mut buf).unwrap();
        let back: Request = recv(&mut &wire[..], &mut buf).unwrap().unwrap();
        assert_eq!(back, request);
    }

    #[test]
    fn a_worker_side_error_keeps_its_causes_across_the_boundary() {
        #[derive(Debug, thiserror::Error)]
        #[error("opening m.fmu")]
        struct Opening(#[source] std::io::Error);
        let e = Opening(io::Error::new(io::ErrorKind::NotFound, "no such file"));
        let (mut buf, mut wire) = (Vec::new(), Vec::new());
        send(
            &mut wire,
            &Reply::SimulationFailed(RemoteError::new(&e)),
            &mut buf,
        )
        .unwrap();
        let Some(Reply::SimulationFailed(back)) = recv(&mut &wire[..], &mut buf).unwrap() else {
            panic!("not a failure")
        };
        assert_eq!(back.to_string(), "opening m.fmu");
        let cause = std::error::Error::source(&back).expect("its cause");
        assert_eq!(cause.to_string(), "no such file");
        assert!(cause.source().is_none());
    }

    #[test]
    fn simulator_errors_keep_their_kind_across_the_boundary() {
        let e = SimError::NonFinite {
            name: "y".into(),
            value: f64::NAN,
            time: 2.5,
        };
        let back = SimError::from(WireError::from(&e));
        assert!(
            matches!(back, SimError::NonFinite { ref name, time, .. } if name == "y" && time == 2.5)
        );
        let e = SimError::Simulation {
            time: 1.0,
            message: "fmi2DoStep failed".into(),
            source: None,
        };
        assert_eq!(
            SimError::from(WireError::from(&e)).to_string(),
            e.to_string()
        );
    }
}
