//! Exact k-nearest-neighbour search by blocked f32 GEMM with exact f64 re-check
//! (the `N_M` of docs/definition.md §3 and the `N_K` of §7).
//!
//! # How it stays exact
//! Pass 1 visits every unordered pair of vertices once: tiles `(I, J)` with
//! `I <= J` of the Gram matrix are computed with faer's GEMM and turned into
//! screening values ([`Screening`]), and each vertex keeps its `L` smallest
//! screening values (`L >= k`; a buffer of `2L` cut back to `L` by selection
//! when full). No `V x V` matrix is held. A fresh search first groups the
//! vertices and skips the tiles of groups proven too far apart to hold any
//! list's value ([`crate::groups`]), or, where groups do not separate, runs
//! on lower bounds from a few principal directions ([`crate::project`]); the
//! lists are the same.
//! Resolution then computes exact f64 distances for the candidates that can
//! matter and *proves* the result: every vertex outside the list has a screening
//! value `>= a_L`, so its exact squared distance is at least `a_L - slack`; if
//! that exceeds the `k`-th exact distance found, the exact top-`k` (ordered by
//! distance, ties by smaller index) is inside the list. Vertices where the proof
//! fails (near-duplicates, heavy ties) are rescanned against all vertices with
//! the exact check on every pair whose lower bound is small enough.
//!
//! Complexity: `V^2 D / 2` GEMM multiply-adds and `O(V (L + k) D)` exact work;
//! memory `O(V L)` beyond the rows.

use std::cmp::Ordering;
use std::sync::Mutex;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::distance::{ExactRows, Screening};
use crate::progress::Progress;

/// Rows per GEMM tile.
pub(crate) const BLOCK: usize = 256;

/// Candidates each vertex keeps from pass 1. Larger lists cover more of the
/// augmented-edge search (see `edges`), smaller ones cost less memory.
pub(crate) const CANDIDATES: usize = 64;

/// A screening candidate: screening value and vertex index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cand {
    pub key: f32,
    pub idx: u32,
}

impl Cand {
    /// By value, then by index.
    #[inline]
    pub(crate) fn cmp(&self, other: &Self) -> Ordering {
        self.key
            .total_cmp(&other.key)
            .then(self.idx.cmp(&other.idx))
    }
}

/// Per-vertex candidate buffers of one block of rows: each row collects up to
/// `2 cap` candidates below its threshold; a full buffer is cut to its `cap`
/// smallest (a linear-time selection) and the threshold drops to the largest
/// kept value. Amortised O(1) per candidate, where a heap costs O(log cap)
/// with a branchy sift; the kept set is the same `cap` smallest.
pub(crate) struct BlockLists {
    cap: usize,
    /// `rows x 2 cap` candidates, row-major.
    items: Vec<Cand>,
    lens: Vec<usize>,
    /// Push threshold of each row: candidates with a value `>= thr` can never
    /// be among the row's `cap` smallest (+inf until the first cut).
    pub(crate) thr: Vec<f32>,
}

impl BlockLists {
    pub(crate) fn new(rows: usize, cap: usize) -> Self {
        Self {
            cap,
            items: vec![PAD; rows * 2 * cap],
            lens: vec![0; rows],
            thr: vec![f32::INFINITY; rows],
        }
    }

    /// Adds a candidate whose value is below the row's threshold.
    #[inline]
    pub(crate) fn push(&mut self, row: usize, c: Cand) {
        let width = 2 * self.cap;
        let len = &mut self.lens[row];
        self.items[row * width + *len] = c;
        *len += 1;
        if *len == width {
            let list = &mut self.items[row * width..(row + 1) * width];
            list.select_nth_unstable_by(self.cap - 1, Cand::cmp);
            *len = self.cap;
            self.thr[row] = list[self.cap - 1].key;
        }
    }

    /// The `cap` smallest candidates of `row` (fewer if it saw fewer), sorted.
    fn sorted(&self, row: usize) -> Vec<Cand> {
        let width = 2 * self.cap;
        let mut list = self.items[row * width..row * width + self.lens[row]].to_vec();
        list.sort_unstable_by(Cand::cmp);
        list.truncate(self.cap);
        list
    }

