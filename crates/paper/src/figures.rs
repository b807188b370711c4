//! Figures that span several experiments (each experiment's own figures
//! are the agent crate's, in its subdirectory). SVG + PNG in `figures/`.

use std::path::Path;

use agent::output::Outputs;
use agent::plot;

use crate::{PaperError, ReproduceSummary, TrainResult};

/// Relative stems (without extension) of the cross-experiment figures.
#[derive(Debug, Clone)]
pub(crate) struct Figures {
    pub training_deterministic: String,
    pub training_stochastic: String,
    pub rpl_boxplot: String,
    pub rpl_medians: String,
    pub skip_transition: String,
    pub generalisation: String,
    pub table4: String,
}

fn curve(r: &TrainResult) -> Vec<(f64, f64)> {
    let offset = r.smoothing_window.min(r.train_episodes);
    r.training_curve
        .iter()
        .enumerate()
        .map(|(i, &y)| ((i + offset) as f64, y))
        .collect()
}

/// Draw the figures into `out` (the top run directory `files` writes,
/// which creates `figures/`).
pub(crate) fn draw(
    files: &dyn Outputs,
    out: &Path,
    s: &ReproduceSummary,
) -> Result<Figures, PaperError> {
    let figs = Figures {
        training_deterministic: "figures/training_deterministic".into(),
        training_stochastic: "figures/training_stochastic".into(),
        rpl_boxplot: "figures/rpl_dependence_boxplot".into(),
        rpl_medians: "figures/rpl_dependence_medians".into(),
        skip_transition: "figures/skip_transition_boxplot".into(),
        generalisation: "figures/generalisation_boxplot".into(),
        table4: "figures/table4_boxplot".into(),
    };
    let stem = |rel: &str| out.join(rel);

    for (rel, det, title) in [
        (&figs.training_deterministic, true, "deterministic"),
        (&figs.training_stochastic, false, "stochastic"),
    ] {
        let runs: Vec<&TrainResult> = s
            .qlearning
            .iter()
            .filter(|r| r.dir.starts_with("ql/det") == det)
            .collect();
        let series: Vec<(String, Vec<(f64, f64)>)> =
            runs.iter().map(|r| (r.title.clone(), curve(r))).collect();
        let hlines: Vec<(String, f64)> = runs
            .iter()
            .take(1)
            .flat_map(|r| {
                [
                    (
                        format!("best constant k = {} (test median)", r.best_k),
                        r.competing.median,
                    ),
                    ("no control (test median)".to_string(), r.baseline.median),
                ]
            })
            .collect();
        let w = runs.first().map_or(0, |r| r.smoothing_window);
        plot::lines(
            files,
            &stem(rel),
            &format!("Training, {title} case (moving average of {w}, mean over repeats)"),
            "training episode",
            "MSE",
            &series,
            &hlines,
        )?;
    }

    // RPL dependence: QL and the best constant k per RPL.
    let mut groups = Vec::new();
    for r in &s.rpl_dependence {
        let rpl = rpl_label(r);
        groups.push((format!("QL, RPL {rpl}"), r.ql_test_mse.clone()));
        groups.push((
            format!("k = {}, RPL {rpl}", r.best_k),
            r.competing_test_mse.clone(),
        ));
    }
    plot::boxplot(
        files,
        &stem(&figs.rpl_boxplot),
        "Test MSE vs constant RPL: Q-learning and the best constant k",
        "episode MSE",
        &groups,
    )?;
    let xs: Vec<f64> = s
        .rpl_dependence
        .iter()
        .map(|r| rpl_label(r).parse().unwrap_or(f64::NAN))
        .collect();
    let line = |name: &str, f: &dyn Fn(&TrainResult) -> f64| {
        (
            name.to_string(),
            xs.iter()
                .zip(&s.rpl_dependence)
                .map(|(&x, r)| (x, f(r)))
                .collect::<Vec<_>>(),
        )
    };
    plot::lines(
        files,
        &stem(&figs.rpl_medians),
        "Median test MSE vs constant RPL",
        "RPL, p.u.",
        "median MSE",
        &[
            line("Q-learning", &|r| r.ql.median),
            line("best constant k", &|r| r.competing.median),
            line("no control", &|r| r.baseline.median),
        ],
        &[],
    )?;

    // Skipping the transition: 0-200 s against 175-375 s.
    let main = s
        .qlearning
        .iter()
        .find(|r| r.dir == crate::plan::MAIN_QL_DIR)
        .unwrap_or(&s.qlearning[0]);
    let k = &s.skip_transition;
    plot::boxplot(
        files,
        &stem(&figs.skip_transition),
        "Test MSE with and without the transition (RPL 1.2, 1 s)",
        "episode MSE",
        &[
            ("QL, 0-200 s".into(), main.ql_test_mse.clone()),
            (
                format!("k = {}, 0-200 s", main.best_k),
                main.competing_test_mse.clone(),
            ),
            ("QL, 175-375 s".into(), k.ql_test_mse.clone()),
            (
                format!("k = {}, 175-375 s", k.best_k),
                k.competing_test_mse.clone(),
            ),
        ],
    )?;

    // Generalisation: everything measured on the test window.
    let g = &s.generalisation;
    let oracle = &s.generalisation_test_window;
    let mut groups = vec![
        ("QL (trained 175-375)".to_string(), g.ql_test_mse.clone()),
        (
            format!("k = {} (train window)", g.best_k),
            g.competing_test_mse.clone(),
        ),
        ("no control".to_string(), g.baseline_test_mse.clone()),
    ];
    if let Some(fresh) = oracle_fresh(out, oracle)? {
        groups.push((format!("k = {} (test-window best)", oracle.best_k), fresh));
    }
    plot::boxplot(
        files,
        &stem(&figs.generalisation),
        "Test window 175-575 s: test MSE",
        "episode MSE",
        &groups,
    )?;

    // Table 4: every strategy's QL test MSE, and the competing approach.
    let mut groups: Vec<(String, Vec<f64>)> = s
        .table4
        .iter()
        .enumerate()
        .map(|(i, r)| (format!("row {}", i + 1), r.ql_test_mse.clone()))
        .collect();
    if let Some(r) = s.table4.first() {
        groups.push((format!("k = {}", r.best_k), r.competing_test_mse.clone()));
    }
    plot::boxplot(
        files,
        &stem(&figs.table4),
        "Table 4 strategies: Q-learning test MSE",
        "episode MSE",
        &groups,
    )?;
    Ok(figs)
}

/// The fresh-episode MSEs of the test-window sweep's best k.
fn oracle_fresh(out: &Path, c: &crate::ConstantResult) -> Result<Option<Vec<f64>>, PaperError> {
    let path = out.join(&c.dir).join("sweep").join("episodes.csv");
    let recs: Vec<agent::EpisodeRecord> = agent::output::read_csv(&path)?;
    let xs: Vec<f64> = recs
        .iter()
        .filter(|r| r.phase == "evaluate")
        .map(|r| r.mse)
        .collect();
    Ok((!xs.is_empty()).then_some(xs))
}

/// "1.05" from `rpl/rpl_105`.
pub(crate) fn rpl_label(r: &TrainResult) -> String {
    r.dir
        .rsplit('_')
        .next()
        .and_then(|d| d.parse::<f64>().ok())
        .map_or_else(|| r.dir.clone(), |x| format!("{:.2}", x / 100.0))
}
