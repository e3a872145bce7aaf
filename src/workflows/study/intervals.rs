//! What a study can claim from repeated trainings: the mean of a figure over seeds with its
//! 95 % interval (Student's t), the paired difference against the baseline variant (the same
//! seed trains both, so seed-to-seed luck that both share cancels), and a verdict.

use serde::{Deserialize, Serialize};

/// Student's t two-sided 95 % quantile (the 97.5 % point) for `df` degrees of freedom.
/// Tabulated to 30; beyond, 1.96 + 2.5 / df (within 0.002 of the exact value at 40, 60, 120).
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080,
        2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        _ => 1.96 + 2.5 / df as f64,
    }
}

/// A mean over seeds and its 95 % interval (NaN bounds with fewer than two seeds).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    /// Seeds with a finite value.
    pub n: usize,
}

impl Interval {
    /// The mean of the finite values and its t interval, mean +- t975(n - 1) sd / sqrt(n).
    pub fn of(values: &[f64]) -> Self {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self { mean: f64::NAN, lo: f64::NAN, hi: f64::NAN, n };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return Self { mean, lo: f64::NAN, hi: f64::NAN, n };
        }
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        let half = t975(n - 1) * sd / (n as f64).sqrt();
        Self { mean, lo: mean - half, hi: mean + half, n }
    }

    /// The paired difference `values[i] - baseline[i]` over the seeds where both are finite.
    pub fn paired(values: &[f64], baseline: &[f64]) -> Self {
        let d: Vec<f64> = values.iter().zip(baseline).filter(|(a, b)| a.is_finite() && b.is_finite()).map(|(a, b)| a - b).collect();
        Self::of(&d)
    }

    /// Whether the interval exists (two or more seeds).
    pub fn is_defined(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }
}

/// What the paired difference says about a variant against the baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The variant the others are compared with.
    Baseline,
    /// The whole interval of the difference lies on the better side of 0.
    Better,
    Worse,
    /// The interval holds 0: the seeds do not separate the two.
    NotDistinguishable,
    /// Fewer than two paired seeds: no interval, no claim.
    TooFewSeeds,
}

impl Verdict {
    /// The verdict of a paired difference for a figure where lower (or higher) is better.
    pub fn of(diff: &Interval, lower_is_better: bool) -> Self {
        if !diff.is_defined() {
            return Verdict::TooFewSeeds;
        }
        let (below, above) = (diff.hi < 0.0, diff.lo > 0.0);
        match (below, above, lower_is_better) {
            (true, _, true) | (_, true, false) => Verdict::Better,
            (true, _, false) | (_, true, true) => Verdict::Worse,
            _ => Verdict::NotDistinguishable,
        }
    }

    pub fn text(&self) -> &'static str {
        match self {
            Verdict::Baseline => "baseline",
            Verdict::Better => "better",
            Verdict::Worse => "worse",
            Verdict::NotDistinguishable => "not distinguishable",
            Verdict::TooFewSeeds => "one seed: no claim",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_match_hand_computed_t_intervals() {
        // 1, 2, 3: mean 2, sd 1, half-width 4.303 / sqrt(3).
        let i = Interval::of(&[1.0, 2.0, 3.0]);
        let half = 4.303 / 3f64.sqrt();
        assert_eq!((i.mean, i.n), (2.0, 3));
        assert!((i.lo - (2.0 - half)).abs() < 1e-12 && (i.hi - (2.0 + half)).abs() < 1e-12);
        // Two seeds: 12.706 sd / sqrt(2); sd of (4, 6) is sqrt(2), so the half-width is 12.706.
        let two = Interval::of(&[4.0, 6.0]);
        assert!((two.hi - two.lo - 2.0 * 12.706).abs() < 1e-9);
        // NaN values are left out; one value has a mean and no interval.
        let one = Interval::of(&[f64::NAN, 5.0]);
        assert_eq!((one.mean, one.n, one.is_defined()), (5.0, 1, false));
        assert!(Interval::of(&[]).mean.is_nan());
        assert!((t975(40) - 2.021).abs() < 2e-3 && (t975(120) - 1.980).abs() < 2e-3 && t975(0).is_nan());
    }

    #[test]
    fn paired_differences_cancel_what_the_seeds_share_and_give_verdicts() {
        // Seeds that vary a lot, a variant always 0.5 lower: the unpaired intervals overlap,
        // the paired one is exactly -0.5 wide 0.
        let base = [10.0, 14.0, 8.0, 12.0];
        let var: Vec<f64> = base.iter().map(|b| b - 0.5).collect();
        let (a, b) = (Interval::of(&base), Interval::of(&var));
        assert!(a.lo < b.hi && b.lo < a.hi, "unpaired intervals overlap");
        let d = Interval::paired(&var, &base);
        assert!((d.mean + 0.5).abs() < 1e-12 && (d.hi - d.lo).abs() < 1e-12);
        assert_eq!(Verdict::of(&d, true), Verdict::Better);
        assert_eq!(Verdict::of(&d, false), Verdict::Worse);
        // Differences of both signs: the interval holds 0.
        let mixed = Interval::paired(&[1.0, 3.0, 2.0], &[2.0, 2.0, 2.0]);
        assert_eq!(Verdict::of(&mixed, true), Verdict::NotDistinguishable);
        // A difference where one seed is missing pairs the rest only.
        let gap = Interval::paired(&[1.0, f64::NAN, 3.0], &[0.0, 0.0, 1.0]);
        assert_eq!((gap.n, gap.mean), (2, 1.5));
        assert_eq!(Verdict::of(&Interval::paired(&[1.0], &[0.0]), true), Verdict::TooFewSeeds);
    }
}
