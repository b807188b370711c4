//! `tclrl sensitivity`: which of our modelling choices decide the paper's
//! findings (issue 15).
//!
//! The paper never published its Modelica model, so parts of our feeder are
//! our choices (`modelica/README.md`): the voltage limits, the regulator's
//! time constant `T_v` (and the regulator itself: a first-order lag, where
//! the paper names a tap changer), the initial temperatures and switch
//! states, and how the stochastic `u` enters. Each [`Variant`] changes one
//! of them from today's defaults (or a few together); for each, Table 1
//! (deterministic, constant RPL 1.2, 1 s), Table 2 (stochastic, RPL 1.2,
//! 1 s) and the main Q-learning case are re-run with the paper's protocol
//! ([`crate::plan::Plan`]), and the report says how far each lands from the
//! paper and which findings change.
//!
//! The variants are fixed in advance ([`variants`]): one value on each side
//! of every default, plus the combinations listed there. Nothing is tuned
//! toward the paper's numbers.

mod report;

use std::path::PathBuf;
use std::time::Instant;

use agent::{output, Progress, SimulatorFactory};
use feeder::{EnvConfig, InitMode, InitialSwitches, InitialTemperatures};
use serde::{Deserialize, Serialize};

use crate::paper_reference as paper;
use crate::plan::{ConstantCase, Plan, TrainRun, MAIN_QL_DIR};
use crate::run::{ConstantResult, Runner, TrainResult};
use crate::verdict::{COMPARABLE_RATIO, SEVERAL_TIMES};
use crate::{Machine, PaperError, ReproduceOptions};

pub use report::{check_sensitivity_report, SENSITIVITY_TABLES};

/// A tap changer in place of the first-order lag (native model only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tap {
    /// Voltage step per tap, p.u.
    pub step: f64,
    /// Delay before each move, s.
    pub delay: f64,
}

/// Our choices of the feeder (`modelica/README.md`, "Our choices"), as one
/// value each. [`Choices::default`] is today's model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Choices {
    /// Voltage limits of the controller, p.u.
    pub v_min: f64,
    pub v_max: f64,
    /// Time constant of the lag, s.
    pub t_v: f64,
    pub initial_temperatures: InitialTemperatures,
    pub initial_switches: InitialSwitches,
    /// Re-draw `u` every so many seconds (stochastic cases); None: once
    /// per episode.
    pub u_redraw_every: Option<f64>,
    /// A tap changer instead of the lag.
    pub tap: Option<Tap>,
}

impl Default for Choices {
    fn default() -> Self {
        let p = tcl_model::FeederParams::default();
        Choices {
            v_min: p.v_min,
            v_max: p.v_max,
            t_v: p.T_v,
            initial_temperatures: InitialTemperatures::Grid,
            initial_switches: InitialSwitches::Paper,
            u_redraw_every: None,
            tap: None,
        }
    }
}

impl Choices {
    /// `env` with these choices: only what differs from the defaults is
    /// set, so today's choices give today's configuration exactly.
    pub fn apply(&self, env: &EnvConfig) -> EnvConfig {
        let d = Choices::default();
        let mut e = env.clone();
        for (name, ours, default) in [
            ("v_min", self.v_min, d.v_min),
            ("v_max", self.v_max, d.v_max),
            ("T_v", self.t_v, d.t_v),
        ] {
            if ours != default {
                e.parameters.insert(name.into(), ours);
            }
        }
        e.initial_temperatures = self.initial_temperatures;
        e.initial_switches = self.initial_switches;
        if e.init == InitMode::Stochastic {
            e.u_redraw_every = self.u_redraw_every;
        }
        if let Some(t) = self.tap {
            e.parameters.insert("tap_step".into(), t.step);
            e.parameters.insert("tap_delay".into(), t.delay);
        }
        e
    }

    /// Whether the initial state is drawn per episode (then even the
    /// deterministic case has one realisation per episode).
    pub fn random_initial_state(&self) -> bool {
        self.initial_temperatures == InitialTemperatures::Uniform
            || self.initial_switches == InitialSwitches::Random
    }

