//! Starting a worker and talking to it: the parent's side of one worker
//! process.
//!
//! * **Channel**: a Unix socket. The parent binds it in a fresh private
//!   directory (`$TMPDIR/tclrl-worker-<pid>-*`, mode 0700), the worker
//!   connects, and the parent removes the directory at once: while the
//!   worker runs, nothing of it is on disk. A directory left by a parent
//!   killed in that instant is swept by the next spawn. Frames are read in
//!   bounded chunks; a length beyond [`protocol::MAX_FRAME`] is a protocol
//!   error before anything of it is stored.
//! * **Black box**: the worker's standard input is an anonymous temporary
//!   file (unlinked from the start). Before every FMI call the worker writes
//!   the call's name and time at its offset 0 (`pwrite`, no reader is woken),
//!   so after a crash the parent reads which call was running.
//! * **Output**: the worker's stdout and stderr (whatever the FMU prints)
//!   are read by two threads, passed on to the parent's stderr and kept,
//!   with the FMU's log messages, for the error report, bounded in bytes
//!   (see [`crate::output`]). The FMU never writes into the protocol.
//! * **Death**: the worker leads a process group of its own (see
//!   [`crate::group`]). While waiting for an answer the parent watches the
//!   worker's pid every [`WATCH_EVERY`], so a worker that died is reported
//!   at once, with its signal or exit status, even when a child the FMU
//!   forked keeps the socket open; a closed socket or an expired step
//!   timeout ends it too. Every end (an error, a drop) kills the whole
//!   group, and the worker kills its group when its parent is gone (a
//!   Ctrl-C, a kill): nothing the FMU started outlives tclrl.
//! * The worker exits when the socket closes, and a watchdog in it exits
//!   when the parent is gone, even while the FMU loops forever.

use std::ffi::OsString;
use std::fs::File;
use std::io::{self, Read};
use std::ops::Range;
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::black_box::read_black_box;
use crate::error::{signal_name, Death, SpawnError, WorkerError};
use crate::group;
use crate::output::{self, with_marker, Kept, SharedKept, MAX_LINE};
use crate::protocol::{self, Reply, Request};

/// How long a worker may take to start and connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the parent looks at the worker's pid while waiting for an
/// answer: the longest a death goes unnoticed when the socket stays open.
pub const WATCH_EVERY: Duration = Duration::from_millis(50);
/// Bytes read from the socket at a time.
const READ_CHUNK: usize = 64 << 10;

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

/// Frames from the worker, read in chunks of [`READ_CHUNK`]: a frame
/// that arrives in parts waits in `buf` across the reads (and their
/// timeouts), and a frame's length is checked before anything of it is
/// stored, so a garbled length allocates nothing.
struct Inbox {
    stream: UnixStream,
    buf: Vec<u8>,
    /// Where the unread bytes of `buf` begin.
    start: usize,
    chunk: Box<[u8]>,
    /// The socket's read timeout as last set (a syscall saved per read).
    timeout: Option<Duration>,
}

impl Inbox {
    fn new(stream: UnixStream) -> Self {
        Inbox {
            stream,
            buf: Vec::new(),
            start: 0,
            chunk: vec![0u8; READ_CHUNK].into_boxed_slice(),
            timeout: None,
        }
    }

    /// The body of the next complete frame in the buffer, if there is one.
    fn frame(&mut self) -> io::Result<Option<Range<usize>>> {
        let unread = &self.buf[self.start..];
        let Some(head) = unread.get(..4) else {
            return Ok(None);
        };
        let len = u32::from_le_bytes(head.try_into().expect("4 bytes")) as usize;
        if len > protocol::MAX_FRAME {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!(
                    "frame of {len} bytes is beyond the limit of {}",
                    protocol::MAX_FRAME
                ),
            ));
        }
        if unread.len() < 4 + len {
            return Ok(None);
        }
        let body = self.start + 4..self.start + 4 + len;
        self.start = body.end;
        Ok(Some(body))
    }

    /// One read of what the worker sent, waiting at most `wait`; `false`
    /// at the end of the stream.
    fn fill(&mut self, wait: Duration) -> io::Result<bool> {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        let wait = wait.max(Duration::from_millis(1));
        if self.timeout != Some(wait) {
            self.stream.set_read_timeout(Some(wait))?;
            self.timeout = Some(wait);
        }
        let n = self.stream.read(&mut self.chunk)?;
        self.buf.extend_from_slice(&self.chunk[..n]);
        Ok(n > 0)
    }
}

/// One live worker process and its connection.
pub(crate) struct Connection {
    /// What it runs, for messages.
    pub fmu: String,
    child: Child,
    /// The worker has been waited for (its group was killed before).
    reaped: bool,
    inbox: Inbox,
    writer: UnixStream,
    black_box: File,
    kept: SharedKept,
    threads: Vec<JoinHandle<()>>,
    step_timeout: Option<Duration>,
    wbuf: Vec<u8>,
    /// Set once the worker failed: every later call fails at once.
    pub dead: bool,
}

