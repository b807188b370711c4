//! Turning the continuous observation (APL, and RPL when it varies) into a
//! Q-table row: the paper's four binning strategies (section "Binning",
//! Table 4) behind one trait.
//!
//! Every strategy here is a set of increasing inner edges `e_1 < ... < e_{n-1}`:
//! bin 0 is `(-inf, e_1)`, bin i is `[e_i, e_{i+1})`, bin n-1 is
//! `[e_{n-1}, +inf)`. The outer bins are open-ended, as in the paper, so no
//! observation is ever out of range.

use serde::{Deserialize, Serialize};

use crate::error::{AgentError, DiscretizerError};
use crate::experiment::SizeError;
use crate::spec::MAX_BINS;
use crate::stats::quantile_sorted;

/// Refuse a bin count beyond [`MAX_BINS`] before its edges are allocated.
fn bounded(what: &'static str, n: f64) -> Result<(), AgentError> {
    if n <= MAX_BINS as f64 {
        Ok(())
    } else {
        Err(DiscretizerError::TooManyBins { what, bins: n }.into())
    }
}

/// A map from a real value to one of `n_bins()` bins.
pub trait Discretizer: Send + Sync + std::fmt::Debug {
    /// Number of bins (>= 1).
    fn n_bins(&self) -> usize;
    /// Bin of `x`, in `0..n_bins()`. NaN goes to bin 0.
    fn bin(&self, x: f64) -> usize;
    /// The inner edges (`n_bins() - 1` increasing values), for reports and
    /// the Q-table file.
    fn edges(&self) -> &[f64];
}

/// Bins given by explicit inner edges; every strategy below builds one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeBins {
    edges: Vec<f64>,
}

impl EdgeBins {
    /// Bins from inner edges; they must be finite and strictly increasing.
    pub fn new(edges: Vec<f64>) -> Result<Self, AgentError> {
        if edges.iter().any(|e| !e.is_finite()) {
            return Err(DiscretizerError::EdgesNotFinite { edges }.into());
        }
        if edges.windows(2).any(|w| w[0] >= w[1]) {
            return Err(DiscretizerError::EdgesNotIncreasing { edges }.into());
        }
        Ok(EdgeBins { edges })
    }
}

impl Discretizer for EdgeBins {
    fn n_bins(&self) -> usize {
        self.edges.len() + 1
    }
    fn bin(&self, x: f64) -> usize {
        if x.is_nan() {
            return 0;
        }
        self.edges.partition_point(|&e| e <= x)
    }
    fn edges(&self) -> &[f64] {
        &self.edges
    }
}

/// Strategy 1: `n` bins of equal width on `[lo, hi]`, outer bins open-ended.
/// Default: the paper's 100 bins on [0.1, 1.7].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EqualWidthBins {
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
}

impl Default for EqualWidthBins {
    fn default() -> Self {
        EqualWidthBins {
            lo: 0.1,
            hi: 1.7,
            n: 100,
        }
    }
}

impl EqualWidthBins {
    /// The bins as edges: `lo + i (hi - lo) / n` for `i = 1..n`.
    pub fn build(&self) -> Result<EdgeBins, AgentError> {
        if self.n == 0 || !self.lo.is_finite() || !self.hi.is_finite() || self.lo >= self.hi {
            return Err(DiscretizerError::EqualWidth {
                n: self.n,
                lo: self.lo,
                hi: self.hi,
            }
            .into());
        }
        bounded("equal-width binning", self.n as f64)?;
        let w = (self.hi - self.lo) / self.n as f64;
        EdgeBins::new((1..self.n).map(|i| self.lo + i as f64 * w).collect())
    }
}

fn sorted_finite(data: &[f64], what: &'static str) -> Result<Vec<f64>, AgentError> {
    let mut s: Vec<f64> = data.iter().copied().filter(|x| x.is_finite()).collect();
    if s.len() < 2 {
        return Err(DiscretizerError::TooFewSamples {
            what,
            samples: s.len(),
        }
        .into());
    }
    s.sort_by(f64::total_cmp);
    if s[0] == s[s.len() - 1] {
        return Err(DiscretizerError::ConstantSamples { what, value: s[0] }.into());
    }
    Ok(s)
}