    /// What differs from today's choices, in words.
    pub fn describe(&self) -> String {
        let d = Choices::default();
        let mut parts = Vec::new();
        if (self.v_min, self.v_max) != (d.v_min, d.v_max) {
            parts.push(format!("v in [{}, {}]", self.v_min, self.v_max));
        }
        if self.t_v != d.t_v {
            parts.push(format!("T_v = {} s", self.t_v));
        }
        match self.initial_temperatures {
            InitialTemperatures::Grid => {}
            InitialTemperatures::Uniform => parts.push("theta_start uniform in the band".into()),
            InitialTemperatures::Constant(x) => parts.push(format!("all theta_start = {x}")),
        }
        if self.initial_switches == InitialSwitches::Random {
            parts.push("random on/off at start".into());
        }
        if let Some(t) = self.u_redraw_every {
            parts.push(format!("u re-drawn every {t} s"));
        }
        if let Some(t) = self.tap {
            parts.push(format!(
                "tap changer, {} p.u. steps, {} s delay",
                t.step, t.delay
            ));
        }
        if parts.is_empty() {
            "today's defaults".into()
        } else {
            parts.join(", ")
        }
    }
}

/// One set of choices to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    /// Short name, also the output subdirectory.
    pub id: String,
    pub choices: Choices,
    /// More than one choice changed.
    pub combination: bool,
}

/// Number of [`variants`] (rows the report's tables must have, besides the
/// paper's).
pub const N_VARIANTS: usize = 15;

/// The variants, in report order: the defaults, each choice one at a time
/// (a value on each side of the default where it is a number), then a few
/// combinations of the choices that move the numbers most in the issue's
/// quick check (the voltage limits) with the others. Fixed in advance, not
/// tuned toward the paper.
pub fn variants() -> Vec<Variant> {
    let d = Choices::default();
    let one = |id: &str, choices: Choices| Variant {
        id: id.into(),
        choices,
        combination: false,
    };
    let combo = |id: &str, choices: Choices| Variant {
        id: id.into(),
        choices,
        combination: true,
    };
    let wide = Choices {
        v_min: 0.8,
        v_max: 1.2,
        ..d
    };
    let random_start = Choices {
        initial_temperatures: InitialTemperatures::Uniform,
        initial_switches: InitialSwitches::Random,
        ..d
    };
    let tap = Some(Tap {
        step: 0.0125,
        delay: 2.0,
    });
    vec![
        one("defaults", d),
        one("v_wide", wide),
        one(
            "v_narrow",
            Choices {
                v_min: 0.95,
                v_max: 1.05,
                ..d
            },
        ),
        one("tv_fast", Choices { t_v: 0.1, ..d }),
        one("tv_slow", Choices { t_v: 2.0, ..d }),
        one(
            "theta_uniform",
            Choices {
                initial_temperatures: InitialTemperatures::Uniform,
                ..d
            },
        ),
        one(
            "theta_all_20",
            Choices {
                initial_temperatures: InitialTemperatures::Constant(20.0),
                ..d
            },
        ),
        one(
            "on_random",
            Choices {
                initial_switches: InitialSwitches::Random,
                ..d
            },
        ),
        one(
            "u_redraw_10s",
            Choices {
                u_redraw_every: Some(10.0),
                ..d
            },
        ),
        one("tap", Choices { tap, ..d }),
        combo("random_start", random_start),
        combo(
            "v_wide_random_start",
            Choices {
                v_min: 0.8,
                v_max: 1.2,
                ..random_start
            },
        ),
        combo(
            "v_wide_u_redraw",
            Choices {
                u_redraw_every: Some(10.0),
                ..wide
            },
        ),
        combo("v_wide_tap", Choices { tap, ..wide }),
        combo(
            "everything_random_v_wide",
            Choices {
                u_redraw_every: Some(10.0),
                ..Choices {
                    v_min: 0.8,
                    v_max: 1.2,
                    ..random_start
                }
            },
        ),
    ]
}

