//! End-to-end tests of `tclrl fmu info | simulate | validate` on the
//! importer's C fixture (compiled here in variants) and the exported
//! feeder: fmpy-like options, the FMU ending the run itself, streamed
//! output, warnings, and that info/validate never load the FMU's code.

mod common;

use std::path::{Path, PathBuf};

use common::{column, feeder_fmu, fixture_fmu, read_csv, tclrl, tclrl_env, tclrl_ok};

fn plain(dir: &Path) -> PathBuf {
    fixture_fmu(dir, "plain", &[], |x| x)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn fmu_info_and_validate_never_load_the_library_but_simulate_does() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "traced", &["-DFIXTURE_TRACE_LOAD"], |x| x);
    let trace = dir.path().join("loaded.txt");
    let env = [("FMI2_FIXTURE_TRACE", trace.as_path())];
    let info = tclrl_env(&["fmu", "info", s(&fmu)], &env);
    assert!(info.status.success(), "{}", stderr(&info));
    assert!(String::from_utf8_lossy(&info.stdout).contains("FirstOrder"));
    let validate = tclrl_env(&["fmu", "validate", s(&fmu)], &env);
    assert!(validate.status.success(), "{}", stderr(&validate));
    assert!(
        !trace.exists(),
        "fmu info or validate loaded the FMU's library"
    );
    // The control: simulating loads it, and the trace appears.
    let out = dir.path().join("y.csv");
    let sim = tclrl_env(
        &[
            "fmu",
            "simulate",
            s(&fmu),
            "--stop",
            "0.2",
            "--step",
            "0.1",
            "--out",
            s(&out),
        ],
        &env,
    );
    assert!(sim.status.success(), "{}", stderr(&sim));
    assert!(trace.exists());
}

#[test]
fn fmu_validate_finds_no_problem_in_the_feeder_or_the_fixture() {
    let dir = tempfile::tempdir().unwrap();
    for fmu in [feeder_fmu().to_path_buf(), plain(dir.path())] {
        let out = tclrl_ok(&["fmu", "validate", s(&fmu), "--run"]);
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(text.contains("no problem found"), "{text}");
        assert!(text.contains("fmi2Reset() -> fmi2OK"), "{text}");
        assert!(text.contains("smoke test passed"), "{text}");
    }
}

#[test]
fn fmu_validate_prints_one_line_per_problem_with_its_xml_line() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "bad", &[], |x| {
        x.replace(
            r#"name="y" valueReference="6""#,
            r#"name="x" valueReference="6""#,
        )
        .replace(
            r#"<Real start="1" unit="1/s"/>"#,
            r#"<Real start="1" unit="1/min"/>"#,
        )
    });
    let out = tclrl(&["fmu", "validate", s(&fmu)]);
    assert!(!out.status.success());
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("modelDescription.xml:30:5: the unit \"1/min\"")),
        "{text}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("modelDescription.xml:34:5: duplicate variable name 'x'")),
        "{text}"
    );
    assert!(
        stderr(&out).contains("2 problems found"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn an_fmu_that_terminates_itself_ends_the_run_cleanly_with_its_last_row() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "ends", &["-DFIXTURE_TERMINATE_AT=0.95"], |x| x);
    let out = dir.path().join("ends.csv");
    let run = tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop-time",
        "2",
        "--step",
        "0.1",
        "--output-variables",
        "x",
        "--out",
        s(&out),
    ]);
    let t = column(&out, "time");
    assert_eq!(t.len(), 11);
    assert_eq!(*t.last().unwrap(), 0.95);
    let x = column(&out, "x");
    assert!((x[10] - (-0.95f64).exp()).abs() < 1e-9);
    assert!(
        stderr(&run).contains("ended the simulation itself at t = 0.95"),
        "{}",
        stderr(&run)
    );
}

