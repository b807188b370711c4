//! End to end, the hostile pass of environment files: names never become
//! paths, non-finite values and absurd sizes refused with a message.

mod common;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::hostile::{fails, ok, s};
use common::root;

/// `examples/feeder/env.toml` (the native feeder: no export, fast) with
/// `edit` applied, written into `dir`.
fn feeder_env(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(root().join("examples/feeder/env.toml")).unwrap();
    let edited = edit(text.clone());
    assert_ne!(edited, text, "the edit changed nothing");
    let path = dir.join("env.toml");
    std::fs::write(&path, edited).unwrap();
    path
}

/// A short training run: one repeat, two learning and one test episode,
/// no reference episodes (rewards are computed in learning episodes only).
const SHORT_TRAIN: [&str; 10] = [
    "--set",
    "train.repeats=1",
    "--set",
    "train.train_episodes=2",
    "--set",
    "train.test_episodes=1",
    "--set",
    "train.competing.enabled=false",
    "--set",
    "train.baseline=false",
];

/// `env check FILE` fails and so does `train --env FILE` (into `dir/out`,
/// which stays unwritten), both with every one of `want` in the message.
fn refused_by_check_and_train(dir: &Path, env: &Path, want: &[&str]) -> String {
    let check = fails(dir, &["env", "check", s(env)], &[]);
    let out = dir.join("out");
    let mut args = vec!["train", "--env", s(env), "--quiet", "--out", s(&out)];
    args.extend(SHORT_TRAIN);
    let train = fails(dir, &args, &[]);
    for text in [&check, &train] {
        for w in want {
            assert!(text.contains(w), "`{w}` missing from:\n{text}");
        }
        assert!(!text.contains("panicked"), "{text}");
    }
    assert!(
        !out.join("episodes.csv").exists(),
        "a refused run wrote results"
    );
    check
}

#[test]
fn names_from_the_environment_file_that_are_not_one_file_name_part_are_refused_and_nothing_escapes()
{
    let dir = tempfile::tempdir().unwrap();
    let deep = dir.path().join("a/b/c");
    std::fs::create_dir_all(&deep).unwrap();
    for (edit, key, value) in [
        (
            ("metric_name = \"mse\"", "metric_name = \"../../ESCAPED\""),
            "episode.metric_name",
            "\"../../ESCAPED\"",
        ),
        (
            ("name = \"k\"", "name = \"../../../X\""),
            "action[0].name",
            "\"../../../X\"",
        ),
        (
            ("name = \"k\"", "name = \"k\\n\""),
            "action[0].name",
            "\"k\\n\"",
        ),
    ] {
        let env = feeder_env(&deep, |t| t.replace(edit.0, edit.1));
        let msg = "a name used in file names must be one path component";
        refused_by_check_and_train(&deep, &env, &[key, value, msg]);
        let out = deep.join("sweep");
        let err = fails(
            &deep,
            &[
                "sweep",
                "--env",
                s(&env),
                "--quiet",
                "--set",
                "sweep.episodes=1",
                "--out",
                s(&out),
            ],
            &[],
        );
        assert!(err.contains(key) && err.contains(msg), "{err}");
    }
    let mut found = Vec::new();
    for d in [dir.path(), &dir.path().join("a"), &dir.path().join("a/b")] {
        for e in std::fs::read_dir(d).unwrap() {
            let name = e.unwrap().file_name().into_string().unwrap();
            if name.contains("ESCAPED") || name.contains('X') {
                found.push(name);
            }
        }
    }
    assert!(found.is_empty(), "written outside --out: {found:?}");
}

