//! End to end, the hostile pass of inputs and outputs of the CLI: outputs
//! never replace inputs, inputs are regular files read with a limit, caches
//! hold only what tclrl put there.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::hostile::{failed_cleanly, fails, mkfifo, ok, run, s, stderr};
use common::{fixture_fmu, root};

/// `tclrl args...` as `hostile::run` does, killed (and the test failed) if
/// it has not ended within `limit`: a FIFO input must not block.
fn run_within(home: &Path, args: &[&str], limit: Duration) -> Output {
    let tmp = home.join("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(args)
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", home.join("cache"))
        .env("TMPDIR", &tmp)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > limit {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("tclrl {} still running after {limit:?}", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// The error message of a run that must fail cleanly within 20 s.
fn fails_at_once(home: &Path, args: &[&str]) -> String {
    failed_cleanly(args, &run_within(home, args, Duration::from_secs(20)))
}

fn plain_fmu(dir: &Path) -> PathBuf {
    fixture_fmu(dir, "plain", &[], |x| x)
}

fn hidden_leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-"))
        .collect()
}

// ---- item 2: an output that is one of the inputs ------------------------

#[test]
fn fmu_simulate_refuses_an_output_that_is_the_fmu_the_input_file_or_the_other_output() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let fmu = plain_fmu(d);
    let fmu_bytes = std::fs::read(&fmu).unwrap();
    let input = d.join("in.csv");
    std::fs::write(&input, "time,u\n0,0\n1,1\n").unwrap();
    let soft = d.join("soft.csv");
    std::os::unix::fs::symlink(&input, &soft).unwrap();
    let hard = d.join("hard.csv");
    std::fs::hard_link(&input, &hard).unwrap();
    let o = d.join("o.csv");
    let log_fmu = format!("--fmi-logging={}", s(&fmu));
    let log_o = format!("--fmi-logging={}", s(&o));
    let sim = |extra: &[&str]| {
        let mut args = vec!["fmu", "simulate", s(&fmu), "--stop", "1", "--step", "0.5"];
        args.extend_from_slice(extra);
        fails(d, &args, &[])
    };
    let err = sim(&["--out", s(&fmu)]);
    assert!(
        err.contains(&format!("--out {} is the same file as the FMU", s(&fmu))),
        "{err}"
    );
    for out in [&input, &soft, &hard] {
        let err = sim(&["--input-file", s(&input), "--out", s(out)]);
        assert!(
            err.contains(&format!("--out {}", s(out)))
                && err.contains(&format!("is the same file as --input-file {}", s(&input))),
            "{err}"
        );
    }
    let err = sim(&[&log_fmu, "--out", s(&o)]);
    assert!(
        err.contains("--fmi-logging") && err.contains("the FMU"),
        "{err}"
    );
    let err = sim(&[&log_o, "--out", s(&o)]);
    assert!(err.contains("each output needs a file of its own"), "{err}");
    assert_eq!(std::fs::read(&fmu).unwrap(), fmu_bytes);
    assert_eq!(std::fs::read(&input).unwrap(), b"time,u\n0,0\n1,1\n");
    assert!(!o.exists());
    assert!(hidden_leftovers(d).is_empty());
    // Distinct files still work.
    ok(
        d,
        &[
            "fmu",
            "simulate",
            s(&fmu),
            "--stop",
            "1",
            "--input-file",
            s(&input),
            &log_o,
            "--out",
            s(&d.join("r.csv")),
        ],
    );
}

#[test]
fn simulate_refuses_an_output_that_is_its_k_schedule() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let k = d.join("k.csv");
    std::fs::write(&k, "time,k_in\n0,1\n").unwrap();
    let link = d.join("link.csv");
    std::os::unix::fs::symlink(&k, &link).unwrap();
    for out in [&k, &link] {
        let err = fails(
            d,
            &[
                "simulate",
                "--stop",
                "2",
                "--step",
                "1",
                "--k-schedule",
                s(&k),
                "--out",
                s(out),
            ],
            &[],
        );
        assert!(
            err.contains(&format!("is the same file as --k-schedule {}", s(&k))),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&k).unwrap(), b"time,k_in\n0,1\n");
}

#[test]
fn export_refuses_an_output_that_is_its_modelica_source() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let mo = d.join("M.mo");
    let text = "model M\n  Real x(start = 1);\nequation\n  der(x) = -x;\nend M;\n";
    std::fs::write(&mo, text).unwrap();
    let link = d.join("M.fmu");
    std::os::unix::fs::symlink(&mo, &link).unwrap();
    for out in [&mo, &link] {
        let err = fails(d, &["export", s(&mo), "--model", "M", "-o", s(out)], &[]);
        assert!(
            err.contains("is the same file as the Modelica source"),
            "{err}"
        );
    }
    assert_eq!(std::fs::read_to_string(&mo).unwrap(), text);
}

