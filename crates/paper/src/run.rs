//! Runs the plan's experiments through the agent crate, one output
//! subdirectory each, and collects what the report needs.

use std::path::Path;
use std::time::Instant;

use agent::output::Outputs;
use agent::{
    output, EpisodeRecord, KStats, Progress, RunContext, SimulatorFactory, Stats, TrainSummary,
};
use feeder::{run_baseline, run_sweep, run_train, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::plan::{ConstantCase, Plan, TrainRun};
use crate::{
    check_report, figures, report, verdict, ExperimentTime, Machine, PaperError, ReproduceOptions,
    ReproduceSummary,
};

/// A constant-control case: the baseline and every constant k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstantResult {
    pub dir: String,
    pub title: String,
    /// k = 0 on the case's episodes.
    pub baseline: Stats,
    /// Every constant k on the same episodes.
    pub per_k: Vec<KStats>,
    /// Lowest median among `per_k`.
    pub best_k: f64,
    /// The best k re-measured on fresh episodes (stochastic cases).
    pub best_fresh: Option<Stats>,
    pub wall_time_s: f64,
}

impl ConstantResult {
    /// Statistics of gain `k` (exact match on the configured value).
    pub fn k(&self, k: f64) -> Option<&Stats> {
        self.per_k.iter().find(|s| s.k == k).map(|s| &s.stats)
    }
    /// The best k's statistics on its selection episodes.
    pub fn best(&self) -> Option<&Stats> {
        self.k(self.best_k)
    }
}

/// One Q-learning run, with the competing approach and the baseline on the
/// same test episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainResult {
    pub dir: String,
    pub title: String,
    /// Where the output files are: `dir`, or the earlier identical run.
    pub files_dir: String,
    pub reused_from: Option<String>,
    pub train_episodes: usize,
    pub repeats: usize,
    /// Q-table rows of the first repeat (bins x RPL levels).
    pub n_states: usize,
    /// Greedy test MSE pooled over repeats.
    pub ql: Stats,
    pub best_k: f64,
    /// Best constant k (chosen on its selection episodes) on the test episodes.
    pub competing: Stats,
    /// k = 0 on the test episodes.
    pub baseline: Stats,
    /// QL test median / competing test median.
    pub ratio: f64,
    /// Smoothed training MSE averaged over repeats.
    pub training_curve: Vec<f64>,
    pub smoothing_window: usize,
    /// Raw test MSEs (for the figures), in repeat order.
    pub ql_test_mse: Vec<f64>,
    pub competing_test_mse: Vec<f64>,
    pub baseline_test_mse: Vec<f64>,
    pub wall_time_s: f64,
}

/// Prefixes the agent's progress labels with the experiment's directory.
struct Labelled<'a> {
    inner: &'a dyn Progress,
    prefix: String,
}

impl Progress for Labelled<'_> {
    fn start(&self, label: &str, total: u64) {
        self.inner.start(&format!("{} {label}", self.prefix), total);
    }
    fn inc(&self, n: u64) {
        self.inner.inc(n);
    }
    fn finish(&self) {
        self.inner.finish();
    }
}

/// Runs constant cases and training runs into `opts.out_dir`, timing each
/// (also used by [`crate::sensitivity`]).
pub(crate) struct Runner<'a> {
    opts: &'a ReproduceOptions,
    factory: &'a SimulatorFactory,
    progress: &'a dyn Progress,
    pub(crate) times: Vec<ExperimentTime>,
    /// Finished training runs, for reuse of identical configurations.
    done: Vec<(TrainConfig, TrainResult)>,
}

fn experiment_err<E: Into<feeder::FeederError>>(dir: &str) -> impl FnOnce(E) -> PaperError + '_ {
    move |source| PaperError::Experiment {
        experiment: dir.to_string(),
        source: source.into(),
    }
}

impl<'a> Runner<'a> {
    pub(crate) fn new(
        opts: &'a ReproduceOptions,
        factory: &'a SimulatorFactory,
        progress: &'a dyn Progress,
    ) -> Self {
        Runner {
            opts,
            factory,
            progress,
            times: Vec::new(),
            done: Vec::new(),
        }
    }

