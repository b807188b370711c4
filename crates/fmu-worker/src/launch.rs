//! Starting a worker and talking to it: the parent's side of one worker
//! process.
//!
//! * **Channel**: a Unix socket. The parent binds it in a fresh private
//!   directory (`$TMPDIR/tclrl-worker-<pid>-*`, mode 0700), the worker
//!   connects, and the parent removes the directory at once: while the
//!   worker runs, nothing of it is on disk. A directory left by a parent
//!   killed in that instant is swept by the next spawn.
//! * **Black box**: the worker's standard input is an anonymous temporary
//!   file (unlinked from the start). Before every FMI call the worker writes
//!   the call's name and time at its offset 0 (`pwrite`, no reader is woken),
//!   so after a crash the parent reads which call was running.
//! * **Output**: the worker's stdout and stderr (whatever the FMU prints)
//!   are read by two threads, passed on to the parent's stderr and kept,
//!   with the FMU's log messages, in a ring of the last [`KEPT_LINES`]
//!   lines for the error report. The FMU never writes into the protocol.
//! * **Death**: a closed socket or an expired step timeout ends the
//!   worker (killed if still alive) and becomes [`WorkerError::Died`] with
//!   the exit status or signal, the black box's call and time, and the ring.
//! * The worker exits when the socket closes, and a watchdog in it exits
//!   when the parent is gone, even while the FMU loops forever.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::os::unix::fs::FileExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::error::{signal_name, Death, WorkerError};
use crate::protocol::{self, Reply, Request};

/// Lines of FMU output and log messages kept for an error report.
pub const KEPT_LINES: usize = 20;
/// Size of the black box record.
pub(crate) const BLACK_BOX_LEN: usize = 256;
/// How long a worker may take to start and connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// How to start a worker process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerCommand {
    /// The executable.
    pub program: PathBuf,
    /// Arguments before the socket path (e.g. `["__fmu-worker"]`).
    pub args: Vec<OsString>,
}

impl WorkerCommand {
    /// The environment variable naming a worker binary (`tclrl-fmu-worker`)
    /// to use instead of the default.
    pub const ENV: &'static str = "TCLRL_FMU_WORKER";

    /// A worker binary that takes the socket path as its only argument
    /// (`tclrl-fmu-worker`).
    pub fn binary(program: impl Into<PathBuf>) -> Self {
        WorkerCommand {
            program: program.into(),
            args: Vec::new(),
        }
    }

    /// `$TCLRL_FMU_WORKER` if set, else this very executable run with
    /// `args` (how `tclrl` serves as its own worker: `tclrl __fmu-worker`).
    pub fn this_executable(args: &[&str]) -> io::Result<Self> {
        if let Some(p) = std::env::var_os(Self::ENV).filter(|p| !p.is_empty()) {
            return Ok(Self::binary(p));
        }
        Ok(WorkerCommand {
            program: std::env::current_exe()?,
            args: args.iter().map(OsString::from).collect(),
        })
    }
}

/// How FMUs are isolated.
#[derive(Debug, Clone, PartialEq)]
pub struct IsolationOptions {
    pub command: WorkerCommand,
    /// Longest time one exchange with the worker (a step, an
    /// initialisation, a reset) may take; `None`: no limit.
    pub step_timeout: Option<Duration>,
    /// Unpack cache the worker opens the FMU through (see `fmi2`).
    pub unpack_cache: Option<PathBuf>,
    /// Pass what the FMU prints on to this process's stderr.
    pub forward_output: bool,
}

impl IsolationOptions {
    /// Workers of `command`, no timeout, no cache, output forwarded.
    pub fn new(command: WorkerCommand) -> Self {
        IsolationOptions {
            command,
            step_timeout: None,
            unpack_cache: None,
            forward_output: true,
        }
    }
}

type Ring = Arc<Mutex<VecDeque<String>>>;

fn push_line(ring: &Ring, line: String) {
    let mut r = ring.lock().unwrap_or_else(|p| p.into_inner());
    if r.len() == KEPT_LINES {
        r.pop_front();
    }
    r.push_back(line);
}

/// Read lines of `pipe` into the ring (and on to stderr) until it closes.
fn drain(
    pipe: impl Read + Send + 'static,
    ring: Ring,
    forward: bool,
) -> io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("fmu-worker-output".into())
        .spawn(move || {
            let mut r = BufReader::new(pipe);
            let mut line = Vec::new();
            loop {
                line.clear();
                match r.read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {
                        let text = String::from_utf8_lossy(&line).trim_end().to_string();
                        if forward {
                            eprintln!("{text}");
                        }
                        push_line(&ring, text);
                    }
                }
            }
        })
}