// ---- item 6: inputs that are not regular files, or too large ------------

#[test]
fn fifos_as_env_config_export_input_file_or_k_schedule_are_refused_at_once() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let fifo = d.join("pipe");
    mkfifo(&fifo);
    let fmu = plain_fmu(d);
    let out = d.join("o.csv");
    let (run1, run2, exported) = (d.join("run1"), d.join("run2"), d.join("M.fmu"));
    let cases: Vec<Vec<&str>> = vec![
        vec!["env", "check", s(&fifo)],
        vec!["train", "--env", s(&fifo), "--out", s(&run1)],
        vec!["train", "--config", s(&fifo), "--out", s(&run2)],
        vec!["export", s(&fifo), "--model", "M", "-o", s(&exported)],
        vec![
            "fmu",
            "simulate",
            s(&fmu),
            "--input-file",
            s(&fifo),
            "--out",
            s(&out),
        ],
        vec![
            "simulate",
            "--stop",
            "1",
            "--step",
            "1",
            "--k-schedule",
            s(&fifo),
            "--out",
            s(&out),
        ],
    ];
    for args in cases {
        let err = fails_at_once(d, &args);
        assert!(
            err.contains(&format!(
                "{}: is a FIFO (named pipe); inputs are read from regular files only",
                s(&fifo)
            )),
            "{}: {err}",
            args.join(" ")
        );
    }
    assert_still_fifo_and_nothing_written(&fifo, &out);
}

fn assert_still_fifo_and_nothing_written(fifo: &Path, out: &Path) {
    common::hostile::assert_still_fifo(fifo);
    assert!(!out.exists());
}

#[test]
fn a_device_as_the_modelica_source_of_an_environment_file_is_refused_without_reading_it() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let env = std::fs::read_to_string(root().join("examples/cartpole/env.toml")).unwrap();
    let env = env.replace(
        r#"modelica = { file = "CartPole.mo", model = "CartPole" }"#,
        r#"modelica = { file = "/dev/zero", model = "CartPole" }"#,
    );
    assert!(env.contains("/dev/zero"));
    let path = d.join("env.toml");
    std::fs::write(&path, &env).unwrap();
    let err = fails_at_once(d, &["env", "check", s(&path)]);
    assert!(
        err.contains("/dev/zero: is a character device; inputs are read from regular files only"),
        "{err}"
    );
    // The same through a link named like a source.
    let link = d.join("CartPole.mo");
    std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
    std::fs::write(&path, env.replace("/dev/zero", "CartPole.mo")).unwrap();
    let err = fails_at_once(d, &["env", "check", s(&path)]);
    assert!(err.contains("is a character device"), "{err}");
}

#[test]
fn inputs_over_their_size_limit_are_refused_with_the_size_and_the_limit() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    // Sparse files: their size is what counts, nothing is read.
    let big = |name: &str, len: u64| {
        let p = d.join(name);
        std::fs::File::create(&p).unwrap().set_len(len).unwrap();
        p
    };
    let env = big("env.toml", 9 << 20);
    let err = fails_at_once(d, &["env", "check", s(&env)]);
    assert!(
        err.contains(&format!(
            "{}: is 9.0 MiB, over the limit of 8.0 MiB for an environment or settings file",
            s(&env)
        )),
        "{err}"
    );
    let table = big("k.csv", 300 << 20);
    let err = fails_at_once(
        d,
        &[
            "simulate",
            "--stop",
            "1",
            "--step",
            "1",
            "--k-schedule",
            s(&table),
            "--out",
            s(&d.join("o.csv")),
        ],
    );
    assert!(
        err.contains("is 300.0 MiB, over the limit of 256.0 MiB for an input table"),
        "{err}"
    );
}

