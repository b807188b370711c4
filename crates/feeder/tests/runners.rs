//! The feeder's runs on agent's toy simulator: thread-count independence,
//! resume, sweeps, test windows, data-driven bins, configs, progress,
//! failures.

use std::path::Path;

use simulator::{SimError, Simulator};

use agent::mock::ToySim;
use agent::output::{self, EpisodeRecord};
use agent::{AgentError, Binning, ConfigFile, NoProgress, Progress, RunContext};
use feeder::{
    run_baseline, run_sweep, run_train, BaselineConfig, CompetingConfig, EnvConfig, FeederError,
    HistorySource, SweepConfig, TrainConfig,
};
use run_dir::{Mode, SimulatorIdentity};

fn toy_factory() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(ToySim::default()))
}

fn small_train() -> TrainConfig {
    TrainConfig {
        repeats: 3,
        train_episodes: 6,
        test_episodes: 4,
        smoothing_window: 3,
        env: EnvConfig {
            length: 30.0,
            ..EnvConfig::default()
        },
        competing: CompetingConfig {
            ks: vec![0.5, 7.0],
            select_episodes: 3,
            ..CompetingConfig::default()
        },
        ..TrainConfig::default()
    }
}

fn ctx<'a>(dir: Option<&'a Path>, threads: usize, resume: bool) -> RunContext<'a> {
    RunContext {
        factory: &toy_factory,
        simulator: SimulatorIdentity::new("toy"),
        threads,
        out_dir: dir,
        mode: if resume { Mode::Resume } else { Mode::Fresh },
        force: false,
        progress: &NoProgress,
    }
}

#[test]
fn episodes_csv_is_bit_identical_for_one_and_two_threads() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let cfg = small_train();
    let s1 = run_train(&cfg, &ctx(Some(a.path()), 1, false)).unwrap();
    let s2 = run_train(&cfg, &ctx(Some(b.path()), 2, false)).unwrap();
    for f in ["episodes.csv", "qtable_r2.csv", "trajectory_test_r0.csv"] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        let y = std::fs::read(b.path().join(f)).unwrap();
        assert!(x == y, "{f} differs between 1 and 2 threads");
    }
    assert_eq!(s1.test, s2.test);
    assert_eq!(s1.training_curve, s2.training_curve);
    let recs: Vec<EpisodeRecord> = output::read_csv(&a.path().join("episodes.csv")).unwrap();
    // 2 ks x 3 select + 4 evaluate + 4 baseline + 3 x (6 + 4).
    assert_eq!(recs.len(), 6 + 4 + 4 + 30);
    let seeds: std::collections::BTreeSet<u64> = recs
        .iter()
        .filter(|r| r.phase == "train")
        .map(|r| r.seed)
        .collect();
    assert_eq!(seeds.len(), 18, "every training episode has its own seed");
    // The test set is the same for every repeat and for the competing approach.
    let t: Vec<u64> = recs
        .iter()
        .filter(|r| r.phase == "test" && r.repeat == 1)
        .map(|r| r.seed)
        .collect();
    let ev: Vec<u64> = recs
        .iter()
        .filter(|r| r.phase == "evaluate")
        .map(|r| r.seed)
        .collect();
    assert_eq!(t, ev);
    let sel: Vec<u64> = recs
        .iter()
        .filter(|r| r.phase == "select")
        .map(|r| r.seed)
        .collect();
    assert!(
        sel.iter().all(|s| !ev.contains(s)),
        "selection and evaluation seeds must differ"
    );
    for f in [
        "config.toml",
        "summary.json",
        "training_curve.svg",
        "training_curve.png",
        "behaviour.png",
        "test_mse_boxplot.svg",
        "qtable_r0.csv",
    ] {
        assert!(a.path().join(f).exists(), "{f} missing");
    }
    // A different master seed changes the episodes.
    let other = TrainConfig { seed: 1, ..cfg };
    let s3 = run_train(&other, &ctx(None, 2, false)).unwrap();
    assert_ne!(s3.test, s1.test);
}

/// Edit a partial result's stored value and re-hash it as tclrl would (an
/// edit without the new hash is not reused, see the run-dir crate), so a
/// test can tell a reused result from a recomputed one.
fn tamper(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    use sha2::{Digest, Sha256};
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    edit(&mut v["value"]);
    let value = serde_json::to_string(&v["value"]).unwrap();
    let digest = v["fingerprint"].as_str().unwrap().to_string();
    let hash = Sha256::digest(format!("{digest}\n{value}\n"));
    v["sha256"] = hash
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>()
        .into();
    std::fs::write(path, serde_json::to_vec(&v).unwrap()).unwrap();
}