/// Strategy 2: equal-width bins over `[min, max]` of historical data with the
/// Freedman-Diaconis width `h = 2 IQR n^(-1/3)`, i.e. `ceil((max - min) / h)`
/// bins (the paper reports about 60 for its data).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FreedmanDiaconisBins;

impl FreedmanDiaconisBins {
    /// The Freedman-Diaconis width of `data` (quantiles interpolated linearly).
    pub fn width(data: &[f64]) -> Result<f64, AgentError> {
        let s = sorted_finite(data, "Freedman-Diaconis binning")?;
        let iqr = quantile_sorted(&s, 0.75) - quantile_sorted(&s, 0.25);
        if iqr <= 0.0 {
            return Err(DiscretizerError::ZeroInterquartileRange.into());
        }
        Ok(2.0 * iqr * (s.len() as f64).powf(-1.0 / 3.0))
    }

    pub fn build(&self, data: &[f64]) -> Result<EdgeBins, AgentError> {
        let h = Self::width(data)?;
        let s = sorted_finite(data, "Freedman-Diaconis binning")?;
        let (lo, hi) = (s[0], s[s.len() - 1]);
        let n = ((hi - lo) / h).ceil().max(1.0);
        bounded("Freedman-Diaconis binning of this data", n)?;
        EqualWidthBins {
            lo,
            hi,
            n: n as usize,
        }
        .build()
    }
}

/// Strategy 3: edges at the `q, 2q, ...` quantiles of historical data (the
/// paper's "10 % quantiles" is `q = 0.1`, giving 10 bins). Repeated quantiles
/// (many equal samples) are merged, so there may be fewer bins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QuantileBins {
    pub q: f64,
}

impl Default for QuantileBins {
    fn default() -> Self {
        QuantileBins { q: 0.1 }
    }
}

impl QuantileBins {
    pub fn build(&self, data: &[f64]) -> Result<EdgeBins, AgentError> {
        if !(self.q > 0.0 && self.q < 1.0) {
            return Err(DiscretizerError::QuantileStep { q: self.q }.into());
        }
        bounded("quantile binning", (1.0 / self.q - 1e-9).floor() + 1.0)?;
        let s = sorted_finite(data, "quantile binning")?;
        let m = (1.0 / self.q - 1e-9).floor() as usize; // quantiles q..m q < 1
        let mut edges: Vec<f64> = (1..=m)
            .map(|j| j as f64 * self.q)
            .filter(|&p| p < 1.0 - 1e-12)
            .map(|p| quantile_sorted(&s, p))
            .collect();
        edges.dedup_by(|a, b| a <= b);
        EdgeBins::new(edges)
    }
}

/// Strategy 4: `n` equal-width bins over `[min, max]` of historical APL,
/// shifted by at most half a width so that the reference (RPL) is an edge:
/// APL above and below the RPL never share a bin. If the reference lies
/// within half a width of the data's ends (or outside), the grid is placed so
/// that its first (last) inner edge is the reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReferenceEdgeBins {
    pub n: usize,
}

impl Default for ReferenceEdgeBins {
    fn default() -> Self {
        ReferenceEdgeBins { n: 10 }
    }
}

impl ReferenceEdgeBins {
    pub fn build(&self, data: &[f64], reference: f64) -> Result<EdgeBins, AgentError> {
        if self.n < 2 || !reference.is_finite() {
            return Err(DiscretizerError::ReferenceEdge {
                n: self.n,
                reference,
            }
            .into());
        }
        bounded("reference-edge binning", self.n as f64)?;
        let s = sorted_finite(data, "reference-edge binning")?;
        let (lo, hi) = (s[0], s[s.len() - 1]);
        let w = (hi - lo) / self.n as f64;
        // Index of the inner edge that lands on the reference.
        let j = (((reference - lo) / w).round() as i64).clamp(1, self.n as i64 - 1);
        EdgeBins::new(
            (1..self.n as i64)
                .map(|i| reference + (i - j) as f64 * w)
                .collect(),
        )
    }
}

/// Which binning the agent uses for APL (a serde-tagged config choice).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "strategy", rename_all = "snake_case")]
pub enum Binning {
    EqualWidth(EqualWidthBins),
    FreedmanDiaconis,
    Quantile(QuantileBins),
    ReferenceEdge(ReferenceEdgeBins),
}

