//! What an FMU prints or logs, as the parent keeps it: bounded in bytes
//! however the FMU misbehaves.
//!
//! * A line (of the worker's stdout or stderr, or one log message) is
//!   passed on cut to [`MAX_LINE`] bytes, ending with a marker saying how
//!   many bytes were cut; the pipes are read in chunks, so a line without
//!   a newline never grows the parent past that.
//! * For the error report, the last [`KEPT_LINES`] lines are kept, each
//!   cut to [`KEPT_LINE`] bytes, and no more than [`KEPT_BYTES`] of them;
//!   what fell out is counted ([`Omitted`]).

use std::collections::VecDeque;
use std::io::{self, Read};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::error::Omitted;

/// The longest line of FMU output or log message passed on.
pub const MAX_LINE: usize = 64 << 10;
/// The longest line kept for an error report.
pub const KEPT_LINE: usize = 4 << 10;
/// Lines of FMU output and log messages kept for an error report.
pub const KEPT_LINES: usize = 20;
/// Bytes of FMU output and log messages kept for an error report.
pub const KEPT_BYTES: usize = 32 << 10;

/// `text` cut to at most `max` bytes (at a character boundary); when
/// anything is cut, counting the `cut` bytes cut from it before, a marker
/// saying how many.
pub(crate) fn with_marker(text: &str, max: usize, cut: u64) -> String {
    let mut n = text.len().min(max);
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    let cut = cut + (text.len() - n) as u64;
    if cut == 0 {
        text.to_string()
    } else {
        format!("{} [... {cut} more bytes cut]", &text[..n])
    }
}

/// `text` cut to at most `max` bytes (at a character boundary) and how
/// many bytes were cut (for the other side to mark).
pub(crate) fn cut_to(text: &str, max: usize) -> (String, u64) {
    let mut n = text.len().min(max);
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    (text[..n].to_string(), (text.len() - n) as u64)
}

/// The last lines the FMU printed or logged, bounded in count and bytes.
#[derive(Debug, Default)]
pub(crate) struct Kept {
    lines: VecDeque<String>,
    bytes: usize,
    omitted: Omitted,
}

impl Kept {
    /// Keep `line` (of which `cut` bytes were cut already), cut to
    /// [`KEPT_LINE`], dropping the oldest lines beyond the bounds.
    pub fn push(&mut self, line: &str, cut: u64) {
        let line = with_marker(line, KEPT_LINE, cut);
        self.bytes += line.len();
        self.lines.push_back(line);
        while self.lines.len() > KEPT_LINES || (self.bytes > KEPT_BYTES && self.lines.len() > 1) {
            let old = self.lines.pop_front().expect("more than one line");
            self.bytes -= old.len();
            self.omitted.messages += 1;
            self.omitted.bytes += old.len() as u64;
        }
    }

    /// The lines kept, oldest first, and what was left out before them.
    pub fn report(&self) -> (Vec<String>, Omitted) {
        (self.lines.iter().cloned().collect(), self.omitted)
    }
}

/// [`Kept`], shared by the output threads and the connection.
pub(crate) type SharedKept = Arc<Mutex<Kept>>;

pub(crate) fn keep(kept: &SharedKept, line: &str, cut: u64) {
    kept.lock()
        .unwrap_or_else(|p| p.into_inner())
        .push(line, cut);
}

pub(crate) fn report(kept: &SharedKept) -> (Vec<String>, Omitted) {
    kept.lock().unwrap_or_else(|p| p.into_inner()).report()
}

/// Splits a byte stream into lines of at most [`MAX_LINE`] bytes, each
/// with the count of bytes cut from it, holding no more than that.
#[derive(Debug, Default)]
pub(crate) struct LineCutter {
    line: Vec<u8>,
    cut: u64,
}

impl LineCutter {
    /// Take in `bytes`; every line they complete goes to `emit`.
    pub fn feed(&mut self, mut bytes: &[u8], emit: &mut impl FnMut(String, u64)) {
        while !bytes.is_empty() {
            let end = bytes.iter().position(|&b| b == b'\n');
            let piece = &bytes[..end.unwrap_or(bytes.len())];
            let room = MAX_LINE - self.line.len();
            let taken = piece.len().min(room);
            self.line.extend_from_slice(&piece[..taken]);
            self.cut += (piece.len() - taken) as u64;
            match end {
                Some(i) => {
                    let (line, cut) = self.take();
                    emit(line, cut);
                    bytes = &bytes[i + 1..];
                }
                None => bytes = &[],
            }
        }
    }

