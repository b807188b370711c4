//! Where the FMU's log messages go.
//!
//! Each instance owns one [`LogSink`]; the C logger shim formats the FMU's
//! printf-style message and the FFI trampoline hands it here. Every message
//! goes to the `log` crate (target `fmi2::fmu`), into a ring of the last
//! [`RECENT_CAPACITY`] messages (attached to the next [`crate::Fmi2Error::CallFailed`]),
//! and, while logging is on, into the list that
//! [`crate::CoSimulationInstance::take_log`] drains.
//!
//! Callers can also have every message handed to them as it is logged
//! ([`MessageHandler`], e.g. to print it), and every FMI call traced with
//! its arguments and status ([`CallLogger`]); both are set through
//! [`crate::InstanceOptions`].
//!
//! A mutex guards the buffers because an FMU may log from threads of its
//! own; it is only taken when the FMU logs or when an error is built, never
//! on the step hot path.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::error::Fmi2Status;

/// Messages kept for error reports.
pub const RECENT_CAPACITY: usize = 64;

/// Upper bound of the `take_log` list, so a chatty FMU that is never drained
/// cannot exhaust memory. Older records are kept; newer ones are counted as
/// dropped (and still reach the `log` crate).
pub const COLLECT_CAPACITY: usize = 1_000_000;

/// Receives one line per FMI call made through an instance:
/// `fmi2DoStep(currentCommunicationPoint=0, communicationStepSize=0.1,
/// noSetFMUStatePriorToCurrentPoint=fmi2True) -> fmi2OK`. Called on the
/// thread driving the instance, only while tracing is on, so it costs
/// nothing otherwise.
pub type CallLogger = Box<dyn FnMut(&str) + Send>;

/// Receives every message the FMU logs, when it logs it (possibly on a
/// thread of the FMU's own, hence `Sync`).
pub type MessageHandler = Arc<dyn Fn(&LogRecord) + Send + Sync>;

/// One message logged by the FMU.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogRecord {
    /// The instance name the FMU reported.
    pub instance_name: String,
    /// The status the FMU attached to the message.
    pub status: Fmi2Status,
    /// The log category (e.g. `logStatusError`).
    pub category: String,
    /// The formatted message text.
    pub message: String,
}

impl LogRecord {
    /// One-line rendering used in error messages.
    pub fn summary(&self) -> String {
        if self.category.is_empty() {
            format!("[{}] {}", self.status, self.message)
        } else {
            format!("[{} {}] {}", self.status, self.category, self.message)
        }
    }
}

#[derive(Debug, Default)]
struct Buffers {
    recent: VecDeque<String>,
    collected: Vec<LogRecord>,
    collecting: bool,
    dropped: usize,
}

/// Per-instance log buffers (see the module docs).
#[derive(Default)]
pub struct LogSink {
    buffers: Mutex<Buffers>,
    handler: Option<MessageHandler>,
}

impl std::fmt::Debug for LogSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogSink")
            .field("buffers", &self.buffers)
            .field("handler", &self.handler.is_some())
            .finish()
    }
}

impl LogSink {
    /// A sink that collects records for `take_log` when `collecting`.
    #[cfg(test)]
    pub fn new(collecting: bool) -> Self {
        Self::with_handler(collecting, None)
    }

    /// A sink that collects records for `take_log` when `collecting` and
    /// hands each record to `handler`.
    pub fn with_handler(collecting: bool, handler: Option<MessageHandler>) -> Self {
        LogSink {
            buffers: Mutex::new(Buffers {
                collecting,
                ..Buffers::default()
            }),
            handler,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Buffers> {
        // A panic while holding the lock cannot leave the buffers in an
        // inconsistent state worth refusing, so recover from poisoning.
        self.buffers.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Records one message (called from the logger callback).
    pub fn record(&self, record: LogRecord) {
        if let Some(handler) = &self.handler {
            handler(&record);
        }
        let level = match record.status {
            Fmi2Status::Ok | Fmi2Status::Pending => log::Level::Info,
            Fmi2Status::Warning | Fmi2Status::Discard => log::Level::Warn,
            Fmi2Status::Error | Fmi2Status::Fatal | Fmi2Status::Unknown(_) => log::Level::Error,
        };
        log::log!(
            target: "fmi2::fmu",
            level,
            "[{}] {}: {}",
            record.instance_name,
            record.category,
            record.message
        );
        let mut b = self.lock();
        if b.recent.len() == RECENT_CAPACITY {
            b.recent.pop_front();
        }
        b.recent.push_back(record.summary());
        if b.collecting {
            if b.collected.len() < COLLECT_CAPACITY {
                b.collected.push(record);
            } else {
                b.dropped += 1;
            }
        }
    }

    /// Turns collection for `take_log` on or off.
    pub fn set_collecting(&self, on: bool) {
        self.lock().collecting = on;
    }

    /// Drains the collected records.
    pub fn take(&self) -> Vec<LogRecord> {
        let mut b = self.lock();
        if b.dropped > 0 {
            log::warn!(
                target: "fmi2",
                "{} FMU log records were not kept (take_log buffer full)",
                b.dropped
            );
            b.dropped = 0;
        }
        std::mem::take(&mut b.collected)
    }

    /// Drains the ring of recent messages (for an error report).
    pub fn drain_recent(&self) -> Vec<String> {
        self.lock().recent.drain(..).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(i: usize) -> LogRecord {
        LogRecord {
            instance_name: "inst".into(),
            status: Fmi2Status::Ok,
            category: "cat".into(),
            message: format!("message {i}"),
        }
    }

    #[test]
    fn recent_ring_keeps_only_the_last_64_messages() {
        let sink = LogSink::new(false);
        for i in 0..100 {
            sink.record(rec(i));
        }
        let recent = sink.drain_recent();
        assert_eq!(recent.len(), RECENT_CAPACITY);
        assert!(recent[0].ends_with("message 36"));
        assert!(recent[63].ends_with("message 99"));
        assert!(sink.drain_recent().is_empty());
    }

    #[test]
    fn take_returns_everything_only_while_collecting() {
        let sink = LogSink::new(false);
        sink.record(rec(0));
        assert!(sink.take().is_empty());
        sink.set_collecting(true);
        for i in 1..=100 {
            sink.record(rec(i));
        }
        let all = sink.take();
        assert_eq!(all.len(), 100);
        assert_eq!(all[99].message, "message 100");
        assert!(sink.take().is_empty());
    }
}