// ---- item 7: `tclrl simulate`'s size guard and streaming ----------------

#[test]
fn simulate_refuses_an_absurd_run_with_its_size_unless_forced() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let out = d.join("huge.csv");
    let err = fails(
        d,
        &[
            "simulate",
            "--stop",
            "1e12",
            "--step",
            "1",
            "--out",
            s(&out),
        ],
        &[],
    );
    assert!(
        err.contains("1000000000000 communication steps (0 to 1000000000000 by 1)")
            && err.contains("TiB of CSV")
            && err.contains("check --stop and --step, or pass --force"),
        "{err}"
    );
    assert!(!out.exists());
    assert!(hidden_leftovers(d).is_empty());
}

/// With `--force` the absurd run starts, and its rows go to the hidden
/// temporary file as it runs (memory stays flat), never under the
/// output's name until the run completes.
#[test]
fn simulate_streams_rows_to_a_temporary_file_while_it_runs() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let out = d.join("huge.csv");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args([
            "simulate", "--stop", "1e12", "--step", "1", "--force", "--out",
        ])
        .arg(&out)
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", d.join("cache"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let streamed = loop {
        let size: u64 = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .map(|e| e.metadata().unwrap().len())
            .sum();
        if size > 4 << 20 || started.elapsed() > Duration::from_secs(30) {
            break size;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let exists = out.exists();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(streamed > 4 << 20, "only {streamed} bytes reached the file");
    assert!(
        !exists,
        "a running simulation wrote under the output's name"
    );
}

// ---- from 16: NaN, infinities, enumeration and Boolean values -----------

#[test]
fn non_finite_start_values_and_input_cells_and_bad_enumeration_or_boolean_cells_are_refused() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let fmu = plain_fmu(d);
    let out = d.join("o.csv");
    let input = d.join("in.csv");
    let sim = |extra: &[&str]| {
        let mut args = vec!["fmu", "simulate", s(&fmu), "--stop", "1", "--step", "0.5"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", s(&out)]);
        fails(d, &args, &[])
    };
    for value in ["nan", "inf", "1e400"] {
        let assignment = format!("k={value}");
        let err = sim(&["--start-values", &assignment]);
        assert!(
            err.contains(&format!(
                "variable 'k' is Real: cannot read `{value}` as a finite number"
            )),
            "{err}"
        );
    }
    let err = sim(&["--start-values", "color=7"]);
    assert!(
        err.contains(
            "cannot read `7` as the value or the name of one of its items: 1 (red), 2 (green)"
        ),
        "{err}"
    );
    let err = sim(&["--start-values", "flag=2"]);
    assert!(err.contains("variable 'flag' is Boolean"), "{err}");
    for (table, message) in [
        (
            "time,u\n0,0\n1,nan\n",
            "line 3, column 'u': `nan` is not a finite number",
        ),
        (
            "time,u\n0,1e400\n",
            "line 2, column 'u': `1e400` is not a finite number",
        ),
        (
            "time,u\n0,-inf\n",
            "line 2, column 'u': `-inf` is not a finite number",
        ),
        (
            "time,color\n0,1\n1,3\n",
            "line 3, column 'color': variable 'color' is Enumeration: cannot read `3` as one \
             of its items: 1 (red), 2 (green)",
        ),
        (
            "time,flag\n0,2\n",
            "line 2, column 'flag': variable 'flag' is Boolean: cannot read `2` as 0 (false) \
             or 1 (true)",
        ),
    ] {
        std::fs::write(&input, table).unwrap();
        let err = sim(&["--input-file", s(&input)]);
        assert!(
            err.contains(&format!("{}: {message}", s(&input))),
            "{table}: {err}"
        );
    }
    assert!(!out.exists());
    // The same table with good cells runs.
    std::fs::write(&input, "time,color,flag\n0,1,0\n0.5,2,1\n").unwrap();
    ok(
        d,
        &[
            "fmu",
            "simulate",
            s(&fmu),
            "--stop",
            "1",
            "--step",
            "0.5",
            "--input-file",
            s(&input),
            "--out",
            s(&out),
        ],
    );
}

