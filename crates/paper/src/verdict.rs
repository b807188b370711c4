//! Whether the paper's qualitative findings hold in our numbers, computed
//! from the results (never typed in).

use agent::stats::quantile;
use serde::{Deserialize, Serialize};

use crate::paper_reference as paper;
use crate::{ReproduceSummary, TrainResult};

/// "Comparable" = QL test median within this factor of the best constant
/// k's (our threshold; the paper does not quantify "comparable").
pub const COMPARABLE_RATIO: f64 = 1.2;

/// "Several times better" = baseline median / best k median at least this
/// (our threshold).
pub const SEVERAL_TIMES: f64 = 1.5;

/// Longer training "does not significantly change" the median when the
/// medians differ by less than this fraction (our threshold).
pub const SAME_MEDIAN_FRACTION: f64 = 0.1;

/// One finding of the paper checked against our data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub finding: String,
    /// What the paper reports.
    pub paper: String,
    /// What our numbers say.
    pub ours: String,
    pub holds: bool,
}

fn f(x: f64) -> String {
    crate::report::num(x)
}

/// Tukey outliers (above Q3 + 1.5 IQR) in `xs`.
pub fn upper_outliers(xs: &[f64]) -> usize {
    if xs.len() < 4 {
        return 0;
    }
    let q1 = quantile(xs, 0.25);
    let q3 = quantile(xs, 0.75);
    let hi = q3 + 1.5 * (q3 - q1);
    xs.iter().filter(|&&x| x > hi).count()
}

fn comparable(r: &TrainResult) -> bool {
    r.ratio <= COMPARABLE_RATIO
}

