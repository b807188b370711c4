//! Every experiment of the paper as a fully resolved agent configuration.
//!
//! Quick and full mode run the same set of experiments with the same gains,
//! RPL values, windows and binnings; quick mode only has fewer episodes and
//! repeats (see [`Scale`]).

use agent::{Binning, EqualWidthBins, QuantileBins, ReferenceEdgeBins};
use feeder::{
    BaselineConfig, CompetingConfig, EnvConfig, HistorySource, InitMode, RplProfile, SweepConfig,
    TrainConfig,
};
use serde::{Deserialize, Serialize};

use crate::paper_reference::CONSTANT_KS;

/// Episode counts; [`Scale::full`] is the paper's protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scale {
    /// Independent Q-learning agents per experiment (paper: 5).
    pub repeats: usize,
    /// Learning episodes per repeat (paper: 100).
    pub train_episodes: usize,
    /// Learning episodes of the "longer training" runs (paper: 200).
    pub long_train_episodes: usize,
    /// Greedy test episodes per repeat (paper: 50).
    pub test_episodes: usize,
    /// Episodes per constant k, stochastic case (paper: 50); also the
    /// selection episodes of the competing approach.
    pub constant_episodes: usize,
    /// Q-learning episodes that collect "QL HD" (paper: 32).
    pub history_episodes: usize,
    /// Moving-average window of the training curves (paper: 20).
    pub smoothing_window: usize,
}

impl Scale {
    /// The paper's episode counts.
    pub fn full() -> Scale {
        Scale {
            repeats: 5,
            train_episodes: 100,
            long_train_episodes: 200,
            test_episodes: 50,
            constant_episodes: 50,
            history_episodes: 32,
            smoothing_window: 20,
        }
    }

    /// The same experiments, far fewer episodes (CI smoke run).
    pub fn quick() -> Scale {
        Scale {
            repeats: 2,
            train_episodes: 20,
            long_train_episodes: 40,
            test_episodes: 10,
            constant_episodes: 10,
            history_episodes: 8,
            smoothing_window: 5,
        }
    }
}

/// A named Q-learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRun {
    /// Output subdirectory, relative to the report (e.g. `ql/stoch_1s`).
    pub dir: String,
    /// What the run is, for the report.
    pub title: String,
    pub config: TrainConfig,
}

/// A constant-control case: the baseline and the constant-k sweep on the
/// same episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstantCase {
    pub dir: String,
    pub title: String,
    pub baseline: BaselineConfig,
    pub sweep: SweepConfig,
}

/// The generalisation experiment: training run (train 175-375 s, test
/// 175-575 s) plus a sweep on the test window that finds the constant k that
/// would have been optimal there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Generalisation {
    pub train: TrainRun,
    pub test_window_sweep: ConstantCase,
}

/// Everything `reproduce` runs, in order; serialised into the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub seed: u64,
    pub quick: bool,
    pub scale: Scale,
    /// Table 1: deterministic, constant RPL / step down x 1 s / 5 s.
    pub table1: Vec<ConstantCase>,
    /// Table 2: stochastic, 1 s, RPL 1.2.
    pub table2: ConstantCase,
    /// Q-learning with the paper's Table 3 settings.
    pub qlearning: Vec<TrainRun>,
    /// Constant RPL 1.05 ..= 1.35.
    pub rpl_dependence: Vec<TrainRun>,
    /// Window 175-375 s.
    pub skip_transition: TrainRun,
    pub generalisation: Generalisation,
    /// Table 4 rows 1-12, in the paper's order.
    pub table4: Vec<TrainRun>,
}

/// Directory of the main Q-learning case (stochastic, RPL 1.2, 1 s); the
/// RPL-dependence run at 1.2 and Table 4 row 1 are the same configuration.
pub const MAIN_QL_DIR: &str = "ql/stoch_1s";

