//! End to end, the reproductions of issue 10 (a careless or hostile user):
//! outputs never replace special files, a resume never mixes runs, two
//! runs never share a directory, absurd or unphysical settings are refused,
//! an FMU that crashes, exits, hangs or garbles its logger ends in an error
//! that names it while the experiment keeps what it finished, and NaN never
//! reaches a reward.

mod common;

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::hostile::{assert_still_fifo, ended, fails, mkfifo, ok, run, s, stderr};
use common::{faulty_fmu, fixture_fmu, root};

// -- 1. outputs -------------------------------------------------------------

#[test]
fn outputs_refuse_a_fifo_and_leave_it_in_place_and_follow_a_symlink() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fifo = h.join("pipe.csv");
    mkfifo(&fifo);
    let fmu = fixture_fmu(h, "plain", &[], |x| x);
    for args in [
        vec!["fmu", "simulate", s(&fmu), "--stop", "2", "--step", "1"],
        vec!["simulate", "--stop", "2", "--step", "1"],
    ] {
        let mut args = args.clone();
        args.extend(["--out", s(&fifo)]);
        let err = fails(h, &args, &[]);
        assert!(err.contains("pipe.csv") && err.contains("FIFO"), "{err}");
        assert_still_fifo(&fifo);
    }
    let fifo_fmu = h.join("pipe.fmu");
    mkfifo(&fifo_fmu);
    let err = fails(
        h,
        &[
            "export",
            "examples/cartpole/CartPole.mo",
            "--model",
            "CartPole",
            "-o",
            s(&fifo_fmu),
        ],
        &[],
    );
    assert!(err.contains("pipe.fmu") && err.contains("FIFO"), "{err}");
    assert_still_fifo(&fifo_fmu);

    // A device node of our own (a null device, as in the report: the
    // system's /dev/null was replaced): refused, left a device. Creating
    // one needs CAP_MKNOD (root, as in CI's container); skipped without it.
    let dev = h.join("null");
    let made = Command::new("mknod")
        .arg(&dev)
        .args(["c", "1", "3"])
        .status()
        .is_ok_and(|s| s.success());
    if made {
        let err = fails(
            h,
            &[
                "fmu",
                "simulate",
                s(&fmu),
                "--stop",
                "2",
                "--step",
                "1",
                "--out",
                s(&dev),
            ],
            &[],
        );
        assert!(err.contains("character device"), "{err}");
        let t = std::fs::symlink_metadata(&dev).unwrap().file_type();
        assert!(t.is_char_device(), "{t:?}");
    } else {
        eprintln!("mknod not permitted: the device case is left to crates/outfile");
    }

    // A symlink to a regular file: written through, and still a link.
    let real = h.join("real.csv");
    std::fs::write(&real, "old").unwrap();
    let link = h.join("link.csv");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    ok(
        h,
        &["simulate", "--stop", "2", "--step", "1", "--out", s(&link)],
    );
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::read_to_string(&real).unwrap().starts_with("time,"));
}

// -- 2. and 3. run directories -----------------------------------------------

const SMALL: [&str; 6] = [
    "--set",
    "repeats=3",
    "--set",
    "train_episodes=4",
    "--set",
    "test_episodes=2",
];

fn train(out: &Path, seed: &str, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = ["train", "-q", "--seed", seed, "--out", s(out)]
        .iter()
        .map(|a| a.to_string())
        .collect();
    args.extend(SMALL.iter().chain(extra).map(|a| a.to_string()));
    args
}

fn refs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

#[test]
fn a_resume_with_another_seed_is_refused_and_the_finished_run_is_untouched() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("D");
    ok(h, &refs(&train(&d, "11", &[])));
    let episodes = std::fs::read(d.join("episodes.csv")).unwrap();
    let config = std::fs::read(d.join("config.toml")).unwrap();

    // Without --resume: another run in D is refused, and D keeps seed 11's
    // config beside seed 11's results.
    let err = fails(h, &refs(&train(&d, "12", &[])), &[]);
    assert!(err.contains("holds a different run"), "{err}");
    assert!(
        err.contains("seed = 11") && err.contains("seed = 12"),
        "{err}"
    );
    // With --resume: refused with the difference.
    let err = fails(h, &refs(&train(&d, "12", &["--resume"])), &[]);
    assert!(err.contains("cannot resume"), "{err}");
    assert!(
        err.contains("seed = 11") && err.contains("seed = 12"),
        "{err}"
    );
    assert_eq!(std::fs::read(d.join("episodes.csv")).unwrap(), episodes);
    assert_eq!(std::fs::read(d.join("config.toml")).unwrap(), config);

    // The same run resumes, saying what it reuses, to the same results.
    let out = ok(h, &refs(&train(&d, "11", &["--resume"])));
    assert!(stderr(&out).contains("reused"), "{}", stderr(&out));
    assert_eq!(std::fs::read(d.join("episodes.csv")).unwrap(), episodes);
    // --overwrite replaces it with seed 12's run.
    ok(h, &refs(&train(&d, "12", &["--overwrite"])));
    let now = std::fs::read_to_string(d.join("config.toml")).unwrap();
    assert!(now.contains("seed = 12"), "{now}");
    assert_ne!(std::fs::read(d.join("episodes.csv")).unwrap(), episodes);
}

