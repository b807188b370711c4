//! The typed errors of isolation.

use std::io;
use std::path::PathBuf;
use std::time::Duration;

use fmi2::simulation::RecorderError;

use crate::protocol::RemoteError;

/// How a worker stopped serving.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Death {
    /// Killed by a signal (a segfault is signal 11, SIGSEGV).
    Signal { number: i32, name: &'static str },
    /// Ended by a call of `exit` (or by returning from main).
    Exited { code: i32 },
    /// Did not answer within the step timeout, and was killed.
    TimedOut { after: Duration },
    /// Closed the connection without ending (yet).
    Hung,
}

/// The FMU's messages left out of a report to keep it bounded (see
/// [`crate::KEPT_LINES`], [`crate::KEPT_BYTES`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Omitted {
    /// Earlier messages no longer kept.
    pub messages: u64,
    /// Their size in bytes.
    pub bytes: u64,
}

impl std::fmt::Display for Death {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Death::Signal { number, name } => write!(f, "was killed by signal {number} ({name})"),
            Death::Exited { code } => write!(f, "exited with status {code}"),
            Death::TimedOut { after } => write!(
                f,
                "did not answer within the step timeout of {} s and was killed",
                after.as_secs_f64()
            ),
            Death::Hung => write!(f, "closed its connection"),
        }
    }
}

/// Why an isolated FMU could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorkerError {
    /// The worker process could not be started or did not connect.
    #[error("cannot start the FMU worker {}", .program.display())]
    Spawn {
        program: PathBuf,
        #[source]
        source: SpawnError,
    },
    /// The worker crashed, exited or hung while running the FMU.
    #[error(
        "the FMU {fmu} {death} during {call} at t = {time}{}",
        log_lines(log, omitted)
    )]
    Died {
        /// The FMU (model name and file).
        fmu: String,
        death: Death,
        /// The FMI function being executed (from the worker's black box).
        call: String,
        /// The communication time of that call.
        time: f64,
        /// The last lines the FMU logged or printed (each cut to
        /// [`crate::KEPT_LINE`] bytes).
        log: Vec<String>,
        /// What was logged or printed before them and not kept.
        omitted: Omitted,
    },
    /// The worker is gone (after an earlier failure).
    #[error("the FMU {fmu} is no longer available: its worker failed earlier")]
    Gone { fmu: String },
    /// The worker answered something that does not fit the protocol.
    #[error("the FMU worker of {fmu} broke the protocol: {reason}")]
    Protocol { fmu: String, reason: String },
    /// The isolated run failed inside the worker (opening the FMU,
    /// planning or running it): the worker's error, with its causes.
    #[error(transparent)]
    Simulation(RemoteError),
    /// The recorder failed on a row the worker sent (e.g. writing the
    /// output file).
    #[error("recording a row")]
    Recording(#[source] RecorderError),
}

/// Why a worker process could not be started.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SpawnError {
    #[error("creating its socket directory")]
    SocketDirectory(#[source] io::Error),
    #[error("binding {}", .socket.display())]
    Bind {
        socket: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("creating its black box")]
    BlackBox(#[source] io::Error),
    #[error("sharing its black box")]
    ShareBlackBox(#[source] io::Error),
    /// The program could not be run (the system's reason says it all).
    #[error(transparent)]
    Start(io::Error),
    #[error("reading its output")]
    ReadOutput(#[source] io::Error),
    #[error("cloning its socket")]
    CloneSocket(#[source] io::Error),
    #[error("setting up its socket")]
    SetUpSocket(#[source] io::Error),
    #[error("accepting its connection")]
    Accept(#[source] io::Error),
    /// It ended before connecting, having printed `output`.
    #[error("it ended ({status}) before connecting{}", printed(.output))]
    EndedBeforeConnecting {
        status: std::process::ExitStatus,
        output: Vec<String>,
    },
    /// It did not connect in time, having printed `output`.
    #[error("it did not connect within {} s{}", .after.as_secs(), printed(.output))]
    NoConnection {
        after: Duration,
        output: Vec<String>,
    },
}

fn printed(output: &[String]) -> String {
    if output.is_empty() {
        String::new()
    } else {
        format!("; it printed:\n    {}", output.join("\n    "))
    }
}

fn log_lines(log: &[String], omitted: &Omitted) -> String {
    if log.is_empty() {
        "; it logged nothing before".to_string()
    } else if omitted.messages == 0 {
        format!("; its last messages:\n    {}", log.join("\n    "))
    } else {
        format!(
            "; its last messages ({} earlier message{} ({} bytes) cut):\n    {}",
            omitted.messages,
            if omitted.messages == 1 { "" } else { "s" },
            omitted.bytes,
            log.join("\n    ")
        )
    }
}

/// The conventional name of signal `n` (Linux numbering).
pub(crate) fn signal_name(n: i32) -> &'static str {
    match n {
        1 => "SIGHUP",
        2 => "SIGINT",
        3 => "SIGQUIT",
        4 => "SIGILL",
        5 => "SIGTRAP",
        6 => "SIGABRT",
        7 => "SIGBUS",
        8 => "SIGFPE",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        13 => "SIGPIPE",
        14 => "SIGALRM",
        15 => "SIGTERM",
        24 => "SIGXCPU",
        25 => "SIGXFSZ",
        31 => "SIGSYS",
        _ => "signal",
    }
}