    /// Appends every row's sorted list to `flat`, padded to `cap` with
    /// `(+inf, u32::MAX)`, and its length to `lens`.
    pub(crate) fn append_sorted(&self, flat: &mut Vec<Cand>, lens: &mut Vec<usize>) {
        for r in 0..self.lens.len() {
            let mut list = self.sorted(r);
            lens.push(list.len());
            list.resize(self.cap, PAD);
            flat.extend_from_slice(&list);
        }
    }
}

/// Flat candidate lists as the columns saved searches and cluster tasks
/// carry: each list's length, the screening values, the vertex indices.
pub(crate) fn list_columns(flat: &[Cand], lens: &[usize]) -> (Vec<u32>, Vec<f32>, Vec<u32>) {
    (
        lens.iter().map(|&l| l as u32).collect(),
        flat.iter().map(|c| c.key).collect(),
        flat.iter().map(|c| c.idx).collect(),
    )
}

/// The padding of a list shorter than its capacity.
pub(crate) const PAD: Cand = Cand {
    key: f32::INFINITY,
    idx: u32::MAX,
};

/// A read-only view of some screening rows: all vertices, or a gathered subset.
pub(crate) struct RowView<'a> {
    /// Global vertex index of each local row; `None` means local == global.
    pub ids: Option<&'a [u32]>,
    pub rows: &'a [f32],
    pub sq: &'a [f32],
}

impl RowView<'_> {
    pub fn len(&self) -> usize {
        self.sq.len()
    }

    #[inline]
    pub fn global(&self, local: usize) -> usize {
        self.ids.map_or(local, |ids| ids[local] as usize)
    }

    pub(crate) fn block(&self, start: usize, end: usize, dim: usize) -> MatRef<'_, f32> {
        MatRef::from_row_major_slice(&self.rows[start * dim..end * dim], end - start, dim)
    }
}

/// Gathered screening rows of a subset of vertices (see [`RowView`]).
pub(crate) struct Gathered {
    pub ids: Vec<u32>,
    rows: Vec<f32>,
    sq: Vec<f32>,
}

impl Gathered {
    pub fn new(screen: &Screening, dim: usize, ids: Vec<u32>) -> Self {
        Self::of(&all_rows(screen), dim, ids)
    }

    /// The rows `ids` of `all`, a view of every vertex (local == global).
    pub fn of(all: &RowView<'_>, dim: usize, ids: Vec<u32>) -> Self {
        debug_assert!(all.ids.is_none());
        let mut rows = Vec::with_capacity(ids.len() * dim);
        let mut sq = Vec::with_capacity(ids.len());
        for &v in &ids {
            let v = v as usize;
            rows.extend_from_slice(&all.rows[v * dim..(v + 1) * dim]);
            sq.push(all.sq[v]);
        }
        Self { ids, rows, sq }
    }

    /// The global indices, row-major rows and squared norms, in row order.
    pub fn into_parts(self) -> (Vec<u32>, Vec<f32>, Vec<f32>) {
        (self.ids, self.rows, self.sq)
    }

    pub fn view(&self) -> RowView<'_> {
        RowView {
            ids: Some(&self.ids),
            rows: &self.rows,
            sq: &self.sq,
        }
    }
}

/// The view of all vertices.
pub(crate) fn all_rows(screen: &Screening) -> RowView<'_> {
    RowView {
        ids: None,
        rows: &screen.rows,
        sq: &screen.sq_norms,
    }
}

