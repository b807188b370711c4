//! End to end: environment files (`--env`), `tclrl env template|check`,
//! CartPole, the feeder as configuration, and capabilities.

mod common;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{feeder_fmu, root};

/// `tclrl args...` from the repository root with a private export cache.
fn tclrl(cache: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tclrl"))
        .args(args)
        .current_dir(root())
        .env("TCLRL_CACHE_DIR", cache)
        .output()
        .expect("running tclrl")
}

fn ok(cache: &Path, args: &[&str]) -> String {
    let out = tclrl(cache, args);
    assert!(
        out.status.success(),
        "tclrl {} failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails(cache: &Path, args: &[&str]) -> String {
    let out = tclrl(cache, args);
    assert!(!out.status.success(), "tclrl {} succeeded", args.join(" "));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The CartPole FMU exported once into `dir`.
fn cartpole_fmu(dir: &Path) -> PathBuf {
    let fmu = dir.join("CartPole.fmu");
    if !fmu.exists() {
        ok(
            dir,
            &[
                "export",
                "examples/cartpole/CartPole.mo",
                "--model",
                "CartPole",
                "-o",
                fmu.to_str().unwrap(),
            ],
        );
    }
    fmu
}

/// `examples/cartpole/env.toml` with `edit` applied, written to `dir`,
/// pointing at the exported CartPole FMU.
fn cartpole_env(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let fmu = cartpole_fmu(dir);
    let text = std::fs::read_to_string(root().join("examples/cartpole/env.toml")).unwrap();
    let text = text.replace(
        "modelica = { file = \"CartPole.mo\", model = \"CartPole\" }",
        &format!("fmu = \"{}\"", fmu.display()),
    );
    let path = dir.join(name);
    std::fs::write(&path, edit(text)).unwrap();
    path
}

/// `env check` of a malformed file fails naming the file, the key and the value.
fn check_rejects(edit: impl Fn(String) -> String, key: &str, value: &str, message: &str) {
    let dir = tempfile::tempdir().unwrap();
    let env = cartpole_env(dir.path(), "bad.toml", edit);
    let err = fails(dir.path(), &["env", "check", env.to_str().unwrap()]);
    for want in [env.to_str().unwrap(), key, value, message] {
        assert!(err.contains(want), "`{want}` missing from:\n{err}");
    }
}

#[test]
fn env_check_rejects_an_unknown_variable_with_the_nearest_names() {
    check_rejects(
        |t| t.replace("variable = \"x_dot\"", "variable = \"x_dott\""),
        "observation[1].variable",
        "\"x_dott\"",
        "did you mean `x_dot`",
    );
    check_rejects(
        |t| t.replace("m_pole = 1.0", "m_pol = 1.0"),
        "parameters.\"m_pol\"",
        "\"m_pol\"",
        "did you mean `m_pole`",
    );
}

#[test]
fn env_check_rejects_an_action_on_an_output() {
    check_rejects(
        |t| t.replace("variable = \"f\"", "variable = \"x\""),
        "action[0].variable",
        "\"x\"",
        "an action must be an input or a tunable parameter; `x` is output",
    );
}

#[test]
fn env_check_rejects_an_action_on_a_fixed_parameter() {
    // theta_0 is the start value of theta: fixed (m_cart, read only by the
    // equations, is tunable: docs/model.md, "Tunable parameters")
    check_rejects(
        |t| t.replace("variable = \"f\"", "variable = \"theta_0\""),
        "action[0].variable",
        "\"theta_0\"",
        "`theta_0` is parameter (fixed)",
    );
}

#[test]
fn env_check_rejects_an_expression_that_does_not_parse() {
    check_rejects(
        |t| t.replace("reward = \"1\"", "reward = \"1 +* (x\""),
        "episode.reward",
        "\"1 +* (x\"",
        "does not parse",
    );
}

#[test]
fn env_check_rejects_an_expression_naming_an_unknown_variable() {
    check_rejects(
        |t| t.replace("abs(x) > 2.4", "abs(xx) > 2.4"),
        "episode.done",
        "abs(xx) > 2.4",
        "unknown variable `xx`",
    );
}

#[test]
fn env_check_rejects_empty_bins() {
    check_rejects(
        |t| {
            t.replace(
                "bins = { strategy = \"equal_width\", lo = -1.0, hi = 1.0, n = 10 }",
                "bins = { strategy = \"edges\", edges = [] }",
            )
        },
        "observation[1].bins",
        "Edges",
        "empty list of edges",
    );
    check_rejects(
        |t| t.replace("lo = -2.4, hi = 2.4, n = 10", "lo = -2.4, hi = 2.4, n = 0"),
        "observation[0].bins",
        "n: 0",
        "no bins",
    );
}

#[test]
fn env_check_rejects_non_increasing_bins() {
    check_rejects(
        |t| {
            t.replace(
                "bins = { strategy = \"equal_width\", lo = -1.0, hi = 1.0, n = 10 }",
                "bins = { strategy = \"edges\", edges = [0.0, 0.5, 0.5, 1.0] }",
            )
        },
        "observation[1].bins",
        "[0.0, 0.5, 0.5, 1.0]",
        "strictly increasing",
    );
}

#[test]
fn env_check_rejects_unknown_keys_and_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let env = cartpole_env(dir.path(), "typo.toml", |t| {
        t.replace("reward_on_done", "reward_on_dne")
    });
    let err = fails(dir.path(), &["env", "check", env.to_str().unwrap()]);
    assert!(
        err.contains("typo.toml") && err.contains("reward_on_dne"),
        "{err}"
    );
}

#[test]
fn template_parses_and_checks_once_pointed_at_a_model() {
    let dir = tempfile::tempdir().unwrap();
    let template = ok(dir.path(), &["env", "template"]);
    assert!(template.contains("[[observation]]") && template.contains("[qlearning]"));
    let fmu = cartpole_fmu(dir.path());
    let env = dir.path().join("env.toml");
    std::fs::write(
        &env,
        template.replace(
            "fmu = \"MyModel.fmu\"",
            &format!("fmu = \"{}\"", fmu.display()),
        ),
    )
    .unwrap();
    let out = ok(dir.path(), &["env", "check", env.to_str().unwrap()]);
    assert!(out.contains("ok against CartPole"), "{out}");
}

#[test]
fn cartpole_exports_checks_and_learns_to_balance_longer() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(dir.path(), &["env", "check", "examples/cartpole/env.toml"]);
    assert!(out.contains("reset strategy: snapshot"), "{out}");
    let res = dir.path().join("train");
    let stdout = ok(
        dir.path(),
        &[
            "train",
            "--env",
            "examples/cartpole/env.toml",
            "--threads",
            "1",
            "--out",
            res.to_str().unwrap(),
        ],
    );
    assert!(stdout.contains("episode length"), "{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("summary.json")).unwrap()).unwrap();
    let steps: Vec<f64> = s["mean_train_steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(steps.len(), 200);
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (first, last) = (mean(&steps[..40]), mean(&steps[160..]));
    assert!(
        last >= 2.0 * first,
        "mean episode length {first} -> {last} over 5 repeats"
    );
    assert_eq!(s["reset_strategy"], "snapshot");
    for f in [
        "episodes.csv",
        "training_curve.png",
        "episode_length.png",
        "behaviour.png",
        "test_mean_abs_angle_boxplot.png",
        "qtable_r4.csv",
        "config.toml",
    ] {
        assert!(res.join(f).exists(), "{f} missing");
    }
    let head = std::fs::read_to_string(res.join("episodes.csv")).unwrap();
    assert!(head.starts_with("repeat,phase,episode,mean_abs_angle,steps,seed,f,terminated\n"));
}

#[test]
fn another_fmu_of_the_cartpole_interface_runs_with_only_fmu_swapped() {
    let dir = tempfile::tempdir().unwrap();
    // Another cart-pole: the pole's mass at its tip, a different model name.
    let mo = std::fs::read_to_string(root().join("examples/cartpole/CartPole.mo")).unwrap();
    let other = mo
        .replace("model CartPole ", "model PointMassCartPole ")
        .replace("end CartPole;", "end PointMassCartPole;")
        .replace("(length / 2)", "length")
        .replace("0.75", "1.0");
    let src = dir.path().join("PointMassCartPole.mo");
    std::fs::write(&src, other).unwrap();
    let fmu = dir.path().join("Other.fmu");
    ok(
        dir.path(),
        &[
            "export",
            src.to_str().unwrap(),
            "--model",
            "PointMassCartPole",
            "-o",
            fmu.to_str().unwrap(),
        ],
    );
    let f = fmu.to_str().unwrap();
    let out = ok(
        dir.path(),
        &["env", "check", "examples/cartpole/env.toml", "--fmu", f],
    );
    assert!(out.contains("PointMassCartPole"), "{out}");
    let res = dir.path().join("train");
    ok(
        dir.path(),
        &[
            "train",
            "--env",
            "examples/cartpole/env.toml",
            "--fmu",
            f,
            "--set",
            "train.repeats=1",
            "--set",
            "train.train_episodes=20",
            "--quiet",
            "--out",
            res.to_str().unwrap(),
        ],
    );
    assert!(res.join("episodes.csv").exists());
}

/// The feeder's environment file and the feeder-specific config give the
/// same episodes, on both backends.
#[test]
fn feeder_env_file_gives_the_same_episodes_as_the_feeder_config() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = feeder_fmu().to_str().unwrap().to_string();
    for backend in ["native", "fmu"] {
        let a = dir.path().join(format!("{backend}_env"));
        let b = dir.path().join(format!("{backend}_cfg"));
        let mut env_args = vec![
            "train",
            "--env",
            "examples/feeder/env.toml",
            "--seed",
            "4",
            "--set",
            "train.repeats=2",
            "--set",
            "train.train_episodes=5",
            "--set",
            "train.test_episodes=2",
            "--set",
            "train.competing.select_episodes=2",
            "--quiet",
            "--out",
            a.to_str().unwrap(),
        ];
        let mut cfg_args = vec![
            "train",
            "--seed",
            "4",
            "--set",
            "repeats=2",
            "--set",
            "train_episodes=5",
            "--set",
            "test_episodes=2",
            "--set",
            "competing.select_episodes=2",
            "--quiet",
            "--out",
            b.to_str().unwrap(),
        ];
        if backend == "fmu" {
            env_args.extend(["--fmu", &fmu]);
            cfg_args.extend(["--backend", "fmu", "--fmu", &fmu]);
        }
        ok(dir.path(), &env_args);
        ok(dir.path(), &cfg_args);
        assert_eq!(
            std::fs::read(a.join("episodes.csv")).unwrap(),
            std::fs::read(b.join("episodes.csv")).unwrap(),
            "{backend}"
        );
    }
}

/// A copy of `fmu` whose model description declares
/// `canBeInstantiatedOnlyOncePerProcess`.
fn only_once(fmu: &Path, out: &Path) {
    let mut zin = zip::ZipArchive::new(std::fs::File::open(fmu).unwrap()).unwrap();
    let mut zout = zip::ZipWriter::new(std::fs::File::create(out).unwrap());
    for i in 0..zin.len() {
        let mut e = zin.by_index(i).unwrap();
        let name = e.name().to_string();
        let mut bytes = Vec::new();
        e.read_to_end(&mut bytes).unwrap();
        if name == "modelDescription.xml" {
            let text = String::from_utf8(bytes).unwrap().replacen(
                "<CoSimulation ",
                "<CoSimulation canBeInstantiatedOnlyOncePerProcess=\"true\" ",
                1,
            );
            bytes = text.into_bytes();
        }
        if e.is_dir() {
            zout.add_directory(name, zip::write::SimpleFileOptions::default())
                .unwrap();
        } else {
            zout.start_file(name, zip::write::SimpleFileOptions::default())
                .unwrap();
            zout.write_all(&bytes).unwrap();
        }
    }
    zout.finish().unwrap();
}

#[test]
fn an_fmu_allowed_once_per_process_runs_on_one_thread_and_refuses_more() {
    let dir = tempfile::tempdir().unwrap();
    let once = dir.path().join("Once.fmu");
    only_once(&cartpole_fmu(dir.path()), &once);
    let f = once.to_str().unwrap();
    let small = [
        "--set",
        "train.repeats=2",
        "--set",
        "train.train_episodes=10",
        "--quiet",
    ];
    let mut args = vec!["train", "--env", "examples/cartpole/env.toml", "--fmu", f];
    args.extend(small);
    let mut two = args.clone();
    two.extend(["--threads", "2", "--out", "/nonexistent/never-written"]);
    let err = fails(dir.path(), &two);
    assert!(
        err.contains("canBeInstantiatedOnlyOncePerProcess") && err.contains("--threads 1"),
        "{err}"
    );
    let out = dir.path().join("one");
    let mut one = args.clone();
    one.extend(["--threads", "1", "--out", out.to_str().unwrap()]);
    ok(dir.path(), &one);
    assert!(out.join("episodes.csv").exists());
}

#[test]
fn baseline_and_sweep_run_on_any_environment() {
    let dir = tempfile::tempdir().unwrap();
    let b = dir.path().join("baseline");
    let out = ok(
        dir.path(),
        &[
            "baseline",
            "--env",
            "examples/cartpole/env.toml",
            "--set",
            "baseline.episodes=2",
            "--out",
            b.to_str().unwrap(),
        ],
    );
    assert!(out.contains("baseline of CartPole"), "{out}");
    let s = dir.path().join("sweep");
    ok(
        dir.path(),
        &[
            "sweep",
            "--env",
            "examples/cartpole/env.toml",
            "--set",
            "sweep.episodes=2",
            "--set",
            "sweep.evaluate_episodes=1",
            "--quiet",
            "--out",
            s.to_str().unwrap(),
        ],
    );
    let csv = std::fs::read_to_string(s.join("episodes.csv")).unwrap();
    // Two constant forces x 2 episodes + 1 fresh episode of the best.
    assert_eq!(csv.lines().count(), 1 + 4 + 1, "{csv}");
    assert!(csv.contains(",-15.0,") && csv.contains(",15.0,"), "{csv}");
    for f in ["mean_abs_angle_by_f.png", "behaviour.png", "summary.json"] {
        assert!(s.join(f).exists(), "{f} missing");
    }
    // --print-config shows the resolved file with the overrides.
    let cfg = ok(
        dir.path(),
        &[
            "train",
            "--env",
            "examples/cartpole/env.toml",
            "--set",
            "qlearning.learning_rate=0.3",
            "--print-config",
        ],
    );
    assert!(cfg.contains("learning_rate = 0.3"), "{cfg}");
}