#[test]
fn non_finite_rewards_and_metrics_end_the_run_naming_the_expression_the_step_and_the_values() {
    let dir = tempfile::tempdir().unwrap();
    // constant: refused before any run
    for (reward, value) in [("1/0", "inf"), ("log(-1)", "NaN")] {
        let env = feeder_env(dir.path(), |t| {
            t.replace(
                "reward = \"-reward_scale * (P_total - P_ref) * (P_total - P_ref)\"",
                &format!("reward = \"{reward}\""),
            )
        });
        refused_by_check_and_train(
            dir.path(),
            &env,
            &[
                "episode.reward",
                reward,
                &format!("is constant and not finite ({value})"),
            ],
        );
    }
    let env = feeder_env(dir.path(), |t| {
        t.replace("reward_on_done = -1000.0", "reward_on_done = nan")
    });
    refused_by_check_and_train(
        dir.path(),
        &env,
        &["episode.reward_on_done", "NaN", "finite"],
    );
    // from the model's values: the run ends with rc 1 and the message
    let env = feeder_env(dir.path(), |t| {
        t.replace(
            "reward = \"-reward_scale * (P_total - P_ref) * (P_total - P_ref)\"",
            "reward = \"log(P_total - 10)\"",
        )
    });
    ok(dir.path(), &["env", "check", s(&env)]);
    let out = dir.path().join("reward");
    let mut args = vec!["train", "--env", s(&env), "--quiet", "--out", s(&out)];
    args.extend(SHORT_TRAIN);
    let err = fails(dir.path(), &args, &[]);
    for want in [
        "episode.reward `log(P_total - 10)` is NaN at step 1",
        "(t = ",
        "P_total = ",
    ] {
        assert!(err.contains(want), "`{want}` missing from:\n{err}");
    }
    let env = feeder_env(dir.path(), |t| {
        t.replace(
            "metric = \"(P_total - P_ref)^2\"",
            "metric = \"log(P_total - 10)\"",
        )
    });
    let out = dir.path().join("metric");
    let err = fails(
        dir.path(),
        &[
            "baseline",
            "--env",
            s(&env),
            "--quiet",
            "--set",
            "baseline.episodes=1",
            "--out",
            s(&out),
        ],
        &[],
    );
    assert!(
        err.contains("episode.metric `log(P_total - 10)` is NaN at step 0"),
        "{err}"
    );
    assert!(!out.join("episodes.csv").exists());
}

/// `n` observations of `P_total` with `bins` bins each, appended.
fn observations(n: usize, bins: u64) -> String {
    (0..n)
        .map(|_| {
            format!(
                "\n[[observation]]\nvariable = \"P_total\"\nbins = {{ strategy = \"equal_width\", lo = 0.1, hi = 1.7, n = {bins} }}\n"
            )
        })
        .collect()
}

#[test]
fn q_tables_too_large_to_count_or_allocate_are_refused_and_large_ones_need_force() {
    let dir = tempfile::tempdir().unwrap();
    let insert =
        |extra: String| move |t: String| t.replace("[episode]", &format!("{extra}\n[episode]"));
    // 4 x 100,000 bins: more states than a u64 holds (was "capacity overflow")
    let env = feeder_env(dir.path(), insert(observations(4, 100_000)));
    refused_by_check_and_train(dir.path(), &env, &["more than 2^64", "cannot be allocated"]);
    // n = 1e9 bins (was 8 GB allocated, then an abort)
    let env = feeder_env(dir.path(), insert(observations(1, 1_000_000_000)));
    refused_by_check_and_train(
        dir.path(),
        &env,
        &[
            "observation[2].bins",
            "1000000000 bins; at most 1000000 per observation",
        ],
    );
    // 7,000 x 7,000 actions (was an abort)
    let values: Vec<String> = (0..7000).map(|i| format!("{}.0", i % 8)).collect();
    let action = format!(
        "[[action]]\nvariable = \"k_in\"\nvalues = [{}]\n",
        values.join(", ")
    );
    let env = feeder_env(dir.path(), insert(format!("{action}\n{action}")));
    refused_by_check_and_train(
        dir.path(),
        &env,
        &["245000000 discrete actions; at most 1000000"],
    );
    // 100 x 1,000 x 1,000 bins x 5 actions: countable, refused by the size
    // guard with its size
    let env = feeder_env(dir.path(), insert(observations(2, 1_000)));
    let check = ok(dir.path(), &["env", "check", s(&env)]);
    let stdout = String::from_utf8_lossy(&check.stdout);
    assert!(
        stdout.contains("100000000 states x 5 actions = 500000000 entries"),
        "{stdout}"
    );
    assert!(
        String::from_utf8_lossy(&check.stderr).contains("refuses it unless --force"),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let out = dir.path().join("big");
    let mut args = vec!["train", "--env", s(&env), "--quiet", "--out", s(&out)];
    args.extend(SHORT_TRAIN);
    let err = fails(dir.path(), &args, &[]);
    assert!(
        err.contains("a Q table of 500000000 entries") && err.contains("--force"),
        "{err}"
    );
    assert!(!out.join("episodes.csv").exists());
}

#[test]
fn a_200000_term_expression_is_refused_with_its_length_not_a_stack_overflow() {
    let dir = tempfile::tempdir().unwrap();
    let long = vec!["P_total"; 200_000].join("+");
    let env = feeder_env(dir.path(), |t| {
        t.replace(
            "reward = \"-reward_scale * (P_total - P_ref) * (P_total - P_ref)\"",
            &format!("reward = \"{long}\""),
        )
    });
    let check = refused_by_check_and_train(
        dir.path(),
        &env,
        &[
            "episode.reward",
            "1599999 characters",
            "at most 10000 are allowed",
        ],
    );
    assert!(
        check.len() < 2000,
        "the message repeats the expression: {} bytes",
        check.len()
    );
}

#[test]
fn unbalanced_braces_in_an_expression_are_a_parse_error() {
    let dir = tempfile::tempdir().unwrap();
    for (bad, why) in [
        ("{P_total - P_ref", "is never closed"),
        ("P_total} - P_ref", "without its `{`"),
        ("{} - P_ref", "empty braced name"),
    ] {
        let env = feeder_env(dir.path(), |t| {
            t.replace(
                "done = \"P_total > P_ref + overshoot_limit\"",
                &format!("done = \"{bad}\""),
            )
        });
        refused_by_check_and_train(dir.path(), &env, &["episode.done", why]);
    }
}

#[test]
fn constants_that_clash_with_a_model_variable_or_a_builtin_are_refused_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    for (constant, want) in [
        ("P_total = 5.0", "the model has a variable `P_total`"),
        ("pi = 3.0", "`pi` is a built-in name"),
        ("sin = 1.0", "`sin` is a built-in name"),
        ("time = 1.0", "`time` is a built-in name"),
    ] {
        let env = feeder_env(dir.path(), |t| {
            t.replace("[constants]\n", &format!("[constants]\n{constant}\n"))
        });
        let key = format!("constants.{}", constant.split(' ').next().unwrap());
        refused_by_check_and_train(dir.path(), &env, &[&key, want]);
    }
}

