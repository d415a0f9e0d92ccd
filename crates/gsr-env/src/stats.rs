//! The uncertainty of a result: sample standard deviations, Wilson intervals
//! for success rates, and paired differences of two methods with their
//! Student-t intervals. Every table gsr renders states these, so a
//! difference is called a finding only when its interval excludes 0.

use serde::Serialize;

/// Mean and sample standard deviation (`n - 1` in the denominator); the
/// standard deviation is 0 for fewer than two values, the mean 0 for none.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    mean_and_sd(xs, 1)
}

/// Mean and population standard deviation (`n` in the denominator): the
/// spread of a whole set (every frame weight of a group), not an estimate
/// from a sample; `(0, 0)` for no values.
pub fn mean_population_sd(xs: &[f64]) -> (f64, f64) {
    mean_and_sd(xs, 0)
}

/// Mean and standard deviation with `n - ddof` in the denominator (0 when
/// that is not positive).
fn mean_and_sd(xs: &[f64], ddof: usize) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (0.0, 0.0);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n <= ddof {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - ddof) as f64;
    (mean, var.sqrt())
}

/// The 95% Wilson score interval of `successes` out of `trials` (`(0, 1)`
/// for no trials): better behaved than the normal approximation near 0 and
/// 1 and for few trials.
pub fn wilson_95(successes: usize, trials: usize) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054;
    let n = trials as f64;
    let p = successes as f64 / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The 0.975 quantile of Student's t distribution with `df` degrees of
/// freedom (the half-width factor of a two-sided 95% interval); `None` for
/// `df = 0`.
pub fn t_975(df: usize) -> Option<f64> {
    // Tabulated for 1-30 degrees of freedom; beyond, the Cornish-Fisher
    // expansion around the normal quantile is within 1e-4.
    const TABLE: [f64; 30] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010,
        2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860, 2.0796, 2.0739,
        2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
    ];
    match df {
        0 => None,
        1..=30 => Some(TABLE[df - 1]),
        _ => {
            let (z, v) = (1.959_963_984_540_054f64, df as f64);
            Some(
                z + (z.powi(3) + z) / (4.0 * v)
                    + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v),
            )
        }
    }
}

/// The difference of two methods paired on the same units (training seeds
/// of one dataset, or datasets of a benchmark): its mean and sample
/// standard deviation, the 95% t interval of the mean, and how many units
/// the first method won, tied and lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedDifference {
    /// Pairs.
    pub n: usize,
    /// Mean of `a - b`.
    pub mean: f64,
    /// Sample standard deviation of `a - b`.
    pub sd: f64,
    /// The 95% interval of the mean (`None` for a single pair).
    pub interval: Option<(f64, f64)>,
    /// Pairs where `a > b`, `a == b`, `a < b`.
    pub wins: usize,
    /// Pairs where `a == b`.
    pub ties: usize,
    /// Pairs where `a < b`.
    pub losses: usize,
}

impl PairedDifference {
    /// The paired difference of `pairs` `(a, b)`; `None` for no pairs.
    pub fn of(pairs: &[(f64, f64)]) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let d: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
        let (mean, sd) = mean_sd(&d);
        let n = d.len();
        let interval = t_975(n - 1).map(|t| {
            let half = t * sd / (n as f64).sqrt();
            (mean - half, mean + half)
        });
        let count = |f: fn(&f64) -> bool| d.iter().filter(|x| f(x)).count();
        Some(Self {
            n,
            mean,
            sd,
            interval,
            wins: count(|x| *x > 0.0),
            ties: count(|x| *x == 0.0),
            losses: count(|x| *x < 0.0),
        })
    }

    /// Whether the interval lies above 0 (`Some(true)`), below it
    /// (`Some(false)`); `None` when it holds 0 or there is no interval.
    pub fn finding(&self) -> Option<bool> {
        match self.interval {
            Some((lo, _)) if lo > 0.0 => Some(true),
            Some((_, hi)) if hi < 0.0 => Some(false),
            _ => None,
        }
    }

    /// `+0.21 [+0.05, +0.37]`, or `+0.21` for a single pair.
    pub fn describe(&self) -> String {
        match self.interval {
            Some((lo, hi)) => format!("{:+.2} [{lo:+.2}, {hi:+.2}]", self.mean),
            None => format!("{:+.2}", self.mean),
        }
    }
}