/// Every verdict of the report, in the order of the paper's text.
pub fn verdicts(s: &ReproduceSummary) -> Vec<Verdict> {
    let mut v = Vec::new();

    // 1. Constant control beats no control (Table 1).
    let t1: Vec<(String, f64, f64, f64)> = s
        .table1
        .iter()
        .map(|c| {
            let best = c.best().map_or(f64::NAN, |b| b.median);
            (c.title.clone(), c.best_k, best, c.baseline.median)
        })
        .collect();
    v.push(Verdict {
        finding: "Every constant k beats no control (deterministic, Table 1)".into(),
        paper: "every k beats the baseline in all four cases".into(),
        ours: t1
            .iter()
            .map(|(t, k, b, base)| format!("{t}: best k = {k}: {} vs {}", f(*b), f(*base)))
            .collect::<Vec<_>>()
            .join("; "),
        holds: s
            .table1
            .iter()
            .all(|c| c.per_k.iter().all(|k| k.stats.median < c.baseline.median)),
    });

    // 2. Best deterministic k and the stochastic one differ (Tables 1, 2).
    let det_k = s.table1.first().map_or(f64::NAN, |c| c.best_k);
    let sto = &s.table2;
    v.push(Verdict {
        finding: "The best constant k differs between the deterministic and the stochastic case"
            .into(),
        paper: format!(
            "k = {} (deterministic) vs k = {} (stochastic)",
            paper::TABLE1_BEST_K,
            paper::TABLE2_BEST_K
        ),
        ours: format!(
            "k = {det_k} (deterministic) vs k = {} (stochastic)",
            sto.best_k
        ),
        holds: det_k != sto.best_k,
    });

    // 3. Stochastic constant control beats no control (Table 2).
    let fresh = sto.best_fresh.map_or(f64::NAN, |b| b.median);
    v.push(Verdict {
        finding: format!(
            "The competing approach is several times (>= {SEVERAL_TIMES}x) better than no \
             control (Table 2)"
        ),
        paper: format!(
            "median {} (k = 7) vs {} (baseline): {:.1}x",
            paper::TABLE2[8].1.median,
            paper::TABLE2[0].1.median,
            paper::TABLE2[0].1.median / paper::TABLE2[8].1.median
        ),
        ours: format!(
            "median {} (k = {}, fresh episodes) vs {} (baseline): {:.1}x",
            f(fresh),
            sto.best_k,
            f(sto.baseline.median),
            sto.baseline.median / fresh
        ),
        holds: sto.baseline.median / fresh >= SEVERAL_TIMES,
    });

    // 4. Q-learning beats no control in every run.
    let all: Vec<&TrainResult> = s
        .qlearning
        .iter()
        .chain(&s.rpl_dependence)
        .chain([&s.skip_transition, &s.generalisation])
        .chain(&s.table4)
        .filter(|r| r.reused_from.is_none())
        .collect();
    let beat = all
        .iter()
        .filter(|r| r.ql.median < r.baseline.median)
        .count();
    v.push(Verdict {
        finding: "The trained controller beats no control".into(),
        paper: "APL approaches RPL after training (behaviour figure); RL medians far below the \
                baseline's"
            .into(),
        ours: format!(
            "QL test median below the baseline's in {beat} of {} runs",
            all.len()
        ),
        holds: beat == all.len(),
    });

    // 5. RL comparable to the best constant k (main case).
    let main = s
        .qlearning
        .iter()
        .find(|r| r.dir == crate::plan::MAIN_QL_DIR)
        .unwrap_or(&s.qlearning[0]);
    v.push(Verdict {
        finding: format!(
            "RL is comparable to the best constant k (stochastic, RPL 1.2, 1 s; ratio of \
             medians <= {COMPARABLE_RATIO})"
        ),
        paper: format!(
            "{:.3} (QL median {} / k = 7 median {})",
            paper::TABLE4[0].1.median / paper::TABLE2[8].1.median,
            paper::TABLE4[0].1.median,
            paper::TABLE2[8].1.median
        ),
        ours: format!(
            "{:.3} (QL median {} / k = {} median {} on the same test episodes)",
            main.ratio,
            f(main.ql.median),
            main.best_k,
            f(main.competing.median)
        ),
        holds: comparable(main),
    });

    // 6. RPL dependence.
    let comparable_rpl: Vec<String> = s
        .rpl_dependence
        .iter()
        .filter(|r| comparable(r))
        .map(crate::figures::rpl_label)
        .collect();
    let not: Vec<String> = s
        .rpl_dependence
        .iter()
        .filter(|r| !comparable(r))
        .map(crate::figures::rpl_label)
        .collect();
    let below_135 = s
        .rpl_dependence
        .iter()
        .filter(|r| !r.dir.ends_with("135"))
        .all(comparable);
    v.push(Verdict {
        finding: "RL is comparable to the best constant k for every RPL in 1.05-1.30".into(),
        paper: "comparable for all RPL except 1.35".into(),
        ours: format!(
            "comparable (ratio <= {COMPARABLE_RATIO}) at RPL: {}; not comparable at: {}",
            list_or_none(&comparable_rpl),
            list_or_none(&not)
        ),
        holds: below_135,
    });

    // 7. Longer training.
    let long = s
        .qlearning
        .iter()
        .find(|r| r.dir == "ql/stoch_1s_long")
        .unwrap_or(main);
    let rel = (long.ql.median - main.ql.median) / main.ql.median;
    v.push(Verdict {
        finding: format!(
            "Longer training (200 episodes) does not change the median much (< {:.0} %) but \
             reduces the spread",
            SAME_MEDIAN_FRACTION * 100.0
        ),
        paper: paper::CLAIM_LONGER_TRAINING.into(),
        ours: format!(
            "median {} -> {} ({:+.1} %), std {} -> {}",
            f(main.ql.median),
            f(long.ql.median),
            rel * 100.0,
            f(main.ql.std),
            f(long.ql.std)
        ),
        holds: rel.abs() < SAME_MEDIAN_FRACTION && long.ql.std <= main.ql.std,
    });

    // 8. Skipping the transition removes the outliers.
    let o_main = upper_outliers(&main.ql_test_mse);
    let o_skip = upper_outliers(&s.skip_transition.ql_test_mse);
    v.push(Verdict {
        finding: "Skipping the transition (175-375 s) removes the RL outliers".into(),
        paper: paper::CLAIM_SKIP_TRANSITION.into(),
        ours: format!(
            "Tukey outliers (> Q3 + 1.5 IQR) among the QL test episodes: {o_main} of {} on 0-200 \
             s, {o_skip} of {} on 175-375 s",
            main.ql_test_mse.len(),
            s.skip_transition.ql_test_mse.len()
        ),
        // The paper: "no more outliers"; fewer is not the same claim.
        holds: o_skip == 0,
    });

    // 9. Generalisation.
    let g = &s.generalisation;
    let oracle = &s.generalisation_test_window;
    v.push(Verdict {
        finding: "RL generalises to the longer test window (175-575 s) at least as well as the \
                  constant k chosen on the training window"
            .into(),
        paper: paper::CLAIM_GENERALISATION.into(),
        ours: format!(
            "test-window median: QL {} vs k = {} (chosen on 175-375 s) {}, ratio {:.3}; the k \
             optimal on the test window is {} ({})",
            f(g.ql.median),
            g.best_k,
            f(g.competing.median),
            g.ratio,
            oracle.best_k,
            if oracle.best_k == g.best_k {
                "the same"
            } else {
                "a different one"
            }
        ),
        holds: g.ratio <= 1.0,
    });

    // 10. Table 4: all strategies comparable.
    let med: Vec<f64> = s.table4.iter().map(|r| r.ql.median).collect();
    let lo = med.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = med.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    v.push(Verdict {
        finding: format!(
            "All discretization strategies perform comparably (max / min median <= \
             {COMPARABLE_RATIO})"
        ),
        paper: format!("median 0.0121-0.0128 ({:.3})", 0.0128 / 0.0121),
        ours: format!("median {}-{} ({:.3})", f(lo), f(hi), hi / lo),
        holds: hi / lo <= COMPARABLE_RATIO,
    });
    v
}

fn list_or_none(xs: &[String]) -> String {
    if xs.is_empty() {
        "none".into()
    } else {
        xs.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tukey_outliers_count_only_the_far_upper_tail() {
        let mut xs: Vec<f64> = (0..20).map(|i| 1.0 + 0.01 * i as f64).collect();
        assert_eq!(upper_outliers(&xs), 0);
        xs.push(5.0);
        xs.push(0.0); // a low value is not an upper outlier
        assert_eq!(upper_outliers(&xs), 1);
        assert_eq!(upper_outliers(&[1.0, 100.0]), 0, "too few values");
    }
}
