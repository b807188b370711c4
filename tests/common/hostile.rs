//! Running `tclrl` as a hostile user would: a private cache and temp dir
//! per test, failures that must be clean (exit status 1, not a signal),
//! FIFOs where files are expected.

use std::os::unix::fs::FileTypeExt;
use std::path::Path;
use std::process::{Command, Output};

use super::root;

/// `tclrl args...` from the repository root with a private cache and temp
/// dir and extra environment variables.
pub fn run(home: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let tmp = home.join("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_tclrl"));
    cmd.args(args)
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", home.join("cache"))
        .env("TMPDIR", &tmp);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("running tclrl")
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

pub fn ok(home: &Path, args: &[&str]) -> Output {
    let out = run(home, args, &[]);
    assert!(
        out.status.success(),
        "tclrl {} failed:\n{}",
        args.join(" "),
        stderr(&out)
    );
    out
}

/// The error message of a run that must fail (exit status 1, not a signal).
pub fn fails(home: &Path, args: &[&str], env: &[(&str, &str)]) -> String {
    failed_cleanly(args, &run(home, args, env))
}

/// The error message of `tclrl args...`, which must have failed cleanly
/// (exit status 1, not a signal).
pub fn failed_cleanly(args: &[&str], out: &Output) -> String {
    assert_eq!(
        out.status.code(),
        Some(1),
        "tclrl {} did not fail cleanly:\n{}",
        args.join(" "),
        stderr(out)
    );
    stderr(out)
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

pub fn mkfifo(path: &Path) {
    let status = Command::new("mkfifo").arg(path).status().unwrap();
    assert!(status.success());
}

pub fn assert_still_fifo(path: &Path) {
    let t = std::fs::symlink_metadata(path).unwrap().file_type();
    assert!(t.is_fifo(), "{} was replaced: {t:?}", path.display());
}

/// Whether process `pid` has ended (gone, or a zombie nobody reaped).
pub fn ended(pid: &str) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
    }
}