/// Fills `tile` (column-major, `a.nrows() x b.nrows()`) with screening values
/// `|a_i|^2 + |b_j|^2 - 2 a_i . b_j`.
pub(crate) fn screening_tile(
    a: MatRef<'_, f32>,
    a_sq: &[f32],
    b: MatRef<'_, f32>,
    b_sq: &[f32],
    tile: &mut [f32],
) {
    let (m, n) = (a.nrows(), b.nrows());
    let dst = MatMut::from_column_major_slice_mut(&mut tile[..m * n], m, n);
    // Sequential inside a tile: tiles are the unit of parallelism.
    matmul(dst, Accum::Replace, a, b.transpose(), -2.0f32, Par::Seq);
    crate::avx::clear_upper_halves();
    for (j, col) in tile[..m * n].chunks_exact_mut(m).enumerate() {
        let bj = b_sq[j];
        for (x, &ai) in col.iter_mut().zip(a_sq) {
            *x += ai + bj;
        }
    }
}

/// The row spans of the tiles and which pairs of spans are computed. A fresh
/// search has uniform blocks of [`BLOCK`] rows and every pair of them; an
/// updated one screens only the pairs that touch a row at or after
/// `first_new` (the rows the saved lists do not cover); a cluster task
/// ([`crate::split`]) the pairs between the rows before `first_new` and those
/// after it; a pruned scan ([`crate::groups`]) the pairs of groups that may
/// hold close rows.
pub(crate) struct Spans {
    /// Disjoint row ranges.
    pub spans: Vec<std::ops::Range<usize>>,
    /// Span pairs `(I, J)`, `I <= J`, whose tiles are computed.
    pub tiles: Vec<(usize, usize)>,
}

impl Spans {
    /// Every pair that touches a row at or after `first_new`.
    pub fn new(n: usize, first_new: usize) -> Self {
        Self::blocked(n, first_new, false)
    }

    /// Only the pairs of a row before `split` with a row at or after it.
    pub fn between(n: usize, split: usize) -> Self {
        Self::blocked(n, split, true)
    }

    /// Given spans (disjoint row ranges) and the pairs of them to compute
    /// (`I <= J`; `(I, I)` covers the pairs inside span `I`).
    pub fn listed(spans: Vec<std::ops::Range<usize>>, tiles: Vec<(usize, usize)>) -> Self {
        debug_assert!(tiles.iter().all(|&(i, j)| i <= j && j < spans.len()));
        Self { spans, tiles }
    }

    /// Blocks of [`BLOCK`] rows over `0..first_new`, then over
    /// `first_new..n`; tiles `(I, J)` with `I <= J` and span `J` new (and `I`
    /// old when `between_only`): each pair of rows of the set falls in
    /// exactly one.
    fn blocked(n: usize, first_new: usize, between_only: bool) -> Self {
        debug_assert!(first_new <= n);
        let blocks = |range: std::ops::Range<usize>| {
            range
                .clone()
                .step_by(BLOCK)
                .map(move |s| s..(s + BLOCK).min(range.end))
        };
        let mut spans: Vec<_> = blocks(0..first_new).collect();
        let first_new_span = spans.len();
        spans.extend(blocks(first_new..n));
        let last_row_span = |j: usize| if between_only { first_new_span } else { j + 1 };
        let tiles = (first_new_span..spans.len())
            .flat_map(|j| (0..last_row_span(j)).map(move |i| (i, j)))
            .collect();
        Self { spans, tiles }
    }
}

/// One computed tile of screening values: rows `rows` of a view against its
/// rows `cols`, column-major (`keys[j * rows.len() + i]`).
struct Tile<'a> {
    diagonal: bool,
    /// Index of the row span and of the column span in their [`Spans`].
    row_span: usize,
    col_span: usize,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
    keys: &'a [f32],
}

impl Tile<'_> {
    /// Column `j` of the tile: the values of column vertex `j` against every row.
    fn full_column(&self, j: usize) -> &[f32] {
        let m = self.rows.len();
        &self.keys[j * m..(j + 1) * m]
    }

    /// Column `j` restricted to rows `i < j` on diagonal tiles, so that every
    /// unordered pair of distinct vertices is seen once.
    fn column(&self, j: usize) -> &[f32] {
        let col = self.full_column(j);
        if self.diagonal { &col[..j] } else { col }
    }
}