/// What `tclrl sensitivity` was asked to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensitivityOptions {
    /// The paper's quick-mode episode counts (CI smoke run).
    pub quick: bool,
    pub seed: u64,
    /// Worker threads (0 = one per core).
    pub threads: usize,
    pub out_dir: PathBuf,
    /// Name of the backend behind the factory; shown in the report.
    pub backend: String,
    /// Fresh, resume or overwrite, for `out_dir` and each variant's
    /// experiment directories (see [`ReproduceOptions::mode`]).
    pub mode: agent::Mode,
    /// Run even when an experiment's size looks absurd.
    pub force: bool,
    /// What the factory simulates (in every run's fingerprint).
    pub simulator: agent::SimulatorIdentity,
}

/// The findings checked per variant (the report's verdicts that Tables 1-2
/// and the main case decide, and the two numbers).
pub const FINDINGS: [&str; 8] = [
    "every constant k beats no control (Table 1, RPL 1.2, 1 s)",
    "the best constant k differs between deterministic and stochastic",
    "the best constant k is >= 1.5x better than no control (Table 2)",
    "Q-learning beats no control (main case)",
    "Q-learning is comparable (median within 1.2x) to the best constant k (main case)",
    "the stochastic median falls with k: median(k = 0.5) / median(k = 7) >= 1.5",
    "the best stochastic constant k is the largest, k = 7",
    "the stochastic baseline is >= 1.5x below the deterministic one",
];

/// The findings as the paper reports them (all hold there).
pub const PAPER_FINDINGS: [bool; 8] = [true; 8];

/// One variant's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariantResult {
    pub variant: Variant,
    pub description: String,
    pub table1: ConstantResult,
    pub table2: ConstantResult,
    pub qlearning: TrainResult,
    /// Mean absolute log-ratio of our medians to the paper's over Table 1
    /// (constant RPL 1.2, 1 s) and Table 2, baseline and every k.
    pub distance: f64,
    /// Table 2: median(k = 0.5) / median(k = 7) (paper 3.1).
    pub k_trend: f64,
    /// Baseline median, deterministic / stochastic (paper 2.7).
    pub baseline_ratio: f64,
    /// Whether each of [`FINDINGS`] holds.
    pub findings: Vec<bool>,
    /// Findings whose verdict differs from the defaults' variant.
    pub changed: Vec<usize>,
    pub wall_time_s: f64,
}

/// Everything `sensitivity` measured (also `sensitivity.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensitivitySummary {
    pub backend: String,
    pub seed: u64,
    pub quick: bool,
    pub threads: usize,
    pub machine: Machine,
    pub total_wall_time_s: f64,
    pub variants: Vec<VariantResult>,
    pub report: PathBuf,
}

/// The paper's Table 2 median for `k` (None: baseline). The printed 0.444
/// for k = 2 is taken as 0.0444 (its mean is 0.0447; see
/// [`paper::TABLE2`]).
pub fn paper_table2_median(k: Option<f64>) -> f64 {
    let m = paper::TABLE2
        .iter()
        .find(|(pk, _)| *pk == k)
        .map_or(f64::NAN, |(_, s)| s.median);
    if k == Some(2.0) {
        m / 10.0
    } else {
        m
    }
}

/// The paper's Table 1 (constant RPL 1.2, 1 s) MSE for `k`.
pub fn paper_table1(k: Option<f64>) -> f64 {
    paper::TABLE1
        .iter()
        .find(|r| r.k == k)
        .map_or(f64::NAN, |r| r.const_1s)
}

/// `(ours, paper)` medians over Table 1 (constant RPL 1.2, 1 s) and Table 2.
fn paired_medians(t1: &ConstantResult, t2: &ConstantResult) -> Vec<(f64, f64)> {
    let mut v = vec![(t1.baseline.median, paper_table1(None))];
    for k in paper::CONSTANT_KS {
        v.push((
            t1.k(k).map_or(f64::NAN, |s| s.median),
            paper_table1(Some(k)),
        ));
    }
    v.push((t2.baseline.median, paper_table2_median(None)));
    for k in paper::CONSTANT_KS {
        v.push((
            t2.k(k).map_or(f64::NAN, |s| s.median),
            paper_table2_median(Some(k)),
        ));
    }
    v
}