/// Whether process `pid` is alive (Linux: `/proc/<pid>` exists).
fn alive(pid: &str) -> bool {
    Path::new("/proc").join(pid).exists()
}

/// Remove socket directories of parents that are gone.
fn sweep_stale_dirs() {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(rest) = name.strip_prefix("tclrl-worker-") {
            let pid = rest.split('-').next().unwrap_or("");
            if !pid.is_empty() && !alive(pid) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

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
        (1, false) => (format!("the FMI call after {text}"), time),
        _ => (text, time),
    }
}

/// Write the black box's record (see [`read_black_box`]): `kind` 0 for a
/// call being entered, 1 for the trace line of the last call returned.
pub(crate) fn write_black_box(
    file: &File,
    record: &mut [u8; BLACK_BOX_LEN],
    kind: u8,
    text: &str,
    time: f64,
) {
    let mut n = text.len().min(BLACK_BOX_LEN - 11);
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    record[..8].copy_from_slice(&time.to_le_bytes());
    record[8] = kind;
    record[9..11].copy_from_slice(&(n as u16).to_le_bytes());
    record[11..11 + n].copy_from_slice(&text.as_bytes()[..n]);
    // A failed write only costs the crash report its last call.
    let _ = file.write_at(&record[..11 + n], 0);
}

/// One live worker process and its connection.
pub(crate) struct Connection {
    /// What it runs, for messages.
    pub fmu: String,
    child: Child,
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    black_box: File,
    ring: Ring,
    threads: Vec<JoinHandle<()>>,
    step_timeout: Option<Duration>,
    wbuf: Vec<u8>,
    rbuf: Vec<u8>,
    /// Set once the worker failed: every later call fails at once.
    pub dead: bool,
}

