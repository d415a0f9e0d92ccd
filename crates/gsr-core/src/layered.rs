//! The graph search without the edge list (docs/definition.md §5): the
//! distances to the goal found layer by layer, testing the augmented edges
//! as the search reaches them instead of storing them.
//!
//! On dense data (many demos through the same states) the augmented edges
//! outnumber the vertices a thousandfold and are the largest structure of a
//! run, while the search needs only `d`. The edges with a *covered* end (a
//! vertex whose candidate list holds its whole ball, [`EdgeTest`]) are few
//! (at most the list length per vertex) and are kept as an adjacency. The
//! rest join two *overflow* vertices; they are never stored:
//!
//! Breadth-first from the goal, layer `L` holds the vertices at distance
//! `L`. Before the layer expands, the overflow rows (grouped as the listed
//! search groups them, [`crate::groups::close_pair_plan`]) are sorted inside
//! each group into the frontier (`d = L`) and the open rows (not reached
//! yet); the done rows (`d < L`) are dropped. The layer computes the tiles
//! of its group pairs that touch a frontier row: frontier with frontier,
//! frontier with open. Every accepted pair is an edge (counted); its
//! open end is reached at `L + 1`, as it is by a dataset edge or a listed
//! edge of the frontier. A pair is therefore computed once in the whole
//! search, in the layer of its nearer end; the pairs of two vertices that
//! never reach the goal are computed at the end, for the count alone. So
//! the search does the work of one exact scan, holds `O(V (K + M))`
//! memory, and gives the distances and the edge counts of the listed search
//! exactly: every pair is decided by the same [`EdgeTest::accept`].

use crate::edges::{EdgeCounts, EdgeTest};
use crate::error::GsrError;
use crate::graph::Adjacency;
use crate::groups::close_pair_plan;
use crate::input::Episodes;
use crate::knn::{RowView, Spans, concat, scan_pairs_of};
use crate::progress::Progress;
use crate::search::UNREACHABLE;
use crate::vertices::Vertices;
use rayon::prelude::*;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

/// `d(v)` for every vertex ([`crate::search::distances_to_goal`] on the
/// edges of `test`) and the counts of those edges, without listing them.
/// [`GsrError::Cancelled`] once `progress` asks to stop.
pub(crate) fn distances_to_goal(
    test: &EdgeTest<'_>,
    vertices: &Vertices,
    episodes: &Episodes,
    progress: &dyn Progress,
) -> Result<(Vec<u32>, EdgeCounts), GsrError> {
    let n = vertices.len();
    let cross = |u: usize, v: usize| vertices.episode[u] != vertices.episode[v];
    let listed = concat(test.listed_pairs());
    let mut counts = EdgeCounts {
        edges: listed.len(),
        cross_episode: listed
            .par_iter()
            .filter(|&&(u, v)| cross(u as usize, v as usize))
            .count(),
        rescanned: 0,
        rescan_share: None,
    };
    let adjacency = Adjacency::from_pairs(n, &listed);
    drop(listed);
    let (overflow, limits) = test.overflow();
    counts.rescanned = overflow.len();
    let mut rows =
        (overflow.len() > 1).then(|| OverflowRows::new(test, &overflow, &limits, progress));
    drop((overflow, limits));
    counts.rescan_share = rows.as_ref().map(|r| r.share);

    // Set once a layer's scan reports a vertex, so each is reported once.
    let claimed: Vec<AtomicBool> = (0..n).map(|_| AtomicBool::new(false)).collect();
    let mut d = vec![UNREACHABLE; n];
    let mut frontier: Vec<usize> = (0..episodes.len())
        .filter(|&e| episodes.success(e))
        .map(|e| vertices.first[e + 1] - 1)
        .collect();
    frontier.iter().for_each(|&x| d[x] = 1);
    let mut layer = 1;
    while !frontier.is_empty() {
        let reached = match rows.as_mut() {
            Some(rows) => {
                let hits = rows.scan(test, &d, Some((layer, &claimed)), &cross, progress);
                if progress.cancelled() {
                    return Err(GsrError::Cancelled);
                }
                counts.edges += hits.edges;
                counts.cross_episode += hits.cross_episode;
                hits.reached
            }
            None => Vec::new(),
        };
        let mut next = Vec::new();
        let predecessors = frontier
            .iter()
            .filter(|&&x| !vertices.is_first(x))
            .map(|&x| x - 1);
        let listed = frontier
            .iter()
            .flat_map(|&x| adjacency.neighbors(x).iter().map(|&y| y as usize));
        for y in predecessors
            .chain(listed)
            .chain(reached.into_iter().map(|y| y as usize))
        {
            if d[y] == UNREACHABLE {
                d[y] = layer + 1;
                next.push(y);
            }
        }
        frontier = next;
        layer += 1;
    }
    if let Some(rows) = rows.as_mut() {
        // The pairs of vertices that never reach the goal, for the counts.
        let hits = rows.scan(test, &d, None, &cross, progress);
        if progress.cancelled() {
            return Err(GsrError::Cancelled);
        }
        counts.edges += hits.edges;
        counts.cross_episode += hits.cross_episode;
    }
    Ok((d, counts))
}

/// What the tiles of one layer found.
#[derive(Default)]
struct LayerHits {
    edges: usize,
    cross_episode: usize,
    /// Open ends of accepted pairs (a vertex may come more than once).
    reached: Vec<u32>,
}

