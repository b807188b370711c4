//! End-to-end checks on the real native feeder (`tcl_model::Feeder`).

use std::path::Path;

use agent::{Binning, EpisodeRecord, NoProgress, QuantileBins, RunContext};
use feeder::{
    run_baseline, run_sweep, run_train, BaselineConfig, EnvConfig, HistorySource, InitMode,
    SweepConfig, TrainConfig,
};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

fn feeder() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(NativeFeeder::new(20)))
}

fn ctx(out_dir: Option<&Path>) -> RunContext<'_> {
    RunContext {
        factory: &feeder,
        threads: 2,
        out_dir,
        simulator: agent::SimulatorIdentity::new("native-feeder"),
        mode: agent::Mode::Fresh,
        force: false,
        progress: &NoProgress,
    }
}

/// The paper's claim on our model, with the paper's settings (stochastic,
/// RPL 1.2, 1 s, 5 x (100 + 50) episodes): the trained controller beats no
/// control and comes within 1.3x of the best constant k, where that k is
/// chosen on one set of episodes and measured on the (fresh) test set.
#[test]
fn trained_controller_beats_baseline_and_nears_best_constant_k() {
    for seed in [0, 1, 2] {
        let cfg = TrainConfig {
            seed,
            ..TrainConfig::default()
        };
        let s = run_train(&cfg, &ctx(None)).unwrap();
        let base = s.baseline.unwrap().median;
        let ca = s.competing.as_ref().unwrap();
        let ratio = s.ratio_to_competing.unwrap();
        eprintln!(
            "seed {seed}: QL median {:.5}, baseline {:.5}, best k {} median {:.5}, ratio {ratio:.3}",
            s.test.median, base, ca.best_k, ca.test.median
        );
        assert_eq!(s.test.n, 250);
        assert!(
            s.test.median < base,
            "seed {seed}: QL does not beat no control"
        );
        assert!(ratio <= 1.3, "seed {seed}: QL / best constant k = {ratio}");
    }
}

#[test]
fn deterministic_case_matches_model_figures() {
    let env = EnvConfig {
        init: InitMode::Deterministic,
        ..EnvConfig::default()
    };
    let b = run_baseline(
        &BaselineConfig {
            episodes: 2,
            env: env.clone(),
            ..BaselineConfig::default()
        },
        &ctx(None),
    )
    .unwrap();
    let s = b.per_k[0].stats;
    // docs/model.md, section 2: about 0.121 uncontrolled; every deterministic episode is equal.
    assert!((s.median - 0.121).abs() < 0.005, "{s:?}");
    assert_eq!(s.std, 0.0);
    let sw = run_sweep(
        &SweepConfig {
            ks: vec![0.5, 2.0, 7.0],
            episodes: 1,
            evaluate_episodes: 1,
            env,
            ..SweepConfig::default()
        },
        &ctx(None),
    )
    .unwrap();
    // docs/model.md, section 2: about 0.053-0.054 for these gains.
    for k in &sw.per_k {
        assert!((k.stats.median - 0.0535).abs() < 0.004, "{k:?}");
    }
    assert_eq!(
        sw.evaluation.unwrap().stats.median,
        sw.per_k
            .iter()
            .find(|k| k.k == sw.best_k)
            .unwrap()
            .stats
            .median
    );
}

