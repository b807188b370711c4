//! `report.md`: our numbers beside the paper's, figures, verdicts, the
//! differences of our reconstruction, wall times and the configuration.

use std::fmt::Write;

use crate::figures::{rpl_label, Figures};
use crate::paper_reference as paper;
use crate::plan::{Plan, MAIN_QL_DIR};
use crate::verdict::{upper_outliers, COMPARABLE_RATIO, SAME_MEDIAN_FRACTION, SEVERAL_TIMES};
use crate::{ConstantResult, ReproduceSummary, TrainResult};

/// A number as the report prints it: 4 decimals, scientific below 1e-3.
pub(crate) fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.is_finite() && (1e-3..1e4).contains(&x.abs()) {
        format!("{x:.4}")
    } else {
        format!("{x:.3e}")
    }
}

fn secs(x: f64) -> String {
    format!("{x:.2}")
}

struct Md(String);

impl Md {
    fn line(&mut self, s: impl AsRef<str>) {
        self.0.push_str(s.as_ref());
        self.0.push('\n');
    }
    fn blank(&mut self) {
        self.0.push('\n');
    }
    fn row<S: AsRef<str>>(&mut self, cells: &[S]) {
        let mut s = String::from("|");
        for c in cells {
            let _ = write!(s, " {} |", c.as_ref().replace('|', "/"));
        }
        self.line(s);
    }
    fn table<S: AsRef<str>>(&mut self, header: &[S]) {
        self.row(header);
        self.line(format!("|{}", "---|".repeat(header.len())));
    }
    fn figure(&mut self, caption: &str, stem: &str) {
        self.line(format!(
            "![{caption}]({stem}.png)  \n*{caption}* ([SVG]({stem}.svg))"
        ));
        self.blank();
    }
}

fn k_label(k: Option<f64>) -> String {
    k.map_or_else(|| "baseline (k = 0)".to_string(), |k| format!("{k}"))
}

fn main_run(s: &ReproduceSummary) -> &TrainResult {
    s.qlearning
        .iter()
        .find(|r| r.dir == MAIN_QL_DIR)
        .unwrap_or(&s.qlearning[0])
}

fn constant_stats(c: &ConstantResult, k: Option<f64>) -> Option<agent::Stats> {
    match k {
        None => Some(c.baseline),
        Some(k) => c.k(k).copied(),
    }
}

fn nan_stats() -> agent::Stats {
    agent::Stats::of(&[])
}

