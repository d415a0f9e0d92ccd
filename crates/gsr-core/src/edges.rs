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
use crate::knn::{Candidates, Gathered, scan_pairs};

/// Relative margin that keeps squared-distance pruning safe against the rounding
/// of `sqrt` and of `r * r`.
const SQ_MARGIN: f64 = 1.0 + 1e-9;

/// The augmented edge set.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AugmentedEdges {
    /// Unordered pairs `(u, v)` with `u < v`, sorted.
    pub pairs: Vec<(u32, u32)>,
    /// Exact squared distance of each pair.
    pub d2: Vec<f64>,
    /// Vertices whose ball overflowed their candidate list (rescanned exactly).
    pub rescanned: usize,
}

/// Finds every augmented edge for tolerances `tol` (all `<= 0`) and `alpha`.
pub(crate) fn augmented_edges(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    cands: &Candidates,
    tol: &[f64],
    alpha: f64,
) -> AugmentedEdges {
    let n = tol.len();
    let radius: Vec<f64> = tol.iter().map(|t| alpha * t.abs()).collect();
    let scale2 = screen.scale2;
    // Pruning threshold in screening units for a pair with radius `r`.
    let limit = |r: f64| r * r * scale2 * SQ_MARGIN;
    let covered: Vec<bool> = (0..n)
        .into_par_iter()
        .map(|v| radius[v] == 0.0 || cands.excluded_bound(screen, v) > limit(radius[v]))
        .collect();
    let accept = |u: usize, v: usize, key: f32| -> Option<f64> {
        let r = radius[u].min(radius[v]);
        if r == 0.0 || screen.lower_bound(key, u, v) > limit(r) {
            return None;
        }
        let d2 = exact.d2(dim, u, v);
        (d2.sqrt() < r).then_some(d2)
    };
    let from_lists: Vec<Vec<(u32, u32, f64)>> = (0..n)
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
                if let Some(d2) = accept(v, u, c.key) {
                    out.push((v.min(u) as u32, v.max(u) as u32, d2));
                }
            }
            out
        })
        .collect();
    let mut found: Vec<(u32, u32, f64)> = from_lists.into_iter().flatten().collect();
    let overflow: Vec<u32> = (0..n as u32).filter(|&v| !covered[v as usize]).collect();
    let rescanned = overflow.len();
    if rescanned > 1 {
        tracing::debug!(rescanned, "exact edge scan of vertices whose ball overflowed");
        let sub = Gathered::new(screen, dim, overflow);
        let view = sub.view();
        let mut state: Vec<Vec<(u32, u32, f64)>> = vec![Vec::new(); sub.ids.len()];
        scan_pairs(&view, &view, dim, &mut state, |out, u, v, key| {
            if u < v
                && let Some(d2) = accept(u, v, key)
            {
                out.push((u as u32, v as u32, d2));
            }
        });
        found.extend(state.into_iter().flatten());
    }
    found.sort_unstable_by_key(|&(u, v, _)| (u, v));
    AugmentedEdges {
        pairs: found.iter().map(|&(u, v, _)| (u, v)).collect(),
        d2: found.iter().map(|&(_, _, d2)| d2).collect(),
        rescanned,
    }
}

impl AugmentedEdges {
    /// Applies the optional degree cap (GSR_SPEC.md §4): every vertex keeps its
    /// `cap` nearest qualifying partners (ties by smaller index), and an edge
    /// stays when either of its ends keeps it.
    pub fn capped(self, vertices: usize, cap: usize) -> Self {
        let mut incident: Vec<Vec<(f64, u32, usize)>> = vec![Vec::new(); vertices];
        for (e, (&(u, v), &d2)) in self.pairs.iter().zip(&self.d2).enumerate() {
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
        let mut pairs = Vec::new();
        let mut d2 = Vec::new();
        for (e, kept) in keep.into_iter().enumerate() {
            if kept {
                pairs.push(self.pairs[e]);
                d2.push(self.d2[e]);
            }
        }
        Self {
            pairs,
            d2,
            rescanned: self.rescanned,
        }
    }
}