#[test]
fn a_second_run_into_a_locked_directory_fails_at_once() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("D");
    ok(h, &refs(&train(&d, "21", &[])));
    let episodes = std::fs::read(d.join("episodes.csv")).unwrap();
    // A run in progress holds the directory's lock (here: this test).
    let lock = std::fs::File::open(d.join(".tclrl.lock")).unwrap();
    lock.try_lock().unwrap();
    let started = std::time::Instant::now();
    for seed in ["21", "22"] {
        let err = fails(h, &refs(&train(&d, seed, &["--overwrite"])), &[]);
        assert!(
            err.contains("another run is writing this directory"),
            "{err}"
        );
    }
    assert!(started.elapsed() < std::time::Duration::from_secs(10));
    assert_eq!(std::fs::read(d.join("episodes.csv")).unwrap(), episodes);
    drop(lock);
    ok(h, &refs(&train(&d, "22", &["--overwrite"])));
}

#[test]
fn an_unrelated_non_empty_directory_is_refused_and_kept() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("mine");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(d.join("config.toml"), "my own settings\n").unwrap();
    std::fs::write(d.join("summary.json"), "{\"mine\": true}\n").unwrap();
    let err = fails(h, &refs(&train(&d, "1", &[])), &[]);
    assert!(err.contains("--overwrite"), "{err}");
    assert_eq!(
        std::fs::read_to_string(d.join("config.toml")).unwrap(),
        "my own settings\n"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("summary.json")).unwrap(),
        "{\"mine\": true}\n"
    );
    assert!(!d.join("episodes.csv").exists());
}

// -- 4. bounds ----------------------------------------------------------------

#[test]
fn absurd_and_unphysical_settings_are_refused_and_threads_are_clamped() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let out = h.join("run");
    let err = fails(
        h,
        &["baseline", "-q", "--set", "env.dt=1e-9", "--out", s(&out)],
        &[],
    );
    assert!(
        err.contains("steps in all") && err.contains("--force"),
        "{err}"
    );
    assert!(!out.exists(), "a refused run created its directory");
    for (set, want) in [
        ("env.rpl.height=-5", "cannot be negative"),
        ("env.parameters.C=-2", "C"),
        ("env.parameters.R=0", "R"),
        ("env.parameters.g0=-1", "g0"),
        ("env.dt=-1", "dt"),
    ] {
        let err = fails(h, &["train", "-q", "--set", set, "--out", s(&out)], &[]);
        assert!(err.contains(want), "{set}: {err}");
    }
    let err = fails(
        h,
        &[
            "train",
            "-q",
            "--set",
            "env.parameters.theta_min=25",
            "--set",
            "env.parameters.theta_max=20",
            "--out",
            s(&out),
        ],
        &[],
    );
    assert!(
        err.contains("theta_max") && err.contains("theta_min"),
        "{err}"
    );

    let mut args = train(&out, "1", &["--threads", "10000"]);
    args.retain(|a| a != "-q");
    let run = ok(h, &refs(&args));
    assert!(
        stderr(&run).contains("--threads 10000: using"),
        "{}",
        stderr(&run)
    );
}

// -- 5. and 6. FMUs that misbehave -------------------------------------------

