//! The size guard of the commands that write one CSV row per communication
//! point (`fmu simulate`, `simulate`): a run far beyond what anyone means
//! is refused with its size unless `--force`.

use anyhow::{bail, Result};

/// Runs above these sizes are refused without `--force`: such numbers are
/// almost always a typo in the stop time or the step.
const MAX_STEPS: u64 = 100_000_000;
const MAX_CSV_BYTES: u64 = 10 << 30;
/// Rough CSV bytes per value (a shortest round-trip f64 and a comma).
const BYTES_PER_VALUE: u64 = 20;

/// The size of a run, as it is known before it starts.
pub struct RunSize {
    pub start: f64,
    pub stop: f64,
    pub step: f64,
    /// Communication steps.
    pub steps: u64,
    /// CSV rows written (the start row included).
    pub rows: u64,
    /// Values per row, the time excluded.
    pub columns: u64,
}

/// Refuses a run whose size looks like a mistake, saying how big it is and
/// which flags (`stop_flag`, `step_flag`) to check.
pub fn check(size: &RunSize, force: bool, stop_flag: &str, step_flag: &str) -> Result<()> {
    let bytes = size
        .rows
        .saturating_mul(1 + size.columns)
        .saturating_mul(BYTES_PER_VALUE);
    if force || (size.steps <= MAX_STEPS && bytes <= MAX_CSV_BYTES) {
        return Ok(());
    }
    bail!(
        "this run would make {} communication steps ({} to {} by {}) and write {} rows \
         (about {} of CSV); that is beyond the limits of {MAX_STEPS} steps and {} and probably \
         not meant: check {stop_flag} and {step_flag}, or pass --force to run it anyway",
        size.steps,
        size.start,
        size.stop,
        size.step,
        size.rows,
        infile::human_bytes(bytes),
        infile::human_bytes(MAX_CSV_BYTES)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size(steps: u64, columns: u64) -> RunSize {
        RunSize {
            start: 0.0,
            stop: steps as f64,
            step: 1.0,
            steps,
            rows: steps.saturating_add(1),
            columns,
        }
    }

    #[test]
    fn runs_beyond_the_step_or_byte_limit_are_refused_unless_forced() {
        check(&size(MAX_STEPS, 3), false, "--stop", "--step").unwrap();
        let e = check(&size(MAX_STEPS + 1, 3), false, "--stop", "--step").unwrap_err();
        assert!(e.to_string().contains("check --stop and --step"), "{e}");
        // 1e7 rows of 100 values: about 19 GiB.
        let e = check(&size(10_000_000, 100), false, "--stop", "--step").unwrap_err();
        assert!(e.to_string().contains("GiB of CSV"), "{e}");
        check(&size(u64::MAX, u64::MAX), true, "--stop", "--step").unwrap();
    }

    #[test]
    fn sizes_are_shown_in_binary_units() {
        assert_eq!(infile::human_bytes(512), "512.0 B");
        assert_eq!(infile::human_bytes(10 << 30), "10.0 GiB");
    }
}
