//! Approximate neighbour search (`--knn approx`): candidates from an HNSW
//! index, every decision re-checked with exact f64 distances.
//!
//! The exact engine ([`crate::knn`]) costs one pass over all vertex pairs,
//! `V^2 D / 2` multiply-adds: hours at millions of vertices. Here the
//! candidates come from a hierarchical navigable small-world graph (HNSW,
//! the usearch library) built over the f32 screening rows, and everything
//! GSR decides from them is decided exactly:
//!
//! * the `k` nearest of each vertex are the `k` smallest *exact* distances
//!   among its [`CANDIDATES`] index candidates (the vertex itself always
//!   included), ties by the smaller index, as the spec orders them;
//!   after one refinement round (a list merged with the lists of its
//!   [`REFINE_FROM`] nearest);
//! * a vertex's augmented edges are read from its candidates when the
//!   farthest of them lies beyond its radius `alpha |Tol(v)|`; when the ball
//!   reaches past them it is walked over the candidate lists (from each
//!   vertex found inside, its candidates are tried); every edge is accepted
//!   on its exact distance for the run's tolerances.
//!
//! So an approximate run may miss a neighbour or an edge that the index and
//! the walk did not reach (and a missed neighbour can shift a tolerance, so
//! an edge), but every distance it uses is exact and every edge it keeps
//! satisfies §4 for its own tolerances. The index is built by one thread,
//! in vertex order, so its graph, and so every result, is the same on every
//! run and for any thread count; queries run on all threads.

use rayon::prelude::*;
use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

use crate::distance::{ExactRows, Screening};
use crate::edges::AugmentedEdges;
use crate::error::GsrError;
use crate::knn::{Cand, Candidates, Knn};
use crate::params::KnnMethod;
use crate::progress::Progress;

/// Links per vertex in the HNSW graph (usearch's `connectivity`).
pub const CONNECTIVITY: usize = 16;
/// Breadth of the candidate search while the graph is built.
pub const EXPANSION_ADD: usize = 96;
/// Breadth of the candidate search of a query (at least the count asked for).
pub const EXPANSION_SEARCH: usize = 64;
/// Candidates asked of the index per vertex (at least `max(K + 1, M)`).
pub const CANDIDATES: usize = 32;
/// How many of a vertex's nearest candidates lend it their own candidate
/// lists in the refinement round.
pub const REFINE_FROM: usize = 8;

/// Vertices per unit of progress and per cancellation check.
const CHUNK: usize = 1024;

/// Relative margin on squared-distance comparisons made from f32 keys.
const KEY_MARGIN: f64 = 1e-5;

/// Cost-model constants fitted on this project's 2-core x86-64 machine to
/// the runs of docs/BENCHMARKS.md ("Approximate neighbours", "Out of core";
/// refitted 2026-12-18 for the connectivity-16 index): seconds per
/// multiply-add of the whole exact run on one thread (2.7e-11 to 3.2e-11 on
/// 43k-861k vertices of 128-512 dimensions, 5.4e-11 on the dense 64-D set);
/// seconds per vertex per dimension of the index build (one thread) and of
/// the queries, refinement and edge walks (per thread), split as before the
/// refit and scaled to the measured 1.5e-6 to 2.9e-6 s per vertex and
/// dimension on 2 threads (5.5e-6 on the dense set).
const EXACT_SECONDS_PER_MAC: f64 = 3.0e-11;
const APPROX_BUILD_SECONDS: f64 = 2.7e-7;
const APPROX_QUERY_SECONDS: f64 = 4.5e-6;

/// The size model of `--knn auto` ([`auto_method`]): approximate when the
/// exact run is predicted to take over a minute and at least 3x longer than
/// the approximate one (from about a million vertices on 2 threads, at any
/// dimension).
pub fn prefer_approx(vertices: usize, dim: usize, threads: usize) -> bool {
    let (v, d, t) = (vertices as f64, dim as f64, threads.max(1) as f64);
    let exact = v * v * d / 2.0 * EXACT_SECONDS_PER_MAC / t;
    let approx = v * d * (APPROX_BUILD_SECONDS + APPROX_QUERY_SECONDS / t);
    exact > 60.0 && exact > 3.0 * approx
}

