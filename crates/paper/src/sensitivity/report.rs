//! `sensitivity.md`: the section "How much our choices matter", its figure
//! and its completeness check.

use std::fmt::Write;
use std::path::Path;

use agent::plot;

use super::{
    paper_table2_median, SensitivitySummary, VariantResult, FINDINGS, N_VARIANTS, PAPER_FINDINGS,
};
use crate::check::{check_tables, TableSpec};
use crate::paper_reference as paper;
use crate::report::num;
use crate::PaperError;

/// Relative stems (without extension) of the figures: one-at-a-time
/// variants, combinations.
const FIGURES: [&str; 2] = [
    "figures/table2_median_vs_k_single",
    "figures/table2_median_vs_k_combined",
];

/// A Table 2 curve with median(k = 0.5) / median(k = 7) below this is
/// called flat (its best k is noise).
const FLAT_TREND: f64 = 1.1;

/// Heading of the variants table.
pub const VARIANTS_HEADING: &str = "Variants";

/// The tables a complete `sensitivity.md` has (one row per variant; the
/// rows are checked against the number of variants too).
pub const SENSITIVITY_TABLES: &[TableSpec] = &[
    TableSpec {
        heading: VARIANTS_HEADING,
        min_rows: N_VARIANTS + 1,
        label_cols: 2,
    },
    TableSpec {
        heading: "Table 2 medians per variant",
        min_rows: N_VARIANTS + 1,
        label_cols: 1,
    },
    TableSpec {
        heading: "Findings per variant",
        min_rows: N_VARIANTS + 1,
        label_cols: usize::MAX,
    },
    TableSpec {
        heading: "Findings under every variant",
        min_rows: FINDINGS.len(),
        label_cols: usize::MAX,
    },
];