#[test]
fn resume_skips_finished_repeats_and_gives_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_train();
    let full = run_train(&cfg, &ctx(Some(dir.path()), 2, false)).unwrap();
    let csv = std::fs::read(dir.path().join("episodes.csv")).unwrap();
    // Simulate an interrupted run: outputs gone, repeat 2 unfinished, and
    // repeat 1's stored result marked so we can tell it was reused.
    std::fs::remove_file(dir.path().join("summary.json")).unwrap();
    std::fs::remove_file(dir.path().join("episodes.csv")).unwrap();
    std::fs::remove_file(dir.path().join("partial/repeat_002.json")).unwrap();
    tamper(&dir.path().join("partial/repeat_001.json"), |v| {
        v["test_metric"][0] = 42.0.into()
    });

    let resumed = run_train(&cfg, &ctx(Some(dir.path()), 2, true)).unwrap();
    assert_eq!(
        resumed.repeats[1].test.max, 42.0,
        "repeat 1 must be reused, not rerun"
    );
    assert_eq!(
        resumed.repeats[2], full.repeats[2],
        "repeat 2 recomputed identically"
    );
    assert_eq!(resumed.repeats[0], full.repeats[0]);
    assert!(dir.path().join("partial/repeat_002.json").exists());
    assert_eq!(std::fs::read(dir.path().join("episodes.csv")).unwrap(), csv);

    // Resuming with another configuration is refused, naming the difference,
    // and leaves the directory as it was.
    let other = TrainConfig {
        seed: 5,
        ..cfg.clone()
    };
    let e = run_train(&other, &ctx(Some(dir.path()), 1, true)).unwrap_err();
    assert!(
        matches!(
            e,
            FeederError::Agent(AgentError::RunDir(
                run_dir::RunDirError::ResumeMismatch { .. }
            ))
        ),
        "{e}"
    );
    assert!(e.to_string().contains("seed = 5"), "{e}");
    // So is a fresh run of another configuration, unless overwriting.
    let e = run_train(&other, &ctx(Some(dir.path()), 1, false)).unwrap_err();
    assert!(
        matches!(
            e,
            FeederError::Agent(AgentError::RunDir(run_dir::RunDirError::OtherRun { .. }))
        ),
        "{e}"
    );
    assert_eq!(std::fs::read(dir.path().join("episodes.csv")).unwrap(), csv);
    let over = RunContext {
        mode: Mode::Overwrite,
        ..ctx(Some(dir.path()), 1, false)
    };
    run_train(&other, &over).unwrap();
    assert!(
        !dir.path().join("partial/repeat_002.json").exists() || {
            // Rewritten by the new run, under its own digest.
            let t = std::fs::read_to_string(dir.path().join("config.toml")).unwrap();
            t.contains("seed = 5")
        }
    );
    // A fresh run of the same configuration over its own directory is fine.
    run_train(&other, &ctx(Some(dir.path()), 1, false)).unwrap();
}

/// A factory whose instances share a countdown: one step fails after `n`.
fn failing_factory(n: usize) -> impl Fn() -> Result<Box<dyn Simulator>, SimError> + Sync {
    let countdown = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(n));
    move || -> Result<Box<dyn Simulator>, SimError> {
        let mut sim = ToySim::default();
        sim.fail_countdown = Some(countdown.clone());
        Ok(Box::new(sim))
    }
}

/// Collects the notes of a run.
#[derive(Default)]
struct Notes(std::sync::Mutex<Vec<String>>);
impl Progress for Notes {
    fn start(&self, _label: &str, _total: u64) {}
    fn inc(&self, _n: u64) {}
    fn finish(&self) {}
    fn note(&self, message: &str) {
        self.0.lock().unwrap().push(message.to_string());
    }
}