/// Mean `|ln(ours / paper)|` over `pairs`.
pub fn log_distance(pairs: &[(f64, f64)]) -> f64 {
    pairs.iter().map(|(a, b)| (a / b).ln().abs()).sum::<f64>() / pairs.len() as f64
}

fn findings(t1: &ConstantResult, t2: &ConstantResult, ql: &TrainResult) -> Vec<bool> {
    let fresh = t2.best_fresh.map_or(f64::NAN, |s| s.median);
    let k_trend = k_trend(t2);
    vec![
        t1.per_k.iter().all(|k| k.stats.median < t1.baseline.median),
        t1.best_k != t2.best_k,
        t2.baseline.median / fresh >= SEVERAL_TIMES,
        ql.ql.median < ql.baseline.median,
        ql.ratio <= COMPARABLE_RATIO,
        k_trend >= SEVERAL_TIMES,
        t2.best_k == 7.0,
        t1.baseline.median / t2.baseline.median >= SEVERAL_TIMES,
    ]
}

fn k_trend(t2: &ConstantResult) -> f64 {
    let m = |k: f64| t2.k(k).map_or(f64::NAN, |s| s.median);
    m(0.5) / m(7.0)
}

/// The variant's Table 1, Table 2 and main-case runs: the plan's, with the
/// variant's choices and its own output directories.
fn variant_runs(plan: &Plan, v: &Variant) -> (ConstantCase, ConstantCase, TrainRun) {
    let c = &v.choices;
    let dir = |rel: &str| format!("variants/{}/{rel}", v.id);
    let retarget = |case: &ConstantCase, rel: &str| -> ConstantCase {
        let mut case = case.clone();
        case.dir = dir(rel);
        case.baseline.env = c.apply(&case.baseline.env);
        case.sweep.env = c.apply(&case.sweep.env);
        case
    };
    let mut t1 = retarget(&plan.table1[0], "table1");
    if c.random_initial_state() {
        // every episode is its own realisation now
        let n = plan.scale.constant_episodes;
        t1.baseline.episodes = n;
        t1.sweep.episodes = n;
    }
    let t2 = retarget(&plan.table2, "table2");
    let main = plan
        .qlearning
        .iter()
        .find(|r| r.dir == MAIN_QL_DIR)
        .expect("the plan has the main case");
    let mut ql = main.clone();
    ql.dir = dir("ql");
    ql.config.env = c.apply(&ql.config.env);
    (t1, t2, ql)
}

