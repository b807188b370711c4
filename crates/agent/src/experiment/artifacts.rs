//! Every output file of an experiment: `episodes.csv` (column names from
//! the environment: the metric's name and the action's label), trajectories,
//! Q tables, `summary.json` and the figures (SVG + PNG), all through the
//! run directory (which records each in its manifest).

use std::path::Path;

use run_dir::RunDir;

use crate::env::Trajectory;
use crate::error::AgentError;
use crate::file_name::encode;
use crate::output::{self, EpisodeRecord, Outputs};
use crate::plot;
use crate::spec::EnvSpec;

use super::runner::Episode;
use super::sweep::metrics;
use super::train::{Reference, RepeatResult};
use super::{SweepSummary, TrainSummary};

/// `episodes.csv`: `repeat, phase, episode, <metric>, steps, seed,
/// <action>, terminated` (for the feeder `mse` and `k`, as always).
pub fn write_episodes(
    out: &dyn Outputs,
    path: &Path,
    records: &[EpisodeRecord],
    metric_name: &str,
    action_label: &str,
) -> Result<(), AgentError> {
    let header = [
        "repeat",
        "phase",
        "episode",
        metric_name,
        "steps",
        "seed",
        action_label,
        "terminated",
    ];
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    w.write_record(header)
        .map_err(|e| AgentError::format(path, e))?;
    for r in records {
        w.serialize(r).map_err(|e| AgentError::format(path, e))?;
    }
    let bytes = w.into_inner().map_err(|e| AgentError::format(path, e))?;
    out.write(path, &bytes)
}

/// A trajectory as CSV (one row per sample).
pub fn trajectory_csv(out: &dyn Outputs, path: &Path, t: &Trajectory) -> Result<(), AgentError> {
    let rows: Vec<Vec<String>> = t
        .rows()
        .map(|r| r.iter().map(|x| format!("{x:?}")).collect())
        .collect();
    output::write_csv_records(out, path, &t.columns, &rows)
}

fn fmt_action(a: &[f64]) -> String {
    a.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join("_")
}

/// The variables drawn in the behaviour figure: the observations.
fn plotted(spec: &EnvSpec) -> Vec<String> {
    spec.observation
        .iter()
        .map(|o| o.variable.clone())
        .collect()
}