/// Vertices whose edge balls [`estimated_edges`] measures.
const BALL_SAMPLES: usize = 64;

/// An estimate of the augmented edges at `alpha`, before any neighbour
/// search, from [`BALL_SAMPLES`] vertices spread evenly through the set: for
/// each, its exact distances to every vertex give its `M` nearest, hence
/// its `Tol`, and the count of vertices inside its ball `alpha |Tol|`; the
/// mean count (less the vertex itself) times `V / 2`. A ball counted at one
/// end's radius holds at least that end's edges, so each sampled count errs
/// high; the mean of a sample is an estimate (within 4% on the dense 10M x
/// 64 set, docs/BENCHMARKS.md), good for the orders of magnitude
/// [`auto_method`] compares. Costs `BALL_SAMPLES x V` exact distances.
pub fn estimated_edges(
    exact: &ExactRows,
    dim: usize,
    raw_tolerance: &[f64],
    tol_neighbors: usize,
    alpha: f64,
) -> f64 {
    let n = raw_tolerance.len();
    let samples = BALL_SAMPLES.min(n);
    let mean_ball: f64 = (0..samples)
        .into_par_iter()
        .map(|i| {
            let v = i * n / samples;
            let mut d: Vec<(f64, usize)> = (0..n).map(|u| (exact.d2(dim, v, u), u)).collect();
            let m = tol_neighbors.min(n);
            d.select_nth_unstable_by(m - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let tol = d[..m].iter().map(|&(_, u)| raw_tolerance[u]).sum::<f64>() / m as f64;
            let r2 = (alpha * tol).powi(2);
            d.iter().filter(|&&(d2, u)| u != v && d2 < r2).count() as f64
        })
        .sum::<f64>()
        / samples.max(1) as f64;
    mean_ball * n as f64 / 2.0
}

/// What `--knn auto` runs: approximate when [`prefer_approx`] says so by
/// size and the edge list that the approximate run must hold (it has no
/// layered search; [`estimated_edges`] of them at
/// [`crate::memory::LISTED_BYTES_PER_EDGE`])
/// fits in half the `budget` bytes ([`crate::memory::Budget`]); exact otherwise. Dense data (many
/// demos through the same states) grows its edges as `V^2`, so at millions
/// of vertices only the exact run, searching layer by layer, can finish.
pub fn auto_method(
    vertices: usize,
    dim: usize,
    threads: usize,
    edges: impl FnOnce() -> f64,
    budget: u64,
) -> KnnMethod {
    if !prefer_approx(vertices, dim, threads) {
        return KnnMethod::Exact;
    }
    let edges = edges();
    let needed = edges * crate::memory::LISTED_BYTES_PER_EDGE;
    let fits = needed <= budget as f64 / 2.0;
    tracing::info!(
        estimated_edges = edges,
        needed_gb = needed / 1e9,
        budget_gb = budget as f64 / 1e9,
        "knn auto: the size model prefers approx; {}",
        if fits {
            "its edge list fits"
        } else {
            "its edge list would not fit, exact runs"
        }
    );
    if fits {
        KnnMethod::Approx
    } else {
        KnnMethod::Exact
    }
}

/// An HNSW index over the screening rows of all vertices.
pub(crate) struct AnnIndex {
    index: Index,
    vertices: usize,
}

fn index_error(what: &'static str, e: impl std::fmt::Display) -> GsrError {
    GsrError::Index {
        what,
        reason: e.to_string(),
    }
}

impl AnnIndex {
    /// Builds the index, one vertex after another (a fixed graph; see the
    /// module docs). Stops with [`GsrError::Cancelled`] when asked to.
    fn build(screen: &Screening, dim: usize, progress: &dyn Progress) -> Result<Self, GsrError> {
        let vertices = screen.sq_norms.len();
        let options = IndexOptions {
            dimensions: dim,
            metric: MetricKind::L2sq,
            quantization: ScalarKind::F32,
            connectivity: CONNECTIVITY,
            expansion_add: EXPANSION_ADD,
            expansion_search: EXPANSION_SEARCH,
            multi: false,
        };
        let index = Index::new(&options).map_err(|e| index_error("create", e))?;
        index
            .reserve_capacity_and_threads(vertices, rayon::current_num_threads())
            .map_err(|e| index_error("reserve", e))?;
        progress.begin("index build", vertices.div_ceil(CHUNK) as u64);
        for start in (0..vertices).step_by(CHUNK) {
            if progress.cancelled() {
                return Err(GsrError::Cancelled);
            }
            for v in start..(start + CHUNK).min(vertices) {
                index
                    .add(v as u64, &screen.rows[v * dim..(v + 1) * dim])
                    .map_err(|e| index_error("add", e))?;
            }
            progress.advance(1);
        }
        progress.end();
        Ok(Self { index, vertices })
    }

    /// Up to `count` approximate nearest vertices of vertex `v`, as the index
    /// orders them.
    fn nearest(
        &self,
        screen: &Screening,
        dim: usize,
        v: usize,
        count: usize,
    ) -> Result<Vec<u32>, GsrError> {
        let count = count.min(self.vertices);
        let query = &screen.rows[v * dim..(v + 1) * dim];
        // usearch searches at least as broadly as the count asked for.
        let found = self
            .index
            .search(query, count)
            .map_err(|e| index_error("search", e))?;
        Ok(found.keys.into_iter().map(|k| k as u32).collect())
    }
}

/// Exact squared distances from `v` to `ids` (and to `v` itself), sorted by
/// distance then index, duplicates removed.
fn exact_sorted(exact: &ExactRows, dim: usize, v: usize, ids: &[u32]) -> Vec<(f64, u32)> {
    let mut out: Vec<(f64, u32)> = std::iter::once(v as u32)
        .chain(ids.iter().copied())
        .map(|u| (exact.d2(dim, v, u as usize), u))
        .collect();
    out.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    out.dedup_by_key(|x| x.1);
    out
}

/// `f(state, v)` for every vertex in parallel chunks, with progress and
/// cancellation; `init` makes each worker's scratch state.
fn map_vertices<S, T: Send>(
    n: usize,
    stage: &'static str,
    progress: &dyn Progress,
    init: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, usize) -> Result<T, GsrError> + Sync,
) -> Result<Vec<T>, GsrError> {
    progress.begin(stage, n.div_ceil(CHUNK) as u64);
    let out: Result<Vec<Vec<T>>, GsrError> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map_init(&init, |state, c| {
            if progress.cancelled() {
                return Err(GsrError::Cancelled);
            }
            let part = (c * CHUNK..((c + 1) * CHUNK).min(n))
                .map(|v| f(state, v))
                .collect::<Result<Vec<T>, GsrError>>();
            progress.advance(1);
            part
        })
        .collect();
    progress.end();
    Ok(crate::knn::concat(out?))
}

