//! End to end, the hostile pass of run directories and output files: tclrl
//! removes and replaces only what it wrote.

mod common;

use std::os::unix::fs::{symlink, PermissionsExt};
use std::path::{Path, PathBuf};

use common::hostile::{assert_still_fifo, fails, mkfifo, ok, s, stderr};
use common::root;

/// A small feeder training run (native backend) into `out`.
fn train(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "train",
        "-q",
        "--seed",
        "5",
        "--out",
        s(out),
        "--set",
        "repeats=2",
        "--set",
        "train_episodes=3",
        "--set",
        "test_episodes=2",
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

fn refs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

/// CartPole's environment file and model copied into `dir` (a run's own
/// inputs), with a short training.
fn cartpole_in(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let src = root().join("examples/cartpole");
    std::fs::copy(src.join("CartPole.mo"), dir.join("CartPole.mo")).unwrap();
    let env = std::fs::read_to_string(src.join("env.toml"))
        .unwrap()
        .replace("repeats = 5", "repeats = 1")
        .replace("train_episodes = 200", "train_episodes = 3")
        .replace("test_episodes = 10", "test_episodes = 1");
    std::fs::write(dir.join("env.toml"), env).unwrap();
    dir.join("env.toml")
}

#[test]
fn overwrite_into_a_foreign_directory_with_a_forged_fingerprint_keeps_the_users_files() {
    // Issue 20, item 1 (a).
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let p = h.join("p");
    std::fs::create_dir_all(p.join("src")).unwrap();
    std::fs::write(p.join("fingerprint.json"), "{\"version\":3}").unwrap();
    std::fs::write(p.join("src/main.c"), "code\n").unwrap();
    let env = cartpole_in(&h.join("in"));
    let out = ok(
        h,
        &[
            "train",
            "--env",
            s(&env),
            "--out",
            s(&p),
            "--overwrite",
            "-q",
        ],
    );
    assert_eq!(
        std::fs::read_to_string(p.join("src/main.c")).unwrap(),
        "code\n"
    );
    assert!(p.join("episodes.csv").exists());
    let err = stderr(&out);
    assert!(
        err.contains("nothing was removed") && err.contains("src"),
        "{err}"
    );
}

#[test]
fn a_second_overwrite_removes_only_what_the_first_wrote_never_the_runs_inputs() {
    // Issue 20, item 1 (b): the run's env.toml and model live in --out.
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let p = h.join("p");
    let env = cartpole_in(&p);
    std::fs::write(p.join("notes.txt"), "mine\n").unwrap();
    let args = [
        "train",
        "--env",
        s(&env),
        "--out",
        s(&p),
        "--overwrite",
        "-q",
    ];
    ok(h, &args);
    let episodes = std::fs::read(p.join("episodes.csv")).unwrap();
    let out = ok(h, &args);
    for kept in ["env.toml", "CartPole.mo", "notes.txt"] {
        assert!(p.join(kept).exists(), "{kept} was removed");
    }
    assert_eq!(std::fs::read(p.join("episodes.csv")).unwrap(), episodes);
    let err = stderr(&out);
    assert!(err.contains("kept what tclrl did not write"), "{err}");
    assert!(
        err.contains("env.toml") && err.contains("notes.txt"),
        "{err}"
    );
    // Another run (another seed) over it: the first run's outputs go, the
    // inputs stay.
    let mut other = args.to_vec();
    other.extend(["--set", "seed=9"]);
    ok(h, &other);
    assert!(p.join("env.toml").exists() && p.join("CartPole.mo").exists());
    assert_ne!(std::fs::read(p.join("episodes.csv")).unwrap(), episodes);
}

#[test]
fn overwrite_keeps_an_output_the_user_changed_since_tclrl_wrote_it() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("D");
    ok(h, &refs(&train(&d, &[])));
    std::fs::write(d.join("summary.json"), "my edit\n").unwrap();
    let out = ok(h, &refs(&train(&d, &["--set", "seed=6", "--overwrite"])));
    // Kept (and then written over by the new run, as any same-named file):
    // the point is the note, and nothing removed that was not tclrl's.
    let err = stderr(&out);
    assert!(
        err.contains("changed since tclrl wrote it: summary.json"),
        "{err}"
    );
}