fn episodes_ylabel(spec: &EnvSpec) -> String {
    format!("episode {}", spec.episode.metric_name)
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn write_sweep(
    out: &RunDir,
    spec: &EnvSpec,
    summary: &SweepSummary,
    phase: &str,
    actions: &[Vec<f64>],
    records: &[EpisodeRecord],
    grid: &[Vec<Episode>],
    eval_eps: &[Episode],
    trajs: &[Trajectory],
) -> Result<(), AgentError> {
    let dir = out.path();
    let label = spec.action_label();
    let metric = &spec.episode.metric_name;
    write_episodes(out, &dir.join("episodes.csv"), records, metric, &label)?;
    for (a, t) in actions.iter().zip(trajs) {
        trajectory_csv(
            out,
            &dir.join(format!(
                "trajectory_{phase}_{}{}.csv",
                encode(&label),
                fmt_action(a)
            )),
            t,
        )?;
    }
    let mut groups: Vec<(String, Vec<f64>)> = actions
        .iter()
        .zip(grid)
        .map(|(a, eps)| (format!("{label} = {}", fmt_action(a)), metrics(eps)))
        .collect();
    if !eval_eps.is_empty() {
        groups.push((
            format!("{label} = {} (fresh)", fmt_action(&summary.best_action)),
            metrics(eval_eps),
        ));
    }
    plot::boxplot(
        out,
        &dir.join(format!("{}_by_{}", encode(metric), encode(&label))),
        &format!("{}: episode {metric} per constant {label}", summary.label),
        &episodes_ylabel(spec),
        &groups,
    )?;
    let panels: Vec<(String, &Trajectory, f64)> = actions
        .iter()
        .zip(trajs)
        .zip(grid)
        .take(4)
        .map(|((a, t), eps)| {
            (
                format!("{label} = {}", fmt_action(a)),
                t,
                eps.first().map_or(f64::NAN, |e| e.metric),
            )
        })
        .collect();
    plot::behaviour(out, &dir.join("behaviour"), &panels, &plotted(spec), metric)?;
    output::write_json(out, &dir.join("summary.json"), summary)
}

fn qtable_csv(
    out: &dyn Outputs,
    path: &Path,
    spec: &EnvSpec,
    res: &RepeatResult,
) -> Result<(), AgentError> {
    let label = spec.action_label();
    let enc = &res.encoder;
    let mut header: Vec<String> = vec!["state".into()];
    for d in enc.digits() {
        match d.map {
            crate::discretize::DigitMap::Levels(_) => header.push(d.name.clone()),
            crate::discretize::DigitMap::Bins { .. } => {
                header.push(format!("{}_lo", d.name));
                header.push(format!("{}_hi", d.name));
            }
        }
    }
    let actions = spec.all_action_values();
    header.extend(
        actions
            .iter()
            .map(|a| format!("q_{label}{}", fmt_action(a))),
    );
    header.extend(
        actions
            .iter()
            .map(|a| format!("visits_{label}{}", fmt_action(a))),
    );
    let rows: Vec<Vec<String>> = (0..res.agent.n_states())
        .map(|s| {
            let mut row = vec![s.to_string()];
            for (d, (lo, hi)) in enc.digits().iter().zip(enc.describe(s)) {
                row.push(lo.to_string());
                if matches!(d.map, crate::discretize::DigitMap::Bins { .. }) {
                    row.push(hi.to_string());
                }
            }
            row.extend(res.agent.row(s).iter().map(f64::to_string));
            row.extend(res.agent.visits(s).iter().map(u64::to_string));
            row
        })
        .collect();
    output::write_csv_records(out, path, &header, &rows)
}

pub(crate) fn write_train(
    out: &RunDir,
    spec: &EnvSpec,
    summary: &TrainSummary,
    reference: &Reference,
    repeats: &[RepeatResult],
    curves: &[Vec<f64>],
) -> Result<(), AgentError> {
    let dir = out.path();
    let label = spec.action_label();
    let metric = &spec.episode.metric_name;
    let mut records = reference.records.clone();
    for r in repeats {
        records.extend(r.records.iter().cloned());
    }
    write_episodes(out, &dir.join("episodes.csv"), &records, metric, &label)?;
    for r in repeats {
        qtable_csv(out, &dir.join(format!("qtable_r{}.csv", r.repeat)), spec, r)?;
    }
    let r0 = &repeats[0];
    trajectory_csv(out, &dir.join("trajectory_test_r0.csv"), &r0.first_test)?;
    trajectory_csv(
        out,
        &dir.join("trajectory_untrained_r0.csv"),
        &r0.first_train,
    )?;
    if !reference.baseline_trajectory.is_empty() {
        trajectory_csv(
            out,
            &dir.join("trajectory_baseline.csv"),
            &reference.baseline_trajectory,
        )?;
    }
    if !reference.competing_trajectory.is_empty() {
        trajectory_csv(
            out,
            &dir.join("trajectory_competing.csv"),
            &reference.competing_trajectory,
        )?;
    }
    // Training curve: the average and each repeat.
    let w = spec.train.smoothing_window.max(1);
    let offset = if r0.train_metric.len() >= w {
        w
    } else {
        r0.train_metric.len()
    };
    let xy = |c: &[f64]| -> Vec<(f64, f64)> {
        c.iter()
            .enumerate()
            .map(|(i, &y)| ((i + offset) as f64, y))
            .collect()
    };
    let mut series: Vec<(String, Vec<(f64, f64)>)> =
        vec![("mean over repeats".into(), xy(&summary.training_curve))];
    for (i, c) in curves.iter().enumerate() {
        series.push((format!("repeat {i}"), xy(c)));
    }
    let mut hlines = Vec::new();
    if let Some(c) = &summary.competing {
        hlines.push((
            format!(
                "best constant {label} = {} (test median)",
                fmt_action(&c.best_action)
            ),
            c.test.median,
        ));
    }
    if let Some(b) = &summary.baseline {
        hlines.push(("baseline (test median)".to_string(), b.median));
    }
    plot::lines(
        out,
        &dir.join("training_curve"),
        &format!("Training: episode {metric}, moving average of {w}"),
        "training episode",
        metric,
        &series,
        &hlines,
    )?;
    // Episode length over training (mean over repeats, smoothed).
    let steps_curve = moving_average(&summary.mean_train_steps, w);
    plot::lines(
        out,
        &dir.join("episode_length"),
        &format!("Training: episode length (steps), mean over repeats, moving average of {w}"),
        "training episode",
        "steps",
        &[("mean over repeats".into(), xy(&steps_curve))],
        &[],
    )?;
    // System behaviour before and after training.
    let mut panels: Vec<(String, &Trajectory, f64)> = Vec::new();
    if !reference.baseline_trajectory.is_empty() {
        panels.push((
            "baseline action, test episode 0".into(),
            &reference.baseline_trajectory,
            reference
                .baseline_test_metric
                .as_ref()
                .and_then(|m| m.first().copied())
                .unwrap_or(f64::NAN),
        ));
    }
    panels.push((
        "untrained agent (training episode 0, repeat 0)".into(),
        &r0.first_train,
        r0.train_metric.first().copied().unwrap_or(f64::NAN),
    ));
    panels.push((
        "trained agent (test episode 0, repeat 0)".into(),
        &r0.first_test,
        r0.test_metric.first().copied().unwrap_or(f64::NAN),
    ));
    plot::behaviour(out, &dir.join("behaviour"), &panels, &plotted(spec), metric)?;
    // Box plot of the test metric.
    let mut groups = vec![(
        "Q-learning".to_string(),
        repeats
            .iter()
            .flat_map(|r| r.test_metric.iter().copied())
            .collect::<Vec<_>>(),
    )];
    if let Some(c) = &summary.competing {
        groups.push((
            format!("best constant {label} = {}", fmt_action(&c.best_action)),
            reference.competing_test_metric.clone(),
        ));
    }
    if let Some(b) = &reference.baseline_test_metric {
        groups.push(("baseline".into(), b.clone()));
    }
    plot::boxplot(
        out,
        &dir.join(format!("test_{}_boxplot", encode(metric))),
        &format!("Test episodes: {metric}"),
        &episodes_ylabel(spec),
        &groups,
    )?;
    output::write_json(out, &dir.join("summary.json"), summary)
}

use crate::stats::moving_average;