    fn ctx<'b>(&'b self, dir: &'b Path, progress: &'b Labelled<'b>) -> RunContext<'b> {
        RunContext {
            factory: self.factory,
            threads: self.opts.threads,
            out_dir: Some(dir),
            simulator: self.opts.simulator.clone(),
            mode: self.opts.mode,
            force: self.opts.force,
            progress,
        }
    }

    fn labelled(&self, dir: &str) -> Labelled<'_> {
        Labelled {
            inner: self.progress,
            prefix: dir.to_string(),
        }
    }

    pub(crate) fn constant(&mut self, case: &ConstantCase) -> Result<ConstantResult, PaperError> {
        log::info!("running {} ({})", case.dir, case.title);
        let t0 = Instant::now();
        let root = self.opts.out_dir.join(&case.dir);
        let label = self.labelled(&case.dir);
        let base_dir = root.join("baseline");
        let b = run_baseline(&case.baseline, &self.ctx(&base_dir, &label))
            .map_err(experiment_err(&case.dir))?;
        let sweep_dir = root.join("sweep");
        let s = run_sweep(&case.sweep, &self.ctx(&sweep_dir, &label))
            .map_err(experiment_err(&case.dir))?;
        let baseline =
            b.per_k
                .first()
                .map(|k| k.stats)
                .ok_or_else(|| PaperError::MissingResult {
                    experiment: case.dir.clone(),
                    what: "the baseline produced no statistics".into(),
                })?;
        let wall = t0.elapsed().as_secs_f64();
        self.times.push(ExperimentTime {
            dir: case.dir.clone(),
            title: case.title.clone(),
            wall_time_s: wall,
            episodes: b.episodes + s.episodes,
            reused_from: None,
        });
        Ok(ConstantResult {
            dir: case.dir.clone(),
            title: case.title.clone(),
            baseline,
            per_k: s.per_k,
            best_k: s.best_k,
            best_fresh: s.evaluation.map(|e| e.stats),
            wall_time_s: wall,
        })
    }

    pub(crate) fn train(&mut self, run: &TrainRun) -> Result<TrainResult, PaperError> {
        if let Some((_, earlier)) = self.done.iter().find(|(c, _)| *c == run.config) {
            log::info!("{}: same configuration as {}, reused", run.dir, earlier.dir);
            let r = TrainResult {
                dir: run.dir.clone(),
                title: run.title.clone(),
                reused_from: Some(earlier.dir.clone()),
                wall_time_s: 0.0,
                ..earlier.clone()
            };
            self.times.push(ExperimentTime {
                dir: run.dir.clone(),
                title: run.title.clone(),
                wall_time_s: 0.0,
                episodes: 0,
                reused_from: Some(earlier.dir.clone()),
            });
            return Ok(r);
        }
        log::info!("running {} ({})", run.dir, run.title);
        let t0 = Instant::now();
        let dir = self.opts.out_dir.join(&run.dir);
        let label = self.labelled(&run.dir);
        let s =
            run_train(&run.config, &self.ctx(&dir, &label)).map_err(experiment_err(&run.dir))?;
        let r = train_result(run, &s, &dir, t0.elapsed().as_secs_f64())?;
        self.times.push(ExperimentTime {
            dir: run.dir.clone(),
            title: run.title.clone(),
            wall_time_s: r.wall_time_s,
            episodes: s.episodes,
            reused_from: None,
        });
        self.done.push((run.config.clone(), r.clone()));
        Ok(r)
    }
}