impl Default for Binning {
    fn default() -> Self {
        Binning::EqualWidth(EqualWidthBins::default())
    }
}

impl Binning {
    /// Whether this strategy needs historical APL data.
    pub fn needs_history(&self) -> bool {
        !matches!(self, Binning::EqualWidth(_))
    }

    /// Build the APL discretizer for one RPL level `reference`.
    pub fn build(&self, history: &[f64], reference: f64) -> Result<EdgeBins, AgentError> {
        match self {
            Binning::EqualWidth(b) => b.build(),
            Binning::FreedmanDiaconis => FreedmanDiaconisBins.build(history),
            Binning::Quantile(b) => b.build(history),
            Binning::ReferenceEdge(b) => b.build(history, reference),
        }
    }
}

/// How one observation becomes a digit of the state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DigitMap {
    /// Index of the nearest level (ties: the first), e.g. the feeder's RPL.
    Levels(Vec<f64>),
    /// Bin index; with `reference`, one bin set per level of that
    /// (earlier, level-valued) observation.
    Bins {
        bins: Vec<EdgeBins>,
        reference: Option<usize>,
    },
}

/// One observation of the state: buffer slot, digit map and radix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationDigit {
    pub name: String,
    pub slot: usize,
    pub map: DigitMap,
    /// Number of digit values (for bins: the largest bin count).
    pub radix: usize,
}

fn nearest_level(levels: &[f64], x: f64) -> usize {
    let mut best = 0;
    for (i, &l) in levels.iter().enumerate() {
        if (l - x).abs() < (levels[best] - x).abs() {
            best = i;
        }
    }
    best
}

/// Mixed-radix state of several observations: the first observation is the
/// most significant digit, `state = ((d0 r1 + d1) r2 + d2) ...`. For the
/// feeder (RPL levels, then APL bins) this is `rpl_index * apl_bins + apl_bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateEncoder {
    digits: Vec<ObservationDigit>,
}

impl StateEncoder {
    /// An encoder of `digits`; a `reference` must point to an earlier
    /// level-valued digit with as many levels as bin sets.
    pub fn new(digits: Vec<ObservationDigit>) -> Result<Self, AgentError> {
        for (i, d) in digits.iter().enumerate() {
            if let DigitMap::Bins { bins, reference } = &d.map {
                if bins.is_empty() {
                    return Err(DiscretizerError::NoBins {
                        observation: d.name.clone(),
                    }
                    .into());
                }
                if let Some(r) = *reference {
                    let ok = r < i
                        && matches!(&digits[r].map, DigitMap::Levels(l) if l.len() == bins.len());
                    if !ok {
                        return Err(DiscretizerError::BadReference {
                            observation: d.name.clone(),
                        }
                        .into());
                    }
                }
            }
            if d.radix == 0 {
                return Err(DiscretizerError::NoLevels {
                    observation: d.name.clone(),
                }
                .into());
            }
        }
        // Every state index must fit: `state` and `describe` then never overflow.
        if digits
            .iter()
            .try_fold(1usize, |n, d| n.checked_mul(d.radix))
            .is_none()
        {
            return Err(SizeError::StateCount {
                radices: digits.iter().map(|d| d.radix).collect(),
            }
            .into());
        }
        Ok(StateEncoder { digits })
    }

    pub fn digits(&self) -> &[ObservationDigit] {
        &self.digits
    }

    /// Number of Q-table rows.
    pub fn n_states(&self) -> usize {
        self.digits.iter().map(|d| d.radix).product()
    }

    #[inline]
    fn digit(&self, i: usize, values: &[f64]) -> usize {
        let d = &self.digits[i];
        let x = values[d.slot];
        match &d.map {
            DigitMap::Levels(l) => nearest_level(l, x),
            DigitMap::Bins { bins, reference } => {
                let k = match *reference {
                    Some(r) => self.digit(r, values),
                    None => 0,
                };
                bins[k].bin(x)
            }
        }
    }

