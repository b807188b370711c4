//! The paper's published numbers, typed in as reference data.
//!
//! Source: O. Lukianykhin and T. Bogodorova, "Reinforcement Learning for
//! Thermostatically Controlled Loads Control using Modelica and Python",
//! Asian Modelica Conference 2020: Table 1 (deterministic constant control),
//! Table 2 (stochastic constant control), Table 4 (discretization strategies)
//! and the run times in the conclusions. The same values are summarised in
//! `docs/model.md`, section 6. Experiments the paper shows only as figures
//! (RPL dependence, skipping the transition, generalisation) have no numbers
//! here, only the paper's qualitative claim.

/// Full citation, printed in the report.
pub const CITATION: &str = "O. Lukianykhin and T. Bogodorova, \"Reinforcement Learning for \
Thermostatically Controlled Loads Control using Modelica and Python\", Asian Modelica \
Conference 2020";

/// The constant gains of Tables 1 and 2, in table order.
pub const CONSTANT_KS: [f64; 8] = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];

/// One row of Table 1: MSE for constant RPL 1.2 (1 s, 5 s) and for the step
/// down 1.4 -> 1.1 (1 s, 5 s). `k = None` is the baseline (no control).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table1Row {
    pub k: Option<f64>,
    pub const_1s: f64,
    pub const_5s: f64,
    pub step_1s: f64,
    pub step_5s: f64,
}

/// Table 1 (deterministic initialisation): baseline, then k = 0.5 .. 7.
pub const TABLE1: [Table1Row; 9] = [
    t1(None, 0.1465, 0.1382, 0.2055, 0.1983),
    t1(Some(0.5), 0.0806, 0.0767, 0.1145, 0.1138),
    t1(Some(1.0), 0.0806, 0.0767, 0.1147, 0.116),
    t1(Some(2.0), 0.0909, 0.0896, 0.1407, 0.1494),
    t1(Some(3.0), 0.0917, 0.0789, 0.1395, 0.1299),
    t1(Some(4.0), 0.0910, 0.0962, 0.1394, 0.1531),
    t1(Some(5.0), 0.09, 0.0834, 0.1405, 0.1298),
    t1(Some(6.0), 0.0913, 0.1, 0.1350, 0.1418),
    t1(Some(7.0), 0.0894, 0.1, 0.1334, 0.1402),
];

const fn t1(k: Option<f64>, const_1s: f64, const_5s: f64, step_1s: f64, step_5s: f64) -> Table1Row {
    Table1Row {
        k,
        const_1s,
        const_5s,
        step_1s,
        step_5s,
    }
}

/// Median, mean and standard deviation of episode MSEs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mms {
    pub median: f64,
    pub mean: f64,
    pub std: f64,
}

const fn mms(median: f64, mean: f64, std: f64) -> Mms {
    Mms { median, mean, std }
}

/// Table 2 (stochastic, 1 s, RPL 1.2, 50 episodes): `(k, stats)`, `k = None`
/// for the baseline.
///
/// The paper prints the median for k = 2 as 0.444, which is inconsistent
/// with its mean 0.0447 and std 0.0098 (a median ten times the mean with that
/// spread is impossible for 50 values); almost certainly a typo for 0.0444.
/// We keep the printed value and flag it in the report.
pub const TABLE2: [(Option<f64>, Mms); 9] = [
    (None, mms(0.0546, 0.0613, 0.0196)),
    (Some(0.5), mms(0.0396, 0.0421, 0.0085)),
    (Some(1.0), mms(0.0427, 0.0424, 0.0094)),
    (Some(2.0), mms(0.444, 0.0447, 0.0098)),
    (Some(3.0), mms(0.0366, 0.0379, 0.0077)),
    (Some(4.0), mms(0.0263, 0.0269, 0.0053)),
    (Some(5.0), mms(0.0198, 0.0208, 0.0041)),
    (Some(6.0), mms(0.0154, 0.0159, 0.004)),
    (Some(7.0), mms(0.0126, 0.013, 0.0043)),
];

/// The paper's best constant gain in Table 1 (deterministic, every case).
pub const TABLE1_BEST_K: f64 = 0.5;
/// The paper's best constant gain in Table 2 (stochastic).
pub const TABLE2_BEST_K: f64 = 7.0;

/// Table 4 (Q-learning test MSE per discretization strategy; stochastic,
/// RPL 1.2, 1 s), rows 1-12 in the paper's order.
pub const TABLE4: [(&str, Mms); 12] = [
    ("100 bins in [0.1; 1.7]", mms(0.0123, 0.0132, 0.0034)),
    ("10 bins in [0.9; 1.7]", mms(0.0126, 0.0133, 0.0036)),
    ("25 bins in [0.9; 1.7]", mms(0.0121, 0.0131, 0.0038)),
    ("50 bins in [0.9; 1.7]", mms(0.0126, 0.0132, 0.0038)),
    ("100 bins in [0.9; 1.7]", mms(0.0127, 0.0142, 0.0066)),
    ("HB CA HD", mms(0.0123, 0.0134, 0.0045)),
    ("HB QL HD (32 episodes)", mms(0.0126, 0.0136, 0.0042)),
    (
        "HB CA HD (200 episodes training)",
        mms(0.0122, 0.0131, 0.0039),
    ),
    ("10 quantile bins, CA HD", mms(0.0128, 0.0134, 0.0039)),
    (
        "10 quantile bins, QL HD (32 episodes)",
        mms(0.0126, 0.0137, 0.0049),
    ),
    (
        "10 bins, RPL as bin edge, CA HD",
        mms(0.0123, 0.0131, 0.0037),
    ),
    (
        "10 bins, RPL as bin edge, QL HD (32 episodes)",
        mms(0.0126, 0.0132, 0.0035),
    ),
];

/// The paper's run times (conclusions): one Q-learning experiment (5 repeats
/// of training + testing), in hours.
pub const RUNTIME_QL_EXPERIMENT_H: f64 = 6.0;
/// ... and the optimal-constant-control experiment (8 gains), in hours.
pub const RUNTIME_CONSTANT_CONTROL_H: f64 = 3.5;
/// The paper's machine.
pub const MACHINE: &str = "Intel i7-7500U 2.7 GHz (3 cores available), 12 GB RAM";

/// Qualitative claims of the figure-only experiments, quoted or closely
/// paraphrased from the paper's text.
pub const CLAIM_RPL_DEPENDENCE: &str = "For all constant RPL values in [1.05, 1.35] p.u. the \
trained controller demonstrates performance comparable to the competing approach, except for \
RPL 1.35 p.u. (figure only, no numbers).";
pub const CLAIM_SKIP_TRANSITION: &str = "On the interval after the transition process \
(175-375 s) there are no more outliers in the controller's performance (figure only, no \
numbers).";
pub const CLAIM_GENERALISATION: &str = "Trained on 175-375 s and tested on 175-575 s, the optimal \
constant control action chosen on the training period is not the optimal one for the testing \
period, while the RL controller slightly outperforms the constant control (text only, no \
numbers).";
pub const CLAIM_LONGER_TRAINING: &str = "Training for 200 instead of 100 episodes does not \
significantly improve the exploitation performance but reduces its variance (figure only).";
pub const CLAIM_COMPARABLE: &str = "The learnt control is comparable with the competing \
approach (best constant k); for RPL 1.2 p.u. the RL controller performs slightly better \
(Table 4 row 1: median 0.0123 vs the best constant k = 7 at 0.0126 in Table 2).";
pub const CLAIM_TABLE4: &str = "All discretization strategies give comparable performance \
(median 0.0121-0.0128); more bins increase the variance.";