#[test]
fn a_lock_file_that_is_a_symlink_or_a_fifo_is_refused_and_never_written() {
    // Issue 20, item 3.
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("d");
    std::fs::create_dir(&d).unwrap();
    let precious = h.join("precious");
    std::fs::write(&precious, "precious\n").unwrap();
    symlink("../precious", d.join(".tclrl.lock")).unwrap();
    let err = fails(h, &refs(&train(&d, &[])), &[]);
    assert!(
        err.contains(".tclrl.lock") && err.contains("symbolic link"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "precious\n");
    std::fs::remove_file(d.join(".tclrl.lock")).unwrap();
    mkfifo(&d.join(".tclrl.lock"));
    let err = fails(h, &refs(&train(&d, &["--overwrite"])), &[]);
    assert!(err.contains(".tclrl.lock") && err.contains("FIFO"), "{err}");
    assert_still_fifo(&d.join(".tclrl.lock"));
}

#[test]
fn a_tampered_partial_result_or_journal_line_is_recomputed_not_reused() {
    // Issue 20, item 19: an mse changed in partial/reference.json, digest
    // (and hash) kept.
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("D");
    ok(h, &refs(&train(&d, &[])));
    let episodes = std::fs::read(d.join("episodes.csv")).unwrap();
    let reference = d.join("partial/reference.json");
    let text = std::fs::read_to_string(&reference).unwrap();
    let at = text.find("\"mse\":").expect("an mse in reference.json") + "\"mse\":".len();
    let end = at + text[at..].find([',', '}']).unwrap();
    let tampered = format!("{}12345.0{}", &text[..at], &text[end..]);
    assert_ne!(tampered, text);
    std::fs::write(&reference, tampered).unwrap();
    let out = ok(h, &refs(&train(&d, &["--resume"])));
    let err = stderr(&out);
    assert!(
        err.contains("partial/reference.json") && err.contains("recomputed"),
        "{err}"
    );
    assert_eq!(std::fs::read(d.join("episodes.csv")).unwrap(), episodes);

    // A journal line (a baseline's finished episode) edited the same way.
    let b = h.join("B");
    let base = ["baseline", "-q", "--set", "episodes=3", "--out", s(&b)];
    ok(h, &base);
    let episodes = std::fs::read(b.join("episodes.csv")).unwrap();
    let journal = std::fs::read_dir(b.join("partial"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "jsonl"))
        .expect("a journal");
    let text = std::fs::read_to_string(&journal).unwrap();
    let at = text.find("\"metric\":").expect("a metric in the journal") + "\"metric\":".len();
    let end = at + text[at..].find([',', '}']).unwrap();
    std::fs::write(&journal, format!("{}12345.0{}", &text[..at], &text[end..])).unwrap();
    let mut resume = base.to_vec();
    resume.push("--resume");
    let out = ok(h, &resume);
    let err = stderr(&out);
    assert!(err.contains("changed since they were written"), "{err}");
    assert_eq!(std::fs::read(b.join("episodes.csv")).unwrap(), episodes);
}

#[test]
fn temporaries_left_by_a_killed_run_are_removed_on_resume() {
    // Issue 20, item 21: SIGKILL while writing leaves `.name.tmp-PID-N`.
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let d = h.join("D");
    ok(h, &refs(&train(&d, &[])));
    // A pid beyond the kernel's pid_max is not running.
    let stale = [
        d.join(".episodes.csv.tmp-99999999-7.csv"),
        d.join("partial/.repeat_000.json.tmp-99999999-8.json"),
    ];
    for p in &stale {
        std::fs::write(p, "half").unwrap();
    }
    let users = d.join("draft.tmp-99999999-1");
    std::fs::write(&users, "mine").unwrap();
    let out = ok(h, &refs(&train(&d, &["--resume"])));
    for p in &stale {
        assert!(!p.exists(), "{} left", p.display());
    }
    assert!(users.exists());
    let err = stderr(&out);
    assert!(err.contains("2 temporary file(s)"), "{err}");
}

#[test]
fn a_dangling_out_symlink_says_so() {
    // Issue 20, item 21: it said "File exists (os error 17)".
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let link = h.join("results");
    symlink(h.join("gone/run"), &link).unwrap();
    let err = fails(h, &refs(&train(&link, &[])), &[]);
    assert!(
        err.contains("symbolic link") && err.contains("gone/run") && err.contains("does not exist"),
        "{err}"
    );
    assert!(!err.contains("os error 17"), "{err}");
    assert!(!h.join("gone").exists());
    let csv = h.join("out.csv");
    symlink(h.join("gone/out.csv"), &csv).unwrap();
    let err = fails(
        h,
        &["simulate", "--stop", "2", "--step", "1", "--out", s(&csv)],
        &[],
    );
    assert!(
        err.contains("gone/out.csv") && err.contains("does not exist"),
        "{err}"
    );
    // A symlink to a directory is followed: the run goes where it points.
    std::fs::create_dir(h.join("real")).unwrap();
    let to_dir = h.join("to_dir");
    symlink(h.join("real"), &to_dir).unwrap();
    ok(h, &refs(&train(&to_dir, &[])));
    assert!(h.join("real/episodes.csv").exists());
}

#[test]
fn a_read_only_output_is_refused_and_a_writable_one_keeps_its_mode() {
    // Issue 20, item 20: a read-only output was replaced and its mode reset.
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let ro = h.join("ro.csv");
    std::fs::write(&ro, "kept\n").unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o444)).unwrap();
    let sim = |out: &Path| -> Vec<String> {
        ["simulate", "--stop", "2", "--step", "1", "--out", s(out)]
            .iter()
            .map(|a| a.to_string())
            .collect()
    };
    let err = fails(h, &refs(&sim(&ro)), &[]);
    assert!(err.contains("ro.csv") && err.contains("read-only"), "{err}");
    assert_eq!(std::fs::read_to_string(&ro).unwrap(), "kept\n");
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o7777;
    assert_eq!(mode(&ro), 0o444);
    // In a run directory too: a results file the user protected.
    let d = h.join("D");
    ok(h, &refs(&train(&d, &[])));
    let summary = d.join("summary.json");
    std::fs::set_permissions(&summary, std::fs::Permissions::from_mode(0o444)).unwrap();
    let before = std::fs::read(&summary).unwrap();
    let err = fails(h, &refs(&train(&d, &[])), &[]);
    assert!(
        err.contains("summary.json") && err.contains("read-only"),
        "{err}"
    );
    assert_eq!(std::fs::read(&summary).unwrap(), before);
    // A writable output keeps its permission bits.
    let rw = h.join("rw.csv");
    std::fs::write(&rw, "old\n").unwrap();
    std::fs::set_permissions(&rw, std::fs::Permissions::from_mode(0o640)).unwrap();
    ok(h, &refs(&sim(&rw)));
    assert!(std::fs::read_to_string(&rw).unwrap().starts_with("time,"));
    assert_eq!(mode(&rw), 0o640);
}