pub(crate) fn render(s: &ReproduceSummary, plan: &Plan, plan_toml: &str, figs: &Figures) -> String {
    let mut m = Md(String::new());
    let sc = plan.scale;
    m.line("# Reproduction report: Q-learning voltage control of 20 TCLs");
    m.blank();
    m.line(format!(
        "Reproduces the experiments of {} with tclrl. Every number under \"ours\" was computed \
         by this run; every number under \"paper\" is typed in from the paper (Tables 1, 2, 4; \
         `crates/paper/src/paper_reference.rs`).",
        paper::CITATION
    ));
    m.blank();
    if s.quick {
        m.line(
            "> **Quick mode.** The same experiments as the full reproduction, with far fewer \
             episodes and repeats: a smoke test of the pipeline. The numbers are noisy and the \
             verdicts below are not meaningful at this size; run without `--quick` for the \
             reproduction.",
        );
        m.blank();
    }
    m.line("## What was run");
    m.blank();
    m.line(format!("- Backend: **{}**", s.backend));
    m.line(format!("- Master seed: {} (every episode's seed is derived from it; same seed, same numbers for any thread count)", s.seed));
    m.line(format!(
        "- Mode: **{}**: Q-learning {} repeats x ({} training + {} greedy test episodes), longer training {} episodes, {} episodes per constant k (stochastic) and {} fresh episodes for the best k, QL historical data from {} episodes, training curves smoothed over {} episodes",
        if s.quick { "quick" } else { "full (the paper's episode counts)" },
        sc.repeats,
        sc.train_episodes,
        sc.test_episodes,
        sc.long_train_episodes,
        sc.constant_episodes,
        sc.constant_episodes,
        sc.history_episodes,
        sc.smoothing_window
    ));
    m.line(format!(
        "- Threads: {} | machine: {} cores, {}",
        if s.threads == 0 {
            "one per core".to_string()
        } else {
            s.threads.to_string()
        },
        s.machine.nproc,
        s.machine.cpu_model
    ));
    let episodes: usize = s.experiments.iter().map(|e| e.episodes).sum();
    m.line(format!(
        "- Total wall time: **{} s** for {} simulated episodes (per experiment: see [Wall time](#wall-time))",
        secs(s.total_wall_time_s),
        episodes
    ));
    m.line("- Outputs: one subdirectory per experiment with the agent's files (`config.toml`, `episodes.csv`, `summary.json`, trajectories, Q tables, figures); `plan.toml` and `summary.json` here; the full configuration is in the [appendix](#configuration).");
    m.blank();

    verdict_section(&mut m, s);
    table1(&mut m, s);
    table2(&mut m, s);
    qlearning(&mut m, s, plan);
    rpl(&mut m, s, figs);
    skip(&mut m, s, figs);
    generalisation(&mut m, s, figs);
    table4(&mut m, s, figs, plan);
    wall_time(&mut m, s);
    differences(&mut m, s);

    m.line("## Configuration");
    m.blank();
    m.line("The fully resolved configuration of every experiment (also in `plan.toml`; each experiment's directory holds its own `config.toml`).");
    m.blank();
    m.line("<details><summary>plan.toml</summary>");
    m.blank();
    m.line("```toml");
    m.line(plan_toml.trim_end());
    m.line("```");
    m.blank();
    m.line("</details>");
    m.0
}

fn verdict_section(m: &mut Md, s: &ReproduceSummary) {
    m.line("## Verdicts");
    m.blank();
    m.line("The paper's qualitative findings, checked against our numbers (computed, not typed in). \"Comparable\" means a ratio of medians of at most 1.2: our threshold, the paper does not quantify it.");
    m.blank();
    m.table(&["Finding", "Paper", "Ours", "Holds in our data"]);
    for v in &s.verdicts {
        m.row(&[
            v.finding.as_str(),
            v.paper.as_str(),
            v.ours.as_str(),
            if v.holds { "yes" } else { "no" },
        ]);
    }
    m.blank();
}

fn table1(m: &mut Md, s: &ReproduceSummary) {
    m.line("## Table 1: constant control, deterministic initialisation (MSE)");
    m.blank();
    m.line(
        "All TCLs with `u = 0`, so every episode is the same: one episode per k. Window 0-200 s.",
    );
    m.blank();
    let mut header = vec!["k".to_string()];
    for c in &s.table1 {
        header.push(format!("{} (ours)", c.title));
        header.push(format!("{} (paper)", c.title));
    }
    m.table(&header);
    for row in paper::TABLE1 {
        let refs = [row.const_1s, row.const_5s, row.step_1s, row.step_5s];
        let mut cells = vec![k_label(row.k)];
        for (c, p) in s.table1.iter().zip(refs) {
            let ours = constant_stats(c, row.k).unwrap_or_else(nan_stats);
            cells.push(num(ours.median));
            cells.push(num(p));
        }
        m.row(&cells);
    }
    m.blank();
    let best: Vec<String> = s
        .table1
        .iter()
        .map(|c| format!("{}: k = {}", c.title, c.best_k))
        .collect();
    m.line(format!(
        "Best constant k, ours: {}. Paper: k = {} in every case (k = 1 ties at constant RPL).",
        best.join("; "),
        paper::TABLE1_BEST_K
    ));
    m.blank();
    if let Some(c) = s.table1.first() {
        m.figure(
            "Deterministic, constant RPL 1.2, 1 s: system behaviour under constant k (first four gains)",
            &format!("{}/sweep/behaviour", c.dir),
        );
        m.figure(
            "Deterministic, constant RPL 1.2, 1 s: no control",
            &format!("{}/baseline/behaviour", c.dir),
        );
    }
}