#[test]
fn nan_and_infinity_in_an_environment_file_are_refused_where_they_are_read() {
    let dir = tempfile::tempdir().unwrap();
    for (from, to, key) in [
        (
            "values = [0.1, 0.5, 1.0, 2.0, 7.0]",
            "values = [0.1, nan]",
            "action[0].values",
        ),
        (
            "P_ref_height = 1.2",
            "P_ref_height = nan",
            "parameters.\"P_ref_height\"",
        ),
        (
            "P_ref_height = 1.2",
            "P_ref_height = \"0/0\"",
            "parameters.\"P_ref_height\"",
        ),
        (
            "reward_scale = 1000.0",
            "reward_scale = inf",
            "constants.reward_scale",
        ),
        (
            "{ uniform = [0.0, 1.0] }",
            "{ normal = [0, nan] }",
            "randomize.\"tcl*.u\".normal",
        ),
        (
            "{ uniform = [0.0, 1.0] }",
            "{ uniform = [0.0, inf] }",
            "randomize.\"tcl*.u\".uniform",
        ),
        ("levels = [1.2]", "levels = [nan]", "observation[0].levels"),
        (
            "warmup = { k_in = 0.0 }",
            "warmup = { k_in = -inf }",
            "time.warmup.k_in",
        ),
        (
            "action = { k_in = 0.0 }",
            "action = { k_in = nan }",
            "baseline.action.k_in",
        ),
        (
            "values = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]\nepisodes",
            "values = [0.5, nan]\nepisodes",
            "sweep.values[1]",
        ),
    ] {
        let env = feeder_env(dir.path(), |t| t.replacen(from, to, 1));
        refused_by_check_and_train(dir.path(), &env, &[key]);
    }
}