#[test]
fn a_discard_without_termination_fails_naming_the_time_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "discards", &["-DFIXTURE_DISCARD_AT=1.0"], |x| x);
    let out = dir.path().join("d.csv");
    let run = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "2",
        "--step",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert!(!run.status.success());
    let err = stderr(&run);
    assert!(
        err.contains("fmi2Discard at t = 1 ") && err.contains("tolerance not met"),
        "{err}"
    );
    assert!(!out.exists());
    assert!(
        leftovers(dir.path()).is_empty(),
        "{:?}",
        leftovers(dir.path())
    );
}

#[test]
fn a_pending_step_is_reported_as_unsupported_asynchronous_stepping() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "pending", &["-DFIXTURE_PENDING"], |x| x);
    let out = dir.path().join("p.csv");
    let run = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "1",
        "--step",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert!(!run.status.success());
    assert!(stderr(&run).contains("fmi2Pending"), "{}", stderr(&run));
    assert!(!out.exists());
}

fn leftovers(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().contains(".tmp-"))
        .collect()
}

/// Rows reach the (hidden, temporary) output file while the run goes on:
/// an FMU run in process that kills the process at t = 1 leaves the rows
/// before it in the temporary file, and no file under the output's name.
#[test]
fn rows_are_streamed_to_the_temporary_file_and_a_half_run_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "dies", &["-DFIXTURE_EXIT_AT=1.0"], |x| x);
    let out = dir.path().join("rows.csv");
    let run = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "2",
        "--step",
        "0.0005",
        "--out",
        s(&out),
        "--in-process",
    ]);
    assert_eq!(run.status.code(), Some(42), "{}", stderr(&run));
    assert!(!out.exists(), "a half-run left a complete-looking output");
    let tmp = leftovers(dir.path());
    assert_eq!(tmp.len(), 1, "{tmp:?}");
    let text = std::fs::read_to_string(&tmp[0]).unwrap();
    assert!(
        text.starts_with("time,x,y,steps,positive\n"),
        "{}",
        &text[..80.min(text.len())]
    );
    // 2000 rows of about 60 bytes before t = 1; at most two 8 KiB buffers
    // are still unwritten when the process dies.
    let complete = text.lines().count() - 1;
    assert!(complete > 1000, "only {complete} rows reached the file");
}

/// The same FMU isolated (the default for an FMU not exported by tclrl):
/// its exit is an error naming the status, the call and the time, and the
/// temporary file is removed.
#[test]
fn an_isolated_fmu_that_exits_is_an_error_naming_the_call_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "dies", &["-DFIXTURE_EXIT_AT=1.0"], |x| x);
    let out = dir.path().join("rows.csv");
    let run = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "2",
        "--step",
        "0.0005",
        "--out",
        s(&out),
    ]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert!(err.contains("exited with status 42"), "{err}");
    assert!(err.contains("dies.fmu"), "{err}");
    // The worker's black box names the call entered, and its time.
    assert!(err.contains("during fmi2DoStep at t = 1;"), "{err}");
    assert!(!out.exists());
    assert!(
        leftovers(dir.path()).is_empty(),
        "{:?}",
        leftovers(dir.path())
    );
}

#[test]
fn a_nan_output_is_warned_about_once_per_variable() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "nan", &["-DFIXTURE_NAN_AT=1.0"], |x| x);
    let out = dir.path().join("nan.csv");
    let run = tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "3",
        "--step",
        "0.25",
        "--out",
        s(&out),
    ]);
    let err = stderr(&run);
    assert_eq!(err.matches("warning: output").count(), 2, "{err}");
    assert_eq!(
        err.matches("warning: output 'x' is NaN at t = 1 ").count(),
        1,
        "{err}"
    );
    assert_eq!(
        err.matches("warning: output 'y' is NaN at t = 1 ").count(),
        1,
        "{err}"
    );
    let (_, rows) = read_csv(&out);
    assert_eq!(rows.iter().filter(|r| r[1] == "NaN").count(), 9);
}