/// A small learning problem on the faulty FMU: 3 repeats of 5 training and
/// 2 test episodes of 10 steps.
fn faulty_env(dir: &Path) -> PathBuf {
    faulty_fmu(dir);
    let env = dir.join("env.toml");
    std::fs::write(
        &env,
        r#"fmu = "faulty.fmu"
seed = 3

[time]
step = 0.5
steps = 10

[[action]]
variable = "u"
values = [0.0, 1.0]

[[observation]]
variable = "x"
bins = { strategy = "equal_width", lo = 0.0, hi = 1.0, n = 5 }

[episode]
reward = "-abs(x - 0.5)"

[qlearning]
learning_rate = 0.5
discount = 0.9
exploration_rate = 0.5
exploration_decay = 0.99
decay_every = "step"
initial_q = 0.0

[train]
repeats = 3
train_episodes = 5
test_episodes = 2
smoothing_window = 2
"#,
    )
    .unwrap();
    env
}

fn train_env(env: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "train",
        "-q",
        "--threads",
        "1",
        "--env",
        s(env),
        "--out",
        s(out),
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

/// Whatever is left in the runs' private temp dir.
fn leftovers(home: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(home.join("tmp"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect()
}

#[test]
fn a_crash_exit_hang_or_bad_log_call_ends_in_an_error_and_the_run_resumes_bit_identically() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let env = faulty_env(h);
    let clean = h.join("clean");
    ok(h, &refs(&train_env(&env, &clean, &[])));
    let want = std::fs::read(clean.join("episodes.csv")).unwrap();

    // The 150th step of the (one) worker is in the third repeat.
    for (fault, death, extra) in [
        ("segv", "killed by signal 11 (SIGSEGV)", &[][..]),
        ("exit0", "exited with status 0", &[][..]),
        ("badlog", "killed by signal", &[][..]),
        (
            "hang",
            "did not answer within the step timeout of 1 s",
            &["--step-timeout", "1"][..],
        ),
    ] {
        let out = h.join(fault);
        let err = fails(
            h,
            &refs(&train_env(&env, &out, extra)),
            &[("FAULTY_FMU_FAULT", fault), ("FAULTY_FMU_AT_STEP", "150")],
        );
        for part in [death, "Faulty", "faulty.fmu", "fmi2DoStep", "t = 4.5"] {
            assert!(err.contains(part), "{fault}: `{part}` missing from:\n{err}");
        }
        if fault != "badlog" {
            assert!(
                err.contains("about to misbehave"),
                "{fault}: the FMU's last message is missing from:\n{err}"
            );
        }
        assert!(!out.join("episodes.csv").exists());
        assert!(leftovers(h).is_empty(), "{fault}: {:?}", leftovers(h));
        let resumed = ok(h, &refs(&train_env(&env, &out, extra_resume(extra))));
        let note = stderr(&resumed);
        assert!(
            note.contains("repeat 0: finished, reused")
                && note.contains("repeat 1: finished, reused"),
            "{fault}: {note}"
        );
        assert_eq!(
            std::fs::read(out.join("episodes.csv")).unwrap(),
            want,
            "{fault}: the resumed run differs from the uninterrupted one"
        );
    }
}

fn extra_resume(extra: &[&str]) -> &'static [&'static str] {
    if extra.is_empty() {
        &["--resume"]
    } else {
        &["--resume", "--step-timeout", "1"]
    }
}

#[test]
fn in_process_a_segfaulting_fmu_takes_tclrl_down_which_is_why_isolation_is_the_default() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let env = faulty_env(h);
    let out = run(
        h,
        &refs(&train_env(&env, &h.join("d"), &["--in-process"])),
        &[("FAULTY_FMU_FAULT", "segv"), ("FAULTY_FMU_AT_STEP", "5")],
    );
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(out.status.signal(), Some(11), "{}", stderr(&out));
}

#[test]
fn a_nan_output_ends_the_episode_with_an_error_naming_the_variable_and_time() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let env = faulty_env(h);
    for isolation in ["--isolate", "--in-process"] {
        let out = h.join(isolation.trim_start_matches('-'));
        let err = fails(
            h,
            &refs(&train_env(&env, &out, &[isolation])),
            &[("FAULTY_FMU_FAULT", "nan"), ("FAULTY_FMU_AT_STEP", "150")],
        );
        assert!(
            err.contains("`x`") && err.contains("NaN"),
            "{isolation}: {err}"
        );
        assert!(err.contains("t = 5"), "{isolation}: {err}");
        assert!(!out.join("episodes.csv").exists());
    }
}

// -- unpacking -----------------------------------------------------------------