/// The `k` nearest of every vertex (self included) and its candidate list,
/// with exact distances: the index's candidates, then one refinement round
/// (each list merged with the lists of its [`REFINE_FROM`] nearest), which
/// recovers most neighbours the graph search missed. The index is dropped
/// after its queries: the edge search walks the lists.
pub(crate) fn approx_search(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    k: usize,
    progress: &dyn Progress,
) -> Result<(Knn, Candidates), GsrError> {
    let index = AnnIndex::build(screen, dim, progress)?;
    let v = screen.sq_norms.len();
    let cap = CANDIDATES.max(k).min(v);
    let k = k.min(v);
    let first = map_vertices(
        v,
        "approximate neighbours",
        progress,
        || (),
        |_, u| {
            let mut found = exact_sorted(exact, dim, u, &index.nearest(screen, dim, u, cap)?);
            found.truncate(cap);
            Ok(found)
        },
    )?;
    drop(index);
    let rows = map_vertices(
        v,
        "neighbour refinement",
        progress,
        || (),
        |_, u| {
            // The own list keeps its distances; only the lent vertices new
            // to it are measured.
            let own = &first[u];
            let mut lent: Vec<u32> = own
                .iter()
                .take(REFINE_FROM)
                .flat_map(|&(_, w)| first[w as usize].iter().map(|&(_, i)| i))
                .filter(|i| !own.iter().any(|x| x.1 == *i))
                .collect();
            lent.sort_unstable();
            lent.dedup();
            let mut found = own.clone();
            found.extend(lent.into_iter().map(|i| (exact.d2(dim, u, i as usize), i)));
            found.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            found.truncate(cap);
            Ok(found)
        },
    )?;
    drop(first);
    let mut knn = Knn {
        k,
        idx: Vec::with_capacity(v * k),
        d2: Vec::with_capacity(v * k),
        rescanned: 0,
        screen: crate::knn::PairScreen::Whole,
    };
    let mut lists = Vec::with_capacity(v * cap);
    let mut lens = Vec::with_capacity(v);
    let pad = Cand {
        key: f32::INFINITY,
        idx: u32::MAX,
    };
    for (u, row) in rows.into_iter().enumerate() {
        // The index found fewer than `k` (it cannot for a connected graph of
        // at least `k` vertices): read the row exactly.
        let row = if row.len() < k {
            knn.rescanned += 1;
            let all: Vec<u32> = (0..v as u32).collect();
            let mut all = exact_sorted(exact, dim, u, &all);
            all.truncate(cap);
            all
        } else {
            row
        };
        for &(d2, i) in &row[..k] {
            knn.idx.push(i);
            knn.d2.push(d2);
        }
        lens.push(row.len());
        lists.extend(row.iter().map(|&(d2, idx)| Cand {
            key: (d2 * screen.scale2) as f32,
            idx,
        }));
        lists.resize((u + 1) * cap, pad);
    }
    let cands = Candidates {
        cap,
        lists,
        lens,
        complete: cap == v,
    };
    Ok((knn, cands))
}