/// Check `sensitivity.md`: the tables above complete and filled, and the
/// figure linked.
pub fn check_sensitivity_report(markdown: &str) -> Result<(), Vec<String>> {
    let mut problems = check_tables(markdown, SENSITIVITY_TABLES)
        .err()
        .unwrap_or_default();
    if !markdown.contains("## How much our choices matter") {
        problems.push("missing the section \"How much our choices matter\"".into());
    }
    for figure in FIGURES {
        if !markdown.contains(&format!("]({figure}.png)")) {
            problems.push(format!("the figure {figure}.png is not linked"));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

/// The figures: Table 2 median MSE against k beside the paper's, for the
/// one-at-a-time variants and for the combinations (with the defaults).
/// Returns the two relative stems.
pub(super) fn draw_figures(out: &Path, s: &SensitivitySummary) -> Result<[String; 2], PaperError> {
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| agent::AgentError::Io {
        path: dir.display().to_string(),
        source: e,
    })?;
    let paper_line = (
        "paper (k = 2: 0.0444 for the printed 0.444)".to_string(),
        paper::CONSTANT_KS
            .iter()
            .map(|&k| (k, paper_table2_median(Some(k))))
            .collect::<Vec<_>>(),
    );
    let line = |v: &VariantResult| {
        (
            v.variant.id.clone(),
            v.table2
                .per_k
                .iter()
                .map(|k| (k.k, k.stats.median))
                .collect::<Vec<_>>(),
        )
    };
    for (stem, combined, what) in [
        (FIGURES[0], false, "one choice at a time"),
        (FIGURES[1], true, "combinations, and the defaults"),
    ] {
        let mut series = vec![paper_line.clone()];
        series.extend(
            s.variants
                .iter()
                .enumerate()
                .filter(|(i, v)| v.variant.combination == combined || (combined && *i == 0))
                .map(|(_, v)| line(v)),
        );
        plot::lines(
            &agent::output::Files,
            &out.join(stem),
            &format!("Table 2 (stochastic, RPL 1.2, 1 s): median MSE vs k, {what}"),
            "k",
            "median MSE",
            &series,
            &[],
        )?;
    }
    Ok(FIGURES.map(String::from))
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

fn ids(vs: &[&VariantResult]) -> String {
    vs.iter()
        .map(|v| format!("`{}`", v.variant.id))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The markdown of `sensitivity.md`.
pub(super) fn render(s: &SensitivitySummary, figures: &[String; 2]) -> String {
    let mut md = String::new();
    let w = &mut md;
    let _ = writeln!(
        w,
        "# Sensitivity of the reproduction to our modelling choices\n"
    );
    let _ = writeln!(
        w,
        "Backend **{}**, seed {}, {} thread(s), {} ({} cores); total wall time {:.1} s.{}\n",
        s.backend,
        s.seed,
        s.threads,
        s.machine.cpu_model,
        s.machine.nproc,
        s.total_wall_time_s,
        if s.quick {
            " **Quick mode**: the paper's experiments with far fewer episodes; the numbers are a smoke test, not a result."
        } else {
            ""
        }
    );
    let _ = writeln!(w, "## How much our choices matter\n");
    let _ = writeln!(
        w,
        "The paper never published its Modelica model, so some parts of our feeder are our \
         choices (`modelica/README.md`, \"Our choices\"). Each variant below changes one of \
         them from today's defaults (the first rows), or a few together (the last rows, marked \
         \"+\"), and re-runs, with the paper's protocol, Table 1 (deterministic, constant RPL \
         1.2, 1 s: the baseline and every constant k; with a random initial state one episode \
         per realisation, as many as Table 2), Table 2 (stochastic, RPL 1.2, 1 s, {} episodes \
         per k) and the main Q-learning case ({} repeats of {} training and {} test episodes). \
         The variants were fixed before any of them was run; nothing is tuned toward the \
         paper's numbers. The voltage limits, `T_v` and the initial states are settings of \
         both the Modelica model and the native model; so is `u` re-drawn every `T_u` s \
         (sample and hold: a tunable parameter of both), and the tap changer is the native \
         model's `tap_step`, `tap_delay` and the Modelica model `TCLGrid.TapFeeder` (each with \
         FMU <-> native parity tests); this study runs on the native backend, the faster one. \
         Random draws (the `u`s, \
         random initial states) come from the episode seeds; the `u`s of a variant are the \
         defaults' `u`s, so the variants are compared on the same realisations.\n",
        s.variants
            .first()
            .map_or(0, |v| v.table2.per_k.first().map_or(0, |k| k.stats.n)),
        s.variants.first().map_or(0, |v| v.qlearning.repeats),
        s.variants.first().map_or(0, |v| v.qlearning.train_episodes),
        s.variants
            .first()
            .map_or(0, |v| v.qlearning.ql_test_mse.len()
                / v.qlearning.repeats.max(1)),
    );
    let _ = writeln!(
        w,
        "Columns: *distance* = mean |ln(ours / paper)| of the medians over Table 1 (constant \
         RPL 1.2, 1 s; baseline and k = 0.5 ... 7) and Table 2 (baseline and every k; the \
         paper's printed 0.444 for k = 2 taken as 0.0444), 0 = the paper's numbers; *k-trend* \
         = Table 2 median(k = 0.5) / median(k = 7) (paper {:.2}); *det/sto* = deterministic / \
         stochastic baseline median (paper {:.2}); *QL/CA* = Q-learning / best constant k test \
         median in the main case (paper 0.98).\n",
        paper_table2_median(Some(0.5)) / paper_table2_median(Some(7.0)),
        paper::TABLE1[0].const_1s / paper::TABLE2[0].1.median,
    );

    // The variants table.
    let _ = writeln!(w, "### {VARIANTS_HEADING}\n");
    let _ = writeln!(
        w,
        "| variant | change | distance | k-trend | det/sto | T1 baseline | T1 best k | T1 best median | T2 baseline | T2 best k | T2 best (fresh) | QL median | QL/CA | wall s |"
    );
    let _ = writeln!(
        w,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let _ = writeln!(
        w,
        "| paper | (the paper's model) | 0 | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | 0 |",
        num(paper_table2_median(Some(0.5)) / paper_table2_median(Some(7.0))),
        num(paper::TABLE1[0].const_1s / paper::TABLE2[0].1.median),
        num(paper::TABLE1[0].const_1s),
        paper::TABLE1_BEST_K,
        num(paper::TABLE1[1].const_1s),
        num(paper::TABLE2[0].1.median),
        paper::TABLE2_BEST_K,
        num(paper::TABLE2[8].1.median),
        num(paper::TABLE4[0].1.median),
        num(paper::TABLE4[0].1.median / paper::TABLE2[8].1.median),
    );
    for v in &s.variants {
        let _ = writeln!(
            w,
            "| {}{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} |",
            if v.variant.combination { "+" } else { "" },
            v.variant.id,
            v.description,
            num(v.distance),
            num(v.k_trend),
            num(v.baseline_ratio),
            num(v.table1.baseline.median),
            v.table1.best_k,
            num(v.table1.best().map_or(f64::NAN, |b| b.median)),
            num(v.table2.baseline.median),
            v.table2.best_k,
            num(v.table2.best_fresh.map_or(f64::NAN, |b| b.median)),
            num(v.qlearning.ql.median),
            num(v.qlearning.ratio),
            v.wall_time_s,
        );
    }
    let _ = writeln!(w);

    // Table 2 medians per k.
    let _ = writeln!(w, "### Table 2 medians per variant\n");
    let [single, combined] = figures;
    let _ = writeln!(
        w,
        "Median episode MSE, stochastic, RPL 1.2, 1 s. Figures: one choice at a time \
         [{single}.png]({single}.png) ([SVG]({single}.svg)), combinations \
         [{combined}.png]({combined}.png) ([SVG]({combined}.svg)).\n\n\
         ![Table 2 median vs k, one choice at a time]({single}.png)\n\n\
         ![Table 2 median vs k, combinations]({combined}.png)\n"
    );
    let mut header = String::from("| variant | baseline |");
    let mut sep = String::from("|---|---|");
    for k in paper::CONSTANT_KS {
        let _ = write!(header, " k = {k} |");
        sep.push_str("---|");
    }
    let _ = writeln!(w, "{header}\n{sep}");
    let mut row = format!("| paper | {} |", num(paper_table2_median(None)));
    for k in paper::CONSTANT_KS {
        let _ = write!(row, " {} |", num(paper_table2_median(Some(k))));
    }
    let _ = writeln!(w, "{row}");
    for v in &s.variants {
        let mut row = format!("| {} | {} |", v.variant.id, num(v.table2.baseline.median));
        for k in paper::CONSTANT_KS {
            let _ = write!(
                row,
                " {} |",
                num(v.table2.k(k).map_or(f64::NAN, |s| s.median))
            );
        }
        let _ = writeln!(w, "{row}");
    }
    let _ = writeln!(w);

    // Findings per variant.
    let _ = writeln!(w, "### Findings per variant\n");
    let _ = writeln!(w, "Findings (F1-F{}):\n", FINDINGS.len());
    for (i, f) in FINDINGS.iter().enumerate() {
        let _ = writeln!(w, "- F{}: {f}", i + 1);
    }
    let _ = writeln!(
        w,
        "\nThresholds are the report's (1.2 for \"comparable\", 1.5 for \"several times\"). \
         *changed* lists the findings whose verdict differs from the defaults' row.\n"
    );
    let mut header = String::from("| variant |");
    let mut sep = String::from("|---|");
    for i in 0..FINDINGS.len() {
        let _ = write!(header, " F{} |", i + 1);
        sep.push_str("---|");
    }
    let _ = writeln!(w, "{header} changed |\n{sep}---|");
    let mut row = String::from("| paper |");
    for b in PAPER_FINDINGS {
        let _ = write!(row, " {} |", yes(b));
    }
    let _ = writeln!(w, "{row} (reference) |");
    for v in &s.variants {
        let mut row = format!("| {} |", v.variant.id);
        for &b in &v.findings {
            let _ = write!(row, " {} |", yes(b));
        }
        let changed = if v.variant.id == "defaults" {
            "(reference)".to_string()
        } else if v.changed.is_empty() {
            "no change".to_string()
        } else {
            v.changed
                .iter()
                .map(|i| format!("F{}", i + 1))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(w, "{row} {changed} |");
    }
    let _ = writeln!(w);

    // Plain statement.
    let _ = writeln!(w, "### Findings under every variant\n");
    let _ = writeln!(w, "| finding | holds under | verdict |");
    let _ = writeln!(w, "|---|---|---|");
    for (i, f) in FINDINGS.iter().enumerate() {
        let holds: Vec<&VariantResult> = s.variants.iter().filter(|v| v.findings[i]).collect();
        let fails: Vec<&VariantResult> = s.variants.iter().filter(|v| !v.findings[i]).collect();
        let verdict = if fails.is_empty() {
            "holds under every variant".to_string()
        } else if holds.is_empty() {
            "fails under every variant".to_string()
        } else if s.variants.first().is_some_and(|d| d.findings[i]) {
            format!("depends on the choices: fails under {}", ids(&fails))
        } else {
            format!("depends on the choices: holds only under {}", ids(&holds))
        };
        let _ = writeln!(
            w,
            "| F{}: {f} | {} of {} | {verdict} |",
            i + 1,
            holds.len(),
            s.variants.len()
        );
    }
    let _ = writeln!(w);
    let _ = writeln!(w, "{}", statement(s));
    md
}

/// The plain-text conclusion: which findings are robust, which hinge on a
/// choice, and whether any variant reproduces the paper's Table 2 shape.
fn statement(s: &SensitivitySummary) -> String {
    let mut out = String::new();
    let n = s.variants.len();
    let robust: Vec<String> = (0..FINDINGS.len())
        .filter(|&i| s.variants.iter().all(|v| v.findings[i]))
        .map(|i| format!("F{}", i + 1))
        .collect();
    let never: Vec<String> = (0..FINDINGS.len())
        .filter(|&i| s.variants.iter().all(|v| !v.findings[i]))
        .map(|i| format!("F{}", i + 1))
        .collect();
    let _ = writeln!(
        out,
        "**In plain words.** Of the {} findings, {} hold under all {n} variants{}; {} fail under \
         all of them{}; the others depend on at least one choice (table above).",
        FINDINGS.len(),
        robust.len(),
        if robust.is_empty() {
            String::new()
        } else {
            format!(" ({})", robust.join(", "))
        },
        never.len(),
        if never.is_empty() {
            String::new()
        } else {
            format!(" ({})", never.join(", "))
        },
    );
    let flat: Vec<&VariantResult> = s
        .variants
        .iter()
        .filter(|v| v.k_trend < FLAT_TREND)
        .collect();
    if !flat.is_empty() {
        let _ = writeln!(
            out,
            "\nUnder {} of the {n} variants ({}) the Table 2 curve is flat (k-trend below \
             {FLAT_TREND}): there the best stochastic k, and with it F2 and F7, is decided by \
             median differences of a few per cent between neighbouring gains, within the noise \
             of {} episodes, and should not be read as a finding either way.",
            flat.len(),
            ids(&flat),
            s.variants
                .first()
                .map_or(0, |v| v.table2.per_k.first().map_or(0, |k| k.stats.n)),
        );
    }
    let paper_trend = paper_table2_median(Some(0.5)) / paper_table2_median(Some(7.0));
    // "Reproduces the shape": the median falls with k by at least 2/3 of the
    // paper's factor and k = 7 is the best gain.
    let shape: Vec<&VariantResult> = s
        .variants
        .iter()
        .filter(|v| v.k_trend >= paper_trend * 2.0 / 3.0 && v.table2.best_k == 7.0)
        .collect();
    let best_trend = s
        .variants
        .iter()
        .max_by(|a, b| a.k_trend.total_cmp(&b.k_trend));
    let closest = s
        .variants
        .iter()
        .min_by(|a, b| a.distance.total_cmp(&b.distance));
    if shape.is_empty() {
        let _ = writeln!(
            out,
            "\nNo variant reproduces the shape of the paper's Table 2 (median falling {:.1}x from \
             k = 0.5 to k = 7 with k = 7 best; we call it reproduced at >= {:.1}x with k = 7 \
             best).{}",
            paper_trend,
            paper_trend * 2.0 / 3.0,
            best_trend.map_or(String::new(), |b| format!(
                " The steepest fall is `{}`'s, {:.2}x (best k = {}).",
                b.variant.id, b.k_trend, b.table2.best_k
            ))
        );
    } else {
        let _ = writeln!(
            out,
            "\nThe shape of the paper's Table 2 (median falling {:.1}x from k = 0.5 to k = 7, \
             k = 7 best) is reproduced (>= {:.1}x with k = 7 best) by {}: {}.",
            paper_trend,
            paper_trend * 2.0 / 3.0,
            ids(&shape),
            shape
                .iter()
                .map(|v| format!("`{}` {:.2}x", v.variant.id, v.k_trend))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let late = |v: &VariantResult| {
            v.table2.k(3.0).map_or(f64::NAN, |s| s.median)
                / v.table2.k(7.0).map_or(f64::NAN, |s| s.median)
        };
        let _ = writeln!(
            out,
            "\nHow the fall is spread: the paper's median keeps falling after k = 3 \
             (median(k = 3) / median(k = 7) = {:.2}); in {} it is {}.",
            paper_table2_median(Some(3.0)) / paper_table2_median(Some(7.0)),
            ids(&shape),
            shape
                .iter()
                .map(|v| format!("{:.2}", late(v)))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let (Some(c), Some(d)) = (closest, s.variants.first()) {
        let _ = writeln!(
            out,
            "\nClosest to the paper's Tables 1-2: `{}` (distance {:.3}, i.e. our medians are off \
             by a factor of {:.2} on average; the defaults: {:.3}, factor {:.2}). The \
             stochastic/deterministic baseline ratio ranges from {:.2} to {:.2} over the \
             variants (paper {:.2}).",
            c.variant.id,
            c.distance,
            c.distance.exp(),
            d.distance,
            d.distance.exp(),
            s.variants
                .iter()
                .map(|v| v.baseline_ratio)
                .fold(f64::INFINITY, f64::min),
            s.variants
                .iter()
                .map(|v| v.baseline_ratio)
                .fold(f64::NEG_INFINITY, f64::max),
            paper::TABLE1[0].const_1s / paper::TABLE2[0].1.median,
        );
    }
    out
}
