//! End to end: Model Exchange FMUs through the command line and the
//! environment files, with nothing changed but the interface.

mod common;

use std::path::Path;

use common::{fixture_fmu, root};

fn tclrl(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("running tclrl")
}

fn ok(args: &[&str]) -> String {
    let out = tclrl(args);
    assert!(
        out.status.success(),
        "tclrl {} failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The fixture without its CoSimulation element: a Model Exchange only FMU.
fn me_only(xml: String) -> String {
    let start = xml.find("  <CoSimulation").unwrap();
    let end = xml.find("</CoSimulation>\n").unwrap() + "</CoSimulation>\n".len();
    format!("{}{}", &xml[..start], &xml[end..])
}

/// An environment on the first-order fixture: drive x to 0.5 with u.
fn env_file(dir: &Path, fmu: &Path, extra: &str) -> std::path::PathBuf {
    let text = format!(
        r#"fmu = "{}"
{extra}
seed = 7

[time]
step = 0.1
steps = 40

[[action]]
variable = "u"
values = [-1.0, 0.0, 1.0]

[[observation]]
variable = "x"
bins = {{ strategy = "equal_width", lo = -1.0, hi = 2.0, n = 12 }}

[episode]
reward = "-abs(x - 0.5)"
metric = "abs(x - 0.5)"
metric_name = "distance"
metric_aggregate = "mean"

[train]
repeats = 1
train_episodes = 40
test_episodes = 3
baseline = false
"#,
        fmu.display()
    );
    let path = dir.join("env.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn mean_test_metric(out: &Path) -> f64 {
    let (header, rows) = common::read_csv(&out.join("episodes.csv"));
    let phase = header.iter().position(|h| h == "phase").unwrap();
    let metric = header.iter().position(|h| h == "distance").unwrap();
    let test: Vec<f64> = rows
        .iter()
        .filter(|r| r[phase] == "test")
        .map(|r| r[metric].parse().unwrap())
        .collect();
    assert_eq!(test.len(), 3);
    test.iter().sum::<f64>() / test.len() as f64
}

#[test]
fn q_learning_runs_on_the_model_exchange_interface_with_only_the_interface_changed() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "both", &[], |x| x);
    let env = env_file(dir.path(), &fmu, "");
    let mut metrics = Vec::new();
    for interface in ["cs", "me"] {
        let out = dir.path().join(interface);
        ok(&[
            "train",
            "--env",
            env.to_str().unwrap(),
            "--interface",
            interface,
            "--threads",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        metrics.push(mean_test_metric(&out));
    }
    // The FMU's RK4 and our BDF (default tolerance 1e-5) agree to ~1e-6 on
    // x, far from every bin edge: the same seed gives the same episodes,
    // the same actions and the same learned policy on both interfaces, with
    // distances that differ only by the integrators' difference.
    let (cs, me) = (metrics[0], metrics[1]);
    eprintln!("mean test distance |x - 0.5|: cs {cs}, me {me}");
    assert!(cs.is_finite() && me.is_finite());
    let (header, cs_rows) = common::read_csv(&dir.path().join("cs/episodes.csv"));
    let (_, me_rows) = common::read_csv(&dir.path().join("me/episodes.csv"));
    assert_eq!(cs_rows.len(), 43, "40 training and 3 test episodes");
    assert_eq!(cs_rows.len(), me_rows.len());
    let distance = header.iter().position(|h| h == "distance").unwrap();
    let mut worst = 0.0f64;
    for (c, m) in cs_rows.iter().zip(&me_rows) {
        for (i, (a, b)) in c.iter().zip(m).enumerate() {
            if i == distance {
                worst = worst.max((a.parse::<f64>().unwrap() - b.parse::<f64>().unwrap()).abs());
            } else {
                assert_eq!(a, b, "column {} of {c:?} vs {m:?}", header[i]);
            }
        }
    }
    eprintln!("max |distance cs - distance me| over all episodes: {worst:.2e}");
    assert!(worst < 1e-5, "episode distances differ by up to {worst:e}");
    let actions = |interface: &str| {
        common::column(
            &dir.path().join(interface).join("trajectory_test_r0.csv"),
            "u",
        )
    };
    assert_eq!(actions("cs"), actions("me"), "greedy test actions");

    // `env check` names the interface it checked against.
    let out = ok(&["env", "check", env.to_str().unwrap(), "--interface", "me"]);
    assert!(out.contains("Model Exchange"), "{out}");
}

#[test]
fn an_fmu_with_model_exchange_only_trains_through_it_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "me_only", &[], me_only);
    let env = env_file(dir.path(), &fmu, "");
    let out = dir.path().join("train");
    ok(&[
        "train",
        "--env",
        env.to_str().unwrap(),
        "--threads",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(mean_test_metric(&out).is_finite());
    // Asking for the interface it lacks fails, saying which it has.
    let env = env_file(dir.path(), &fmu, "interface = \"cs\"");
    let fail = tclrl(&["env", "check", env.to_str().unwrap()]);
    assert!(!fail.status.success());
    let err = String::from_utf8_lossy(&fail.stderr);
    assert!(err.contains("no usable Co-Simulation interface"), "{err}");
}

#[test]
fn fmu_simulate_interface_me_matches_the_closed_form_and_cs() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = fixture_fmu(dir.path(), "both", &[], |x| x);
    for (interface, solver) in [("cs", "bdf"), ("me", "bdf"), ("me", "tsit45")] {
        let out = dir.path().join(format!("{interface}-{solver}.csv"));
        ok(&[
            "fmu",
            "simulate",
            fmu.to_str().unwrap(),
            "--interface",
            interface,
            "--solver",
            solver,
            "--relative-tolerance",
            "1e-9",
            "--stop-time",
            "3",
            "--step",
            "0.1",
            "--out",
            out.to_str().unwrap(),
        ]);
        let t = common::column(&out, "time");
        let x = common::column(&out, "x");
        assert_eq!(t.len(), 31);
        for (ti, xi) in t.iter().zip(&x) {
            assert!(
                (xi - (-ti).exp()).abs() < 1e-7,
                "{interface} {solver}: x({ti}) = {xi}"
            );
        }
    }
    // An ME-only FMU is simulated through Model Exchange without asking.
    let only = fixture_fmu(dir.path(), "me_only", &[], me_only);
    let out = dir.path().join("default.csv");
    ok(&[
        "fmu",
        "simulate",
        only.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(common::column(&out, "time").len(), 51);
    let info = ok(&["fmu", "info", only.to_str().unwrap()]);
    assert!(
        info.contains("Model Exchange") && info.contains("ME Model Identifier"),
        "{info}"
    );
    let validate = ok(&["fmu", "validate", only.to_str().unwrap(), "--run"]);
    assert!(validate.contains("fmi2NewDiscreteStates"), "{validate}");
}