/// The vertices around `v` closer than exact distance `r`, as far as the
/// candidate lists reach: its own list when that reaches past `r`, else a
/// walk over the lists (from each vertex found inside the ball, its
/// candidates are tried). `seen` is a per-thread scratch of marks. Returns
/// `(d2, u)` pairs and whether the walk was needed.
fn ball(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    cands: &Candidates,
    v: usize,
    r: f64,
    seen: &mut Marks,
) -> (Vec<(f64, u32)>, bool) {
    let r2 = r * r;
    let beyond = |key: f32| key as f64 > r2 * screen.scale2 * (1.0 + KEY_MARGIN);
    let list = cands.row(v);
    if cands.complete || list.last().is_some_and(|c| beyond(c.key)) {
        let near = list
            .iter()
            .take_while(|c| !beyond(c.key))
            .map(|c| (exact.d2(dim, v, c.idx as usize), c.idx))
            .filter(|&(d2, _)| d2 < r2)
            .collect();
        return (near, false);
    }
    seen.next_round();
    seen.mark(v);
    let mut inside: Vec<(f64, u32)> = Vec::new();
    let mut frontier = vec![v as u32];
    while let Some(w) = frontier.pop() {
        for c in cands.row(w as usize) {
            let u = c.idx as usize;
            if !seen.mark(u) {
                continue;
            }
            let d2 = exact.d2(dim, v, u);
            if d2 < r2 {
                inside.push((d2, c.idx));
                frontier.push(c.idx);
            }
        }
    }
    (inside, true)
}

/// Visit marks over all vertices, reset in O(1) per round.
struct Marks {
    round: u32,
    stamp: Vec<u32>,
}

impl Marks {
    fn new(n: usize) -> Self {
        Self {
            round: 0,
            stamp: vec![0; n],
        }
    }

    fn next_round(&mut self) {
        self.round = self.round.wrapping_add(1);
        if self.round == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.round = 1;
        }
    }

    /// Marks `v`; false when it was already marked this round.
    fn mark(&mut self, v: usize) -> bool {
        let fresh = self.stamp[v] != self.round;
        self.stamp[v] = self.round;
        fresh
    }
}

