//! How alpha is set (docs/definition.md §4), and the automatic choice.
//!
//! The paper tunes alpha by eye: it draws the augmented edges for several
//! alphas, looks for edges that join clearly different states, and takes
//! the largest alpha whose share of such errors stays below a threshold
//! (paper §V-D, "Tolerance alpha"). [`Alpha::Auto`] makes that rule
//! mechanical with an error proxy computed from the graph alone:
//!
//! An augmented edge costs one step, like a dataset edge. It **over-reaches**
//! when it is longer than the one-step motion of both its ends,
//! `dist(u, v) > max(|Tol_raw(u)|, |Tol_raw(v)|)`: it joins two states
//! farther apart than either demo moved in one vertex step there, so the
//! search can travel faster along it than any demo did. At alpha below 1
//! few edges do (the tolerance is about one step); as alpha grows past 1 the
//! share rises quickly and the distances to the goal stop telling the fast
//! demos from the slow ones.
//!
//! The automatic alpha is the largest value of [`AUTO_ALPHA_GRID`] such that
//! it and every smaller grid value have an over-reach share of at most
//! [`OVER_REACH_LIMIT`]; the grid is walked upwards and stops at the first
//! value above the limit, so no edge set larger than needed is built. The
//! whole curve is reported ([`AlphaChoice`]). docs/studies.md shows how the
//! choice compares with the policy-side alpha studies.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::distance::ExactRows;
use crate::edges::AugmentedEdges;
use crate::setting::Setting;

/// The alphas the automatic choice tries, in increasing order.
pub const AUTO_ALPHA_GRID: [f64; 15] = [
    0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0, 1.125, 1.25, 1.375, 1.5, 1.625, 1.75, 1.875, 2.0,
];

/// The largest share of over-reaching augmented edges the automatic alpha
/// accepts.
pub const OVER_REACH_LIMIT: f64 = 0.1;

/// alpha of docs/definition.md §4: a value, or [`Setting::Auto`], the
/// largest alpha whose edges over-reach rarely (module docs).
pub type Alpha = Setting;

/// The over-reach of the augmented edges at one alpha.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlphaPoint {
    /// The alpha.
    pub alpha: f64,
    /// Augmented edges at this alpha.
    pub edges: usize,
    /// Of those, the ones longer than both ends' one-step motion.
    pub over_reaching: usize,
    /// `over_reaching / edges` (0 without edges).
    pub over_reach_share: f64,
}

/// What the automatic alpha chose, and from what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlphaChoice {
    /// The alpha chosen.
    pub alpha: f64,
    /// The limit on the over-reach share ([`OVER_REACH_LIMIT`]).
    pub limit: f64,
    /// Whether the chosen alpha is within the limit (false when even the
    /// smallest grid value exceeds it; then the smallest is used).
    pub within_limit: bool,
    /// Every alpha tried, in increasing order, up to the first above the limit.
    pub curve: Vec<AlphaPoint>,
}

impl AlphaChoice {
    /// One line for logs and summaries: the chosen alpha, its over-reach
    /// share and the limit.
    pub fn describe(&self) -> String {
        let share = self
            .curve
            .iter()
            .find(|p| p.alpha == self.alpha)
            .map_or(0.0, |p| p.over_reach_share);
        format!(
            "alpha auto chose {}: {:.1}% of its augmented edges over-reach (limit {:.0}%){}",
            self.alpha,
            100.0 * share,
            100.0 * self.limit,
            if self.within_limit {
                ""
            } else {
                "; the limit was exceeded at every alpha tried"
            }
        )
    }
}

/// `dist(u, v) / max(|Tol_raw(u)|, |Tol_raw(v)|)`: how many of its ends' own
/// steps an edge spans (infinite when both ends stand still). Above 1 the
/// edge over-reaches (module docs); the report ranks edges by it.
pub fn step_ratio(distance: f64, raw_u: f64, raw_v: f64) -> f64 {
    distance / raw_u.abs().max(raw_v.abs())
}