#[test]
fn train_run_writes_every_output_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        repeats: 2,
        train_episodes: 25,
        test_episodes: 5,
        binning: Binning::Quantile(QuantileBins { q: 0.1 }),
        history: HistorySource::QLearning { episodes: 4 },
        ..TrainConfig::default()
    };
    let s = run_train(&cfg, &ctx(Some(dir.path()))).unwrap();
    assert_eq!(s.training_curve.len(), 25 - 20 + 1);
    for f in [
        "config.toml",
        "episodes.csv",
        "summary.json",
        "qtable_r0.csv",
        "qtable_r1.csv",
        "trajectory_test_r0.csv",
        "trajectory_untrained_r0.csv",
        "trajectory_baseline.csv",
        "trajectory_competing.csv",
        "training_curve.svg",
        "training_curve.png",
        "behaviour.svg",
        "behaviour.png",
        "test_mse_boxplot.svg",
        "test_mse_boxplot.png",
    ] {
        let p = dir.path().join(f);
        assert!(
            p.metadata().map(|m| m.len() > 0).unwrap_or(false),
            "{f} missing or empty"
        );
    }
    let recs: Vec<EpisodeRecord> = csv::Reader::from_path(dir.path().join("episodes.csv"))
        .unwrap()
        .deserialize()
        .collect::<Result<_, _>>()
        .unwrap();
    let phases: std::collections::BTreeSet<&str> = recs.iter().map(|r| r.phase.as_str()).collect();
    assert_eq!(
        phases.into_iter().collect::<Vec<_>>(),
        ["baseline", "evaluate", "history", "select", "test", "train"]
    );
    let q = std::fs::read_to_string(dir.path().join("qtable_r0.csv")).unwrap();
    assert!(
        q.starts_with("state,P_ref,P_total_lo,P_total_hi,q_k0.1,q_k0.5,q_k1,q_k2,q_k7,"),
        "{}",
        q.lines().next().unwrap()
    );
    assert_eq!(q.lines().count(), 1 + 10, "10 quantile bins");
    let cfg_back: TrainConfig =
        toml::from_str(&std::fs::read_to_string(dir.path().join("config.toml")).unwrap()).unwrap();
    assert_eq!(cfg_back, cfg);
    // Keep one set of figures for inspection when asked to.
    if let Ok(keep) = std::env::var("AGENT_KEEP_FIGURES") {
        let keep = Path::new(&keep);
        std::fs::create_dir_all(keep).unwrap();
        for e in std::fs::read_dir(dir.path()).unwrap() {
            let e = e.unwrap();
            if e.path().is_file() {
                std::fs::copy(e.path(), keep.join(e.file_name())).unwrap();
            }
        }
    }
}

#[test]
fn native_outputs_are_bit_identical_for_one_and_two_threads() {
    let cfg = TrainConfig {
        repeats: 3,
        train_episodes: 5,
        test_episodes: 3,
        competing: feeder::CompetingConfig {
            ks: vec![1.0, 7.0],
            select_episodes: 2,
            ..Default::default()
        },
        ..TrainConfig::default()
    };
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    for (threads, d) in [1, 2].into_iter().zip(&dirs) {
        let c = RunContext {
            threads,
            ..ctx(Some(d.path()))
        };
        run_train(&cfg, &c).unwrap();
    }
    for f in ["episodes.csv", "qtable_r1.csv", "trajectory_test_r0.csv"] {
        let a = std::fs::read(dirs[0].path().join(f)).unwrap();
        let b = std::fs::read(dirs[1].path().join(f)).unwrap();
        assert!(a == b, "{f} differs between 1 and 2 threads");
    }
}

#[test]
fn step_down_rpl_uses_joint_state_with_reference_edges() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        repeats: 1,
        train_episodes: 5,
        test_episodes: 2,
        env: EnvConfig {
            rpl: feeder::RplProfile::StepDown {
                high: 1.4,
                low: 1.1,
            },
            ..EnvConfig::default()
        },
        binning: Binning::ReferenceEdge(agent::ReferenceEdgeBins { n: 10 }),
        competing: feeder::CompetingConfig {
            ks: vec![0.5, 7.0],
            select_episodes: 2,
            ..Default::default()
        },
        ..TrainConfig::default()
    };
    let s = run_train(&cfg, &ctx(Some(dir.path()))).unwrap();
    assert_eq!(s.repeats[0].n_states, 20);
    let q = std::fs::read_to_string(dir.path().join("qtable_r0.csv")).unwrap();
    let mut levels = std::collections::BTreeSet::new();
    let mut hi_edges = Vec::new();
    for line in q.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        levels.insert(f[1].to_string());
        hi_edges.push((f[1].parse::<f64>().unwrap(), f[3].parse::<f64>().unwrap()));
    }
    assert_eq!(levels.len(), 2, "{levels:?}");
    for rpl in [1.4, 1.1] {
        assert!(
            hi_edges
                .iter()
                .any(|&(r, e)| r == rpl && (e - rpl).abs() < 1e-12),
            "RPL {rpl} must be a bin edge of its own block"
        );
    }
    let traj = std::fs::read_to_string(dir.path().join("trajectory_test_r0.csv")).unwrap();
    assert!(traj.starts_with("t,P_ref,P_total,v,k\n"), "{traj:.40}");
    let rpl_at = |t: &str| {
        traj.lines()
            .find(|l| l.starts_with(&format!("{t},")))
            .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap())
            .unwrap()
    };
    assert_eq!(rpl_at("99.0"), 1.4);
    assert!((rpl_at("150.0") - 1.1).abs() < 1e-12);
}