fn table2(m: &mut Md, s: &ReproduceSummary) {
    let c = &s.table2;
    let n = c.baseline.n;
    m.line(format!(
        "## Table 2: constant control, stochastic initialisation (RPL 1.2, 1 s, {n} episodes)"
    ));
    m.blank();
    m.line("Every k is measured on the same episodes (same `u` draws). Standard deviations are population values (ddof = 0).");
    m.blank();
    m.table(&[
        "k",
        "median (ours)",
        "median (paper)",
        "mean (ours)",
        "mean (paper)",
        "std (ours)",
        "std (paper)",
    ]);
    for (k, p) in paper::TABLE2 {
        let ours = constant_stats(c, k).unwrap_or_else(nan_stats);
        let mut label = k_label(k);
        if k == Some(c.best_k) {
            label.push_str(" (our best)");
        }
        m.row(&[
            label,
            num(ours.median),
            num(p.median),
            num(ours.mean),
            num(p.mean),
            num(ours.std),
            num(p.std),
        ]);
    }
    m.blank();
    if let Some(f) = c.best_fresh {
        m.line(format!(
            "Competing approach: our best k = {} (paper: {}), selected by median on these episodes, re-measured on {} fresh episodes: median {}, mean {}, std {} (the minimum over noisy medians is biased low, hence the fresh set).",
            c.best_k,
            paper::TABLE2_BEST_K,
            f.n,
            num(f.median),
            num(f.mean),
            num(f.std)
        ));
        m.blank();
    }
    m.line("The paper prints the k = 2 median as 0.444, inconsistent with its mean 0.0447 and std 0.0098; almost certainly a typo for 0.0444. We show the printed value.");
    m.blank();
    m.figure(
        "Stochastic, RPL 1.2, 1 s: episode MSE per constant k",
        &format!("{}/sweep/mse_by_k", c.dir),
    );
}

fn qlearning(m: &mut Md, s: &ReproduceSummary, plan: &Plan) {
    m.line("## Q-learning runs (Table 3 settings)");
    m.blank();
    let q = plan
        .qlearning
        .first()
        .map(|r| r.config.qlearning.clone())
        .unwrap_or_default();
    let actions = plan
        .qlearning
        .first()
        .map(|r| format!("{:?}", r.config.env.actions))
        .unwrap_or_default();
    m.line(format!(
        "Hyperparameters (paper's Table 3): learning rate {}, discount {}, exploration rate {} decayed by {} per learning step, actions k in {actions}, reward -1000 (APL - RPL)^2, state = APL bin (100 equal-width bins on [0.1, 1.7]; plus the RPL level for the step profile). Each run: the best constant k is chosen on its own selection episodes, then it, no control and every repeat's greedy agent are measured on the same test episodes. Ratio = QL test median / best constant k test median.",
        q.learning_rate, q.discount, q.exploration_rate, q.exploration_decay
    ));
    m.blank();
    m.line("The paper gives these only as figures (training curves, box plots); its Table 4 row 1 (median 0.0123, mean 0.0132, std 0.0034) is the stochastic RPL 1.2, 1 s case.");
    m.blank();
    m.table(&[
        "experiment",
        "directory",
        "training episodes",
        "repeats",
        "QL median",
        "QL mean",
        "QL std",
        "best k",
        "best k median",
        "no control median",
        "ratio",
    ]);
    for r in &s.qlearning {
        m.row(&[
            r.title.clone(),
            format!("`{}`", r.dir),
            r.train_episodes.to_string(),
            r.repeats.to_string(),
            num(r.ql.median),
            num(r.ql.mean),
            num(r.ql.std),
            format!("{}", r.best_k),
            num(r.competing.median),
            num(r.baseline.median),
            format!("{:.3}", r.ratio),
        ]);
    }
    m.blank();
    let main = main_run(s);
    m.figure(
        "Training curves, deterministic case (1 s and 5 s, 100 and 200 episodes)",
        "figures/training_deterministic",
    );
    m.figure(
        "Training curves, stochastic case",
        "figures/training_stochastic",
    );
    m.figure(
        "System behaviour before (no control; untrained agent) and after training (stochastic, RPL 1.2, 1 s)",
        &format!("{}/behaviour", main.files_dir),
    );
    m.figure(
        "Test MSE: Q-learning vs the best constant k vs no control (stochastic, RPL 1.2, 1 s)",
        &format!("{}/test_mse_boxplot", main.files_dir),
    );
    if let Some(step) = s
        .qlearning
        .iter()
        .find(|r| r.dir == "ql/stoch_step_1s_long")
    {
        m.figure(
            "Test MSE, step down 1.4 -> 1.1, 200 training episodes",
            &format!("{}/test_mse_boxplot", step.files_dir),
        );
    }
    m.line("Per-run figures: ");
    for r in &s.qlearning {
        m.line(format!(
            "- {}: [training curve]({d}/training_curve.png), [behaviour]({d}/behaviour.png), [test box plot]({d}/test_mse_boxplot.png)",
            r.title,
            d = r.files_dir
        ));
    }
    m.blank();
}

