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

/// How many augmented edges a search found, and how it found them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EdgeCounts {
    /// Augmented edges (unordered pairs).
    pub edges: usize,
    /// Of those, the ones joining two episodes.
    pub cross_episode: usize,
    /// Vertices whose ball overflowed their candidate list.
    pub rescanned: usize,
    /// Share of the pairs of those vertices inside computed tiles (`None`
    /// with fewer than two of them).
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

/// The `i`-th of [`OVERFLOW_SAMPLES`] distinct indices below `n`: a walk
/// with a stride near `n` times the golden ratio's fraction, made prime to
/// `n`, so the samples spread over the whole range without following a
/// period of the data.
fn sample_index(i: usize, n: usize) -> usize {
    let mut stride = ((n as f64 * 0.618_033_988_75) as usize).max(1);
    while gcd(stride, n) != 1 {
        stride += 1;
    }
    ((i as u128 * stride as u128) % n as u128) as usize
}

/// Greatest common divisor.
fn gcd(a: usize, b: usize) -> usize {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// Overflowing vertices whose degrees [`EdgeTest::estimated_edges`] counts.
const OVERFLOW_SAMPLES: usize = 256;

/// The edge test of one alpha over a finished neighbour search: each
/// vertex's radius `alpha |Tol(v)|`, whether its candidate list holds its
/// whole ball ("covered"), and the decision for a screened pair. The listed
/// search ([`augmented_edges`]) and the layered one ([`crate::layered`])
/// both decide every pair here.
pub(crate) struct EdgeTest<'a> {
    exact: &'a ExactRows,
    screen: &'a Screening,
    dim: usize,
    cands: &'a Candidates,
    radius: Vec<f64>,
    covered: Vec<bool>,
}

impl<'a> EdgeTest<'a> {
    /// The test for tolerances `tol` (all `<= 0`) and `alpha`.
    pub fn new(
        exact: &'a ExactRows,
        screen: &'a Screening,
        dim: usize,
        cands: &'a Candidates,
        tol: &[f64],
        alpha: f64,
    ) -> Self {
        let radius: Vec<f64> = tol.iter().map(|t| alpha * t.abs()).collect();
        let mut test = Self {
            exact,
            screen,
            dim,
            cands,
            radius,
            covered: Vec::new(),
        };
        test.covered = (0..tol.len())
            .into_par_iter()
            .map(|v| {
                let r = test.radius[v];
                r == 0.0 || cands.excluded_bound(screen, v) > test.limit(r)
            })
            .collect();
        test
    }

    /// Vertices.
    pub fn len(&self) -> usize {
        self.radius.len()
    }