#[test]
fn a_run_that_fails_keeps_its_finished_episodes_and_resumes_bit_identically() {
    let clean = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        binning: Binning::Quantile(Default::default()),
        history: HistorySource::QLearning { episodes: 2 },
        ..small_train()
    };
    run_train(&cfg, &ctx(Some(clean.path()), 1, false)).unwrap();
    let want = std::fs::read(clean.path().join("episodes.csv")).unwrap();
    // Fail at several points: in the reference episodes, in the history
    // episodes, in training, in the test episodes of a later repeat. Each
    // episode is 30 steps; the reference takes 2 x 3 + 4 + 4 episodes.
    for fail_at in [
        100,
        14 * 30 + 40,
        14 * 30 + 3 * 30 + 10,
        14 * 30 + 2 * 12 * 30 + 250,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let failing = failing_factory(fail_at);
        let c = RunContext {
            factory: &failing,
            ..ctx(Some(dir.path()), 1, false)
        };
        let e = run_train(&cfg, &c).unwrap_err();
        assert!(error_text::chain(&e).contains("failed on purpose"), "{e}");
        assert!(!dir.path().join("episodes.csv").exists());
        let notes = Notes::default();
        let c = RunContext {
            progress: &notes,
            ..ctx(Some(dir.path()), 1, true)
        };
        let resumed = run_train(&cfg, &c).unwrap();
        assert!(resumed.repeats.len() == 3);
        let notes = notes.0.lock().unwrap();
        assert!(
            notes
                .iter()
                .any(|n| n.contains("reused") || n.contains("continuing after")),
            "failing at step {fail_at}: the resume reused nothing: {notes:?}"
        );
        assert!(
            std::fs::read(dir.path().join("episodes.csv")).unwrap() == want,
            "failing at step {fail_at} then resuming changed episodes.csv"
        );
    }
    // Sweeps keep their finished episodes too.
    let sweep = SweepConfig {
        ks: vec![0.1, 1.0, 7.0],
        episodes: 4,
        evaluate_episodes: 3,
        env: EnvConfig {
            length: 20.0,
            ..EnvConfig::default()
        },
        ..SweepConfig::default()
    };
    let clean = tempfile::tempdir().unwrap();
    run_sweep(&sweep, &ctx(Some(clean.path()), 1, false)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let failing = failing_factory(7 * 20 + 5);
    let c = RunContext {
        factory: &failing,
        ..ctx(Some(dir.path()), 1, false)
    };
    run_sweep(&sweep, &c).unwrap_err();
    let journal = std::fs::read_to_string(dir.path().join("partial/sweep.jsonl")).unwrap();
    assert_eq!(
        journal.lines().count(),
        1 + 7,
        "the header and 7 finished episodes"
    );
    run_sweep(&sweep, &ctx(Some(dir.path()), 1, true)).unwrap();
    assert_eq!(
        std::fs::read(dir.path().join("episodes.csv")).unwrap(),
        std::fs::read(clean.path().join("episodes.csv")).unwrap()
    );
}

#[test]
fn a_second_run_into_a_busy_directory_fails_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_train();
    let fp = run_dir::Fingerprint {
        tool: run_dir::TOOL.into(),
        experiment: "train".into(),
        simulator: SimulatorIdentity::new("toy"),
        config: cfg.config_text().unwrap(),
    };
    let held = run_dir::RunDir::open(dir.path(), &fp, Mode::Fresh).unwrap();
    let e = run_train(&cfg, &ctx(Some(dir.path()), 1, false)).unwrap_err();
    assert!(
        matches!(
            e,
            FeederError::Agent(AgentError::RunDir(run_dir::RunDirError::Busy { .. }))
        ),
        "{e}"
    );
    drop(held);
    run_train(&cfg, &ctx(Some(dir.path()), 1, false)).unwrap();
}

#[test]
fn an_absurd_run_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let cfg = BaselineConfig {
        env: EnvConfig {
            dt: 1e-9,
            ..EnvConfig::default()
        },
        ..BaselineConfig::default()
    };
    let e = run_baseline(&cfg, &ctx(Some(&out), 1, false)).unwrap_err();
    assert!(
        matches!(e, FeederError::Agent(AgentError::TooLarge(_))),
        "{e}"
    );
    assert!(e.to_string().contains("steps in all"), "{e}");
    assert!(!out.exists(), "nothing written for a refused run");
}

#[test]
fn sweep_selects_best_median_and_reevaluates_on_fresh_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SweepConfig {
        ks: vec![0.1, 1.0, 7.0],
        episodes: 4,
        evaluate_episodes: 3,
        env: EnvConfig {
            length: 20.0,
            ..EnvConfig::default()
        },
        ..SweepConfig::default()
    };
    let s = run_sweep(&cfg, &ctx(Some(dir.path()), 2, false)).unwrap();
    let best = s
        .per_k
        .iter()
        .min_by(|a, b| a.stats.median.total_cmp(&b.stats.median))
        .unwrap();
    assert_eq!(s.best_k, best.k);
    let ev = s.evaluation.as_ref().unwrap();
    assert_eq!(ev.stats.n, 3);
    assert_ne!(ev.stats.median, best.stats.median);
    let recs: Vec<EpisodeRecord> = output::read_csv(&dir.path().join("episodes.csv")).unwrap();
    assert_eq!(recs.len(), 12 + 3);
    assert!(dir.path().join("mse_by_k.png").exists());
    let b = run_baseline(
        &BaselineConfig {
            episodes: 4,
            env: cfg.env.clone(),
            ..BaselineConfig::default()
        },
        &ctx(None, 1, false),
    )
    .unwrap();
    assert_eq!(b.per_k.len(), 1);
    assert_eq!(b.best_k, 0.0);
}