fn rpl(m: &mut Md, s: &ReproduceSummary, figs: &Figures) {
    m.line("## Dependence on the RPL (stochastic, 1 s)");
    m.blank();
    m.line(format!(
        "Paper: {} Our numbers:",
        paper::CLAIM_RPL_DEPENDENCE
    ));
    m.blank();
    m.table(&[
        "RPL",
        "QL median",
        "QL mean",
        "best k",
        "best k median",
        "best k mean",
        "no control median",
        "ratio",
    ]);
    for r in &s.rpl_dependence {
        m.row(&[
            rpl_label(r),
            num(r.ql.median),
            num(r.ql.mean),
            format!("{}", r.best_k),
            num(r.competing.median),
            num(r.competing.mean),
            num(r.baseline.median),
            format!("{:.3}", r.ratio),
        ]);
    }
    m.blank();
    if let Some(r) = s.rpl_dependence.iter().find(|r| r.reused_from.is_some()) {
        m.line(format!(
            "RPL {} is the same configuration as `{}` and reuses its results.",
            rpl_label(r),
            r.reused_from.as_deref().unwrap_or_default()
        ));
        m.blank();
    }
    m.figure(
        "Test MSE per constant RPL: Q-learning and the best constant k",
        &figs.rpl_boxplot,
    );
    m.figure("Median test MSE vs RPL", &figs.rpl_medians);
}

fn skip(m: &mut Md, s: &ReproduceSummary, figs: &Figures) {
    m.line("## Skipping the transition (window 175-375 s)");
    m.blank();
    m.line(format!(
        "Paper: {} The feeder is simulated with k = 0 from 0 to 175 s before each episode.",
        paper::CLAIM_SKIP_TRANSITION
    ));
    m.blank();
    m.table(&[
        "window",
        "QL median",
        "QL mean",
        "QL std",
        "QL max",
        "QL outliers (> Q3 + 1.5 IQR)",
        "best k",
        "best k median",
        "best k mean",
        "ratio",
    ]);
    for (label, r) in [
        ("0-200 s (`ql/stoch_1s`)", main_run(s)),
        ("175-375 s (`skip_transition`)", &s.skip_transition),
    ] {
        m.row(&[
            label.to_string(),
            num(r.ql.median),
            num(r.ql.mean),
            num(r.ql.std),
            num(r.ql.max),
            upper_outliers(&r.ql_test_mse).to_string(),
            format!("{}", r.best_k),
            num(r.competing.median),
            num(r.competing.mean),
            format!("{:.3}", r.ratio),
        ]);
    }
    m.blank();
    m.figure(
        "Test MSE with and without the transition",
        &figs.skip_transition,
    );
}

