//! What is wrong with an FMU but does not stop it from running (its model
//! description's deviations from FMI 2.0, identical duplicate entries in
//! its archive): a third-party FMU can have dozens, and every open finds
//! them again, so a run says so in one line per FMU, pointing to
//! `tclrl fmu validate`, which lists them; none with `--quiet`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The FMUs summarised so far by this process.
static SUMMARISED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// One line on stderr about `warnings` of the FMU at `fmu`, the first time
/// this process meets that FMU; nothing when `quiet` or there are none.
pub fn summarise(fmu: &Path, warnings: &[fmi2::Problem], quiet: bool) {
    if quiet || warnings.is_empty() {
        return;
    }
    let mut seen = SUMMARISED.lock().unwrap_or_else(|p| p.into_inner());
    if seen.iter().any(|p| p == fmu) {
        return;
    }
    seen.push(fmu.to_path_buf());
    let in_xml = warnings.iter().filter(|p| p.line.is_some()).count();
    let place = match (in_xml, warnings.len() - in_xml) {
        (_, 0) => "in modelDescription.xml",
        (0, _) => "in the archive",
        _ => "in the archive and modelDescription.xml",
    };
    let n = warnings.len();
    eprintln!(
        "warning: {}: {n} warning{} {place} (it runs anyway); see `tclrl fmu validate {}`",
        fmu.display(),
        if n == 1 { "" } else { "s" },
        fmu.display()
    );
}

/// A problem as `fmu info` and `fmu validate` print it, on one line: with
/// its place in `modelDescription.xml`, else the FMU's path; control
/// characters of the message (a name may hold a newline) escaped.
pub fn located(fmu: &Path, p: &fmi2::Problem) -> String {
    let message: String = p
        .message
        .chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect();
    match (p.line, p.column) {
        (Some(line), Some(column)) => format!("modelDescription.xml:{line}:{column}: {message}"),
        (Some(line), None) => format!("modelDescription.xml:{line}: {message}"),
        _ => format!("{}: {message}", fmu.display()),
    }
}