#[test]
fn start_values_and_the_output_interval_match_the_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = plain(dir.path());
    let out = dir.path().join("y.csv");
    tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop-time",
        "5",
        "--step",
        "0.1",
        "--output-interval",
        "0.5",
        "--start-values",
        "k=0.7",
        "x0=2",
        "gain=3",
        "--output-variables",
        "y",
        "--out",
        s(&out),
    ]);
    let t = column(&out, "time");
    assert_eq!(t, (0..=10).map(|i| i as f64 * 0.5).collect::<Vec<_>>());
    for (t, y) in t.iter().zip(column(&out, "y")) {
        assert!((y - 6.0 * (-0.7 * t).exp()).abs() < 1e-9, "t = {t}");
    }
    // --set is the same thing; a variable given twice is an error.
    let again = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "1",
        "--set",
        "k=1",
        "--start-values",
        "k=2",
        "--out",
        s(&out),
    ]);
    assert!(
        stderr(&again).contains("'k' is given a value twice"),
        "{}",
        stderr(&again)
    );
}

#[test]
fn defaults_come_from_the_default_experiment() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = plain(dir.path());
    let out = dir.path().join("d.csv");
    tclrl_ok(&["fmu", "simulate", s(&fmu), "--out", s(&out)]);
    // startTime 0, stopTime 5, stepSize 0.1.
    let t = column(&out, "time");
    assert_eq!((t.len(), t[1], *t.last().unwrap()), (51, 0.1, 5.0));
}

#[test]
fn fmi_logging_traces_every_call_to_stderr_or_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = plain(dir.path());
    let out = dir.path().join("y.csv");
    let log = dir.path().join("calls.log");
    let log_arg = format!("--fmi-logging={}", s(&log));
    tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "0.2",
        "--step",
        "0.1",
        "--relative-tolerance",
        "1e-4",
        &log_arg,
        "--out",
        s(&out),
    ]);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.starts_with("fmi2Instantiate(instanceName=\"tclrl\""),
        "{text}"
    );
    assert!(
        text.contains(
            "fmi2SetupExperiment(toleranceDefined=fmi2True, tolerance=0.0001, startTime=0"
        ),
        "{text}"
    );
    assert_eq!(text.matches("fmi2DoStep(").count(), 2, "{text}");
    assert!(text.trim_end().ends_with("fmi2FreeInstance()"), "{text}");
    let run = tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "0.2",
        "--step",
        "0.1",
        "--fmi-logging",
        "--out",
        s(&out),
    ]);
    assert_eq!(
        stderr(&run).matches("fmi2DoStep(").count(),
        2,
        "{}",
        stderr(&run)
    );
}

#[test]
fn debug_logging_shows_the_fmu_messages_of_the_categories() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = plain(dir.path());
    let out = dir.path().join("y.csv");
    let quiet = tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "0.2",
        "--step",
        "0.1",
        "--out",
        s(&out),
    ]);
    assert!(!stderr(&quiet).contains("step to t="));
    let run = tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "0.2",
        "--step",
        "0.1",
        "--out",
        s(&out),
        "--debug-logging",
        "logEvents",
    ]);
    assert!(
        stderr(&run).contains("logEvents: step to t=0.2"),
        "{}",
        stderr(&run)
    );
    let bad = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "0.2",
        "--out",
        s(&out),
        "--debug-logging",
        "logEvent",
    ]);
    assert!(
        stderr(&bad).contains("did you mean 'logEvents'"),
        "{}",
        stderr(&bad)
    );
}

#[test]
fn the_timeout_fails_the_run_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = plain(dir.path());
    let out = dir.path().join("t.csv");
    let run = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "1",
        "--step",
        "0.1",
        "--timeout",
        "0",
        "--out",
        s(&out),
    ]);
    assert!(!run.status.success());
    assert!(stderr(&run).contains("time limit"), "{}", stderr(&run));
    assert!(!out.exists());
}