fn generalisation(m: &mut Md, s: &ReproduceSummary, figs: &Figures) {
    let g = &s.generalisation;
    let o = &s.generalisation_test_window;
    m.line("## Generalisation (train on 175-375 s, test on 175-575 s)");
    m.blank();
    m.line(format!(
        "Paper: {} We use the constant RPL 1.2, 1 s case (the paper's text does not say which RPL profile this experiment used).",
        paper::CLAIM_GENERALISATION
    ));
    m.blank();
    m.table(&["approach", "median", "mean", "std"]);
    m.row(&[
        "QL trained on 175-375 s, tested on 175-575 s".to_string(),
        num(g.ql.median),
        num(g.ql.mean),
        num(g.ql.std),
    ]);
    m.row(&[
        format!("k = {} (chosen on 175-375 s), same test episodes", g.best_k),
        num(g.competing.median),
        num(g.competing.mean),
        num(g.competing.std),
    ]);
    m.row(&[
        "no control, same test episodes".to_string(),
        num(g.baseline.median),
        num(g.baseline.mean),
        num(g.baseline.std),
    ]);
    let fresh = o.best_fresh.unwrap_or_else(nan_stats);
    m.row(&[
        format!(
            "k = {} (best on 175-575 s itself; its own fresh episodes)",
            o.best_k
        ),
        num(fresh.median),
        num(fresh.mean),
        num(fresh.std),
    ]);
    m.row(&[
        "for reference: QL trained and tested on 175-375 s".to_string(),
        num(s.skip_transition.ql.median),
        num(s.skip_transition.ql.mean),
        num(s.skip_transition.ql.std),
    ]);
    m.blank();
    m.line(format!(
        "Ratio QL / constant k chosen on the training window, on the test window: {:.3} (on the training window itself, `skip_transition`: {:.3}). The k optimal on the test window is {}{}.",
        g.ratio,
        s.skip_transition.ratio,
        o.best_k,
        if o.best_k == g.best_k {
            ", the same as the one chosen on the training window"
        } else {
            ", not the one chosen on the training window"
        }
    ));
    m.blank();
    m.figure("Test window 175-575 s", &figs.generalisation);
}

fn table4(m: &mut Md, s: &ReproduceSummary, figs: &Figures, plan: &Plan) {
    m.line("## Table 4: discretization strategies (stochastic, RPL 1.2, 1 s)");
    m.blank();
    m.line(format!(
        "Paper: {} HB = Freedman-Diaconis histogram binning, CA HD = APL history of the competing approach (best constant k's selection episodes), QL HD = the first {} Q-learning episodes under the default binning (paper: 32).",
        paper::CLAIM_TABLE4,
        plan.scale.history_episodes
    ));
    m.blank();
    m.table(&[
        "n",
        "strategy",
        "states",
        "median (ours)",
        "median (paper)",
        "mean (ours)",
        "mean (paper)",
        "std (ours)",
        "std (paper)",
        "ratio to best k",
    ]);
    for (i, (r, (name, p))) in s.table4.iter().zip(paper::TABLE4).enumerate() {
        let name = match &r.reused_from {
            Some(d) => format!("{name} (same run as `{d}`)"),
            None => name.to_string(),
        };
        m.row(&[
            (i + 1).to_string(),
            name,
            r.n_states.to_string(),
            num(r.ql.median),
            num(p.median),
            num(r.ql.mean),
            num(p.mean),
            num(r.ql.std),
            num(p.std),
            format!("{:.3}", r.ratio),
        ]);
    }
    m.blank();
    if let Some(r) = s.table4.first() {
        m.line(format!(
            "Best constant k on the same test episodes: k = {}, median {}.",
            r.best_k,
            num(r.competing.median)
        ));
        m.blank();
    }
    m.figure("Table 4 strategies: Q-learning test MSE", &figs.table4);
}