/// The overflow rows not yet done, in scan order, each group kept sorted
/// into its frontier and open rows (module docs).
struct OverflowRows {
    dim: usize,
    ids: Vec<u32>,
    rows: Vec<f32>,
    sq: Vec<f32>,
    limits: Vec<f32>,
    /// The groups (row ranges) and the group pairs that may hold edges.
    groups: Spans,
    share: f64,
    /// Per group: how many frontier rows lead it, then how many open rows
    /// (its span holds both).
    front: Vec<usize>,
    open: Vec<usize>,
}

impl OverflowRows {
    fn new(test: &EdgeTest<'_>, overflow: &[u32], limits: &[f32], progress: &dyn Progress) -> Self {
        let plan = close_pair_plan(test.screen(), test.dim(), overflow, limits, progress);
        let (ids, rows, sq) = plan.rows.into_parts();
        let groups = plan.spans;
        let open = groups.spans.iter().map(Range::len).collect();
        Self {
            dim: test.dim(),
            ids,
            rows,
            sq,
            limits: plan.limits,
            front: vec![0; groups.spans.len()],
            open,
            groups,
            share: plan.share,
        }
    }

    /// Sorts every group into its frontier (`d = layer`) and open
    /// (unreached) rows, keeping index order inside each part, and drops
    /// the done rows: no later layer computes them again.
    fn sort_groups(&mut self, d: &[u32], layer: Option<u32>) {
        let class = |v: u32| match d[v as usize] {
            x if Some(x) == layer => 0u8,
            UNREACHABLE => 1,
            _ => 2,
        };
        let ids = &self.ids;
        let kept: Vec<(Vec<usize>, usize)> = self
            .groups
            .spans
            .par_iter()
            .map(|span| {
                let mut rows: Vec<(u8, usize)> = span
                    .clone()
                    .map(|r| (class(ids[r]), r))
                    .filter(|&(c, _)| c < 2)
                    .collect();
                rows.sort_by_key(|&(c, _)| c);
                let front = rows.iter().take_while(|&&(c, _)| c == 0).count();
                (rows.into_iter().map(|(_, r)| r).collect(), front)
            })
            .collect();
        let mut perm = Vec::with_capacity(self.ids.len());
        for (g, (rows, front)) in kept.into_iter().enumerate() {
            self.groups.spans[g] = perm.len()..perm.len() + rows.len();
            self.front[g] = front;
            self.open[g] = rows.len() - front;
            perm.extend(rows);
        }
        let dim = self.dim;
        let mut rows = vec![0.0f32; perm.len() * dim];
        rows.par_chunks_mut(dim)
            .zip(perm.par_iter())
            .for_each(|(dst, &p)| dst.copy_from_slice(&self.rows[p * dim..(p + 1) * dim]));
        self.rows = rows;
        self.ids = perm.iter().map(|&p| self.ids[p]).collect();
        self.sq = perm.iter().map(|&p| self.sq[p]).collect();
        self.limits = perm.iter().map(|&p| self.limits[p]).collect();
    }

    /// Layer `Some((L, claimed))`: the edges of the pairs that touch a
    /// frontier row and the open rows they reach, each reported once (the
    /// first report sets its `claimed` flag). `None`: the edges among the
    /// open rows (after the search, the vertices that never reach the goal).
    fn scan(
        &mut self,
        test: &EdgeTest<'_>,
        d: &[u32],
        layer: Option<(u32, &[AtomicBool])>,
        cross: &(dyn Fn(usize, usize) -> bool + Sync),
        progress: &dyn Progress,
    ) -> LayerHits {
        self.sort_groups(d, layer.map(|(l, _)| l));
        // Span 2g is group g's frontier rows, span 2g + 1 its open rows.
        let mut spans = Vec::with_capacity(2 * self.front.len());
        for (g, group) in self.groups.spans.iter().enumerate() {
            let split = group.start + self.front[g];
            spans.push(group.start..split);
            spans.push(split..split + self.open[g]);
        }
        let filled = |s: usize| !spans[s].is_empty();
        let mut tiles = Vec::new();
        for &(g, h) in &self.groups.tiles {
            let (fg, og, fh, oh) = (2 * g, 2 * g + 1, 2 * h, 2 * h + 1);
            let pairs: &[(usize, usize)] = match (layer.is_some(), g == h) {
                (true, true) => &[(fg, fg), (fg, og)],
                (true, false) => &[(fg, fh), (fg, oh), (og, fh)],
                (false, true) => &[(og, og)],
                (false, false) => &[(og, oh)],
            };
            tiles.extend(
                pairs
                    .iter()
                    .copied()
                    .filter(|&(a, b)| filled(a) && filled(b)),
            );
        }
        let spans = Spans::listed(spans, tiles);
        let view = RowView {
            ids: Some(&self.ids),
            rows: &self.rows,
            sq: &self.sq,
        };
        let parts = scan_pairs_of(
            &view,
            &self.limits,
            self.dim,
            &spans,
            "edge search",
            progress,
            |u, v, key, hits: &mut LayerHits| {
                if !test.accept(u, v, key) {
                    return;
                }
                hits.edges += 1;
                hits.cross_episode += usize::from(cross(u, v));
                if let Some((_, claimed)) = layer {
                    for y in [u, v] {
                        let first = || !claimed[y].swap(true, Ordering::Relaxed);
                        if d[y] == UNREACHABLE && !claimed[y].load(Ordering::Relaxed) && first() {
                            hits.reached.push(y as u32);
                        }
                    }
                }
            },
        );
        let (edges, cross_episode) = parts
            .iter()
            .fold((0, 0), |(e, c), h| (e + h.edges, c + h.cross_episode));
        LayerHits {
            edges,
            cross_episode,
            reached: concat(parts.into_iter().map(|h| h.reached).collect()),
        }
    }
}
