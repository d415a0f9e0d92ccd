//! Augmented edges over all pairs of vertices (GSR_SPEC.md §4; paper Eq. 4).
//!
//! `u != v` are joined (both directions) iff
//! `dist(u, v) < alpha * min(|Tol(u)|, |Tol(v)|)`. The search reuses the
//! neighbour search's candidate lists: when a vertex's list provably holds its
//! whole ball of radius `alpha |Tol(v)|` (every vertex outside the list is
//! farther, by the screening bound), its edges are read from the list. Pairs of
//! vertices whose balls both overflow their lists are found by an exact scan of
//! those vertices against each other. Every accepted pair is checked with the
//! exact distance, so the edge set is exactly the spec's.

use rayon::prelude::*;

use crate::distance::{ExactRows, Screening};
use crate::knn::{Candidates, Gathered, concat, scan_unordered_pairs};
use crate::progress::Progress;

/// Relative margin that keeps squared-distance decisions made on bounds safe
/// against the rounding of `sqrt` and of `r * r`.
const SQ_MARGIN: f64 = 1e-9;

/// The augmented edge set.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AugmentedEdges {
    /// Unordered pairs `(u, v)` with `u < v`, sorted.
    pub pairs: Vec<(u32, u32)>,
    /// Vertices whose ball overflowed their candidate list (rescanned exactly).
    pub rescanned: usize,
}

/// Finds every augmented edge for tolerances `tol` (all `<= 0`) and `alpha`.
/// The exact scan of overflowing balls (the long part on dense data) stops
/// early once `progress` is cancelled; the edge set is then incomplete and
/// the caller must check.
pub(crate) fn augmented_edges(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    cands: &Candidates,
    tol: &[f64],
    alpha: f64,
    progress: &dyn Progress,
) -> AugmentedEdges {
    let n = tol.len();
    let radius: Vec<f64> = tol.iter().map(|t| alpha * t.abs()).collect();
    let scale2 = screen.scale2;
    // Pruning threshold in screening units for a pair with radius `r`.
    let limit = |r: f64| r * r * scale2 * (1.0 + SQ_MARGIN);
    let covered: Vec<bool> = (0..n)
        .into_par_iter()
        .map(|v| radius[v] == 0.0 || cands.excluded_bound(screen, v) > limit(radius[v]))
        .collect();
    // The edge test: decided by the screening bounds when they are conclusive,
    // by the exact distance otherwise.
    let accept = |u: usize, v: usize, key: f32| -> bool {
        let r = radius[u].min(radius[v]);
        if r == 0.0 {
            return false;
        }
        let slack = screen.slack(screen.norms[u], screen.norms[v]);
        let r2 = r * r * scale2;
        if key as f64 - slack > r2 * (1.0 + SQ_MARGIN) {
            false
        } else if key as f64 + slack < r2 * (1.0 - SQ_MARGIN) {
            true
        } else {
            exact.d2(dim, u, v).sqrt() < r
        }
    };
    let from_lists: Vec<Vec<(u32, u32)>> = (0..n)
        .into_par_iter()
        .map(|v| {
            let mut out = Vec::new();
            if !covered[v] || radius[v] == 0.0 {
                return out;
            }
            let stop = limit(radius[v]) + screen.slack_any(v);
            for c in cands.row(v) {
                if c.key as f64 > stop {
                    break;
                }
                let u = c.idx as usize;
                // A covered partner with the smaller index reports the pair.
                if u == v || (covered[u] && u < v) {
                    continue;
                }
                if accept(v, u, c.key) {
                    out.push((v.min(u) as u32, v.max(u) as u32));
                }
            }
            out
        })
        .collect();
    let mut parts = from_lists;
    let overflow: Vec<u32> = (0..n as u32).filter(|&v| !covered[v as usize]).collect();
    let rescanned = overflow.len();
    if rescanned > 1 {
        tracing::debug!(
            rescanned,
            "exact edge scan of vertices whose ball overflowed"
        );
        // Largest screening value an edge at `v` can have, rounded up to f32.
        let key_limit: Vec<f32> = overflow
            .iter()
            .map(|&v| {
                let v = v as usize;
                let t = limit(radius[v]) + screen.slack_any(v);
                (t as f32).next_up()
            })
            .collect();
        let sub = Gathered::new(screen, dim, overflow);
        parts.extend(scan_unordered_pairs(
            &sub.view(),
            &key_limit,
            dim,
            "edge rescan",
            progress,
            |u, v, key, out| {
                if accept(u, v, key) {
                    out.push((u as u32, v as u32));
                }
            },
        ));
    }
    // One allocation of the exact size: the pair list can be the largest
    // structure of a run.
    let mut pairs = concat(parts);
    pairs.sort_unstable();
    AugmentedEdges { pairs, rescanned }
}

impl AugmentedEdges {
    /// Applies the optional degree cap (GSR_SPEC.md §4): every vertex keeps its
    /// `cap` nearest qualifying partners by exact distance (ties by smaller
    /// index), and an edge stays when either of its ends keeps it.
    pub(crate) fn capped(self, exact: &ExactRows, dim: usize, vertices: usize, cap: usize) -> Self {
        let d2: Vec<f64> = self
            .pairs
            .par_iter()
            .map(|&(u, v)| exact.d2(dim, u as usize, v as usize))
            .collect();
        let mut incident: Vec<Vec<(f64, u32, usize)>> = vec![Vec::new(); vertices];
        for (e, (&(u, v), &d2)) in self.pairs.iter().zip(&d2).enumerate() {
            incident[u as usize].push((d2, v, e));
            incident[v as usize].push((d2, u, e));
        }
        let mut keep = vec![false; self.pairs.len()];
        for list in &mut incident {
            list.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for &(_, _, e) in list.iter().take(cap) {
                keep[e] = true;
            }
        }
        let pairs = self
            .pairs
            .into_iter()
            .zip(keep)
            .filter_map(|(p, kept)| kept.then_some(p))
            .collect();
        Self {
            pairs,
            rescanned: self.rescanned,
        }
    }
}