/// Computes the tiles of [`Spans::tiles`] of the screening matrix of `view`
/// with itself in parallel (each unordered pair of rows once) and returns
/// `on_tile` of each, in tile order (`R::default()` for the tiles skipped once
/// `progress` is cancelled). `stage` names the pass for the progress bar.
fn map_upper_tiles<R: Send + Default>(
    view: &RowView<'_>,
    dim: usize,
    spans: &Spans,
    stage: &'static str,
    progress: &dyn Progress,
    on_tile: impl Fn(&Tile<'_>) -> R + Sync,
) -> Vec<R> {
    let span = |b: usize| spans.spans[b].clone();
    let tiles = &spans.tiles;
    progress.begin(stage, tiles.len() as u64);
    let out = tiles
        .par_iter()
        .map_init(
            || vec![0.0f32; BLOCK * BLOCK],
            |buf, &(bi, bj)| {
                // A cancelled run skips the remaining tiles; the caller
                // returns `Cancelled` and never reads their results.
                if progress.cancelled() {
                    return R::default();
                }
                let (rows, cols) = (span(bi), span(bj));
                let len = rows.len() * cols.len();
                screening_tile(
                    view.block(rows.start, rows.end, dim),
                    &view.sq[rows.clone()],
                    view.block(cols.start, cols.end, dim),
                    &view.sq[cols.clone()],
                    buf,
                );
                let r = on_tile(&Tile {
                    diagonal: bi == bj,
                    row_span: bi,
                    col_span: bj,
                    rows,
                    cols,
                    keys: &buf[..len],
                });
                progress.advance(1);
                r
            },
        )
        .collect();
    progress.end();
    out
}

/// Visits every unordered pair `u < v` (global indices) of the rows of `view`
/// once whose screening value is below both rows' `limit` (indexed like the
/// rows of `view`); `visit` may push results into the tile's output. Returns
/// the outputs of the tiles in tile order (see [`concat`]); incomplete once
/// `progress` is cancelled (the caller must check).
pub(crate) fn scan_unordered_pairs<T: Send>(
    view: &RowView<'_>,
    limit: &[f32],
    dim: usize,
    stage: &'static str,
    progress: &dyn Progress,
    visit: impl Fn(usize, usize, f32, &mut Vec<T>) + Sync,
) -> Vec<Vec<T>> {
    let spans = Spans::new(view.len(), 0);
    scan_pairs_of(view, limit, dim, &spans, stage, progress, visit)
}

/// [`scan_unordered_pairs`] over the pairs of `spans`, each tile's pairs
/// folded into an accumulator of any kind (a list, a count, a few hits):
/// returns one per tile.
pub(crate) fn scan_pairs_of<A: Send + Default>(
    view: &RowView<'_>,
    limit: &[f32],
    dim: usize,
    spans: &Spans,
    stage: &'static str,
    progress: &dyn Progress,
    visit: impl Fn(usize, usize, f32, &mut A) + Sync,
) -> Vec<A> {
    map_upper_tiles(view, dim, spans, stage, progress, |tile| {
        let mut out = A::default();
        let row_limit = &limit[tile.rows.clone()];
        for j in 0..tile.cols.len() {
            let col_limit = limit[tile.cols.start + j];
            let col = tile.column(j);
            if min_key(col) >= col_limit {
                continue;
            }
            let gj = view.global(tile.cols.start + j);
            for (c0, chunk) in col.chunks(16).enumerate() {
                let base = c0 * 16;
                if !any_below(chunk, &row_limit[base..base + chunk.len()]) {
                    continue;
                }
                for (o, &key) in chunk.iter().enumerate() {
                    if key < row_limit[base + o] && key < col_limit {
                        visit(view.global(tile.rows.start + base + o), gj, key, &mut out);
                    }
                }
            }
        }
        out
    })
}

/// Concatenates `parts` into one vector allocated once, freeing each part as
/// it is moved (keeps the peak near one copy of the data).
pub(crate) fn concat<T>(parts: Vec<Vec<T>>) -> Vec<T> {
    let mut out = Vec::with_capacity(parts.iter().map(Vec::len).sum());
    for part in parts {
        out.extend(part);
    }
    out
}

/// Whether any `keys[i] < thr[i]`, written so it vectorises (a count of
/// comparison results; a short-circuiting or boolean fold does not).
#[inline]
fn any_below(keys: &[f32], thr: &[f32]) -> bool {
    keys.iter()
        .zip(thr)
        .map(|(k, t)| u32::from(k < t))
        .sum::<u32>()
        != 0
}

/// The smallest of `keys` (+inf when empty), written so it vectorises: sixteen
/// lane-wise running minima (a float reduction in one chain stays scalar, as
/// the compiler may not reorder it), then their minimum.
#[inline]
fn min_key(keys: &[f32]) -> f32 {
    const LANES: usize = 16;
    let mut lanes = [f32::INFINITY; LANES];
    let chunks = keys.chunks_exact(LANES);
    let tail = chunks.remainder();
    for chunk in chunks {
        for (m, &k) in lanes.iter_mut().zip(chunk) {
            *m = if k < *m { k } else { *m };
        }
    }
    let lanes_min = lanes
        .iter()
        .fold(f32::INFINITY, |m, &k| if k < m { k } else { m });
    tail.iter()
        .fold(lanes_min, |m, &k| if k < m { k } else { m })
}

/// Pass 1: the `cap` smallest screening values of every vertex, over all pairs,
/// each unordered pair computed once. Returns row-sorted flat lists, their
/// lengths and how the pairs were screened.
///
/// With `saved` lists (sorted, of vertices `0..V0`, each holding the smallest
/// values of its vertex over the pairs among `0..V0`, at least `cap` of them
/// or all), only the pairs that touch a vertex `>= V0` are computed; each list
/// starts from its saved values, so it ends as the `cap` smallest over all
/// pairs, as a fresh pass gives.
pub(crate) fn screen_all_pairs(
    screen: &Screening,
    dim: usize,
    cap: usize,
    saved: Option<&Candidates>,
    progress: &dyn Progress,
) -> (Vec<Cand>, Vec<usize>, PairScreen) {
    if saved.is_none() {
        if let Some(found) = crate::groups::nearest_lists(screen, dim, cap, progress) {
            return found;
        }
        if let Some(found) = crate::project::nearest_lists(screen, dim, cap, progress) {
            return found;
        }
    }
    let v = screen.sq_norms.len();
    let spans = Spans::new(v, saved.map_or(0, |c| c.lens.len()));
    let (lists, lens) = screen_pairs(&all_rows(screen), dim, cap, &spans, saved, progress);
    (lists, lens, PairScreen::Whole)
}

/// The `cap` smallest screening values of every row of `view` over the
/// pairs of `spans` (indices global, through the view), each list seeded
/// with the `seed` lists of the rows it covers (the first rows).
pub(crate) fn screen_pairs(
    view: &RowView<'_>,
    dim: usize,
    cap: usize,
    spans: &Spans,
    seed: Option<&Candidates>,
    progress: &dyn Progress,
) -> (Vec<Cand>, Vec<usize>) {
    let seeded = seed.map_or(0, |c| c.lens.len());
    let store: Vec<Mutex<BlockLists>> = spans
        .spans
        .iter()
        .map(|span| {
            let mut lists = BlockLists::new(span.len(), cap);
            for (r, g) in span.clone().take_while(|&g| g < seeded).enumerate() {
                let old = seed.expect("rows before `seeded` have lists").row(g);
                // Fewer than `2 cap` pushes: nothing is cut yet.
                old.iter().take(cap).for_each(|&c| lists.push(r, c));
            }
            Mutex::new(lists)
        })
        .collect();
    map_upper_tiles(view, dim, spans, "neighbour search", progress, |tile| {
        let (bi, bj) = (tile.row_span, tile.col_span);
        {
            // Row side: rows of block I against the tile's columns (on a
            // diagonal tile that is every pair of the block, self included).
            let mut rows = store[bi].lock().expect("no panics while locked");
            for j in 0..tile.cols.len() {
                let idx = view.global(tile.cols.start + j) as u32;
                for (c0, chunk) in tile.full_column(j).chunks(16).enumerate() {
                    let base = c0 * 16;
                    if !any_below(chunk, &rows.thr[base..base + chunk.len()]) {
                        continue;
                    }
                    for (o, &key) in chunk.iter().enumerate() {
                        if key < rows.thr[base + o] {
                            rows.push(base + o, Cand { key, idx });
                        }
                    }
                }
            }
        }
        if !tile.diagonal {
            // Column side: the same values seen from the rows of block J.
            let mut cols = store[bj].lock().expect("no panics while locked");
            for j in 0..tile.cols.len() {
                let col = tile.column(j);
                if min_key(col) >= cols.thr[j] {
                    continue;
                }
                for (c0, chunk) in col.chunks(16).enumerate() {
                    if min_key(chunk) >= cols.thr[j] {
                        continue;
                    }
                    for (o, &key) in chunk.iter().enumerate() {
                        if key < cols.thr[j] {
                            let idx = view.global(tile.rows.start + c0 * 16 + o) as u32;
                            cols.push(j, Cand { key, idx });
                        }
                    }
                }
            }
        }
    });
    let mut flat = Vec::with_capacity(view.len() * cap);
    let mut lens = Vec::with_capacity(view.len());
    for block in store {
        block
            .into_inner()
            .expect("no panics while locked")
            .append_sorted(&mut flat, &mut lens);
    }
    (flat, lens)
}

/// Visits every pair (row of `rows`, row of `cols`) with its screening value,
/// rows in parallel blocks. `state[r]` belongs to local row `r` of `rows`;
/// `visit(state, global_row, global_col, screening_value)`.
pub(crate) fn scan_pairs<S: Send>(
    rows: &RowView<'_>,
    cols: &RowView<'_>,
    dim: usize,
    state: &mut [S],
    visit: impl Fn(&mut S, usize, usize, f32) + Sync,
) {
    state.par_chunks_mut(BLOCK).enumerate().for_each_init(
        || vec![0.0f32; BLOCK * BLOCK],
        |tile, (b, st)| {
            let (si, ei) = (b * BLOCK, b * BLOCK + st.len());
            let m = ei - si;
            for sj in (0..cols.len()).step_by(BLOCK) {
                let ej = (sj + BLOCK).min(cols.len());
                screening_tile(
                    rows.block(si, ei, dim),
                    &rows.sq[si..ei],
                    cols.block(sj, ej, dim),
                    &cols.sq[sj..ej],
                    tile,
                );
                for (j, col) in tile[..m * (ej - sj)].chunks_exact(m).enumerate() {
                    let gj = cols.global(sj + j);
                    for (i, &key) in col.iter().enumerate() {
                        visit(&mut st[i], rows.global(si + i), gj, key);
                    }
                }
            }
        },
    );
}

/// How pass 1 of the exact search screened the pairs (reported).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum PairScreen {
    /// Every pair on the full rows (also an update and the approximate
    /// search, whose lists come from elsewhere).
    #[default]
    Whole,
    /// Only the tiles of groups that may hold close pairs
    /// ([`crate::groups`]); `share` of the pairs computed.
    Grouped {
        /// Share of the pairs in computed tiles.
        share: f64,
    },
    /// On `columns` bounding columns from the leading principal directions,
    /// the values of candidates computed alone ([`crate::project`]).
    Projected {
        /// Columns of the bounding rows (`p + 1`).
        columns: usize,
        /// Rows scanned again for more bounds than they kept.
        rescanned: usize,
    },
}