impl Connection {
    /// Start a worker for the FMU described as `fmu`.
    pub fn spawn(options: &IsolationOptions, fmu: String) -> Result<Connection, WorkerError> {
        let program = options.command.program.clone();
        let spawn_err = |reason: String| WorkerError::Spawn {
            program: program.clone(),
            reason,
        };
        sweep_stale_dirs();
        let dir = tempfile::Builder::new()
            .prefix(&format!("tclrl-worker-{}-", std::process::id()))
            .tempdir()
            .map_err(|e| spawn_err(format!("creating its socket directory: {e}")))?;
        let socket = dir.path().join("s");
        let listener = UnixListener::bind(&socket)
            .map_err(|e| spawn_err(format!("binding {}: {e}", socket.display())))?;
        let black_box =
            tempfile::tempfile().map_err(|e| spawn_err(format!("creating its black box: {e}")))?;
        let child_box = black_box
            .try_clone()
            .map_err(|e| spawn_err(format!("sharing its black box: {e}")))?;
        let mut child = Command::new(&options.command.program)
            .args(&options.command.args)
            .arg(&socket)
            .stdin(Stdio::from(child_box))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| spawn_err(e.to_string()))?;
        let ring: Ring = Arc::new(Mutex::new(VecDeque::new()));
        let mut threads = Vec::new();
        for pipe in [
            child
                .stdout
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
            child
                .stderr
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
        ]
        .into_iter()
        .flatten()
        {
            match drain(pipe, ring.clone(), options.forward_output) {
                Ok(t) => threads.push(t),
                Err(e) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(spawn_err(format!("reading its output: {e}")));
                }
            }
        }
        let stream = match accept(&listener, &mut child) {
            Ok(s) => s,
            Err(reason) => {
                let _ = child.kill();
                let _ = child.wait();
                for t in threads {
                    let _ = t.join();
                }
                let lines: Vec<String> = ring
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .iter()
                    .cloned()
                    .collect();
                let output = if lines.is_empty() {
                    String::new()
                } else {
                    format!("; it printed:\n    {}", lines.join("\n    "))
                };
                return Err(spawn_err(format!("{reason}{output}")));
            }
        };
        drop(listener);
        drop(dir);
        let writer = stream
            .try_clone()
            .map_err(|e| spawn_err(format!("cloning its socket: {e}")))?;
        Ok(Connection {
            fmu,
            child,
            reader: BufReader::new(stream),
            writer,
            black_box,
            ring,
            threads,
            step_timeout: options.step_timeout,
            wbuf: Vec::new(),
            rbuf: Vec::new(),
            dead: false,
        })
    }

    /// The worker's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Send one request.
    pub fn send(&mut self, req: &Request) -> Result<(), WorkerError> {
        if self.dead {
            return Err(WorkerError::Gone {
                fmu: self.fmu.clone(),
            });
        }
        if protocol::send(&mut self.writer, req, &mut self.wbuf).is_err() {
            return Err(self.died(None));
        }
        Ok(())
    }

    /// The next reply other than a log message (those go to the ring and
    /// to the `log` crate), within the step timeout.
    pub fn recv(&mut self) -> Result<Reply, WorkerError> {
        let deadline = self.step_timeout.map(|t| (Instant::now() + t, t));
        loop {
            if let Some((at, _)) = deadline {
                let left = at.saturating_duration_since(Instant::now());
                let left = left.max(Duration::from_millis(1));
                let _ = self.reader.get_ref().set_read_timeout(Some(left));
            }
            match protocol::recv::<Reply>(&mut self.reader, &mut self.rbuf) {
                Ok(Some(Reply::Log {
                    level,
                    instance,
                    category,
                    message,
                })) => {
                    let lvl = match level {
                        1 => log::Level::Error,
                        2 => log::Level::Warn,
                        _ => log::Level::Info,
                    };
                    // As fmi2 logs an FMU's message in process.
                    log::log!(target: "fmi2::fmu", lvl, "[{instance}] {category}: {message}");
                    push_line(&self.ring, format!("[{category}] {message}"));
                }
                Ok(Some(reply)) => return Ok(reply),
                Ok(None) => return Err(self.died(None)),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Err(self.died(deadline.map(|d| d.1)))
                }
                Err(e) if e.kind() == io::ErrorKind::InvalidData => {
                    self.dead = true;
                    let _ = self.child.kill();
                    return Err(WorkerError::Protocol {
                        fmu: self.fmu.clone(),
                        reason: e.to_string(),
                    });
                }
                Err(_) => return Err(self.died(None)),
            }
        }
    }

    /// The worker is gone or must go: end it and say how it died.
    pub fn died(&mut self, timed_out: Option<Duration>) -> WorkerError {
        self.dead = true;
        if timed_out.is_some() {
            let _ = self.child.kill();
        }
        // A worker that closed the socket but lingers gets a moment to end.
        let started = Instant::now();
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if started.elapsed() < Duration::from_secs(2) => {
                    std::thread::sleep(Duration::from_millis(2))
                }
                _ => {
                    let _ = self.child.kill();
                    break self.child.wait().ok();
                }
            }
        };
        // Let the output threads take in the last lines.
        let started = Instant::now();
        while self.threads.iter().any(|t| !t.is_finished())
            && started.elapsed() < Duration::from_millis(500)
        {
            std::thread::sleep(Duration::from_millis(2));
        }
        let death = match (timed_out, status) {
            (Some(after), _) => Death::TimedOut { after },
            (None, Some(s)) => match (s.signal(), s.code()) {
                (Some(n), _) => Death::Signal {
                    number: n,
                    name: signal_name(n),
                },
                (None, Some(code)) => Death::Exited { code },
                (None, None) => Death::Hung,
            },
            (None, None) => Death::Hung,
        };
        let (call, time) = read_black_box(&self.black_box);
        let log = self
            .ring
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .iter()
            .cloned()
            .collect();
        WorkerError::Died {
            fmu: self.fmu.clone(),
            death,
            call,
            time,
            log,
        }
    }
}

/// Wait for the worker to connect (or to die trying).
fn accept(listener: &UnixListener, child: &mut Child) -> Result<UnixStream, String> {
    listener
        .set_nonblocking(true)
        .map_err(|e| format!("setting up its socket: {e}"))?;
    let started = Instant::now();
    loop {
        match listener.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false)
                    .map_err(|e| format!("setting up its socket: {e}"))?;
                return Ok(s);
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(format!("it ended ({status}) before connecting"));
                }
                if started.elapsed() > CONNECT_TIMEOUT {
                    return Err(format!(
                        "it did not connect within {} s",
                        CONNECT_TIMEOUT.as_secs()
                    ));
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            Err(e) => return Err(format!("accepting its connection: {e}")),
        }
    }
}

impl Drop for Connection {
    fn drop(&mut self) {
        // Closing the socket ends the worker's loop: it frees the instance
        // and exits. One that does not within a second is killed.
        let _ = self.writer.shutdown(std::net::Shutdown::Both);
        let started = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if started.elapsed() < Duration::from_secs(1) => {
                    std::thread::sleep(Duration::from_millis(1))
                }
                _ => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    break;
                }
            }
        }
    }
}