    /// Q-table row of the observations in the value buffer `values`.
    #[inline]
    pub fn state(&self, values: &[f64]) -> usize {
        let mut s = 0;
        for (i, d) in self.digits.iter().enumerate() {
            s = s * d.radix + self.digit(i, values);
        }
        s
    }

    /// For the Q-table file: per observation, its level or the (lower,
    /// upper) edges of its bin (NaN for padding rows of a shorter bin set).
    pub fn describe(&self, mut state: usize) -> Vec<(f64, f64)> {
        let mut digits = vec![0; self.digits.len()];
        for (i, d) in self.digits.iter().enumerate().rev() {
            digits[i] = state % d.radix;
            state /= d.radix;
        }
        self.digits
            .iter()
            .enumerate()
            .map(|(i, d)| match &d.map {
                DigitMap::Levels(l) => (l[digits[i]], l[digits[i]]),
                DigitMap::Bins { bins, reference } => {
                    let set = &bins[reference.map_or(0, |r| digits[r])];
                    let b = digits[i];
                    if b >= set.n_bins() {
                        return (f64::NAN, f64::NAN);
                    }
                    let e = set.edges();
                    let lo = if b == 0 { f64::NEG_INFINITY } else { e[b - 1] };
                    let hi = if b == e.len() { f64::INFINITY } else { e[b] };
                    (lo, hi)
                }
            })
            .collect()
    }
}