impl std::fmt::Display for PairScreen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PairScreen::Whole => write!(f, "all pairs"),
            PairScreen::Grouped { share } => {
                write!(f, "grouped, {:.1}% of the pairs", 100.0 * share)
            }
            PairScreen::Projected { columns, rescanned } => write!(
                f,
                "bounds on {columns} principal columns, {rescanned} rows scanned again"
            ),
        }
    }
}

/// Exact nearest neighbours of every vertex, `k` per row (fewer only when
/// there are fewer than `k` vertices), self included, ordered by exact
/// distance with ties broken by the smaller index.
#[derive(Debug, Clone)]
pub struct Knn {
    /// Neighbours per row.
    pub k: usize,
    /// `V x k` neighbour indices.
    pub idx: Vec<u32>,
    /// `V x k` exact squared distances, matching `idx`.
    pub d2: Vec<f64>,
    /// Vertices whose list needed the exhaustive rescan (reported).
    pub rescanned: usize,
    /// How pass 1 screened the pairs (reported).
    pub screen: PairScreen,
}

impl Knn {
    /// Neighbours of `v` (self included), nearest first.
    pub fn row(&self, v: usize) -> (&[u32], &[f64]) {
        (
            &self.idx[v * self.k..(v + 1) * self.k],
            &self.d2[v * self.k..(v + 1) * self.k],
        )
    }
}