fn wall_time(m: &mut Md, s: &ReproduceSummary) {
    m.line("## Wall time");
    m.blank();
    m.table(&["experiment", "wall time, s", "episodes"]);
    for e in &s.experiments {
        let label = match &e.reused_from {
            Some(d) => format!("`{}` (reused `{d}`)", e.dir),
            None => format!("`{}`", e.dir),
        };
        m.row(&[label, secs(e.wall_time_s), e.episodes.to_string()]);
    }
    let episodes: usize = s.experiments.iter().map(|e| e.episodes).sum();
    m.row(&[
        "total (including figures and report)".to_string(),
        secs(s.total_wall_time_s),
        episodes.to_string(),
    ]);
    m.blank();
    let main = main_run(s);
    m.line(format!(
        "The paper's run times ({}): one Q-learning experiment (5 repeats of training + testing) about {} h, the optimal-constant-control experiment (8 gains) about {} h. Ours on {} ({}): `{}` {} s ({} repeats), `{}` {} s.",
        paper::MACHINE,
        paper::RUNTIME_QL_EXPERIMENT_H,
        paper::RUNTIME_CONSTANT_CONTROL_H,
        s.backend,
        if s.quick { "quick mode, fewer episodes" } else { "same episode counts" },
        main.dir,
        secs(main.wall_time_s),
        main.repeats,
        s.table2.dir,
        secs(s.table2.wall_time_s)
    ));
    m.blank();
}

fn differences(m: &mut Md, s: &ReproduceSummary) {
    m.line("## Where our reconstruction differs from the paper");
    m.blank();
    let main = main_run(s);
    let items = [
        "**The model.** The paper's Modelica model was never published. We implement its published TCL equations and switching rule (`docs/model.md`, section 1), but the voltage controller (tap changer + proportional controller with one coefficient k) is our reconstruction: `v_set = clamp(1 + k (P_ref - P_total), 0.9, 1.1)`, `T_v dv/dt = v_set - v` with `T_v = 0.5 s`. Absolute MSEs therefore differ from the paper's; the comparisons between approaches are what can be reproduced.".to_string(),
        "**Initial temperatures** are our choice (the paper gives none): within each group of ten TCLs (1-10 on, 11-20 off) evenly spread over the dead band. The deterministic case is a single realisation, so Table 1 depends strongly on this choice.".to_string(),
        "**Termination.** The paper's environment ends an episode with reward -1000 when APL > RPL + 1. We apply that only to learning episodes (`Termination::TrainingOnly`); evaluation episodes (baseline, constant k, greedy test) run the whole window so that their MSE covers the whole interval; otherwise the uncontrolled deterministic feeder would stop at about 37 s.".to_string(),
        "**Competing approach.** The best constant k is selected by median MSE on one set of episodes and measured on a fresh set (the test episodes of the Q-learning run, shared with the agent and no control, so comparisons are paired). The paper selected and reported on the same episodes, which biases the competing approach low.".to_string(),
        "**Exploration.** ModelicaGym's QLearner never drew the last action (k = 7) at random (`randint(0, n - 1)` excludes the upper bound); we draw uniformly from all actions. Ties in argmax are broken at random.".to_string(),
        "**Historical data.** CA HD = the APL samples of the best k's selection episodes; QL HD = the APL samples of the first Q-learning episodes under the default binning, collected per repeat before a fresh agent is trained on the derived bins.".to_string(),
        "**Generalisation** uses constant RPL 1.2; the paper's text does not say which profile it used there.".to_string(),
        format!("**Verdict thresholds** are ours: \"comparable\" = ratio of medians <= {COMPARABLE_RATIO}; \"several times better\" = ratio >= {SEVERAL_TIMES}; \"not much change\" = medians within {:.0} %; outliers = Tukey's Q3 + 1.5 IQR.", SAME_MEDIAN_FRACTION * 100.0),
        format!(
            "**Result in one line:** on our model the trained controller reaches {} times the best constant k's median (k = {}) in the main case, against about {:.2} in the paper.",
            format_args!("{:.3}", main.ratio),
            main.best_k,
            paper::TABLE4[0].1.median / paper::TABLE2[8].1.median
        ),
    ];
    for i in items {
        m.line(format!("- {i}"));
    }
    m.blank();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_with_four_decimals_or_scientific() {
        assert_eq!(num(0.08061), "0.0806");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(2.5e-5), "2.500e-5");
        assert!(num(2.5e-5).parse::<f64>().is_ok());
        assert_eq!(num(f64::NAN), "NaN");
    }
}