/// Counts the edges of `edges` that over-reach (module docs).
pub(crate) fn over_reach(
    edges: &AugmentedEdges,
    exact: &ExactRows,
    dim: usize,
    raw_tolerance: &[f64],
    alpha: f64,
) -> AlphaPoint {
    let over_reaching = edges
        .pairs
        .par_iter()
        .filter(|&&(u, v)| {
            let (u, v) = (u as usize, v as usize);
            let distance = exact.d2(dim, u, v).sqrt();
            step_ratio(distance, raw_tolerance[u], raw_tolerance[v]) > 1.0
        })
        .count();
    let n = edges.pairs.len();
    AlphaPoint {
        alpha,
        edges: n,
        over_reaching,
        over_reach_share: if n == 0 {
            0.0
        } else {
            over_reaching as f64 / n as f64
        },
    }
}

/// The automatic choice: measures `point(alpha)` (a curve point and what
/// was built for it, e.g. the edge set) upwards along the grid until the
/// first point above `limit`, and returns the choice with what was built
/// for the chosen alpha.
pub(crate) fn choose<T, E>(
    limit: f64,
    mut point: impl FnMut(f64) -> Result<(AlphaPoint, T), E>,
) -> Result<(AlphaChoice, T), E> {
    let mut curve = Vec::new();
    let mut kept: Option<T> = None;
    for &alpha in &AUTO_ALPHA_GRID {
        let (p, built) = point(alpha)?;
        let above = p.over_reach_share > limit;
        curve.push(p);
        if above {
            // Even the smallest alpha exceeds the limit: it is used anyway.
            kept.get_or_insert(built);
            break;
        }
        kept = Some(built);
    }
    let within = curve
        .iter()
        .take_while(|p| p.over_reach_share <= limit)
        .last();
    let choice = AlphaChoice {
        alpha: within.map_or(AUTO_ALPHA_GRID[0], |p| p.alpha),
        limit,
        within_limit: within.is_some(),
        curve,
    };
    Ok((choice, kept.expect("the grid is not empty")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The choice for the given shares along the grid; checks that what
    /// comes back was built for the chosen alpha.
    fn curve(shares: &[f64]) -> Result<AlphaChoice, ()> {
        let mut at = shares.iter();
        let (choice, built_for) = choose(OVER_REACH_LIMIT, |alpha| {
            let share = *at.next().expect("asked past the shares given");
            let p = AlphaPoint {
                alpha,
                edges: 100,
                over_reaching: (share * 100.0) as usize,
                over_reach_share: share,
            };
            Ok((p, alpha))
        })?;
        assert_eq!(built_for, choice.alpha);
        Ok(choice)
    }

    #[test]
    fn choice_is_the_last_alpha_before_the_limit_is_first_crossed() {
        let c = curve(&[0.01, 0.02, 0.05, 0.1, 0.3]).unwrap();
        assert_eq!(
            c.alpha, AUTO_ALPHA_GRID[3],
            "a share equal to the limit is within it"
        );
        assert!(c.within_limit);
        assert_eq!(c.curve.len(), 5, "the walk stops at the first crossing");
        // A dip below the limit after a crossing is not reached.
        let c = curve(&[0.01, 0.2, 0.05]).unwrap();
        assert_eq!((c.alpha, c.curve.len()), (AUTO_ALPHA_GRID[0], 2));
    }

    #[test]
    fn choice_falls_back_to_the_smallest_alpha_and_says_so() {
        let c = curve(&[0.5]).unwrap();
        assert_eq!(c.alpha, AUTO_ALPHA_GRID[0]);
        assert!(!c.within_limit);
        let all = curve(&[0.0; AUTO_ALPHA_GRID.len()]).unwrap();
        assert_eq!(
            all.alpha, 2.0,
            "never above the limit: the largest grid value"
        );
        assert_eq!(all.curve.len(), AUTO_ALPHA_GRID.len());
    }
}