/// The `k` smallest exact `(d2, idx)` pairs seen so far, sorted.
#[derive(Debug, Clone)]
struct ExactTopK {
    k: usize,
    items: Vec<(f64, u32)>,
}

impl ExactTopK {
    fn new(k: usize) -> Self {
        Self {
            k,
            items: Vec::with_capacity(k + 1),
        }
    }

    /// The current `k`-th value (an upper bound on the true `k`-th), +inf if short.
    fn bound(&self) -> f64 {
        if self.items.len() < self.k {
            f64::INFINITY
        } else {
            self.items[self.k - 1].0
        }
    }

    fn offer(&mut self, d2: f64, idx: u32) {
        let key = (d2, idx);
        let less = |a: &(f64, u32), b: &(f64, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        if self.items.len() == self.k && less(&key, &self.items[self.k - 1]) != Ordering::Less {
            return;
        }
        let pos = self
            .items
            .partition_point(|x| less(x, &key) == Ordering::Less);
        if self.items.get(pos).is_some_and(|x| x.1 == idx) {
            return;
        }
        self.items.insert(pos, key);
        self.items.truncate(self.k);
    }
}

/// Pass-1 candidate lists, sorted per row by screening value.
pub(crate) struct Candidates {
    pub cap: usize,
    pub lists: Vec<Cand>,
    pub lens: Vec<usize>,
    /// Whether each list holds every vertex (small datasets).
    pub complete: bool,
}

impl Candidates {
    pub fn row(&self, v: usize) -> &[Cand] {
        &self.lists[v * self.cap..v * self.cap + self.lens[v]]
    }