impl Connection {
    /// Start a worker for the FMU described as `fmu`.
    pub fn spawn(options: &IsolationOptions, fmu: String) -> Result<Connection, WorkerError> {
        let program = options.command.program.clone();
        let spawn_err = |source: SpawnError| WorkerError::Spawn {
            program: program.clone(),
            source,
        };
        sweep_stale_dirs();
        let dir = tempfile::Builder::new()
            .prefix(&format!("tclrl-worker-{}-", std::process::id()))
            .tempdir()
            .map_err(|e| spawn_err(SpawnError::SocketDirectory(e)))?;
        let socket = dir.path().join("s");
        let listener = UnixListener::bind(&socket).map_err(|source| {
            spawn_err(SpawnError::Bind {
                socket: socket.clone(),
                source,
            })
        })?;
        let black_box = tempfile::tempfile().map_err(|e| spawn_err(SpawnError::BlackBox(e)))?;
        let child_box = black_box
            .try_clone()
            .map_err(|e| spawn_err(SpawnError::ShareBlackBox(e)))?;
        let mut child = Command::new(&options.command.program)
            .args(&options.command.args)
            .arg(&socket)
            .stdin(Stdio::from(child_box))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            // A group of its own: whatever the FMU forks is killed with it.
            .process_group(0)
            .spawn()
            .map_err(|e| spawn_err(SpawnError::Start(e)))?;
        let end_child = |child: &mut Child| {
            group::kill(child);
            let _ = child.wait();
        };
        let kept: SharedKept = Arc::new(Mutex::new(Kept::default()));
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
            match output::drain(pipe, kept.clone(), options.forward_output) {
                Ok(t) => threads.push(t),
                Err(e) => {
                    end_child(&mut child);
                    return Err(spawn_err(SpawnError::ReadOutput(e)));
                }
            }
        }
        let stream = match accept(&listener, &mut child) {
            Ok(s) => s,
            Err(failure) => {
                end_child(&mut child);
                for t in threads {
                    let _ = t.join();
                }
                let (output, _) = output::report(&kept);
                return Err(spawn_err(failure.with_output(output)));
            }
        };
        drop(listener);
        drop(dir);
        let writer = match stream.try_clone() {
            Ok(w) => w,
            Err(e) => {
                end_child(&mut child);
                return Err(spawn_err(SpawnError::CloneSocket(e)));
            }
        };
        Ok(Connection {
            fmu,
            child,
            reaped: false,
            inbox: Inbox::new(stream),
            writer,
            black_box,
            kept,
            threads,
            step_timeout: options.step_timeout,
            wbuf: Vec::new(),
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

    /// The next reply other than a log message (those are kept for the
    /// report and go to the `log` crate), within the step timeout. The
    /// worker's pid is watched meanwhile: its death ends the wait at once.
    pub fn recv(&mut self) -> Result<Reply, WorkerError> {
        if self.dead {
            return Err(WorkerError::Gone {
                fmu: self.fmu.clone(),
            });
        }
        let deadline = self.step_timeout.map(|t| (Instant::now() + t, t));
        loop {
            match self.inbox.frame() {
                Ok(Some(body)) => {
                    match postcard::from_bytes::<Reply>(&self.inbox.buf[body]) {
                        Ok(Reply::Log {
                            level,
                            instance,
                            category,
                            message,
                            cut,
                        }) => self.log(level, &instance, &category, &message, cut),
                        Ok(reply) => return Ok(reply),
                        Err(e) => return Err(self.broke_protocol(e.to_string())),
                    }
                    continue;
                }
                Ok(None) => {}
                Err(e) => return Err(self.broke_protocol(e.to_string())),
            }
            let wait = match deadline {
                None => WATCH_EVERY,
                Some((at, after)) => {
                    let left = at.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Err(self.died(Some(after)));
                    }
                    left.min(WATCH_EVERY)
                }
            };
            match self.inbox.fill(wait) {
                Ok(true) => {}
                Ok(false) => return Err(self.died(None)),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::Interrupted
                    ) =>
                {
                    if group::exited(&self.child) {
                        return Err(self.died(None));
                    }
                }
                Err(_) => return Err(self.died(None)),
            }
        }
    }

    /// A message the FMU logged (`cut` bytes of it cut by the worker): to
    /// the `log` crate as fmi2 logs it in process, and kept for the report.
    fn log(&mut self, level: u8, instance: &str, category: &str, message: &str, cut: u64) {
        let lvl = match level {
            1 => log::Level::Error,
            2 => log::Level::Warn,
            _ => log::Level::Info,
        };
        let category = with_marker(category, 256, 0);
        log::log!(
            target: "fmi2::fmu",
            lvl,
            "[{}] {category}: {}",
            with_marker(instance, 256, 0),
            with_marker(message, MAX_LINE, cut)
        );
        output::keep(&self.kept, &format!("[{category}] {message}"), cut);
    }

    /// The worker said something that is not the protocol: end it.
    fn broke_protocol(&mut self, reason: String) -> WorkerError {
        self.dead = true;
        self.end_group();
        WorkerError::Protocol {
            fmu: self.fmu.clone(),
            reason,
        }
    }