    /// The unfinished last line, if any (at the end of the stream).
    pub fn finish(&mut self) -> Option<(String, u64)> {
        (!self.line.is_empty() || self.cut > 0).then(|| self.take())
    }

    fn take(&mut self) -> (String, u64) {
        let text = String::from_utf8_lossy(&self.line).trim_end().to_string();
        let cut = self.cut;
        self.line.clear();
        self.cut = 0;
        (text, cut)
    }
}

/// Read `pipe` in chunks until it closes: each line (cut as
/// [`LineCutter`] does) on to stderr if `forward`, and into `kept`.
pub(crate) fn drain(
    mut pipe: impl Read + Send + 'static,
    kept: SharedKept,
    forward: bool,
) -> io::Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name("fmu-worker-output".into())
        .spawn(move || {
            let mut chunk = vec![0u8; 16 << 10];
            let mut cutter = LineCutter::default();
            let mut emit = |text: String, cut: u64| {
                if forward {
                    eprintln!("{}", with_marker(&text, MAX_LINE, cut));
                }
                keep(&kept, &text, cut);
            };
            loop {
                match pipe.read(&mut chunk) {
                    Ok(0) => break,
                    Ok(n) => cutter.feed(&chunk[..n], &mut emit),
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                    Err(_) => break,
                }
            }
            if let Some((last, cut)) = cutter.finish() {
                emit(last, cut);
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_without_newline_is_held_to_max_line_bytes_and_counts_what_was_cut() {
        let mut cutter = LineCutter::default();
        let mut lines = Vec::new();
        let chunk = vec![b'x'; 1 << 20];
        for _ in 0..300 {
            cutter.feed(&chunk, &mut |l, cut| lines.push((l, cut)));
            assert!(cutter.line.len() <= MAX_LINE);
        }
        assert!(lines.is_empty());
        cutter.feed(b"\nnext line\npartial", &mut |l, cut| lines.push((l, cut)));
        let cut = (300 << 20) - MAX_LINE as u64;
        assert_eq!(lines.len(), 2);
        assert_eq!((lines[0].0.len(), lines[0].1), (MAX_LINE, cut));
        assert!(with_marker(&lines[0].0, MAX_LINE, cut)
            .ends_with(&format!("x [... {cut} more bytes cut]")));
        assert_eq!(lines[1], ("next line".to_string(), 0));
        assert_eq!(cutter.finish(), Some(("partial".to_string(), 0)));
        assert_eq!(cutter.finish(), None);
    }

    #[test]
    fn kept_lines_are_bounded_in_count_and_bytes_and_count_what_fell_out() {
        let mut kept = Kept::default();
        for i in 0..30 {
            kept.push(&format!("line {i}"), 0);
        }
        let (lines, omitted) = kept.report();
        assert_eq!(lines.len(), KEPT_LINES);
        assert_eq!(lines[0], "line 10");
        assert_eq!(omitted.messages, 10);
        assert_eq!(omitted.bytes, 10 * "line 0".len() as u64);

        let mut kept = Kept::default();
        for _ in 0..20 {
            kept.push(&"y".repeat(MAX_LINE), 100);
        }
        let (lines, omitted) = kept.report();
        let each = KEPT_LINE + " [... 61540 more bytes cut]".len();
        assert_eq!(lines[0].len(), each, "{}", &lines[0][KEPT_LINE - 5..]);
        assert_eq!(lines.len(), KEPT_BYTES / each);
        assert_eq!(omitted.messages, 20 - lines.len() as u64);
        assert_eq!(omitted.bytes, omitted.messages * each as u64);
    }

    #[test]
    fn a_long_message_is_cut_at_a_character_boundary() {
        let text = "é".repeat(MAX_LINE);
        let (cut, n) = cut_to(&text, MAX_LINE);
        assert_eq!((cut.len(), n), (MAX_LINE, MAX_LINE as u64));
        let marked = with_marker(&text, 5, 0);
        assert_eq!(
            marked,
            format!("éé [... {} more bytes cut]", 2 * MAX_LINE - 4)
        );
        assert_eq!(with_marker("short", MAX_LINE, 0), "short");
    }
}