fn train_result(
    run: &TrainRun,
    s: &TrainSummary,
    dir: &Path,
    wall: f64,
) -> Result<TrainResult, PaperError> {
    let missing = |what: &str| PaperError::MissingResult {
        experiment: run.dir.clone(),
        what: what.into(),
    };
    let competing = s
        .competing
        .as_ref()
        .ok_or_else(|| missing("no competing approach"))?;
    let baseline = s.baseline.ok_or_else(|| missing("no baseline"))?;
    let ratio = s
        .ratio_to_competing
        .ok_or_else(|| missing("no ratio to the competing approach"))?;
    let path = dir.join("episodes.csv");
    let records: Vec<EpisodeRecord> = output::read_csv(&path).map_err(experiment_err(&run.dir))?;
    let phase = |p: &str| -> Vec<f64> {
        records
            .iter()
            .filter(|r| r.phase == p)
            .map(|r| r.mse)
            .collect()
    };
    Ok(TrainResult {
        dir: run.dir.clone(),
        title: run.title.clone(),
        files_dir: run.dir.clone(),
        reused_from: None,
        train_episodes: run.config.train_episodes,
        repeats: run.config.repeats,
        n_states: s.repeats.first().map_or(0, |r| r.n_states),
        ql: s.test,
        best_k: competing.best_k,
        competing: competing.test,
        baseline,
        ratio,
        training_curve: s.training_curve.clone(),
        smoothing_window: run.config.smoothing_window,
        ql_test_mse: phase("test"),
        competing_test_mse: phase("evaluate"),
        baseline_test_mse: phase("baseline"),
        wall_time_s: wall,
    })
}

pub(crate) fn reproduce(
    opts: &ReproduceOptions,
    factory: &SimulatorFactory,
    progress: &dyn Progress,
) -> Result<ReproduceSummary, PaperError> {
    let t0 = Instant::now();
    let plan = Plan::new(opts.seed, opts.quick);
    let plan_toml = plan.to_toml().map_err(PaperError::Config)?;
    // The top directory is a run of its own (fingerprint, lock); each
    // experiment's subdirectory is another, opened by the agent crate.
    let fingerprint = run_dir::Fingerprint {
        tool: run_dir::TOOL.to_string(),
        experiment: "reproduce".into(),
        simulator: opts.simulator.clone(),
        config: format!("backend = {:?}\n{plan_toml}", opts.backend),
    };
    let top = run_dir::RunDir::open(&opts.out_dir, &fingerprint, opts.mode)
        .map_err(|e| PaperError::Output(e.into()))?;
    for note in top.notes() {
        progress.note(&format!("{}: {note}", opts.out_dir.display()));
    }
    let files: &dyn Outputs = &top;
    files.write(&opts.out_dir.join("plan.toml"), plan_toml.as_bytes())?;
    let mut r = Runner::new(opts, factory, progress);
    let table1 = plan
        .table1
        .iter()
        .map(|c| r.constant(c))
        .collect::<Result<Vec<_>, _>>()?;
    let table2 = r.constant(&plan.table2)?;
    let qlearning = plan
        .qlearning
        .iter()
        .map(|t| r.train(t))
        .collect::<Result<Vec<_>, _>>()?;
    let rpl_dependence = plan
        .rpl_dependence
        .iter()
        .map(|t| r.train(t))
        .collect::<Result<Vec<_>, _>>()?;
    let skip_transition = r.train(&plan.skip_transition)?;
    let generalisation = r.train(&plan.generalisation.train)?;
    let generalisation_test_window = r.constant(&plan.generalisation.test_window_sweep)?;
    let table4 = plan
        .table4
        .iter()
        .map(|t| r.train(t))
        .collect::<Result<Vec<_>, _>>()?;

    let mut summary = ReproduceSummary {
        backend: opts.backend.clone(),
        seed: opts.seed,
        quick: opts.quick,
        threads: opts.threads,
        machine: Machine::detect(),
        total_wall_time_s: 0.0,
        experiments: r.times,
        table1,
        table2,
        qlearning,
        rpl_dependence,
        skip_transition,
        generalisation,
        generalisation_test_window,
        table4,
        verdicts: Vec::new(),
        report: opts.out_dir.join("report.md"),
    };
    summary.verdicts = verdict::verdicts(&summary);
    let figs = figures::draw(files, &opts.out_dir, &summary)?;
    summary.total_wall_time_s = t0.elapsed().as_secs_f64();
    let markdown = report::render(&summary, &plan, &plan_toml, &figs);
    files.write(&summary.report, markdown.as_bytes())?;
    output::write_json(files, &opts.out_dir.join("summary.json"), &summary)?;
    check_report(&markdown).map_err(|problems| PaperError::ReportCheck {
        path: summary.report.display().to_string(),
        problems,
    })?;
    Ok(summary)
}
