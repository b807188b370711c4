//! The experiments give the same numbers on the FMU and on the native
//! backend (issue: agent crate over either backend): `baseline` and `sweep`
//! episode MSEs to 1e-6, `train` test-MSE medians within 1 %; and the same
//! seed gives bit-identical `episodes.csv` with 1 and 2 threads.

mod common;

use std::path::Path;

use common::{feeder_fmu, read_csv, tclrl_ok};

fn run(cmd: &str, backend: &str, out: &Path, extra: &[&str]) {
    let mut args = vec![
        cmd,
        "--backend",
        backend,
        "--fmu",
        feeder_fmu().to_str().unwrap(),
        "--seed",
        "7",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    tclrl_ok(&args);
}

fn mse_by_row(dir: &Path) -> Vec<(String, f64)> {
    let (header, rows) = read_csv(&dir.join("episodes.csv"));
    let j = header.iter().position(|h| h == "mse").unwrap();
    rows.iter()
        .map(|r| {
            let key = r
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != j)
                .map(|(_, s)| s.as_str())
                .collect::<Vec<_>>()
                .join(",");
            (key, r[j].parse().unwrap())
        })
        .collect()
}

fn assert_same_episodes(a: &Path, b: &Path, tol: f64) {
    let (x, y) = (mse_by_row(a), mse_by_row(b));
    assert_eq!(x.len(), y.len());
    for ((ka, ma), (kb, mb)) in x.iter().zip(&y) {
        assert_eq!(ka, kb, "episode rows differ");
        assert!((ma - mb).abs() <= tol, "{ka}: mse {ma} vs {mb}");
    }
}

#[test]
fn baseline_and_sweep_give_the_same_episode_mses_on_both_backends() {
    let dir = tempfile::tempdir().unwrap();
    for cmd in ["baseline", "sweep"] {
        let extra = ["--set", "episodes=10"];
        let (f, n) = (
            dir.path().join(format!("{cmd}_fmu")),
            dir.path().join(format!("{cmd}_native")),
        );
        run(cmd, "fmu", &f, &extra);
        run(cmd, "native", &n, &extra);
        assert_same_episodes(&f, &n, 1e-6);
    }
}

#[test]
fn training_gives_the_same_test_median_on_both_backends() {
    let dir = tempfile::tempdir().unwrap();
    let (f, n) = (dir.path().join("fmu"), dir.path().join("native"));
    run("train", "fmu", &f, &[]);
    run("train", "native", &n, &[]);
    let median = |d: &Path| -> f64 {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap())
                .unwrap();
        s["test"]["median"].as_f64().unwrap()
    };
    let (mf, mn) = (median(&f), median(&n));
    assert!(
        (mf - mn).abs() <= 0.01 * mn,
        "test medians: FMU {mf} vs native {mn}"
    );
}

#[test]
fn the_same_seed_gives_identical_episodes_with_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("t1"), dir.path().join("t2"));
    let small = [
        "--set",
        "repeats=2",
        "--set",
        "train_episodes=20",
        "--set",
        "test_episodes=5",
    ];
    run(
        "train",
        "fmu",
        &a,
        &[&small[..], &["--threads", "1"]].concat(),
    );
    run(
        "train",
        "fmu",
        &b,
        &[&small[..], &["--threads", "2"]].concat(),
    );
    assert_eq!(
        std::fs::read(a.join("episodes.csv")).unwrap(),
        std::fs::read(b.join("episodes.csv")).unwrap()
    );
}