#[test]
fn test_length_lengthens_test_episodes_but_not_training_or_selection() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        test_length: Some(50.0),
        repeats: 2,
        ..small_train()
    };
    let s = run_train(&cfg, &ctx(Some(dir.path()), 2, false)).unwrap();
    let recs: Vec<EpisodeRecord> = output::read_csv(&dir.path().join("episodes.csv")).unwrap();
    for r in &recs {
        let want = match r.phase.as_str() {
            "train" | "select" => 30,
            "test" | "evaluate" | "baseline" => 50,
            p => panic!("unexpected phase {p}"),
        };
        assert_eq!(r.steps, want, "{r:?}");
    }
    // Training is unchanged by the longer test window.
    let same = run_train(&small_train(), &ctx(None, 1, false)).unwrap();
    assert_eq!(s.repeats[1].curve, same.repeats[1].curve);
    assert_eq!(
        s.competing.as_ref().unwrap().per_k,
        same.competing.as_ref().unwrap().per_k
    );
    // A test window that is not a whole number of steps is rejected.
    let bad = TrainConfig {
        test_length: Some(50.5),
        ..small_train()
    };
    assert!(run_train(&bad, &ctx(None, 1, false)).is_err());
    // Without the override the config file does not mention it.
    let text = output::to_toml(&small_train()).unwrap();
    assert!(!text.contains("test_length"));
}

#[test]
fn data_driven_binnings_build_from_both_history_sources() {
    for (binning, history) in [
        (Binning::FreedmanDiaconis, HistorySource::CompetingApproach),
        (
            Binning::Quantile(Default::default()),
            HistorySource::QLearning { episodes: 2 },
        ),
        (
            Binning::ReferenceEdge(Default::default()),
            HistorySource::CompetingApproach,
        ),
    ] {
        let cfg = TrainConfig {
            binning: binning.clone(),
            history,
            repeats: 1,
            ..small_train()
        };
        let s = run_train(&cfg, &ctx(None, 1, false)).unwrap();
        assert!(s.repeats[0].n_states >= 2, "{binning:?}");
    }
}

#[test]
fn configs_round_trip_through_toml_with_defaults_filled_in() {
    let cfg = TrainConfig {
        binning: Binning::ReferenceEdge(Default::default()),
        history: HistorySource::QLearning { episodes: 32 },
        ..TrainConfig::default()
    };
    let text = output::to_toml(&cfg).unwrap();
    let back: TrainConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, cfg);
    let partial: TrainConfig = toml::from_str("seed = 3\n[env]\ndt = 5.0\n").unwrap();
    assert_eq!(partial.seed, 3);
    assert_eq!(partial.env.dt, 5.0);
    assert_eq!(partial.repeats, 5);
    assert!(
        toml::from_str::<TrainConfig>("sed = 3\n").is_err(),
        "typos are rejected"
    );
    let s: SweepConfig =
        toml::from_str(&output::to_toml(&SweepConfig::default()).unwrap()).unwrap();
    assert_eq!(s, SweepConfig::default());
}

#[derive(Default)]
struct Counting {
    total: std::sync::atomic::AtomicU64,
    done: std::sync::atomic::AtomicU64,
}
impl Progress for Counting {
    fn start(&self, _label: &str, total: u64) {
        self.total
            .fetch_add(total, std::sync::atomic::Ordering::SeqCst);
    }
    fn inc(&self, n: u64) {
        self.done.fetch_add(n, std::sync::atomic::Ordering::SeqCst);
    }
    fn finish(&self) {}
}

#[test]
fn progress_counts_every_episode_once() {
    let p = Counting::default();
    let cfg = TrainConfig {
        binning: Binning::Quantile(Default::default()),
        history: HistorySource::QLearning { episodes: 2 },
        ..small_train()
    };
    let c = RunContext {
        progress: &p,
        ..ctx(None, 2, false)
    };
    let s = run_train(&cfg, &c).unwrap();
    let total = p.total.load(std::sync::atomic::Ordering::SeqCst);
    assert_eq!(total, p.done.load(std::sync::atomic::Ordering::SeqCst));
    assert_eq!(total, s.episodes as u64);
}

#[test]
fn backend_factory_failure_is_reported() {
    let failing =
        || -> Result<Box<dyn Simulator>, SimError> { Err(SimError::Other("no FMU".into())) };
    let c = RunContext {
        factory: &failing,
        ..ctx(None, 1, false)
    };
    let e = run_baseline(&BaselineConfig::default(), &c).unwrap_err();
    assert!(error_text::chain(&e).contains("no FMU"), "{e}");
}