    /// Lower bound (scaled units) on the exact squared distance from `v` to any
    /// vertex *not* in its list; +inf when the list is complete.
    pub fn excluded_bound(&self, screen: &Screening, v: usize) -> f64 {
        if self.complete {
            f64::INFINITY
        } else {
            let a_l = self.row(v).last().map_or(f64::INFINITY, |c| c.key as f64);
            a_l - screen.slack_any(v)
        }
    }
}

/// The length of the candidate lists pass 1 keeps for `v` vertices and `k`
/// neighbours.
pub(crate) fn candidate_cap(v: usize, k: usize) -> usize {
    CANDIDATES.max(k).min(v)
}

/// Pass 1 plus resolution and rescans: the exact `k`-NN of every vertex, and the
/// candidate lists for the edge search. `saved`: the lists of an earlier
/// search of the first vertices (see [`screen_all_pairs`]).
pub(crate) fn exact_knn(
    exact: &ExactRows,
    screen: &Screening,
    dim: usize,
    k: usize,
    saved: Option<&Candidates>,
    progress: &dyn Progress,
) -> (Knn, Candidates) {
    let v = screen.sq_norms.len();
    let cap = candidate_cap(v, k);
    let k = k.min(v);
    let (lists, lens, how) = screen_all_pairs(screen, dim, cap, saved, progress);
    let cands = Candidates {
        cap,
        lists,
        lens,
        complete: cap == v,
    };
    if progress.cancelled() {
        // The caller returns `Cancelled`; nothing below would be used.
        let empty = Knn {
            k,
            idx: Vec::new(),
            d2: Vec::new(),
            rescanned: 0,
            screen: how,
        };
        return (empty, cands);
    }
    let scale2 = screen.scale2;
    // Resolution: exact distances for the candidates that can be in the top k.
    let resolved: Vec<(ExactTopK, bool)> = (0..v)
        .into_par_iter()
        .map(|u| {
            let list = cands.row(u);
            let mut top = ExactTopK::new(k);
            let slack_u = screen.slack_any(u);
            for (n, c) in list.iter().enumerate() {
                let bound = top.bound() * scale2;
                if n >= k && c.key as f64 - slack_u > bound {
                    break;
                }
                if n >= k && screen.lower_bound(c.key, u, c.idx as usize) > bound {
                    continue;
                }
                top.offer(exact.d2(dim, u, c.idx as usize), c.idx);
            }
            let proven = cands.excluded_bound(screen, u) > top.bound() * scale2;
            (top, proven)
        })
        .collect();
    let mut tops: Vec<ExactTopK> = Vec::with_capacity(v);
    let mut unresolved = Vec::new();
    for (u, (top, proven)) in resolved.into_iter().enumerate() {
        if !proven {
            unresolved.push(u as u32);
        }
        tops.push(top);
    }
    let rescanned = unresolved.len();
    if rescanned > 0 {
        tracing::debug!(
            rescanned,
            "exact rescan of vertices with unproven neighbour lists"
        );
        let sub = Gathered::new(screen, dim, unresolved);
        let mut state: Vec<ExactTopK> = sub.ids.iter().map(|&u| tops[u as usize].clone()).collect();
        scan_pairs(
            &sub.view(),
            &all_rows(screen),
            dim,
            &mut state,
            |top, u, j, key| {
                if screen.lower_bound(key, u, j) <= top.bound() * scale2 {
                    top.offer(exact.d2(dim, u, j), j as u32);
                }
            },
        );
        for (&u, top) in sub.ids.iter().zip(state) {
            tops[u as usize] = top;
        }
    }
    let mut idx = Vec::with_capacity(v * k);
    let mut d2 = Vec::with_capacity(v * k);
    for top in &tops {
        debug_assert_eq!(top.items.len(), k);
        for &(d, i) in &top.items {
            idx.push(i);
            d2.push(d);
        }
    }
    (
        Knn {
            k,
            idx,
            d2,
            rescanned,
            screen: how,
        },
        cands,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candidate_lists_keep_the_smallest() {
        let cap = 3;
        let mut lists = BlockLists::new(1, cap);
        let keys = [5.0, 1.0, 4.0, 3.0, 2.0, 6.0, 1.0, 0.5, 7.0, 2.5, 0.25];
        for (i, &key) in keys.iter().enumerate() {
            // The caller pushes only values below the threshold.
            if key < lists.thr[0] {
                lists.push(0, Cand { key, idx: i as u32 });
            }
        }
        let got: Vec<(f32, u32)> = lists.sorted(0).iter().map(|c| (c.key, c.idx)).collect();
        assert_eq!(got, vec![(0.25, 10), (0.5, 7), (1.0, 1)]);
        // Every value left out is at least the threshold.
        assert!(
            keys.iter()
                .filter(|&&k| k > 1.0)
                .all(|&k| k >= lists.thr[0])
        );
        // A row that saw fewer than `cap` keeps them all.
        let mut short = BlockLists::new(1, cap);
        short.push(0, Cand { key: 2.0, idx: 4 });
        assert_eq!(short.sorted(0).len(), 1);
    }

    #[test]
    fn exact_top_k_orders_ties_by_index() {
        let mut t = ExactTopK::new(2);
        t.offer(1.0, 5);
        t.offer(1.0, 2);
        t.offer(1.0, 3);
        t.offer(1.0, 2);
        assert_eq!(t.items, vec![(1.0, 2), (1.0, 3)]);
        assert_eq!(t.bound(), 1.0);
    }
}