#[test]
fn fmus_are_unpacked_once_into_the_cache_and_cache_clean_removes_them() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let env = faulty_env(h);
    let unpacked = h.join("cache/unpacked");
    let entries = || -> Vec<PathBuf> {
        std::fs::read_dir(&unpacked)
            .map(|d| d.map(|e| e.unwrap().path()).collect())
            .unwrap_or_default()
    };
    ok(h, &refs(&train_env(&env, &h.join("a"), &[])));
    let first = entries();
    assert!(!first.is_empty());
    // After a crash: nothing new in the cache, nothing in the temp dir.
    fails(
        h,
        &refs(&train_env(&env, &h.join("b"), &[])),
        &[("FAULTY_FMU_FAULT", "segv"), ("FAULTY_FMU_AT_STEP", "3")],
    );
    assert_eq!(entries(), first);
    assert!(leftovers(h).is_empty(), "{:?}", leftovers(h));
    let out = ok(h, &["cache", "clean"]);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("removed 1 unpacked FMU(s)"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(entries().iter().all(|p| !p.is_dir()), "{:?}", entries());
}

// -- the installed binary ---------------------------------------------------------

/// `tclrl args...` in `cwd` with the cache `cache`.
fn run_in(cwd: &Path, cache: &Path, args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(args)
        .current_dir(cwd)
        .env("TCLRL_CACHE_DIR", cache)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    out
}

#[test]
fn outside_the_project_the_feeder_is_exported_from_the_built_in_source_into_the_user_cache() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let cache = h.join("cache");
    let args = ["simulate", "--backend", "fmu", "--stop", "2", "--step", "1"];
    let mut with_out = args.to_vec();
    with_out.extend(["--out", "x.csv"]);
    let out = run_in(h, &cache, &with_out);
    assert!(
        stderr(&out).contains(s(&cache.join("fmus"))),
        "{}",
        stderr(&out)
    );
    // The built-in source, written beside its export (named by its digest).
    let source = std::fs::read_dir(cache.join("sources"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("TCLGrid-")
        })
        .expect("the feeder source in the cache");
    assert_eq!(
        std::fs::read_to_string(source).unwrap(),
        std::fs::read_to_string(root().join("modelica/TCLGrid.mo")).unwrap()
    );
    assert!(h.join("x.csv").is_file());
    assert!(!h.join("fmus").exists());
    // Once exported, reused.
    let again = run_in(h, &cache, &with_out);
    assert!(!stderr(&again).contains("exported"), "{}", stderr(&again));

    // `cache list` names every kind of entry written, and nothing else.
    std::fs::write(cache.join("notes.txt"), b"the user's").unwrap();
    std::fs::write(cache.join("fmus/Mine.fmu"), b"the user's").unwrap();
    let listed =
        String::from_utf8_lossy(&run_in(h, &cache, &["cache", "list"]).stdout).into_owned();
    for kind in ["unpacked ", "exported ", "source "] {
        assert!(
            listed.lines().any(|l| l.starts_with(kind)),
            "{kind}: {listed}"
        );
    }
    assert!(listed.contains("3 entries"), "{listed}");
    assert!(
        !listed.contains("notes.txt") && !listed.contains("Mine.fmu"),
        "{listed}"
    );
    // `cache clean` leaves none of them, and every file of the user's.
    run_in(h, &cache, &["cache", "clean"]);
    let listed =
        String::from_utf8_lossy(&run_in(h, &cache, &["cache", "list"]).stdout).into_owned();
    assert!(listed.starts_with("0 entries"), "{listed}");
    assert!(!cache.join("sources").exists());
    assert_eq!(
        std::fs::read(cache.join("notes.txt")).unwrap(),
        b"the user's"
    );
    assert_eq!(
        std::fs::read(cache.join("fmus/Mine.fmu")).unwrap(),
        b"the user's"
    );
}

