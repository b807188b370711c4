//! The black box: where the worker notes, before each FMI call, which call
//! it is about to make and at what time, so that the parent can name the
//! call a crash happened in (not the last one answered).
//!
//! It is the worker's standard input, an anonymous temporary file the
//! parent keeps a handle of; one record at offset 0, rewritten with
//! `pwrite` (no reader is woken, nothing is buffered). A record is either a
//! call being entered or the trace line of a call that returned (for calls
//! no hook precedes: those inside a Model Exchange integration step), read
//! back as "the FMI call after ...".

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::sync::{Arc, Mutex};

use fmi2::{Fmi2Error, Interface, ModelDescription, Phase, StepOutcome, Stepper, Value};

/// Size of the black box record.
pub(crate) const BLACK_BOX_LEN: usize = 256;

const ENTERING: u8 = 0;
const RETURNED: u8 = 1;

/// The black box's record: the FMI call entered (or, for a trace line,
/// the last call returned) and its time.
pub(crate) fn read_black_box(file: &File) -> (String, f64) {
    let mut buf = [0u8; BLACK_BOX_LEN];
    if file.read_at(&mut buf, 0).unwrap_or(0) < 11 {
        return ("its start (before any FMI call)".into(), 0.0);
    }
    let time = f64::from_le_bytes(buf[..8].try_into().expect("8 bytes"));
    let kind = buf[8];
    let len = usize::from(u16::from_le_bytes([buf[9], buf[10]])).min(BLACK_BOX_LEN - 11);
    let text = String::from_utf8_lossy(&buf[11..11 + len]).into_owned();
    match (kind, text.is_empty()) {
        (_, true) => ("its start (before any FMI call)".into(), time),
        (RETURNED, false) => (format!("the FMI call after {text}"), time),
        _ => (text, time),
    }
}

/// The worker's end of the black box.
pub(crate) struct BlackBox {
    file: File,
    record: [u8; BLACK_BOX_LEN],
}

/// A [`BlackBox`] written by both the call trace and the stepper.
pub(crate) type SharedBlackBox = Arc<Mutex<BlackBox>>;

impl BlackBox {
    pub fn new(file: File) -> Self {
        BlackBox {
            file,
            record: [0; BLACK_BOX_LEN],
        }
    }

    pub fn shared(file: File) -> SharedBlackBox {
        Arc::new(Mutex::new(Self::new(file)))
    }

    /// The FMI function `call` is about to be called at `time`.
    pub fn entering(&mut self, call: &str, time: f64) {
        self.write(ENTERING, call, time);
    }

    /// The call of the trace line `line` returned (at `time`), or, for
    /// `fmi2FreeInstance`, whose line is traced before the call, is about
    /// to be made.
    pub fn traced(&mut self, line: &str, time: f64) {
        if line.starts_with("fmi2FreeInstance") {
            self.write(ENTERING, "fmi2FreeInstance", time);
        } else {
            self.write(RETURNED, line, time);
        }
    }

    fn write(&mut self, kind: u8, text: &str, time: f64) {
        let mut n = text.len().min(BLACK_BOX_LEN - 11);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        let record = &mut self.record;
        record[..8].copy_from_slice(&time.to_le_bytes());
        record[8] = kind;
        record[9..11].copy_from_slice(&(n as u16).to_le_bytes());
        record[11..11 + n].copy_from_slice(&text.as_bytes()[..n]);
        // A failed write only costs the crash report its last call.
        let _ = self.file.write_at(&record[..11 + n], 0);
    }
}

pub(crate) fn lock(black_box: &SharedBlackBox) -> std::sync::MutexGuard<'_, BlackBox> {
    black_box.lock().unwrap_or_else(|p| p.into_inner())
}

/// A [`Stepper`] that notes each FMI call in the black box before making
/// it. A Co-Simulation stepper makes one FMI call per method (those of its
/// names); a Model Exchange step is many calls of the integrator, which the
/// call trace notes as they return.
pub(crate) struct Announced<S> {
    pub inner: S,
    pub black_box: SharedBlackBox,
}

