//! End to end, the hostile pass of FMUs in worker processes: bounded buffers,
//! a worker's death noticed by its pid, fmu validate --run isolated.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::hostile::{ended, fails, ok, s, stderr};
use common::{faulty_fmu, root};

/// `tclrl fmu simulate FMU --out OUT extra...` (the fixture's default
/// experiment: 0 to 10 by 0.1).
fn simulate_args<'a>(fmu: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["fmu", "simulate", s(fmu), "--out", s(out)];
    args.extend_from_slice(extra);
    args
}

/// Whatever is left in the runs' private temp dir.
fn leftovers(home: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(home.join("tmp"))
        .map(|d| d.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default()
}

/// Waits up to `limit` for process `pid` to end.
fn ends_within(pid: &str, limit: Duration) -> bool {
    let started = Instant::now();
    while !ended(pid) {
        if started.elapsed() > limit {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}

/// The pid the fixture wrote for the child it forked.
fn forked_pid(file: &Path) -> String {
    let started = Instant::now();
    loop {
        if let Some(pid) = std::fs::read_to_string(file)
            .ok()
            .filter(|t| t.ends_with('\n'))
        {
            return pid.trim().to_string();
        }
        assert!(started.elapsed() < Duration::from_secs(30), "no pid file");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `VmHWM` (peak resident memory) of process `pid`, in kB.
fn peak_kb(pid: u32) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches(" kB")
        .parse()
        .ok()
}

// -- 8. bounded buffers ----------------------------------------------------------

#[test]
fn a_200_mb_line_without_newline_is_cut_in_the_parent_which_stays_small_and_says_what_was_cut() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = faulty_fmu(h);
    let out = h.join("o.csv");
    std::fs::create_dir_all(h.join("tmp")).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(simulate_args(&fmu, &out, &["--isolate"]))
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", h.join("cache"))
        .env("TMPDIR", h.join("tmp"))
        .env("FAULTY_FMU_FAULT", "bigline")
        .env("FAULTY_FMU_AT_STEP", "2")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let waiter = std::thread::spawn(move || child.wait_with_output().unwrap());
    // While the FMU prints, until it crashes.
    let mut peak = 0;
    while !waiter.is_finished() {
        peak = peak.max(peak_kb(pid).unwrap_or(0));
        std::thread::sleep(Duration::from_millis(10));
    }
    let run = waiter.join().unwrap();
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert!(
        peak < 60 << 10,
        "tclrl grew to {peak} kB on 200 MB of output"
    );
    // The line, passed on cut with the count of bytes cut; in the report,
    // it and the message cut shorter, with their counts.
    let line_cut = (200usize << 20) - fmu_worker::MAX_LINE;
    assert!(
        err.contains(&format!("x [... {line_cut} more bytes cut]")),
        "{}",
        &err[err.len().saturating_sub(2000)..]
    );
    let report = &err[err.find("was killed by signal 11").expect(&err[..2000])..];
    // (A log message's line in the report starts with its category.)
    for (what, size) in [("x", 200usize << 20), ("m", (20 << 20) + "[logAll] ".len())] {
        let cut = size - fmu_worker::KEPT_LINE;
        assert!(
            report.contains(&format!("{what} [... {cut} more bytes cut]")),
            "{what}: {}",
            &report[report.len().saturating_sub(2000)..]
        );
    }
    // The report keeps the last messages within its bounds, and says how
    // many earlier ones it left out.
    assert!(
        report.len() < 2 * fmu_worker::KEPT_BYTES,
        "{} bytes",
        report.len()
    );
    assert!(
        report.contains("earlier messages (") && report.contains("bytes) cut)"),
        "{}",
        &report[..500]
    );
    // Forwarded output is bounded too: two cut lines and short ones.
    assert!(err.len() < 1 << 20, "{} bytes on stderr", err.len());
    assert!(!out.exists());
    assert!(leftovers(h).is_empty(), "{:?}", leftovers(h));
}

// -- 9. a worker's death, noticed by its pid ---------------------------------------

#[test]
fn a_worker_that_forks_then_segfaults_is_reported_at_once_as_a_crash_and_its_child_is_killed() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = faulty_fmu(h);
    let out = h.join("o.csv");
    let pid_file = h.join("forked.pid");
    let started = Instant::now();
    // The child sleeps 60 s holding the socket: before, tclrl waited for
    // it, and with a step timeout called the crash a timeout.
    let err = fails(
        h,
        &simulate_args(&fmu, &out, &["--step-timeout", "20"]),
        &[
            ("FAULTY_FMU_FAULT", "forksegv"),
            ("FAULTY_FMU_AT_STEP", "3"),
            ("FAULTY_FMU_PID_FILE", s(&pid_file)),
        ],
    );
    let took = started.elapsed();
    assert!(took < Duration::from_secs(10), "took {took:?}: {err}");
    assert!(
        err.contains("was killed by signal 11 (SIGSEGV)") && !err.contains("step timeout"),
        "{err}"
    );
    let child = forked_pid(&pid_file);
    assert!(
        ends_within(&child, Duration::from_secs(5)),
        "the FMU's forked child {child} outlived the run"
    );
    assert!(leftovers(h).is_empty(), "{:?}", leftovers(h));
}

#[test]
fn a_killed_tclrl_leaves_no_process_the_fmu_forked() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = faulty_fmu(h);
    let out = h.join("o.csv");
    let pid_file = h.join("forked.pid");
    std::fs::create_dir_all(h.join("tmp")).unwrap();
    let mut tclrl = Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(simulate_args(&fmu, &out, &["--isolate"]))
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", h.join("cache"))
        .env("TMPDIR", h.join("tmp"))
        .env("FAULTY_FMU_FAULT", "forkhang")
        .env("FAULTY_FMU_AT_STEP", "3")
        .env("FAULTY_FMU_PID_FILE", &pid_file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let child = forked_pid(&pid_file);
    tclrl.kill().unwrap();
    tclrl.wait().unwrap();
    assert!(
        ends_within(&child, Duration::from_secs(5)),
        "the FMU's forked child {child} outlived tclrl"
    );
    assert!(!out.exists());
}

// -- from 21: the call that crashed ---------------------------------------------

#[test]
fn isolated_fmu_simulate_names_the_fmi_call_that_crashed_and_its_time() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = faulty_fmu(h);
    let out = h.join("o.csv");
    for (fault, death) in [
        ("segv", "was killed by signal 11 (SIGSEGV)"),
        ("exit0", "exited with status 0"),
    ] {
        let err = fails(
            h,
            &simulate_args(&fmu, &out, &["--isolate"]),
            &[("FAULTY_FMU_FAULT", fault), ("FAULTY_FMU_AT_STEP", "3")],
        );
        // The third step starts at t = 0.2.
        assert!(
            err.contains(&format!("{death} during fmi2DoStep at t = 0.2")),
            "{fault}: {err}"
        );
        assert!(err.contains("about to misbehave"), "{fault}: {err}");
        assert!(!out.exists());
    }
    let err = fails(
        h,
        &simulate_args(&fmu, &out, &[]),
        &[("FAULTY_FMU_FAULT", "instantiate_exit0")],
    );
    assert!(
        err.contains("exited with status 0 during fmi2Instantiate at t = 0"),
        "{err}"
    );
}

// -- 10. fmu validate --run in a worker --------------------------------------------

#[test]
fn fmu_validate_run_isolates_a_crash_an_exit_0_and_a_hang_and_leaves_nothing_in_tmp() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = faulty_fmu(h);
    let validate = ["fmu", "validate", s(&fmu), "--run"];
    for (fault, extra, want) in [
        (
            "segv",
            &[][..],
            "was killed by signal 11 (SIGSEGV) during the FMI call after \
             fmi2ExitInitializationMode() -> fmi2OK at t = 0",
        ),
        (
            "instantiate_exit0",
            &[][..],
            "exited with status 0 during fmi2Instantiate at t = 0",
        ),
        (
            "hang",
            &["--step-timeout", "1"][..],
            "did not answer within the step timeout of 1 s and was killed during the FMI call \
             after fmi2ExitInitializationMode() -> fmi2OK",
        ),
    ] {
        let mut args = validate.to_vec();
        args.extend_from_slice(extra);
        let started = Instant::now();
        let out = common::hostile::run(
            h,
            &args,
            &[("FAULTY_FMU_FAULT", fault), ("FAULTY_FMU_AT_STEP", "1")],
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(1),
            "{fault}: {text}{}",
            stderr(&out)
        );
        assert!(
            text.contains("smoke test failed: ") && text.contains(want),
            "{fault}: {text}"
        );
        assert!(started.elapsed() < Duration::from_secs(20), "{fault}");
        assert!(leftovers(h).is_empty(), "{fault}: {:?}", leftovers(h));
    }
    // The calls made before the crash are shown as they were made.
    let out = common::hostile::run(
        h,
        &validate,
        &[("FAULTY_FMU_FAULT", "segv"), ("FAULTY_FMU_AT_STEP", "2")],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("in a worker process")
            && text.contains("fmi2ExitInitializationMode() -> fmi2OK")
            && text.contains("during the FMI call after fmi2DoStep(currentCommunicationPoint=0,")
            && text.contains("at t = 0.1"),
        "{text}"
    );
    // A well-behaved run passes, isolated or (asked for) in process.
    for extra in [&[][..], &["--in-process"][..]] {
        let mut args = validate.to_vec();
        args.extend_from_slice(extra);
        let out = ok(h, &args);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains("fmi2Reset() -> fmi2OK") && text.contains("smoke test passed"),
            "{extra:?}: {text}"
        );
    }
    assert!(leftovers(h).is_empty(), "{:?}", leftovers(h));
    // The flags belong to the smoke test.
    let err = fails(h, &["fmu", "validate", s(&fmu), "--isolate"], &[]);
    assert!(err.contains("add --run"), "{err}");
}