/// The augmented edges (§4) at `alpha` from the candidate lists: every
/// vertex's ball, each pair accepted on its exact distance.
pub(crate) fn approx_edges(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    cands: &Candidates,
    tol: &[f64],
    alpha: f64,
    progress: &dyn Progress,
) -> Result<AugmentedEdges, GsrError> {
    let n = tol.len();
    let radius: Vec<f64> = tol.iter().map(|t| alpha * t.abs()).collect();
    let balls = map_vertices(
        n,
        "approximate edges",
        progress,
        || Marks::new(n),
        |seen, v| {
            if radius[v] == 0.0 {
                return Ok((Vec::new(), false));
            }
            let (near, walked) = ball(exact, screen, dim, cands, v, radius[v], seen);
            // A pair is reported by its end with the smaller radius (ties:
            // the smaller index): the other end lies in that end's ball, and
            // each pair is held once.
            let pairs: Vec<(u32, u32)> = near
                .into_iter()
                .filter_map(|(d2, u)| {
                    let u = u as usize;
                    let owner = (radius[v], v) < (radius[u], u);
                    (owner && d2.sqrt() < radius[v]).then(|| (v.min(u) as u32, v.max(u) as u32))
                })
                .collect();
            Ok((pairs, walked))
        },
    )?;
    let rescanned = balls.iter().filter(|b| b.1).count();
    let mut pairs = crate::knn::concat(balls.into_iter().map(|b| b.0).collect());
    pairs.sort_unstable();
    Ok(AugmentedEdges {
        pairs,
        rescanned,
        rescan_share: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        EdgeSearch, Episodes, Features, GsrParams, NoProgress, Setting, compute_weights,
        distance::ExactRows, tolerance::raw_tolerances,
    };
    use rand::{Rng, SeedableRng};

    #[test]
    fn auto_runs_exact_where_the_approximate_edge_list_would_not_fit() {
        // 2.15M vertices of 128: approx by size. The 10M set of 50 scenes had
        // 83.7M edges (it fits); one dense scene of that size about 2e10.
        let (v, d, memory) = (2_152_982, 128, 24_000_000_000);
        assert_eq!(auto_method(v, d, 2, || 8.4e7, memory), KnnMethod::Approx);
        assert_eq!(auto_method(v, d, 2, || 2.0e10, memory), KnnMethod::Exact);
        // Below the size switch the edges are not even estimated.
        let unasked = || -> f64 { panic!("estimated below the size switch") };
        assert_eq!(auto_method(50_000, 64, 2, unasked, 1), KnnMethod::Exact);
    }

    #[test]
    fn the_edge_estimate_errs_high_within_a_small_factor() {
        // Walks through one 2-D region: dense balls, most beyond the lists.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut x, mut ends) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let mut p = [rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)];
            for _ in 0..rng.random_range(80..120) {
                x.extend(p);
                p = p.map(|c| c + 0.05 * rng.random_range(0.0..2.0));
            }
            ends.push(x.len() as i64 / 2);
        }
        let features = ndarray::Array2::from_shape_vec((x.len() / 2, 2), x).unwrap();
        let episodes = Episodes::new(&ends, features.nrows(), None).unwrap();
        for alpha in [0.5, 1.0, 3.0] {
            let params = GsrParams {
                stride: 2,
                alpha: Setting::Value(alpha),
                edges: EdgeSearch::Listed,
                ..GsrParams::default()
            };
            let out = compute_weights(
                Features::F32(features.view()),
                &episodes,
                &params,
                &NoProgress,
            )
            .unwrap();
            let rows = ExactRows::gather(
                &Features::F32(features.view()),
                &out.vertices.frame,
                &mut |_| {},
            )
            .unwrap();
            let raw = raw_tolerances(&out.vertices, &rows, 2);
            let estimate = estimated_edges(&rows, 2, &raw, params.tol_neighbors, alpha);
            let edges = out.report.augmented_edges as f64;
            assert!(
                estimate >= 0.8 * edges && estimate <= 4.0 * edges,
                "alpha {alpha}: estimated {estimate}, listed {edges}"
            );
        }
    }
}
