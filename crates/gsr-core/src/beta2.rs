//! How beta2 is set (docs/definition.md §7), and the automatic choice.
//!
//! beta2 is the temperature of the value term of the retrieval softmax
//! (paper Eq. 5): at 0 a vertex shares its unit by similarity alone, and as
//! beta2 grows the unit goes to the neighbours that reach the goal fastest.
//! How strong a given beta2 is depends on the dataset: on a dense graph the
//! distances to the goal of a vertex's neighbours differ by a few steps, on
//! a sparse one by tens, so one fixed value concentrates the weights on a
//! few frames of one dataset and hardly moves those of another (the
//! benchmark of docs/studies.md measured both).
//!
//! [`Beta2::Auto`] fixes what the weighting does to the data instead of the
//! temperature: it picks the beta2 whose frame weights have an *effective
//! share* ([`effective_share`], Kish's effective sample size over the frame
//! count) of [`AUTO_SHARE_TARGET`] (or the `auto_share` a run sets,
//! [`crate::GsrParams::share_target`]), so the policy learns from about that
//! share of the frames' worth whatever the graph's scale. Frames that weigh
//! 0 whatever beta2 is (failed episodes under `failed = exclude`, dropped
//! units) count as frames, so the rest is kept broader.
//!
//! The choice searches beta2 in `[0, AUTO_BETA2_MAX]` by bisection on the
//! retrieval step alone (the graph search does not depend on beta2): the
//! share falls as beta2 rises (each unit concentrates on fewer neighbours),
//! and where it does not fall monotonically the bisection still ends at a
//! crossing of the target. The bracket is narrowed until it is
//! [`AUTO_BETA2_RESOLUTION`] wide relative to its upper end, then the
//! upper end is rounded to three significant digits, so the chosen value
//! reads back exactly (`--beta2 1.83` gives the same weights). When the
//! share stays above the target up to the largest beta2, or is below it
//! already at beta2 0, the nearer end is used and the choice says so.

use serde::{Deserialize, Serialize};

use crate::setting::Setting;

/// beta2 of docs/definition.md §7: a value, or [`Setting::Auto`], the beta2
/// whose weights have the target effective share (module docs).
pub type Beta2 = Setting;

/// The effective share the automatic beta2 aims at: 40% of the frames.
///
/// Chosen on the tuning half of the benchmark (docs/studies.md): the policy
/// gains came at shares of about 40%, the losses of success rate at about
/// 35% and below, and at 60% and above the weighting did little.
pub const AUTO_SHARE_TARGET: f64 = 0.4;

/// The largest beta2 the automatic choice tries.
pub const AUTO_BETA2_MAX: f64 = 64.0;

/// The bisection stops when its bracket is this narrow relative to its
/// upper end.
pub const AUTO_BETA2_RESOLUTION: f64 = 1e-3;

/// The most weighings one choice makes (a bound for curves that fall
/// steeply near 0; about 20 are needed otherwise).
const AUTO_BETA2_STEPS: usize = 64;

/// `(sum w)^2 / (frames * sum w^2)`: the share of the frames a weighted
/// average over them is worth (1 for equal weights, `1 / frames` when one
/// frame holds all the weight, 0 when none weighs anything).
pub fn effective_share(weights: &[f64]) -> f64 {
    let sum: f64 = weights.iter().sum();
    let squares: f64 = weights.iter().map(|w| w * w).sum();
    if squares > 0.0 {
        sum * sum / (weights.len() as f64 * squares)
    } else {
        0.0
    }
}

/// The effective share of the weights at one beta2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Beta2Point {
    /// The beta2.
    pub beta2: f64,
    /// [`effective_share`] of the frame weights at this beta2.
    pub share: f64,
}

/// What the automatic beta2 chose, and from what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Beta2Choice {
    /// The beta2 chosen (three significant digits).
    pub beta2: f64,
    /// The effective share at the chosen beta2.
    pub share: f64,
    /// The share aimed at ([`AUTO_SHARE_TARGET`] unless the run set
    /// `auto_share`).
    pub target: f64,
    /// Whether the target lies within the range searched (false when the
    /// share is below it at beta2 0, or above it at [`AUTO_BETA2_MAX`]:
    /// then that end is chosen).
    pub reached: bool,
    /// Every beta2 evaluated, in the order evaluated.
    pub curve: Vec<Beta2Point>,
}

impl Beta2Choice {
    /// One line for logs and summaries.
    pub fn describe(&self) -> String {
        format!(
            "beta2 auto chose {}: effective share {:.1}% (target {}%){}",
            self.beta2,
            100.0 * self.share,
            three_digits(100.0 * self.target),
            if self.reached {
                ""
            } else if self.beta2 == 0.0 {
                "; the share is below the target even at beta2 0"
            } else {
                "; the share stays above the target up to the largest beta2 tried"
            }
        )
    }
}