#[test]
fn input_files_follow_fmpy_conventions_and_bad_ones_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = plain(dir.path());
    let out = dir.path().join("u.csv");
    let input = dir.path().join("in.csv");
    let run = |table: &str, extra: &[&str]| {
        std::fs::write(&input, table).unwrap();
        let mut args = vec![
            "fmu",
            "simulate",
            s(&fmu),
            "--stop",
            "2",
            "--step",
            "0.5",
            "--input-file",
            s(&input),
        ];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--output", "u", "--out", s(&out)]);
        tclrl(&args)
    };
    // u is recorded after each step: the value applied at the step's start.
    let ok = run("time,u\n0,0\n1,1\n2,0\n", &[]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    assert_eq!(column(&out, "u"), [0.0, 0.0, 0.0, 1.0, 1.0]);
    let ok = run("time,u\n0,0\n1,1\n2,0\n", &["--interpolate"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    assert_eq!(column(&out, "u"), [0.0, 0.0, 0.5, 1.0, 0.5]);
    for (table, message) in [
        (
            "time,u\n0,0\nnan,1\n",
            "line 3: the time `nan` is not a finite number",
        ),
        ("time,u,u\n0,0,1\n", "column 'u' appears twice"),
        ("time,x\n0,0\n", "'x'"),
        ("time,uu\n0,0\n", "did you mean 'u'"),
    ] {
        let bad = run(table, &[]);
        assert!(!bad.status.success(), "{table}");
        assert!(stderr(&bad).contains(message), "{table}: {}", stderr(&bad));
    }
    let both = run("time,u\n0,0\n", &["--input", "u=1"]);
    assert!(
        stderr(&both).contains("'u' is given a value twice"),
        "{}",
        stderr(&both)
    );
    let twice = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "1",
        "--output",
        "x,y,x",
        "--out",
        s(&out),
    ]);
    assert!(
        stderr(&twice).contains("output variable 'x' is listed twice"),
        "{}",
        stderr(&twice)
    );
}

#[test]
fn a_fixed_step_fmu_refuses_a_stop_time_it_cannot_reach() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "fixed", &["-DFIXTURE_FIXED_STEP"], |x| {
        x.replace(
            r#"canHandleVariableCommunicationStepSize="true""#,
            r#"canHandleVariableCommunicationStepSize="false""#,
        )
    });
    let out = dir.path().join("f.csv");
    let bad = tclrl(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "1.05",
        "--step",
        "0.1",
        "--out",
        s(&out),
    ]);
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("choose a stop time of 1 or 1.1"),
        "{}",
        stderr(&bad)
    );
    assert!(!out.exists());
    tclrl_ok(&[
        "fmu",
        "simulate",
        s(&fmu),
        "--stop",
        "1",
        "--step",
        "0.1",
        "--out",
        s(&out),
    ]);
    assert_eq!(column(&out, "time").len(), 11);
}

#[test]
fn an_absurd_run_is_refused_with_its_size_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("huge.csv");
    let run = tclrl(&[
        "fmu",
        "simulate",
        s(feeder_fmu()),
        "--stop",
        "1e9",
        "--step",
        "1e-3",
        "--out",
        s(&out),
    ]);
    assert!(!run.status.success());
    let err = stderr(&run);
    assert!(
        err.contains("1000000000000 communication steps") && err.contains("TiB of CSV"),
        "{err}"
    );
    assert!(err.contains("--force"), "{err}");
    assert!(!out.exists());
    // With --force it starts (and here stops at once at its time limit).
    let forced = tclrl(&[
        "fmu",
        "simulate",
        s(feeder_fmu()),
        "--stop",
        "1e9",
        "--step",
        "1e-3",
        "--force",
        "--timeout",
        "0",
        "--out",
        s(&out),
    ]);
    assert!(
        stderr(&forced).contains("exceeded its time limit"),
        "{}",
        stderr(&forced)
    );
    assert!(!out.exists());
}