/// The RPL values of the dependence experiment (paper: 1.05 ..= 1.35).
pub fn rpl_values() -> Vec<f64> {
    (0..7).map(|i| 1.05 + 0.05 * i as f64).map(round4).collect()
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// The paper's step down 1.4 -> 1.1 in the middle of the window.
pub fn step_down() -> RplProfile {
    RplProfile::StepDown {
        high: 1.4,
        low: 1.1,
    }
}

fn env(init: InitMode, rpl: RplProfile, dt: f64) -> EnvConfig {
    EnvConfig {
        dt,
        rpl,
        init,
        ..EnvConfig::default()
    }
}

fn constant_case(
    seed: u64,
    dir: &str,
    title: &str,
    env: EnvConfig,
    episodes: usize,
    evaluate_episodes: usize,
) -> ConstantCase {
    ConstantCase {
        dir: dir.into(),
        title: title.into(),
        baseline: BaselineConfig {
            seed,
            episodes,
            env: env.clone(),
        },
        sweep: SweepConfig {
            seed,
            ks: CONSTANT_KS.to_vec(),
            episodes,
            evaluate_episodes,
            env,
        },
    }
}

impl Plan {
    /// The whole experiment set for `seed`; `quick` only shrinks episode
    /// counts.
    pub fn new(seed: u64, quick: bool) -> Plan {
        let scale = if quick { Scale::quick() } else { Scale::full() };
        let s = scale;
        let det = InitMode::Deterministic;
        let sto = InitMode::Stochastic;
        let c12 = RplProfile::Constant { height: 1.2 };

        // Deterministic episodes are all identical: one episode per k.
        let table1 = [
            ("const_1s", "constant RPL 1.2, 1 s", c12, 1.0),
            ("const_5s", "constant RPL 1.2, 5 s", c12, 5.0),
            ("step_1s", "step down 1.4 -> 1.1, 1 s", step_down(), 1.0),
            ("step_5s", "step down 1.4 -> 1.1, 5 s", step_down(), 5.0),
        ]
        .iter()
        .map(|&(id, title, rpl, dt)| {
            constant_case(
                seed,
                &format!("table1/{id}"),
                title,
                env(det, rpl, dt),
                1,
                0,
            )
        })
        .collect();
        let table2 = constant_case(
            seed,
            "table2",
            "stochastic, constant RPL 1.2, 1 s",
            env(sto, c12, 1.0),
            s.constant_episodes,
            s.constant_episodes,
        );

        let train = |dir: &str, title: &str, env: EnvConfig, episodes: usize| {
            let deterministic = env.init == InitMode::Deterministic;
            TrainRun {
                dir: dir.into(),
                title: title.into(),
                config: TrainConfig {
                    seed,
                    repeats: s.repeats,
                    train_episodes: episodes,
                    test_episodes: s.test_episodes,
                    smoothing_window: s.smoothing_window,
                    baseline: true,
                    env,
                    competing: CompetingConfig {
                        enabled: true,
                        ks: CONSTANT_KS.to_vec(),
                        // Every deterministic episode is the same realisation.
                        select_episodes: if deterministic {
                            1
                        } else {
                            s.constant_episodes
                        },
                    },
                    ..TrainConfig::default()
                },
            }
        };
        let (n, long) = (s.train_episodes, s.long_train_episodes);
        let qlearning = vec![
            train(
                "ql/det_1s",
                "deterministic, RPL 1.2, 1 s",
                env(det, c12, 1.0),
                n,
            ),
            train(
                "ql/det_5s",
                "deterministic, RPL 1.2, 5 s",
                env(det, c12, 5.0),
                n,
            ),
            train(
                "ql/det_1s_long",
                "deterministic, RPL 1.2, 1 s, longer training",
                env(det, c12, 1.0),
                long,
            ),
            train(
                "ql/det_5s_long",
                "deterministic, RPL 1.2, 5 s, longer training",
                env(det, c12, 5.0),
                long,
            ),
            train(
                MAIN_QL_DIR,
                "stochastic, RPL 1.2, 1 s",
                env(sto, c12, 1.0),
                n,
            ),
            train(
                "ql/stoch_5s",
                "stochastic, RPL 1.2, 5 s",
                env(sto, c12, 5.0),
                n,
            ),
            train(
                "ql/stoch_1s_long",
                "stochastic, RPL 1.2, 1 s, longer training",
                env(sto, c12, 1.0),
                long,
            ),
            train(
                "ql/stoch_step_1s",
                "stochastic, step down 1.4 -> 1.1, 1 s",
                env(sto, step_down(), 1.0),
                n,
            ),
            train(
                "ql/stoch_step_1s_long",
                "stochastic, step down 1.4 -> 1.1, 1 s, longer training",
                env(sto, step_down(), 1.0),
                long,
            ),
        ];
        let rpl_dependence = rpl_values()
            .into_iter()
            .map(|h| {
                train(
                    &format!("rpl/rpl_{}", (h * 100.0).round() as u32),
                    &format!("stochastic, constant RPL {h:.2}, 1 s"),
                    env(sto, RplProfile::Constant { height: h }, 1.0),
                    n,
                )
            })
            .collect();
        let skip_env = EnvConfig {
            t_start: 175.0,
            ..env(sto, c12, 1.0)
        };
        let skip_transition = train(
            "skip_transition",
            "stochastic, RPL 1.2, 1 s, window 175-375 s",
            skip_env.clone(),
            n,
        );
        let mut gen_train = train(
            "generalisation/train",
            "stochastic, RPL 1.2, 1 s, trained on 175-375 s, tested on 175-575 s",
            skip_env.clone(),
            n,
        );
        gen_train.config.test_length = Some(400.0);
        let generalisation = Generalisation {
            train: gen_train,
            test_window_sweep: constant_case(
                seed,
                "generalisation/test_window_constant",
                "constant k on the test window 175-575 s",
                EnvConfig {
                    length: 400.0,
                    ..skip_env
                },
                s.constant_episodes,
                s.constant_episodes,
            ),
        };

        let main_env = env(sto, c12, 1.0);
        let t4 = |i: usize, id: &str, binning: Binning, history: HistorySource, episodes| {
            let mut r = train(
                &format!("table4/{i:02}_{id}"),
                crate::paper_reference::TABLE4[i - 1].0,
                main_env.clone(),
                episodes,
            );
            r.config.binning = binning;
            r.config.history = history;
            r
        };
        let ew = |lo: f64, n_bins: usize| {
            Binning::EqualWidth(EqualWidthBins {
                lo,
                hi: 1.7,
                n: n_bins,
            })
        };
        let ca = HistorySource::CompetingApproach;
        let ql = HistorySource::QLearning {
            episodes: s.history_episodes,
        };
        let quantile = Binning::Quantile(QuantileBins { q: 0.1 });
        let rpl_edge = Binning::ReferenceEdge(ReferenceEdgeBins { n: 10 });
        let table4 = vec![
            t4(1, "ew100_0.1", ew(0.1, 100), ca, n),
            t4(2, "ew10_0.9", ew(0.9, 10), ca, n),
            t4(3, "ew25_0.9", ew(0.9, 25), ca, n),
            t4(4, "ew50_0.9", ew(0.9, 50), ca, n),
            t4(5, "ew100_0.9", ew(0.9, 100), ca, n),
            t4(6, "fd_ca", Binning::FreedmanDiaconis, ca, n),
            t4(7, "fd_ql", Binning::FreedmanDiaconis, ql, n),
            t4(8, "fd_ca_long", Binning::FreedmanDiaconis, ca, long),
            t4(9, "quantile_ca", quantile.clone(), ca, n),
            t4(10, "quantile_ql", quantile, ql, n),
            t4(11, "rpl_edge_ca", rpl_edge.clone(), ca, n),
            t4(12, "rpl_edge_ql", rpl_edge, ql, n),
        ];
        Plan {
            seed,
            quick,
            scale,
            table1,
            table2,
            qlearning,
            rpl_dependence,
            skip_transition,
            generalisation,
            table4,
        }
    }

    /// Every training run in execution order.
    pub fn train_runs(&self) -> impl Iterator<Item = &TrainRun> {
        self.qlearning
            .iter()
            .chain(&self.rpl_dependence)
            .chain(std::iter::once(&self.skip_transition))
            .chain(std::iter::once(&self.generalisation.train))
            .chain(&self.table4)
    }

    /// Every constant-control case in execution order.
    pub fn constant_cases(&self) -> impl Iterator<Item = &ConstantCase> {
        self.table1
            .iter()
            .chain(std::iter::once(&self.table2))
            .chain(std::iter::once(&self.generalisation.test_window_sweep))
    }

    /// The plan as TOML (the report's configuration appendix).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quick_and_full_plans_run_the_same_experiments_with_fewer_episodes() {
        let q = Plan::new(3, true);
        let f = Plan::new(3, false);
        let dirs = |p: &Plan| -> Vec<String> {
            p.train_runs()
                .map(|r| r.dir.clone())
                .chain(p.constant_cases().map(|c| c.dir.clone()))
                .collect()
        };
        assert_eq!(dirs(&q), dirs(&f));
        assert_eq!(q.table4.len(), 12);
        assert_eq!(q.rpl_dependence.len(), 7);
        for (a, b) in q.train_runs().zip(f.train_runs()) {
            assert_eq!(a.config.env, b.config.env, "{}", a.dir);
            assert_eq!(a.config.binning, b.config.binning, "{}", a.dir);
            assert_eq!(a.config.competing.ks, b.config.competing.ks);
            assert_eq!(a.config.test_length, b.config.test_length);
            assert!(a.config.train_episodes < b.config.train_episodes);
            assert!(a.config.repeats <= b.config.repeats);
            assert_eq!(a.config.seed, 3);
        }
        assert_eq!(f.table2.sweep.episodes, 50);
        assert_eq!(f.qlearning[4].config.repeats, 5);
        assert_eq!(f.qlearning[4].config.train_episodes, 100);
        assert_eq!(f.table4[7].config.train_episodes, 200);
        let mut all: Vec<String> = dirs(&f);
        all.sort();
        all.dedup();
        assert_eq!(
            all.len(),
            dirs(&f).len(),
            "every experiment has its own dir"
        );
    }

    #[test]
    fn main_case_is_shared_by_rpl_dependence_and_table4_row1() {
        let p = Plan::new(0, false);
        let main = &p.qlearning.iter().find(|r| r.dir == MAIN_QL_DIR).unwrap();
        let rpl12 = p
            .rpl_dependence
            .iter()
            .find(|r| r.dir == "rpl/rpl_120")
            .unwrap();
        assert_eq!(rpl12.config, main.config);
        assert_eq!(p.table4[0].config, main.config);
        assert_eq!(
            rpl_values(),
            vec![1.05, 1.1, 1.15, 1.2, 1.25, 1.3, 1.35],
            "paper's RPL range"
        );
    }

    #[test]
    fn plan_serialises_to_toml_and_back() {
        let p = Plan::new(7, true);
        let text = p.to_toml().unwrap();
        assert!(text.contains("test_length = 400.0"));
        let back: Plan = toml::from_str(&text).unwrap();
        assert_eq!(back, p);
    }
}