#[test]
fn simulate_refuses_non_finite_k_and_k_schedule_cells() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let out = d.join("o.csv");
    let sim = |extra: &[&str]| {
        let mut args = vec!["simulate", "--stop", "1", "--step", "1"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", s(&out)]);
        fails(d, &args, &[])
    };
    let err = sim(&["--k", "nan"]);
    assert!(
        err.contains("--k must be a finite number, got NaN"),
        "{err}"
    );
    let k = d.join("k.csv");
    std::fs::write(&k, "time,k_in\n0,1\n1,1e400\n").unwrap();
    let err = sim(&["--k-schedule", s(&k)]);
    assert!(
        err.contains("line 3, column 'k_in': `1e400` is not a finite number"),
        "{err}"
    );
    assert!(!out.exists());
}

// ---- from 20: a k-schedule with a misspelled column ---------------------

#[test]
fn a_k_schedule_whose_column_is_not_k_in_is_refused_naming_it() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let k = d.join("k.csv");
    let out = d.join("o.csv");
    let sim = || {
        fails(
            d,
            &[
                "simulate",
                "--stop",
                "2",
                "--step",
                "1",
                "--k-schedule",
                s(&k),
                "--out",
                s(&out),
            ],
            &[],
        )
    };
    std::fs::write(&k, "time,k_inn\n0,2\n").unwrap();
    let err = sim();
    assert!(
        err.contains("a k-schedule has a time column and one column `k_in`")
            && err.contains("`k_inn`")
            && err.contains("did you mean `k_in`?"),
        "{err}"
    );
    std::fs::write(&k, "time,k_in,extra\n0,2,3\n").unwrap();
    assert!(sim().contains("`k_in,extra`"));
    assert!(!out.exists());
    std::fs::write(&k, "t,k_in\n0,2\n").unwrap();
    ok(
        d,
        &[
            "simulate",
            "--stop",
            "2",
            "--step",
            "1",
            "--k-schedule",
            s(&k),
            "--out",
            s(&out),
        ],
    );
}

// ---- from 21: negative numbers are values, refused with the real reason --

#[test]
fn negative_numbers_are_parsed_as_values_and_refused_with_the_real_reason() {
    let home = tempfile::tempdir().unwrap();
    let d = home.path();
    let out = d.join("o.csv");
    let fmu = plain_fmu(d);
    for (args, message) in [
        (
            vec![
                "simulate",
                "--stop",
                "2",
                "--step",
                "-0.1",
                "--out",
                s(&out),
            ],
            "--step must be a positive number, got -0.1",
        ),
        (
            vec!["simulate", "--stop", "-2", "--step", "1", "--out", s(&out)],
            "--stop must be a positive number, got -2",
        ),
        (
            vec![
                "fmu",
                "simulate",
                s(&fmu),
                "--step",
                "-0.1",
                "--out",
                s(&out),
            ],
            "the step size must be a positive number, not -0.1",
        ),
        (
            vec![
                "fmu",
                "simulate",
                s(&fmu),
                "--output-interval",
                "-1",
                "--out",
                s(&out),
            ],
            "the output interval must be a positive number, not -1",
        ),
        (
            vec![
                "fmu",
                "simulate",
                s(&fmu),
                "--absolute-tolerance",
                "-1e-6",
                "--out",
                s(&out),
            ],
            "--absolute-tolerance must be a positive number, got -0.000001",
        ),
        (
            vec![
                "fmu",
                "simulate",
                s(&fmu),
                "--timeout",
                "-1",
                "--out",
                s(&out),
            ],
            "--timeout needs a number of seconds >= 0, not -1",
        ),
    ] {
        let err = fails(d, &args, &[]);
        assert!(err.contains(message), "{}: {err}", args.join(" "));
        assert!(!err.contains("unexpected argument"), "{err}");
    }
    // Integer options: clap's own message on the value (usage error, 2).
    for (args, message) in [
        (
            vec![
                "simulate",
                "--stop",
                "2",
                "--step",
                "1",
                "--tcls",
                "-3",
                "--out",
                s(&out),
            ],
            "invalid value '-3' for '--tcls <TCLS>': -3 is not in 1..=100000",
        ),
        (
            vec!["train", "--threads", "-1", "--out", s(&d.join("run"))],
            "invalid value '-1' for '--threads <THREADS>'",
        ),
    ] {
        let out = run(d, &args, &[]);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        assert!(stderr(&out).contains(message), "{}", stderr(&out));
    }
    assert!(!out.exists());
}