impl<S: Stepper> Announced<S> {
    fn enter(&self, call: &str, time: f64) {
        lock(&self.black_box).entering(call, time);
    }

    fn enter_now(&self, call: &str) {
        self.enter(call, self.inner.time());
    }
}

impl<S: Stepper> Stepper for Announced<S> {
    fn interface(&self) -> Interface {
        self.inner.interface()
    }
    fn model_description(&self) -> &ModelDescription {
        self.inner.model_description()
    }
    fn phase(&self) -> Phase {
        self.inner.phase()
    }
    fn time(&self) -> f64 {
        self.inner.time()
    }
    fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2SetDebugLogging");
        self.inner.set_debug_logging(on, categories)
    }
    fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Fmi2Error> {
        self.enter("fmi2SetupExperiment", start_time);
        self.inner
            .setup_experiment(tolerance, start_time, stop_time)
    }
    fn enter_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2EnterInitializationMode");
        self.inner.enter_initialization_mode()
    }
    fn exit_initialization_mode(&mut self) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2ExitInitializationMode");
        self.inner.exit_initialization_mode()
    }
    fn step(&mut self, current_time: f64, step_size: f64) -> Result<StepOutcome, Fmi2Error> {
        if self.inner.interface() == Interface::CoSimulation {
            self.enter("fmi2DoStep", current_time);
        }
        self.inner.step(current_time, step_size)
    }
    fn terminate(&mut self) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2Terminate");
        self.inner.terminate()
    }
    fn reset(&mut self) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2Reset");
        self.inner.reset()
    }
    fn get_real(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2GetReal");
        self.inner.get_real(vrs, values)
    }
    fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2SetReal");
        self.inner.set_real(vrs, values)
    }
    fn get_integer(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2GetInteger");
        self.inner.get_integer(vrs, values)
    }
    fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2SetInteger");
        self.inner.set_integer(vrs, values)
    }
    fn get_boolean(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2GetBoolean");
        self.inner.get_boolean(vrs, values)
    }
    fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2SetBoolean");
        self.inner.set_boolean(vrs, values)
    }
    fn get_string(&mut self, vrs: &[u32], values: &mut [String]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2GetString");
        self.inner.get_string(vrs, values)
    }
    fn set_string(&mut self, vrs: &[u32], values: &[&str]) -> Result<(), Fmi2Error> {
        self.enter_now("fmi2SetString");
        self.inner.set_string(vrs, values)
    }
    fn set_value(&mut self, name: &str, value: &Value) -> Result<(), Fmi2Error> {
        self.enter_now(match value {
            Value::Real(_) => "fmi2SetReal",
            Value::Integer(_) => "fmi2SetInteger",
            Value::Boolean(_) => "fmi2SetBoolean",
            Value::String(_) => "fmi2SetString",
        });
        self.inner.set_value(name, value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_call_entered_is_named_and_a_returned_one_is_the_one_before() {
        let file = tempfile::tempfile().unwrap();
        let mut bb = BlackBox::new(file.try_clone().unwrap());
        assert_eq!(read_black_box(&file).0, "its start (before any FMI call)");
        bb.entering("fmi2DoStep", 1.5);
        assert_eq!(read_black_box(&file), ("fmi2DoStep".to_string(), 1.5));
        bb.traced("fmi2GetReal(vr=[1], nvr=1, value=[0.5]) -> fmi2OK", 2.0);
        assert_eq!(
            read_black_box(&file).0,
            "the FMI call after fmi2GetReal(vr=[1], nvr=1, value=[0.5]) -> fmi2OK"
        );
        bb.traced("fmi2FreeInstance()", 2.0);
        assert_eq!(read_black_box(&file).0, "fmi2FreeInstance");
    }
}