/// A [`crate::spec::BinSpec`] as edges: `history` feeds the data-driven
/// strategies; `references` are the levels of the reference observation
/// (one bin set each) for `reference_edge`.
pub fn build_bins(
    spec: &crate::spec::BinSpec,
    history: &[f64],
    references: &[f64],
) -> Result<Vec<EdgeBins>, AgentError> {
    use crate::spec::BinSpec;
    Ok(match spec {
        BinSpec::EqualWidth { lo, hi, n } => vec![EqualWidthBins {
            lo: *lo,
            hi: *hi,
            n: *n,
        }
        .build()?],
        BinSpec::Edges { edges } => vec![EdgeBins::new(edges.clone())?],
        BinSpec::FreedmanDiaconis => vec![FreedmanDiaconisBins.build(history)?],
        BinSpec::Quantile { q } => vec![QuantileBins { q: *q }.build(history)?],
        BinSpec::ReferenceEdge { n, .. } => references
            .iter()
            .map(|&r| ReferenceEdgeBins { n: *n }.build(history, r))
            .collect::<Result<Vec<_>, _>>()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn equal_width_edges_and_open_outer_bins() {
        let b = EqualWidthBins {
            lo: 0.0,
            hi: 1.0,
            n: 4,
        }
        .build()
        .unwrap();
        assert_eq!(b.edges(), &[0.25, 0.5, 0.75]);
        assert_eq!(b.n_bins(), 4);
        assert_eq!(b.bin(-5.0), 0);
        assert_eq!(b.bin(0.25), 1);
        assert_eq!(b.bin(0.6), 2);
        assert_eq!(b.bin(99.0), 3);
        let d = EqualWidthBins::default().build().unwrap();
        assert_eq!(d.n_bins(), 100);
        assert!((d.edges()[0] - 0.116).abs() < 1e-12);
        assert_eq!(d.bin(1.2), 68); // (1.2 - 0.1) / 0.016 = 68.75
    }

    #[test]
    fn freedman_diaconis_width_on_known_data() {
        // 0..=100: IQR = 75 - 25 = 50, n = 101 -> h = 100 / 101^(1/3).
        let data: Vec<f64> = (0..=100).map(f64::from).collect();
        let h = FreedmanDiaconisBins::width(&data).unwrap();
        assert!((h - 100.0 / 101f64.cbrt()).abs() < 1e-12);
        let b = FreedmanDiaconisBins.build(&data).unwrap();
        assert_eq!(b.n_bins(), (100.0 / h).ceil() as usize); // 5 bins
        assert_eq!(b.n_bins(), 5);
        assert!((b.edges()[0] - 20.0).abs() < 1e-12);
        assert!(FreedmanDiaconisBins.build(&[1.0, 1.0, 1.0]).is_err());
    }

    #[test]
    fn quantile_edges_on_known_data() {
        let data: Vec<f64> = (0..=10).map(f64::from).collect();
        let b = QuantileBins { q: 0.1 }.build(&data).unwrap();
        let want: Vec<f64> = (1..=9).map(f64::from).collect();
        assert_eq!(b.n_bins(), 10);
        for (e, w) in b.edges().iter().zip(&want) {
            assert!((e - w).abs() < 1e-12, "{e} vs {w}");
        }
        let q = QuantileBins { q: 0.25 }.build(&data).unwrap();
        assert_eq!(q.edges(), &[2.5, 5.0, 7.5]);
        // Heavily repeated values merge edges instead of failing.
        let mut rep = vec![1.0; 50];
        rep.push(2.0);
        assert!(QuantileBins { q: 0.1 }.build(&rep).unwrap().n_bins() < 10);
    }

    #[test]
    fn reference_is_an_edge_and_width_is_kept() {
        let data = [0.9, 1.0, 1.3, 1.7];
        let b = ReferenceEdgeBins { n: 10 }.build(&data, 1.2).unwrap();
        assert_eq!(b.n_bins(), 10);
        assert!(b.edges().iter().any(|&e| (e - 1.2).abs() < 1e-12));
        for w in b.edges().windows(2) {
            assert!((w[1] - w[0] - 0.08).abs() < 1e-12);
        }
        assert!(b.bin(1.2 - 1e-9) < b.bin(1.2));
        // Reference beyond the data: it becomes the last inner edge.
        let c = ReferenceEdgeBins { n: 4 }.build(&data, 5.0).unwrap();
        assert_eq!(*c.edges().last().unwrap(), 5.0);
    }

    #[test]
    fn joint_encoder_separates_rpl_levels() {
        let apl = EqualWidthBins {
            lo: 0.0,
            hi: 2.0,
            n: 4,
        }
        .build()
        .unwrap();
        let enc = StateEncoder::new(vec![
            ObservationDigit {
                name: "P_ref".into(),
                slot: 0,
                map: DigitMap::Levels(vec![1.4, 1.1]),
                radix: 2,
            },
            ObservationDigit {
                name: "P_total".into(),
                slot: 1,
                map: DigitMap::Bins {
                    bins: vec![apl],
                    reference: None,
                },
                radix: 4,
            },
        ])
        .unwrap();
        assert_eq!(enc.n_states(), 8);
        assert_eq!(enc.state(&[1.4, 0.7]), 1);
        assert_eq!(enc.state(&[1.1, 0.7]), 5);
        assert_eq!(enc.state(&[1.12, 0.7]), 5);
        assert_eq!(enc.describe(5), vec![(1.1, 1.1), (0.5, 1.0)]);
    }

    #[test]
    fn encoders_refuse_observations_without_bins_and_state_counts_that_overflow() {
        let digit = |name: &str, radix| ObservationDigit {
            name: name.into(),
            slot: 0,
            map: DigitMap::Levels(vec![0.0; radix]),
            radix,
        };
        let e = StateEncoder::new(vec![digit("x", 0)]).unwrap_err();
        assert!(
            matches!(&e, AgentError::Discretizer(DiscretizerError::NoLevels { observation }) if observation == "x"),
            "{e:?}"
        );
        assert_eq!(e.to_string(), "discretizer: `x` has no levels");
        let huge = ObservationDigit {
            map: DigitMap::Levels(vec![0.0]),
            ..digit("y", 0)
        };
        let e = StateEncoder::new(vec![
            ObservationDigit {
                radix: usize::MAX,
                ..huge.clone()
            },
            ObservationDigit { radix: 2, ..huge },
        ])
        .unwrap_err();
        assert!(
            matches!(&e, AgentError::TooLarge(SizeError::StateCount { radices }) if radices.len() == 2),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            format!(
                "the observations make {} x 2 states: too many to count",
                usize::MAX
            )
        );
    }

    proptest! {
        #[test]
        fn bin_is_in_range_and_monotone(a in -10.0f64..10.0, b in -10.0f64..10.0) {
            let d = EqualWidthBins::default().build().unwrap();
            let (x, y) = if a <= b { (a, b) } else { (b, a) };
            prop_assert!(d.bin(y) < d.n_bins());
            prop_assert!(d.bin(x) <= d.bin(y));
        }
    }
}