    /// The screening the keys of [`EdgeTest::accept`] come from.
    pub fn screen(&self) -> &'a Screening {
        self.screen
    }

    /// Feature columns.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Pruning threshold in screening units for a pair with radius `r`.
    fn limit(&self, r: f64) -> f64 {
        r * r * self.screen.scale2 * (1.0 + SQ_MARGIN)
    }

    /// Whether `u` and `v`, whose screening value is `key`, are joined:
    /// decided by the screening bounds when they are conclusive, by the
    /// exact distance otherwise. Symmetric in `u` and `v`.
    pub fn accept(&self, u: usize, v: usize, key: f32) -> bool {
        let r = self.radius[u].min(self.radius[v]);
        if r == 0.0 {
            return false;
        }
        let screen = self.screen;
        let slack = screen.slack(screen.norms[u], screen.norms[v]);
        let r2 = r * r * screen.scale2;
        if key as f64 - slack > r2 * (1.0 + SQ_MARGIN) {
            false
        } else if key as f64 + slack < r2 * (1.0 - SQ_MARGIN) {
            true
        } else {
            self.exact.d2(self.dim, u, v).sqrt() < r
        }
    }

    /// Every edge with a covered end, read from the covered ends' candidate
    /// lists (an edge needs `dist < alpha |Tol|` at both ends, so a covered
    /// end's list holds it): unordered pairs `u < v`, in parts.
    pub fn listed_pairs(&self) -> Vec<Vec<(u32, u32)>> {
        (0..self.len())
            .into_par_iter()
            .map(|v| {
                let mut out = Vec::new();
                self.covered_edges_of(v, |u| out.push((v.min(u) as u32, v.max(u) as u32)));
                out
            })
            .collect()
    }

    /// The partners `u` of the edges that covered vertex `v` reports (none
    /// unless `v` is covered; a pair of two covered ends is reported by the
    /// end with the smaller index), each given to `edge`.
    fn covered_edges_of(&self, v: usize, mut edge: impl FnMut(usize)) {
        if !self.covered[v] || self.radius[v] == 0.0 {
            return;
        }
        let stop = self.limit(self.radius[v]) + self.screen.slack_any(v);
        for c in self.cands.row(v) {
            if c.key as f64 > stop {
                break;
            }
            let u = c.idx as usize;
            // A covered partner with the smaller index reports the pair.
            if u == v || (self.covered[u] && u < v) {
                continue;
            }
            if self.accept(v, u, c.key) {
                edge(u);
            }
        }
    }

    /// An estimate of the augmented edges, before any is listed: the edges
    /// with a covered end, counted exactly from the lists, and those among
    /// the overflowing vertices from [`OVERFLOW_SAMPLES`] of them (taken
    /// with a stride prime to their number, so they do not follow the
    /// episodes' period): each one's exact count of overflowing partners, averaged,
    /// times half their number. Costs `OVERFLOW_SAMPLES` exact distances
    /// per overflowing vertex (nothing on sparse data, where none overflow).
    pub fn estimated_edges(&self) -> f64 {
        let covered: usize = (0..self.len())
            .into_par_iter()
            .map(|v| {
                let mut n = 0;
                self.covered_edges_of(v, |_| n += 1);
                n
            })
            .sum();
        let (overflow, _) = self.overflow();
        let samples = OVERFLOW_SAMPLES.min(overflow.len());
        let mean_degree = (0..samples)
            .into_par_iter()
            .map(|i| {
                let u = overflow[sample_index(i, overflow.len())] as usize;
                overflow
                    .iter()
                    .filter(|&&v| {
                        let v = v as usize;
                        let r = self.radius[u].min(self.radius[v]);
                        v != u && self.exact.d2(self.dim, u, v) < r * r
                    })
                    .count() as f64
            })
            .sum::<f64>()
            / samples.max(1) as f64;
        covered as f64 + mean_degree * overflow.len() as f64 / 2.0
    }

    /// The vertices whose ball overflowed their candidate lists (ascending),
    /// whose edges among themselves only an exact scan finds, and the
    /// largest screening value an edge at each can have (rounded up to f32).
    pub fn overflow(&self) -> (Vec<u32>, Vec<f32>) {
        let ids: Vec<u32> = (0..self.len() as u32)
            .filter(|&v| !self.covered[v as usize])
            .collect();
        let limits = ids
            .iter()
            .map(|&v| {
                let v = v as usize;
                let t = self.limit(self.radius[v]) + self.screen.slack_any(v);
                (t as f32).next_up()
            })
            .collect();
        (ids, limits)
    }
}

/// Finds every augmented edge of `test` and lists it. The exact scan of
/// overflowing balls (the long part on dense data) runs here, or through
/// `scan` when given; here it stops early once `progress` is cancelled; the
/// edge set is then incomplete and the caller must check.
pub(crate) fn augmented_edges(
    test: &EdgeTest<'_>,
    scan: Option<&dyn OverflowScan>,
    progress: &dyn Progress,
) -> Result<AugmentedEdges, GsrError> {
    let (screen, dim, n) = (test.screen, test.dim, test.len());
    let mut parts = test.listed_pairs();
    let (overflow, key_limit) = test.overflow();
    let rescanned = overflow.len();
    let mut rescan_share = None;
    if rescanned > 1 {
        tracing::debug!(
            rescanned,
            "exact edge scan of vertices whose ball overflowed"
        );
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
                        if test.accept(u, v, key) {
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
                if let Some(&(u, v, _)) = found.iter().find(|&&(u, v, _)| u >= v || v as usize >= n)
                {
                    return Err(GsrError::SavedSearch(format!(
                        "split edge scan: a pair ({u}, {v}) that is not of two vertices u < v"
                    )));
                }
                parts.push(
                    found
                        .into_par_iter()
                        .filter(|&(u, v, key)| test.accept(u as usize, v as usize, key))
                        .map(|(u, v, _)| (u, v))
                        .collect(),
                );
            }
        }
    }
    // One allocation of the exact size: the pair list can be the largest
    // structure of a run.
    let mut pairs = concat(parts);
    pairs.par_sort_unstable();
    // A scan elsewhere may report a pair twice; the local paths never do.
    pairs.dedup();
    Ok(AugmentedEdges {
        pairs,
        rescanned,
        rescan_share,
    })
}

impl AugmentedEdges {
    /// The counts of this edge set, for `vertices`.
    pub(crate) fn counts(&self, vertices: &crate::Vertices) -> EdgeCounts {
        let episode = |v: u32| vertices.episode[v as usize];
        EdgeCounts {
            edges: self.pairs.len(),
            cross_episode: self
                .pairs
                .par_iter()
                .filter(|&&(u, v)| episode(u) != episode(v))
                .count(),
            rescanned: self.rescanned,
            rescan_share: self.rescan_share,
        }
    }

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