/// The area under the ROC curve of weights as a detector of waste: the
/// probability that a random wasted frame weighs less than a random useful
/// one (ties count half). 1 ranks every wasted frame below every useful
/// one, 0.5 is chance, 0 the reverse. `None` without frames of both kinds.
/// `O(n log n)` (ranks with ties averaged: the Mann-Whitney statistic).
pub fn waste_auc(weights: &[f32], waste: &[bool]) -> Option<f64> {
    assert_eq!(weights.len(), waste.len(), "one label per weight");
    let wasted = waste.iter().filter(|&&w| w).count();
    let useful = waste.len() - wasted;
    if wasted == 0 || useful == 0 {
        return None;
    }
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| weights[a].total_cmp(&weights[b]));
    // Sum of the (tie-averaged, 1-based) ranks of the useful frames.
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && weights[order[j + 1]] == weights[order[i]] {
            j += 1;
        }
        let mean_rank = (i + j) as f64 / 2.0 + 1.0;
        rank_sum += mean_rank * order[i..=j].iter().filter(|&&k| !waste[k]).count() as f64;
        i = j + 1;
    }
    let (u, w) = (useful as f64, wasted as f64);
    Some((rank_sum - u * (u + 1.0) / 2.0) / (u * w))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_deviation_and_wilson_by_hand() {
        let (m, s) = mean_sd(&[0.4, 0.6, 0.8]);
        assert!((m - 0.6).abs() < 1e-12 && (s - 0.2).abs() < 1e-12);
        assert_eq!(mean_sd(&[0.5]), (0.5, 0.0));
        let (m, p) = mean_population_sd(&[1.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12 && (p - 1.0).abs() < 1e-12);
        // 40 of 50: centre (0.8 + 1.92/50) / (1 + 3.84/50), half-width by hand.
        let (lo, hi) = wilson_95(40, 50);
        assert!(
            (lo - 0.6696).abs() < 1e-3 && (hi - 0.8876).abs() < 1e-3,
            "{lo} {hi}"
        );
        assert_eq!(wilson_95(0, 10).0, 0.0);
        assert!(wilson_95(0, 10).1 > 0.25 && wilson_95(10, 10).0 < 0.75);
    }

    #[test]
    fn t_quantiles_meet_the_normal_limit() {
        assert_eq!(t_975(0), None);
        assert_eq!(t_975(4), Some(2.7764));
        // Continuous across the end of the table, and toward 1.96.
        assert!((t_975(31).unwrap() - 2.0395).abs() < 2e-4);
        assert!((t_975(120).unwrap() - 1.9799).abs() < 2e-4);
        assert!((t_975(100_000).unwrap() - 1.96).abs() < 1e-3);
    }

    #[test]
    fn waste_auc_against_brute_force() {
        let w = [0.1f32, 0.5, 0.5, 2.0, 0.0, 1.0, 0.5];
        let bad = [true, false, true, false, true, false, false];
        // Every (wasted, useful) pair: 1 when the wasted frame weighs less, 1/2 on ties.
        let mut score = 0.0;
        let mut pairs = 0.0;
        for (i, _) in bad.iter().enumerate().filter(|(_, b)| **b) {
            for (j, _) in bad.iter().enumerate().filter(|(_, b)| !**b) {
                score += match w[i].partial_cmp(&w[j]).unwrap() {
                    std::cmp::Ordering::Less => 1.0,
                    std::cmp::Ordering::Equal => 0.5,
                    std::cmp::Ordering::Greater => 0.0,
                };
                pairs += 1.0;
            }
        }
        assert!((waste_auc(&w, &bad).unwrap() - score / pairs).abs() < 1e-12);
        assert_eq!(waste_auc(&[1.0, 2.0], &[true, false]), Some(1.0));
        assert_eq!(waste_auc(&[1.0, 1.0], &[true, false]), Some(0.5));
        assert_eq!(waste_auc(&[1.0], &[true]), None);
    }

    #[test]
    fn paired_differences_count_and_bound() {
        let d = PairedDifference::of(&[(0.8, 0.5), (0.7, 0.6), (0.6, 0.6), (0.5, 0.7)]).unwrap();
        assert_eq!((d.n, d.wins, d.ties, d.losses), (4, 2, 1, 1));
        assert!((d.mean - 0.05).abs() < 1e-12);
        // d = 0.3, 0.1, 0, -0.2: sd = sqrt(0.13 / 3); half = 3.1824 sd / 2.
        let half = 3.1824 * (0.13f64 / 3.0).sqrt() / 2.0;
        let (lo, hi) = d.interval.unwrap();
        assert!((lo - (0.05 - half)).abs() < 1e-9 && (hi - (0.05 + half)).abs() < 1e-9);
        assert_eq!(d.finding(), None);
        let clear = PairedDifference::of(&[(0.9, 0.5), (0.8, 0.5), (0.85, 0.5)]).unwrap();
        assert_eq!(clear.finding(), Some(true));
        assert_eq!(clear.describe(), "+0.35 [+0.23, +0.47]");
        assert!(
            PairedDifference::of(&[(0.1, 0.2)])
                .unwrap()
                .interval
                .is_none()
        );
        assert!(PairedDifference::of(&[]).is_none());
    }
}