#[test]
fn test_steps_0_and_a_step_too_small_for_the_episode_are_refused_by_env_check_as_by_train() {
    let dir = tempfile::tempdir().unwrap();
    let env = feeder_env(dir.path(), |t| {
        t.replace(
            "smoothing_window = 20",
            "smoothing_window = 20\ntest_steps = 0",
        )
    });
    refused_by_check_and_train(dir.path(), &env, &["train.test_steps must be >= 1"]);
    let env = feeder_env(dir.path(), |t| t.replace("step = 1.0", "step = 5e-324"));
    refused_by_check_and_train(dir.path(), &env, &["time.step", "5e-324", "too small"]);
    let env = feeder_env(dir.path(), |t| {
        t.replace("step = 1.0", "step = 5e-324")
            .replace("steps = 200", "stop = 200.0")
    });
    refused_by_check_and_train(dir.path(), &env, &["time.stop", "whole number of steps"]);
}

#[test]
fn a_mistyped_value_says_what_was_expected_not_untagged_enum() {
    let dir = tempfile::tempdir().unwrap();
    for (from, to, want) in [
        (
            "values = [0.1, 0.5, 1.0, 2.0, 7.0]",
            "values = \"0.1\"",
            "a list of numbers",
        ),
        (
            "values = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]\nepisodes",
            "values = [\"a\"]\nepisodes",
            "a number or a list of numbers",
        ),
        (
            "P_ref_height = 1.2",
            "P_ref_height = [1.2]",
            "a number, a Boolean or a constant expression",
        ),
    ] {
        let env = feeder_env(dir.path(), |t| t.replacen(from, to, 1));
        let err = fails(dir.path(), &["env", "check", s(&env)], &[]);
        assert!(err.contains(want) && !err.contains("untagged"), "{err}");
        assert!(err.contains(s(&env)), "{err}");
    }
}

/// The CartPole FMU, exported once per test binary, and a copy of it that
/// declares `canBeInstantiatedOnlyOncePerProcess`.
fn once_per_process_fmu() -> &'static Path {
    static FMU: OnceLock<PathBuf> = OnceLock::new();
    FMU.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hardening_envfile");
        std::fs::create_dir_all(&dir).unwrap();
        let fmu = dir.join("CartPole.fmu");
        ok(
            &dir,
            &[
                "export",
                "examples/cartpole/CartPole.mo",
                "--model",
                "CartPole",
                "-o",
                s(&fmu),
            ],
        );
        let once = dir.join("Once.fmu");
        let mut zin = zip::ZipArchive::new(std::fs::File::open(&fmu).unwrap()).unwrap();
        let mut zout = zip::ZipWriter::new(std::fs::File::create(&once).unwrap());
        for i in 0..zin.len() {
            let mut e = zin.by_index(i).unwrap();
            let name = e.name().to_string();
            let mut bytes = Vec::new();
            e.read_to_end(&mut bytes).unwrap();
            if name == "modelDescription.xml" {
                bytes = String::from_utf8(bytes)
                    .unwrap()
                    .replacen(
                        "<CoSimulation ",
                        "<CoSimulation canBeInstantiatedOnlyOncePerProcess=\"true\" ",
                        1,
                    )
                    .into_bytes();
            }
            let options = zip::write::SimpleFileOptions::default();
            if e.is_dir() {
                zout.add_directory(name, options).unwrap();
            } else {
                zout.start_file(name, options).unwrap();
                zout.write_all(&bytes).unwrap();
            }
        }
        zout.finish().unwrap();
        once
    })
}

#[test]
fn a_once_per_process_fmu_in_process_runs_on_one_thread_by_default_and_refuses_explicit_threads() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = once_per_process_fmu();
    let out = dir.path().join("auto");
    let args = [
        "train",
        "--env",
        "examples/cartpole/env.toml",
        "--fmu",
        s(fmu),
        "--in-process",
        "--quiet",
        "--set",
        "train.repeats=2",
        "--set",
        "train.train_episodes=5",
        "--set",
        "train.test_episodes=2",
    ];
    let mut auto = args.to_vec();
    auto.extend(["--out", s(&out)]);
    let run = ok(dir.path(), &auto);
    assert!(out.join("episodes.csv").exists());
    let note = String::from_utf8_lossy(&run.stderr);
    if std::thread::available_parallelism().map_or(1, usize::from) > 1 {
        assert!(note.contains("running on one thread"), "{note}");
    }
    let two_out = dir.path().join("two");
    let mut two = args.to_vec();
    two.extend(["--threads", "2", "--out", s(&two_out)]);
    let err = fails(dir.path(), &two, &[]);
    assert!(err.contains("canBeInstantiatedOnlyOncePerProcess"), "{err}");
}
