//! Summary statistics and smoothing used by the paper's tables and figures.

use serde::{Deserialize, Serialize};

/// Median, mean and spread of a set of episode MSEs (the paper's tables).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub n: usize,
    pub median: f64,
    pub mean: f64,
    /// Population standard deviation (ddof = 0, numpy's default, which the
    /// paper's Python pipeline most likely used).
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

impl Stats {
    /// Statistics of `xs`; all NaN for an empty slice.
    pub fn of(xs: &[f64]) -> Stats {
        if xs.is_empty() {
            return Stats {
                n: 0,
                median: f64::NAN,
                mean: f64::NAN,
                std: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Stats {
            n: xs.len(),
            median: median(xs),
            mean,
            std: var.sqrt(),
            min: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// Median (mean of the two middle values for an even count); NaN if empty.
pub fn median(xs: &[f64]) -> f64 {
    quantile(xs, 0.5)
}

/// Quantile with linear interpolation between order statistics (numpy's
/// default "linear" method, Hyndman & Fan type 7); NaN if empty.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    quantile_sorted(&sorted(xs), q)
}

/// [`quantile`] of already sorted data.
pub fn quantile_sorted(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return f64::NAN;
    }
    let h = (s.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

/// Trailing moving average with a window of `w` values: element i is the mean
/// of `xs[i + 1 - w ..= i]` (pandas `rolling(w).mean()` without the leading
/// NaNs, so the result has `len - w + 1` values). Shorter input than `w`
/// gives the mean of everything (one value) so short runs still get a curve.
pub fn moving_average(xs: &[f64], w: usize) -> Vec<f64> {
    let w = w.max(1);
    if xs.is_empty() {
        return Vec::new();
    }
    if xs.len() < w {
        return vec![xs.iter().sum::<f64>() / xs.len() as f64];
    }
    xs.windows(w)
        .map(|win| win.iter().sum::<f64>() / w as f64)
        .collect()
}

/// Element-wise mean of equally long curves (the training curve averaged over
/// repeats). Curves of different lengths are cut to the shortest.
pub fn mean_curve(curves: &[Vec<f64>]) -> Vec<f64> {
    let len = curves.iter().map(Vec::len).min().unwrap_or(0);
    (0..len)
        .map(|i| curves.iter().map(|c| c[i]).sum::<f64>() / curves.len() as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_known_values() {
        let s = Stats::of(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!(s.median, 2.5);
        assert_eq!(s.mean, 2.5);
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max, s.n), (1.0, 4.0, 4));
        assert!(Stats::of(&[]).median.is_nan());
    }

    #[test]
    fn quantile_interpolates_like_numpy() {
        let xs = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&xs, 0.25), 2.0);
        assert!((quantile(&xs, 0.1) - 1.4).abs() < 1e-12);
        assert_eq!(quantile(&xs, 1.0), 5.0);
    }

    #[test]
    fn moving_average_is_trailing_window_mean() {
        assert_eq!(
            moving_average(&[1.0, 2.0, 3.0, 4.0, 5.0], 2),
            vec![1.5, 2.5, 3.5, 4.5]
        );
        assert_eq!(moving_average(&[1.0, 3.0], 20), vec![2.0]);
        assert_eq!(
            mean_curve(&[vec![1.0, 2.0], vec![3.0, 4.0, 9.0]]),
            vec![2.0, 3.0]
        );
    }
}