    /// Kill the worker's group and reap the worker (once).
    fn end_group(&mut self) -> Option<std::process::ExitStatus> {
        if !self.reaped {
            group::kill(&self.child);
            self.reaped = true;
        }
        self.child.wait().ok()
    }

    /// The worker is gone or must go: end its group and say how it died.
    /// `timed_out`: the step timeout expired (a worker found dead then
    /// died, it did not time out).
    pub fn died(&mut self, timed_out: Option<Duration>) -> WorkerError {
        self.dead = true;
        // A worker that closed the socket but lingers gets a moment to end;
        // one that timed out gets none.
        let grace = if timed_out.is_some() {
            Duration::ZERO
        } else {
            Duration::from_secs(2)
        };
        let started = Instant::now();
        let mut ended = group::exited(&self.child);
        while !ended && started.elapsed() < grace {
            std::thread::sleep(Duration::from_millis(2));
            ended = group::exited(&self.child);
        }
        let status = self.end_group();
        // Let the output threads take in the last lines.
        let started = Instant::now();
        while self.threads.iter().any(|t| !t.is_finished())
            && started.elapsed() < Duration::from_millis(500)
        {
            std::thread::sleep(Duration::from_millis(2));
        }
        let death = match (ended, timed_out, status) {
            (false, Some(after), _) => Death::TimedOut { after },
            (_, _, Some(s)) => match (s.signal(), s.code()) {
                (Some(n), _) => Death::Signal {
                    number: n,
                    name: signal_name(n),
                },
                (None, Some(code)) => Death::Exited { code },
                (None, None) => Death::Hung,
            },
            (_, _, None) => Death::Hung,
        };
        let (call, time) = read_black_box(&self.black_box);
        let (log, omitted) = output::report(&self.kept);
        WorkerError::Died {
            fmu: self.fmu.clone(),
            death,
            call,
            time,
            log,
            omitted,
        }
    }
}

/// Why a worker did not connect; what it printed is added by the caller.
enum NoConnection {
    Ended(std::process::ExitStatus),
    TimedOut,
    Socket(SpawnError),
}

impl NoConnection {
    fn with_output(self, output: Vec<String>) -> SpawnError {
        match self {
            NoConnection::Ended(status) => SpawnError::EndedBeforeConnecting { status, output },
            NoConnection::TimedOut => SpawnError::NoConnection {
                after: CONNECT_TIMEOUT,
                output,
            },
            NoConnection::Socket(e) => e,
        }
    }
}

/// Wait for the worker to connect (or to die trying).
fn accept(listener: &UnixListener, child: &mut Child) -> Result<UnixStream, NoConnection> {
    let set_up = |e| NoConnection::Socket(SpawnError::SetUpSocket(e));
    listener.set_nonblocking(true).map_err(set_up)?;
    let started = Instant::now();
    loop {
        match listener.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false).map_err(set_up)?;
                return Ok(s);
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(NoConnection::Ended(status));
                }
                if started.elapsed() > CONNECT_TIMEOUT {
                    return Err(NoConnection::TimedOut);
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            Err(e) => return Err(NoConnection::Socket(SpawnError::Accept(e))),
        }
    }
}

impl Drop for Connection {
    fn drop(&mut self) {
        if self.reaped {
            return;
        }
        // Closing the socket ends the worker's loop: it frees the instance
        // and exits. One that does not within a second is killed; so is
        // whatever its FMU left running.
        let _ = self.writer.shutdown(std::net::Shutdown::Both);
        let started = Instant::now();
        while !group::exited(&self.child) && started.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(1));
        }
        self.end_group();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_frame_sent_in_parts_waits_across_read_timeouts_and_a_huge_length_is_refused() {
        let (mut worker, parent) = UnixStream::pair().unwrap();
        let mut inbox = Inbox::new(parent);
        let mut frame = Vec::new();
        protocol::encode(&Reply::Trace("fmi2DoStep(...)".into()), &mut frame).unwrap();
        let (first, rest) = frame.split_at(5);
        worker.write_all(first).unwrap();
        assert!(inbox.fill(Duration::from_millis(5)).unwrap());
        assert_eq!(inbox.frame().unwrap(), None);
        let e = inbox.fill(Duration::from_millis(5)).unwrap_err();
        assert!(matches!(
            e.kind(),
            io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
        ));
        worker.write_all(rest).unwrap();
        assert!(inbox.fill(Duration::from_millis(5)).unwrap());
        let body = inbox.frame().unwrap().expect("the whole frame");
        let reply: Reply = postcard::from_bytes(&inbox.buf[body]).unwrap();
        assert_eq!(reply, Reply::Trace("fmi2DoStep(...)".into()));

        // A garbled length of 4 GB: refused at its four bytes.
        worker.write_all(&u32::MAX.to_le_bytes()).unwrap();
        assert!(inbox.fill(Duration::from_millis(5)).unwrap());
        let e = inbox.frame().unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert!(inbox.buf.capacity() < 1 << 20);
        drop(worker);
    }
}