#[test]
fn inside_a_project_an_fmu_of_another_exporter_is_stale_and_re_exported() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let project = h.join("project");
    std::fs::create_dir_all(project.join("modelica")).unwrap();
    std::fs::create_dir_all(project.join("fmus")).unwrap();
    std::fs::create_dir_all(project.join("sub")).unwrap();
    std::fs::copy(
        root().join("modelica/TCLGrid.mo"),
        project.join("modelica/TCLGrid.mo"),
    )
    .unwrap();
    // Newer than the source, but not made by this exporter.
    std::fs::copy(faulty_fmu(h), project.join("fmus/Feeder.fmu")).unwrap();
    let args = [
        "simulate",
        "--backend",
        "fmu",
        "--stop",
        "2",
        "--step",
        "1",
        "--out",
        "x.csv",
    ];
    let out = run_in(&project.join("sub"), &h.join("cache"), &args);
    assert!(stderr(&out).contains("exported"), "{}", stderr(&out));
    let md = fmi2::FmuArchive::read(project.join("fmus/Feeder.fmu")).unwrap();
    let tool = md.model_description().generation_tool.clone().unwrap();
    assert!(tool.starts_with("tclrl fmu-codegen"), "{tool}");
    let again = run_in(&project.join("sub"), &h.join("cache"), &args);
    assert!(!stderr(&again).contains("exported"), "{}", stderr(&again));
    // The export's key, recorded beside it: another exporter's (or an older
    // tclrl's export, with no record) is exported again.
    let record = project.join("fmus/.Feeder.fmu.export-key");
    let current = std::fs::read_to_string(&record).unwrap();
    let (key, digest) = current.trim().split_once(' ').unwrap();
    assert_eq!(key.len(), 16, "{current}");
    std::fs::write(&record, format!("0123456789abcdef {digest}\n")).unwrap();
    let other_exporter = run_in(&project.join("sub"), &h.join("cache"), &args);
    assert!(
        stderr(&other_exporter).contains("exported"),
        "{}",
        stderr(&other_exporter)
    );
    assert_eq!(std::fs::read_to_string(&record).unwrap(), current);
    std::fs::remove_file(&record).unwrap();
    let no_record = run_in(&project.join("sub"), &h.join("cache"), &args);
    assert!(
        stderr(&no_record).contains("exported"),
        "{}",
        stderr(&no_record)
    );
    assert_eq!(std::fs::read_to_string(&record).unwrap(), current);
}

/// This process's ignored-signals mask, for the message of a test that
/// needs SIGINT delivered.
fn sigint_disposition() -> String {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let ignored = status
        .lines()
        .find_map(|l| l.strip_prefix("SigIgn:"))
        .and_then(|m| u64::from_str_radix(m.trim(), 16).ok());
    match ignored {
        Some(mask) if mask & (1 << 1) != 0 => "SIGINT is ignored (SigIgn has bit 2 set)".into(),
        Some(_) => "SIGINT is not ignored".into(),
        None => "signal mask unknown".into(),
    }
}

#[test]
fn ctrl_c_during_a_hung_fmu_call_ends_the_worker_and_leaves_nothing_in_the_temp_dir() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let env = faulty_env(h);
    std::fs::create_dir_all(h.join("tmp")).unwrap();
    let out = h.join("d");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(refs(&train_env(&env, &out, &["--isolate"])))
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", h.join("cache"))
        .env("TMPDIR", h.join("tmp"))
        .env("FAULTY_FMU_FAULT", "hang")
        .env("FAULTY_FMU_AT_STEP", "150")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id().to_string();
    // Wait for the worker to be in the hung call (repeat 2 started).
    let started = std::time::Instant::now();
    while !out.join("partial/repeat_001.json").exists() {
        assert!(started.elapsed() < std::time::Duration::from_secs(30));
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let pgrep = Command::new("pgrep").args(["-P", &pid]).output().unwrap();
    let workers: Vec<String> = String::from_utf8_lossy(&pgrep.stdout)
        .split_whitespace()
        .map(String::from)
        .collect();
    assert_eq!(workers.len(), 1, "{workers:?}");
    // SIGINT to tclrl alone (a terminal's Ctrl-C would reach the worker too).
    let kill = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(kill.success());
    use std::os::unix::process::ExitStatusExt;
    let started = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if started.elapsed() > std::time::Duration::from_secs(20) {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!(
                "tclrl did not end on SIGINT within 20 s (SIGINT is ignored by a process started in the background by a non-interactive shell, and that is inherited: this test's {})",
                sigint_disposition()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert_eq!(status.signal(), Some(2));
    let started = std::time::Instant::now();
    while !ended(&workers[0]) {
        assert!(
            started.elapsed() < std::time::Duration::from_secs(5),
            "the worker outlived tclrl"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(leftovers(h).is_empty(), "{:?}", leftovers(h));
    // The finished repeats are kept, and the run resumes.
    let resumed = ok(h, &refs(&train_env(&env, &out, &["--resume"])));
    assert!(stderr(&resumed).contains("repeat 1: finished, reused"));
}
