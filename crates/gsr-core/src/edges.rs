//! Augmented edges over all pairs of vertices (docs/definition.md §4; paper Eq. 4).
//!
//! `u != v` are joined (both directions) iff
//! `dist(u, v) < alpha * min(|Tol(u)|, |Tol(v)|)`. The search reuses the
//! neighbour search's candidate lists: when a vertex's list provably holds its
//! whole ball of radius `alpha |Tol(v)|` (every vertex outside the list is
//! farther, by the screening bound), its edges are read from the list. Pairs of
//! vertices whose balls both overflow their lists are found by an exact scan of
//! those vertices against each other, skipping groups of them proven farther
//! apart than their radii ([`crate::groups`]). Every accepted pair is checked with the
//! exact distance, so the edge set is exactly the spec's.

use rayon::prelude::*;

use crate::distance::{ExactRows, Screening};
use crate::error::GsrError;
use crate::groups::scan_close_pairs;
use crate::knn::{
    Candidates, Gathered, RowView, Spans, concat, scan_pairs_of, scan_unordered_pairs,
};
use crate::progress::{NoProgress, Progress};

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
    /// Share of the pairs of the rescanned vertices whose screening values
    /// were computed (below 1 where groups of them were proven far apart);
    /// `None` when no local rescan ran.
    pub rescan_share: Option<f64>,
}

/// The vertices whose edge ball overflowed their candidate lists, as the
/// rescan sees them: global indices (ascending), f32 screening rows, squared
/// norms and the largest screening value an edge at each can have.
#[derive(Debug, Clone, Copy)]
pub struct OverflowRows<'a> {
    /// Global vertex index of each row, ascending.
    pub ids: &'a [u32],
    /// Row-major screening rows.
    pub rows: &'a [f32],
    /// `|row|^2` of each row.
    pub sq_norms: &'a [f32],
    /// Key limit of each row: a pair is a candidate when its screening value
    /// is below both rows' limits.
    pub limits: &'a [f32],
}

impl OverflowRows<'_> {
    fn view(&self) -> RowView<'_> {
        RowView {
            ids: Some(self.ids),
            rows: self.rows,
            sq: self.sq_norms,
        }
    }

    fn check(&self) -> Result<usize, GsrError> {
        let n = self.ids.len();
        let bad = |what: String| GsrError::SavedSearch(format!("split edge scan: {what}"));
        if n == 0 || self.sq_norms.len() != n || self.limits.len() != n {
            return Err(bad(format!(
                "{n} ids, {} norms and {} limits",
                self.sq_norms.len(),
                self.limits.len()
            )));
        }
        if self.rows.is_empty() || !self.rows.len().is_multiple_of(n) {
            return Err(bad(format!(
                "{} screening values for {n} rows",
                self.rows.len()
            )));
        }
        Ok(self.rows.len() / n)
    }
}

/// Where the rescan of overflowing balls runs: here by default, or on a
/// cluster (`gsr.distributed` hands it to Ray tasks running
/// [`overflow_pairs`]).
pub trait OverflowScan: Sync {
    /// Every pair `(u, v)`, `u < v` (global indices), of `rows` whose
    /// screening value is below both rows' limits, with that value, in any
    /// order and each pair once.
    fn candidate_pairs(&self, rows: &OverflowRows<'_>) -> Result<Vec<(u32, u32, f32)>, GsrError>;
}

/// The kernel of one overflow-scan task: the candidate pairs among the rows
/// of `a` (`b = None`) or between the rows of `a` and those of `b` (blocks of
/// one [`OverflowRows`], `a` before `b`). Runs on the current rayon pool.
pub fn overflow_pairs(
    a: &OverflowRows<'_>,
    b: Option<&OverflowRows<'_>>,
) -> Result<Vec<(u32, u32, f32)>, GsrError> {
    let dim = a.check()?;
    let visit = |u: usize, v: usize, key: f32, out: &mut Vec<(u32, u32, f32)>| {
        out.push((u.min(v) as u32, u.max(v) as u32, key));
    };
    let Some(b) = b else {
        let parts =
            scan_unordered_pairs(&a.view(), a.limits, dim, "edge rescan", &NoProgress, visit);
        return Ok(concat(parts));
    };
    if b.check()? != dim {
        return Err(GsrError::SavedSearch(
            "split edge scan: blocks of different dimensions".into(),
        ));
    }
    let ids = [a.ids, b.ids].concat();
    let (rows, sq, limits) = (
        [a.rows, b.rows].concat(),
        [a.sq_norms, b.sq_norms].concat(),
        [a.limits, b.limits].concat(),
    );
    let all = OverflowRows {
        ids: &ids,
        rows: &rows,
        sq_norms: &sq,
        limits: &limits,
    };
    let spans = Spans::between(ids.len(), a.ids.len());
    let parts = scan_pairs_of(
        &all.view(),
        &limits,
        dim,
        &spans,
        "edge rescan",
        &NoProgress,
        visit,
    );
    Ok(concat(parts))
}

/// Finds every augmented edge for tolerances `tol` (all `<= 0`) and `alpha`.
/// The exact scan of overflowing balls (the long part on dense data) runs
/// here, or through `scan` when given; here it stops early once `progress`
/// is cancelled; the edge set is then incomplete and the caller must check.
#[allow(clippy::too_many_arguments)]
pub(crate) fn augmented_edges(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    cands: &Candidates,
    tol: &[f64],
    alpha: f64,
    scan: Option<&dyn OverflowScan>,
    progress: &dyn Progress,
) -> Result<AugmentedEdges, GsrError> {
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
    let mut rescan_share = None;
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
        match scan {
            None => {
                let found = scan_close_pairs(
                    screen,
                    dim,
                    &overflow,
                    &key_limit,
                    "edge rescan",
                    progress,
                    |u, v, key, out| {
                        if accept(u, v, key) {
                            out.push((u as u32, v as u32));
                        }
                    },
                );
                rescan_share = Some(found.computed_share);
                parts.extend(found.parts);
            }
            Some(scan) => {
                let sub = Gathered::new(screen, dim, overflow);
                let view = sub.view();
                let rows = OverflowRows {
                    ids: &sub.ids,
                    rows: view.rows,
                    sq_norms: view.sq,
                    limits: &key_limit,
                };
                let found = scan.candidate_pairs(&rows)?;
                let n = tol.len();
                if let Some(&(u, v, _)) = found.iter().find(|&&(u, v, _)| u >= v || v as usize >= n)
                {
                    return Err(GsrError::SavedSearch(format!(
                        "split edge scan: a pair ({u}, {v}) that is not of two vertices u < v"
                    )));
                }
                parts.push(
                    found
                        .into_par_iter()
                        .filter(|&(u, v, key)| accept(u as usize, v as usize, key))
                        .map(|(u, v, _)| (u, v))
                        .collect(),
                );
            }
        }
    }
    // One allocation of the exact size: the pair list can be the largest
    // structure of a run.
    let mut pairs = concat(parts);
    pairs.sort_unstable();
    // A scan elsewhere may report a pair twice; the local paths never do.
    pairs.dedup();
    Ok(AugmentedEdges {
        pairs,
        rescanned,
        rescan_share,
    })
}

impl AugmentedEdges {
    /// Applies the optional degree cap (docs/definition.md §4): every vertex keeps its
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
            rescan_share: self.rescan_share,
        }
    }
}