/// Run every variant into `opts.out_dir/variants/<id>/`, write
/// `sensitivity.md` (with its figure) and `sensitivity.json`, and check the
/// report.
pub fn sensitivity(
    opts: &SensitivityOptions,
    factory: &SimulatorFactory,
    progress: &dyn Progress,
) -> Result<SensitivitySummary, PaperError> {
    let t0 = Instant::now();
    let plan = Plan::new(opts.seed, opts.quick);
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| {
        PaperError::Output(agent::AgentError::Io {
            path: opts.out_dir.display().to_string(),
            source: e,
        })
    })?;
    let run_opts = ReproduceOptions {
        quick: opts.quick,
        seed: opts.seed,
        threads: opts.threads,
        out_dir: opts.out_dir.clone(),
        backend: opts.backend.clone(),
        mode: opts.mode,
        force: opts.force,
        simulator: opts.simulator.clone(),
    };
    let mut runner = Runner::new(&run_opts, factory, progress);
    let mut results: Vec<VariantResult> = Vec::new();
    for v in variants() {
        let tv = Instant::now();
        let (c1, c2, q) = variant_runs(&plan, &v);
        let table1 = runner.constant(&c1)?;
        let table2 = runner.constant(&c2)?;
        let qlearning = runner.train(&q)?;
        let found = findings(&table1, &table2, &qlearning);
        let changed = match results.first() {
            Some(d) => (0..FINDINGS.len())
                .filter(|&i| d.findings[i] != found[i])
                .collect(),
            None => Vec::new(),
        };
        results.push(VariantResult {
            description: v.choices.describe(),
            distance: log_distance(&paired_medians(&table1, &table2)),
            k_trend: k_trend(&table2),
            baseline_ratio: table1.baseline.median / table2.baseline.median,
            findings: found,
            changed,
            variant: v,
            table1,
            table2,
            qlearning,
            wall_time_s: tv.elapsed().as_secs_f64(),
        });
    }
    let mut summary = SensitivitySummary {
        backend: opts.backend.clone(),
        seed: opts.seed,
        quick: opts.quick,
        threads: opts.threads,
        machine: Machine::detect(),
        total_wall_time_s: 0.0,
        variants: results,
        report: opts.out_dir.join("sensitivity.md"),
    };
    let figures = report::draw_figures(&opts.out_dir, &summary)?;
    summary.total_wall_time_s = t0.elapsed().as_secs_f64();
    let markdown = report::render(&summary, &figures);
    output::write_atomic(&summary.report, markdown.as_bytes())?;
    output::write_json(
        &output::Files,
        &opts.out_dir.join("sensitivity.json"),
        &summary,
    )?;
    check_sensitivity_report(&markdown).map_err(|problems| PaperError::ReportCheck {
        path: summary.report.display().to_string(),
        problems,
    })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_variant_runs_exactly_the_plans_experiments() {
        let plan = Plan::new(3, false);
        let v = &variants()[0];
        assert_eq!(v.choices, Choices::default());
        let (t1, t2, ql) = variant_runs(&plan, v);
        assert_eq!(t1.baseline, plan.table1[0].baseline);
        assert_eq!(t1.sweep, plan.table1[0].sweep);
        assert_eq!(t2.sweep, plan.table2.sweep);
        assert_eq!(ql.config, plan.qlearning[4].config);
        assert_eq!(v.choices.describe(), "today's defaults");
    }

    #[test]
    fn every_variant_changes_something_and_has_its_own_directory() {
        let all = variants();
        let mut ids: Vec<&str> = all.iter().map(|v| v.id.as_str()).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), all.len());
        assert_eq!(all.len(), N_VARIANTS);
        for v in &all[1..] {
            assert_ne!(v.choices, Choices::default(), "{}", v.id);
            assert_ne!(v.choices.describe(), "today's defaults");
        }
        let plan = Plan::new(0, true);
        let tap = all.iter().find(|v| v.id == "tap").unwrap();
        let (t1, t2, _) = variant_runs(&plan, tap);
        assert_eq!(t1.sweep.env.parameters["tap_step"], 0.0125);
        assert_eq!(t1.sweep.env.u_redraw_every, None);
        let redraw = all.iter().find(|v| v.id == "u_redraw_10s").unwrap();
        let (t1, t2r, _) = variant_runs(&plan, redraw);
        assert_eq!(t1.sweep.env.u_redraw_every, None, "no u to re-draw");
        assert_eq!(t2r.sweep.env.u_redraw_every, Some(10.0));
        assert_eq!(t2.sweep.episodes, t2r.sweep.episodes);
        let random = all.iter().find(|v| v.id == "random_start").unwrap();
        let (t1, _, _) = variant_runs(&plan, random);
        assert_eq!(t1.baseline.episodes, plan.scale.constant_episodes);
    }

    #[test]
    fn distance_is_the_mean_absolute_log_ratio() {
        let d = log_distance(&[(2.0, 1.0), (0.5, 1.0), (1.0, 1.0)]);
        assert!((d - 2.0 * 2f64.ln() / 3.0).abs() < 1e-15);
        assert!((paper_table2_median(Some(2.0)) - 0.0444).abs() < 1e-15);
        assert_eq!(paper_table2_median(None), 0.0546);
        assert_eq!(paper_table1(Some(0.5)), 0.0806);
    }
}