/// `x` rounded to three significant digits (0 stays 0).
fn three_digits(x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    // One correctly rounded division: the double nearest the decimal, so
    // the value reads back from its printed digits.
    let scale = 10f64.powi(2 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

/// The automatic choice (module docs): `weigh(beta2)` weighs at a beta2,
/// `frames` reads the frame weights from what it built; returns the choice
/// with what was built at the chosen beta2.
pub(crate) fn choose<T>(
    target: f64,
    mut weigh: impl FnMut(f64) -> T,
    frames: impl Fn(&T) -> &[f64],
) -> (Beta2Choice, T) {
    let mut curve = Vec::new();
    let mut at = |beta2: f64, curve: &mut Vec<Beta2Point>| {
        let built = weigh(beta2);
        let share = effective_share(frames(&built));
        curve.push(Beta2Point { beta2, share });
        (share, built)
    };
    let done = |beta2: f64, share: f64, reached: bool, curve: Vec<Beta2Point>| Beta2Choice {
        beta2,
        share,
        target,
        reached,
        curve,
    };
    let (low_share, low) = at(0.0, &mut curve);
    if low_share <= target {
        return (done(0.0, low_share, low_share == target, curve), low);
    }
    let (high_share, high) = at(AUTO_BETA2_MAX, &mut curve);
    if high_share > target {
        return (done(AUTO_BETA2_MAX, high_share, false, curve), high);
    }
    // share(lo) > target >= share(hi).
    let (mut lo, mut hi) = (0.0, AUTO_BETA2_MAX);
    while hi - lo > AUTO_BETA2_RESOLUTION * hi && curve.len() < AUTO_BETA2_STEPS {
        // Halving while the bracket starts at 0 (it spans orders of
        // magnitude), then the midpoint.
        let mid = if lo == 0.0 { hi / 2.0 } else { 0.5 * (lo + hi) };
        if at(mid, &mut curve).0 > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let chosen = three_digits(hi);
    let (share, built) = at(chosen, &mut curve);
    (done(chosen, share, true, curve), built)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effective_share_of_equal_one_hot_and_empty_weights() {
        assert_eq!(effective_share(&[2.0; 10]), 1.0);
        assert!((effective_share(&[0.0, 0.0, 5.0, 0.0]) - 0.25).abs() < 1e-15);
        assert_eq!(effective_share(&[0.0; 3]), 0.0);
        // Half the frames at 0, the rest equal: one half.
        assert!((effective_share(&[0.0, 1.0, 0.0, 1.0]) - 0.5).abs() < 1e-15);
    }

    /// Ten frame weights whose effective share is `share` (0.1 to 1): one
    /// frame of weight 1 and nine of weight x, whose share
    /// `(1 + 9x)^2 / (10 (1 + 9x^2))` rises from 0.1 at x = 0 to 1 at x = 1.
    fn weights_with_share(share: f64) -> Vec<f64> {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..200 {
            let x = 0.5 * (lo + hi);
            let s = (1.0 + 9.0 * x).powi(2) / (10.0 * (1.0 + 9.0 * x * x));
            if s < share { lo = x } else { hi = x }
        }
        let x = 0.5 * (lo + hi);
        std::iter::once(1.0)
            .chain(std::iter::repeat_n(x, 9))
            .collect()
    }

    #[test]
    fn the_choice_meets_a_smooth_share_curve_at_the_target() {
        // share(b) = 0.1 + 0.9 / (1 + b): 1 at b = 0, 0.4 at b = 2.
        let (c, built) = choose(
            0.4,
            |b| (weights_with_share(0.1 + 0.9 / (1.0 + b)), b),
            |(w, _)| w,
        );
        assert!(c.reached);
        assert_eq!(built.1, c.beta2, "what comes back was built at the choice");
        assert_eq!(c.beta2, 2.0, "three digits of the crossing at 2");
        assert!((c.share - 0.4).abs() < 1e-6);
        assert_eq!(c.curve.last().unwrap().beta2, c.beta2);
        // Another crossing, at b = 20/3: 6.67 after rounding.
        let (c, _) = choose(
            0.4,
            |b| weights_with_share(0.1 + 0.9 / (1.0 + 0.3 * b)),
            |w| w,
        );
        assert_eq!(c.beta2, 6.67);
        assert!(c.curve.len() < 40, "{} evaluations", c.curve.len());
    }

    #[test]
    fn the_ends_are_used_and_named_when_the_target_is_out_of_reach() {
        let (c, _) = choose(0.4, |_| weights_with_share(0.3), |w| w);
        assert_eq!((c.beta2, c.reached, c.curve.len()), (0.0, false, 1));
        assert!(c.describe().contains("below the target even at beta2 0"));
        let (c, _) = choose(0.4, |_| vec![1.0; 5], |w| w);
        assert_eq!((c.beta2, c.reached), (AUTO_BETA2_MAX, false));
        assert!(c.describe().contains("largest beta2"));
    }

    #[test]
    fn three_digits_rounds_and_reads_back() {
        assert_eq!(three_digits(1.8349), 1.83);
        assert_eq!(three_digits(0.0123456), 0.0123);
        assert_eq!(three_digits(63.96), 64.0);
        assert_eq!(three_digits(0.0), 0.0);
    }
}
