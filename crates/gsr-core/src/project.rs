//! Lower bounds on the screening values from a few principal components, so
//! that pass 1 of the exact search ([`crate::knn`]) runs its GEMM on fewer
//! columns.
//!
//! Feature rows of demonstrations vary mostly along a few directions (a
//! learned encoder's embedding of a low-dimensional state). Let `Q` be the
//! `D x P` matrix of the leading principal directions of the screening rows,
//! `y = Q^T s` a row's coordinates along them and `w = s - Q y` the rest,
//! orthogonal to them. Split `y` into its first `p` coordinates `a` and the
//! others `b`; then, for two rows,
//!
//! `|s_u - s_v|^2 = |a_u - a_v|^2 + |[b_u, w_u] - [b_v, w_v]|^2
//!                >= |a_u - a_v|^2 + (rho_u - rho_v)^2`, `rho = |[b, w]|`
//!
//! (the reverse triangle inequality), the squared distance of the
//! `(p + 1)`-column rows `z = [a, rho]`. Pass 1 runs on those rows and
//! keeps each row's `L'` smallest bounds (`L' >= 2 L`), then computes the
//! full screening values of its candidates in the order of their bounds
//! until the next bound passes the `L`-th smallest value found (plus the
//! margin below): every row left out has a value at least that one, so the
//! lists are the `L` smallest values, as the full pass keeps them. A row
//! whose `L'` bounds all lie below that mark (its ball holds more rows) is
//! scanned again against every row for the bounds below it. Where the rows'
//! variance lies in the first `p` directions, the bounds are tight: few
//! values are computed beyond the lists themselves.
//!
//! # Why it stays exact
//! The bound holds for exactly orthonormal `Q` in exact arithmetic. Here `Q`
//! comes from an f64 eigendecomposition (checked orthonormal to `1e-12`),
//! `a` and the residual `s - Q_p a` (whose norm is `rho`) are computed in
//! f64, never `rho` as a difference of squared norms, so every error is
//! relative to `(|s_u| + |s_v|)^2` and far below `2^-24` of it; the `z`
//! rows are rounded to f32 (`2^-24` each) and
//! their tile values carry the GEMM error of `p + 1` columns. Together these
//! stay within the screening slack of `D` columns ([`Screening::slack`],
//! `2 (D + 24) 2^-24`) for any `p <= D - 4` (here at most `D / 2`); with the
//! full values' own slack, a pair's bound is at most two slacks above its
//! screening value, the margin of the stopping rule.
//!
//! # When it runs
//! For a fresh search whose groups do not separate ([`crate::groups`]). The
//! directions are estimated from a sample of rows, then `p` and `L'` are
//! chosen by a cost model from a few probe rows: how many values their
//! bounds at each `p` leave to compute, how many rows would be scanned
//! again, against the pass's cost per pair. Where no `p` saves a fifth of
//! the full pass (variance spread over many directions), it runs on the
//! full rows.

use std::cmp::Ordering;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;

use crate::distance::Screening;
use crate::groups::map_seed_keys;
use crate::knn::{
    BLOCK, Cand, Gathered, PAD, PairScreen, RowView, Spans, all_rows, scan_pairs, screen_pairs,
};
use crate::progress::{NoProgress, Progress};

/// Rows the principal directions are estimated from (evenly spaced).
const SAMPLE_ROWS: usize = 4096;

/// Rows whose bounds choose `p` (evenly spaced).
const PROBES: usize = 32;

/// Sets smaller than this (or than `16 D`) run pass 1 on the full rows.
const MIN_ROWS: usize = 4 * BLOCK;

/// Rows of fewer columns run pass 1 on themselves.
const MIN_DIM: usize = 32;

/// The most leading coordinates a projection keeps (at most half the
/// columns): how many a bound needs follows the data's own dimension, not
/// the embedding's.
const MOST_COLUMNS: usize = 128;

/// The costs of the cost model, in multiply-adds of a pair's GEMM on the
/// full rows (fitted on 200k x 512 frames, docs/BENCHMARKS.md): a pair's
/// scan in pass 1 beyond its GEMM (adding the norms, the threshold tests),
const SCAN_COST: f64 = 83.0;
/// a candidate pushed into a list (a write into the list's buffer, its
/// share of the cuts),
const PUSH_COST: f64 = 2000.0;
/// a multiply-add of a value computed alone (rows gathered from anywhere in
/// the matrix),
const ALONE_COST: f64 = 14.0;
/// and a pair of the scan of a row again, per pair of pass 1 (each pair is
/// visited alone).
const RESCAN_COST: f64 = 1.3;

/// The share of the full pass's cost below which the projection is used.
const MAX_COST_SHARE: f64 = 0.8;

/// Bounds kept per row, as multiples of the lists' length `L`: at least
/// two, at most four (memory: `2 L'` candidates of 8 bytes per row).
const DEPTHS: [usize; 3] = [2, 3, 4];

/// Lists of depth 2 take twice the memory of the full pass's lists (`16 L`
/// bytes a row); deeper ones are tried only while they take at most this.
const DEEP_LIST_BYTES: usize = 1 << 30;

/// The bounding rows `z = [a, rho]` of every vertex.
struct Projection {
    /// `V x cols` rows in f32, in vertex order.
    rows: Vec<f32>,
    /// `|row|^2` of each f32 row.
    sq: Vec<f32>,
    /// `p + 1`.
    cols: usize,
}

impl Projection {
    fn view(&self) -> RowView<'_> {
        RowView {
            ids: None,
            rows: &self.rows,
            sq: &self.sq,
        }
    }
}

/// How pass 1 runs on a projection: `p` leading coordinates, `depth` bounds
/// kept per row.
#[derive(Debug, Clone, Copy)]
struct Plan {
    p: usize,
    depth: usize,
}

/// Pass 1 of a fresh exact search on the bounding rows: the `cap` smallest
/// screening values of every vertex (lists in vertex order, their lengths
/// and how the pairs were screened), the same lists as the full pass
/// (values computed alone may round differently, within the slack). `None`
/// where the full rows cost less (few rows or columns, variance spread over
/// many directions).
pub(crate) fn nearest_lists(
    screen: &Screening,
    dim: usize,
    cap: usize,
    progress: &dyn Progress,
) -> Option<(Vec<Cand>, Vec<usize>, PairScreen)> {
    let n = screen.sq_norms.len();
    // The eigendecomposition costs `O(D^3)`: a few percent of the pass
    // (`V^2 D / 2`) from `V = 16 D`.
    if n < MIN_ROWS.max(16 * dim) || dim < MIN_DIM || cap * DEPTHS[0] >= n {
        return None;
    }
    let q = principal_directions(screen, dim, (dim / 2).min(MOST_COLUMNS))?;
    let plan = choose(screen, dim, cap, q.as_ref())?;
    Some(lists_on(
        screen,
        dim,
        cap,
        q.subcols(0, plan.p),
        plan.depth,
        progress,
    ))
}

/// [`nearest_lists`] on the bounding rows of the directions `q`, keeping
/// `depth x cap` bounds per row (`depth >= 1`).
fn lists_on(
    screen: &Screening,
    dim: usize,
    cap: usize,
    q: MatRef<'_, f64>,
    depth: usize,
    progress: &dyn Progress,
) -> (Vec<Cand>, Vec<usize>, PairScreen) {
    let n = screen.sq_norms.len();
    let proj = project(screen, dim, q);
    let deep = (cap * depth).min(n);
    let (bounds, lens) = screen_pairs(
        &proj.view(),
        proj.cols,
        deep,
        &Spans::new(n, 0),
        None,
        progress,
    );
    let how = |rescanned| PairScreen::Projected {
        columns: proj.cols,
        rescanned,
    };
    if progress.cancelled() {
        // The caller returns `Cancelled` and never reads the lists.
        return (Vec::new(), Vec::new(), how(0));
    }
    let full = all_rows(screen);
    let arch = pulp::Arch::new();
    let margin = |u: usize| 2.0 * screen.slack_any(u);
    let mut lists: Vec<Nearest> = (0..n)
        .into_par_iter()
        .map(|u| {
            let row = &bounds[u * deep..u * deep + lens[u]];
            let mut top = Nearest::new(cap);
            let stopped = top.take(&full, dim, arch, u, row, margin(u));
            // A row left out bounds at least the last kept one; a list of
            // fewer than `deep` holds every row.
            let last = row.last().map_or(f64::INFINITY, |c| c.key as f64);
            top.unresolved = !stopped && lens[u] == deep && deep < n && last < top.mark(margin(u));
            top
        })
        .collect();
    drop(bounds);
    let unresolved: Vec<u32> = (0..n as u32)
        .filter(|&u| lists[u as usize].unresolved)
        .collect();
    tracing::debug!(
        rows = n,
        columns = proj.cols,
        kept = deep,
        rescanned = unresolved.len(),
        "pass 1 on bounding rows"
    );
    if !unresolved.is_empty() {
        rescan(screen, dim, &proj, &unresolved, &mut lists, arch, &margin);
    }
    let mut flat = Vec::with_capacity(n * cap);
    let mut out_lens = Vec::with_capacity(n);
    for top in lists {
        out_lens.push(top.items.len());
        flat.extend_from_slice(&top.items);
        flat.extend(std::iter::repeat_n(PAD, cap - top.items.len()));
    }
    (flat, out_lens, how(unresolved.len()))
}

/// Scans the rows `ids` against every row and computes the value of each
/// pair whose bound is below the row's mark (the earlier mark, then the
/// mark of the values found, whichever is lower): memory stays `O(cap)` a
/// row however many bounds lie below it.
fn rescan(
    screen: &Screening,
    dim: usize,
    proj: &Projection,
    ids: &[u32],
    lists: &mut [Nearest],
    arch: pulp::Arch,
    margin: &(dyn Fn(usize) -> f64 + Sync),
) {
    let mut state: Vec<(f64, Nearest)> = ids
        .iter()
        .map(|&u| {
            let old = &lists[u as usize];
            (old.mark(margin(u as usize)), Nearest::new(old.cap))
        })
        .collect();
    let sub = Gathered::of(&proj.view(), proj.cols, ids.to_vec());
    let full = all_rows(screen);
    scan_pairs(
        &sub.view(),
        &proj.view(),
        proj.cols,
        &mut state,
        |(mark, top), u, v, key| {
            let key = key as f64;
            if key < *mark && key < top.mark(margin(u)) {
                let mut value = Vec::with_capacity(1);
                arch.dispatch(Values {
                    view: &full,
                    dim,
                    col: u,
                    rows: &[v],
                    out: &mut value,
                });
                top.offer(Cand {
                    key: value[0],
                    idx: v as u32,
                });
            }
        },
    );
    for (&u, (_, top)) in ids.iter().zip(state) {
        lists[u as usize] = top;
    }
}

/// The smallest screening values of a row, found from its bounds.
struct Nearest {
    cap: usize,
    /// Sorted by value, then index; at most `cap`.
    items: Vec<Cand>,
    /// Whether its kept bounds did not reach its mark.
    unresolved: bool,
}

impl Nearest {
    fn new(cap: usize) -> Self {
        Self {
            cap,
            items: Vec::with_capacity(cap + 1),
            unresolved: false,
        }
    }

    /// The bound from which no row can enter: the `cap`-th value plus the
    /// margin (+inf while fewer are held).
    fn mark(&self, margin: f64) -> f64 {
        if self.items.len() < self.cap {
            f64::INFINITY
        } else {
            self.items[self.cap - 1].key as f64 + margin
        }
    }

    fn offer(&mut self, c: Cand) {
        if self.items.len() == self.cap && c.cmp(&self.items[self.cap - 1]) != Ordering::Less {
            return;
        }
        let at = self.items.partition_point(|x| x.cmp(&c) == Ordering::Less);
        self.items.insert(at, c);
        self.items.truncate(self.cap);
    }

    /// Computes the values of row `u` with the rows of `bounds` (ascending
    /// bounds) in order, until a bound reaches the mark; whether it did
    /// (otherwise every bound was taken).
    fn take(
        &mut self,
        full: &RowView<'_>,
        dim: usize,
        arch: pulp::Arch,
        u: usize,
        bounds: &[Cand],
        margin: f64,
    ) -> bool {
        const BATCH: usize = 16;
        let mut rows = Vec::with_capacity(BATCH);
        let mut keys = Vec::with_capacity(BATCH);
        for batch in bounds.chunks(BATCH) {
            let mark = self.mark(margin);
            let open = batch.partition_point(|c| (c.key as f64) < mark);
            rows.clear();
            rows.extend(batch[..open].iter().map(|c| c.idx as usize));
            keys.clear();
            arch.dispatch(Values {
                view: full,
                dim,
                col: u,
                rows: &rows,
                out: &mut keys,
            });
            for (&idx, &key) in rows.iter().zip(&keys) {
                self.offer(Cand {
                    key,
                    idx: idx as u32,
                });
            }
            if open < batch.len() {
                return true;
            }
        }
        false
    }
}

/// The screening values of row `col` of `view` with each of its `rows`
/// (`|x|^2 + |y|^2 - 2 x.y` as a tile computes it; the rounding may differ
/// within the slack), on the widest SIMD instructions the CPU has (through
/// [`pulp::Arch::dispatch`]).
struct Values<'a> {
    view: &'a RowView<'a>,
    dim: usize,
    col: usize,
    rows: &'a [usize],
    out: &'a mut Vec<f32>,
}

impl pulp::WithSimd for Values<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let Self {
            view,
            dim,
            col,
            rows,
            out,
        } = self;
        let row = |r: usize| &view.rows[r * dim..(r + 1) * dim];
        let (y_head, y_tail) = S::as_simd_f32s(row(col));
        for &r in rows {
            let (x_head, x_tail) = S::as_simd_f32s(row(r));
            // Four accumulators hide the latency of the fused multiply-adds.
            let mut acc = [simd.splat_f32s(0.0); 4];
            let (xs, ys) = (x_head.chunks_exact(4), y_head.chunks_exact(4));
            let (x_rest, y_rest) = (xs.remainder(), ys.remainder());
            for (x, y) in xs.zip(ys) {
                for l in 0..4 {
                    acc[l] = simd.mul_add_f32s(x[l], y[l], acc[l]);
                }
            }
            for (&x, &y) in x_rest.iter().zip(y_rest) {
                acc[0] = simd.mul_add_f32s(x, y, acc[0]);
            }
            let lanes = simd.add_f32s(simd.add_f32s(acc[0], acc[1]), simd.add_f32s(acc[2], acc[3]));
            let tail: f32 = x_tail.iter().zip(y_tail).map(|(p, q)| p * q).sum();
            let dot = simd.reduce_sum_f32s(lanes) + tail;
            out.push(-2.0 * dot + (view.sq[r] + view.sq[col]));
        }
    }
}

/// `p` and the depth of the kept bounds by the cost model, from the probes'
/// bounds; `None` when none of them costs less than [`MAX_COST_SHARE`] of
/// the full pass.
fn choose(screen: &Screening, dim: usize, cap: usize, q: MatRef<'_, f64>) -> Option<Plan> {
    let n = screen.sq_norms.len() as f64;
    let most = q.ncols();
    let choices: Vec<usize> = (1..=4).map(|i| (i * most / 4).max(1)).collect();
    let counts = probe_counts(screen, dim, cap, q, &choices);
    let pairs = n * n / 2.0;
    // Pushes into lists of `kept`: records of a stream, `kept ln(n / kept)` a row.
    let pushes = |kept: f64| n * kept * (n / kept).ln().max(1.0) * PUSH_COST;
    let full = pairs * (dim as f64 + SCAN_COST) + pushes(cap as f64);
    let fits = |depth: usize| {
        let bytes = n as usize * 2 * cap * depth * std::mem::size_of::<Cand>();
        depth <= 2 || bytes <= DEEP_LIST_BYTES
    };
    let mut best: Option<(Plan, f64)> = None;
    for (c, &p) in choices.iter().enumerate() {
        let through: Vec<usize> = counts.iter().map(|probe| probe[c]).collect();
        let mean = through.iter().sum::<usize>() as f64 / through.len() as f64;
        for depth in DEPTHS.into_iter().filter(|&d| fits(d)) {
            let kept = cap * depth;
            let beyond =
                through.iter().filter(|&&t| t > kept).count() as f64 / through.len() as f64;
            let per_pair = (p + 1) as f64 + SCAN_COST;
            let cost = pairs * per_pair
                + pushes(kept as f64)
                + n * mean * dim as f64 * ALONE_COST
                + beyond * n * n * per_pair * RESCAN_COST;
            if best.is_none_or(|(_, b)| cost < b) {
                best = Some((Plan { p, depth }, cost));
            }
        }
    }
    let (plan, cost) = best?;
    tracing::debug!(
        rows = n,
        dim,
        ?plan,
        cost_share = cost / full,
        "projection for pass 1"
    );
    (cost < MAX_COST_SHARE * full).then_some(plan)
}

/// The `count` leading principal directions of the screening rows (`dim x
/// count`, f64, by decreasing variance), from an evenly spaced sample of
/// rows; `None` if the eigendecomposition fails or is not orthonormal.
fn principal_directions(screen: &Screening, dim: usize, count: usize) -> Option<Mat<f64>> {
    let n = screen.sq_norms.len();
    let take = n.min(SAMPLE_ROWS);
    let mut sample = Vec::with_capacity(take * dim);
    for i in 0..take {
        let v = i * n / take;
        sample.extend_from_slice(&screen.rows[v * dim..(v + 1) * dim]);
    }
    let x = MatRef::from_row_major_slice(&sample, take, dim);
    // The scatter matrix in f32 (its rounding only moves the directions,
    // which the bound does not depend on).
    let mut scatter = Mat::<f32>::zeros(dim, dim);
    matmul(
        scatter.as_mut(),
        Accum::Replace,
        x.transpose(),
        x,
        1.0f32,
        Par::rayon(0),
    );
    let scatter = Mat::<f64>::from_fn(dim, dim, |i, j| scatter[(i, j)] as f64);
    let eigen = scatter.self_adjoint_eigen(Side::Lower).ok()?;
    // Eigenvalues ascend: the last columns lead.
    let u = eigen.U();
    let q = Mat::<f64>::from_fn(dim, count, |i, j| u[(i, dim - 1 - j)]);
    let mut gram = Mat::<f64>::zeros(count, count);
    matmul(
        gram.as_mut(),
        Accum::Replace,
        q.transpose(),
        q.as_ref(),
        1.0,
        Par::Seq,
    );
    // After the scatter matrix's products on the pool, the
    // eigendecomposition's and the Gram matrix's.
    crate::avx::clear_upper_halves_everywhere();
    let defect = (0..count)
        .flat_map(|i| (0..count).map(move |j| (i, j)))
        .map(|(i, j)| (gram[(i, j)] - f64::from(u8::from(i == j))).abs())
        .fold(0.0, f64::max);
    (defect <= 1e-12).then_some(q)
}

/// The bounding rows `[a, rho]` of every vertex for the leading directions
/// `q` (`D x p`): `a = Q^T s` and `rho = |s - Q a|` in f64 (row blocks in
/// parallel), then rounded to f32, with their squared norms.
fn project(screen: &Screening, dim: usize, q: MatRef<'_, f64>) -> Projection {
    let n = screen.sq_norms.len();
    let p = q.ncols();
    let cols = p + 1;
    let mut rows = vec![0.0f32; n * cols];
    rows.par_chunks_mut(BLOCK * cols)
        .enumerate()
        .for_each(|(b, out)| {
            let (start, m) = (b * BLOCK, out.len() / cols);
            let s = Mat::<f64>::from_fn(m, dim, |i, k| screen.rows[(start + i) * dim + k] as f64);
            let mut a = Mat::<f64>::zeros(m, p);
            matmul(a.as_mut(), Accum::Replace, s.as_ref(), q, 1.0, Par::Seq);
            let mut rest = s;
            matmul(
                rest.as_mut(),
                Accum::Add,
                a.as_ref(),
                q.transpose(),
                -1.0,
                Par::Seq,
            );
            crate::avx::clear_upper_halves();
            for (i, z) in out.chunks_exact_mut(cols).enumerate() {
                for (j, x) in z[..p].iter_mut().enumerate() {
                    *x = a[(i, j)] as f32;
                }
                let rho2: f64 = (0..dim).map(|k| rest[(i, k)] * rest[(i, k)]).sum();
                z[p] = rho2.sqrt() as f32;
            }
        });
    let sq = rows
        .chunks_exact(cols)
        .map(|z| z.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>() as f32)
        .collect();
    Projection { rows, sq, cols }
}

/// For each probe row and each `p` of `choices`, the rows whose bound at
/// `p` is below the probe's `cap`-th smallest screening value plus its
/// margin: the values a pass at `p` computes for that row. An estimate, in
/// f32: coordinates along the leading directions `q`, and `rho^2` as `|s|^2`
/// less their squares.
fn probe_counts(
    screen: &Screening,
    dim: usize,
    cap: usize,
    q: MatRef<'_, f64>,
    choices: &[usize],
) -> Vec<Vec<usize>> {
    let n = screen.sq_norms.len();
    let most = q.ncols();
    let all = all_rows(screen);
    let q32 = Mat::<f32>::from_fn(dim, most, |i, j| q[(i, j)] as f32);
    let mut y = vec![0.0f32; n * most];
    y.par_chunks_mut(BLOCK * most)
        .enumerate()
        .for_each(|(b, out)| {
            let start = b * BLOCK;
            let m = out.len() / most;
            matmul(
                MatMut::from_row_major_slice_mut(out, m, most),
                Accum::Replace,
                all.block(start, start + m, dim),
                q32.as_ref(),
                1.0,
                Par::Seq,
            );
            crate::avx::clear_upper_halves();
        });
    // Each row's `rho` for each choice, `choices.len()` a row.
    let rho: Vec<f32> = (0..n)
        .flat_map(|v| {
            let coords = &y[v * most..(v + 1) * most];
            let mut lead = 0.0f32;
            let mut from = 0;
            choices
                .iter()
                .map(|&p| {
                    lead += coords[from..p].iter().map(|c| c * c).sum::<f32>();
                    from = p;
                    (screen.sq_norms[v] - lead).max(0.0).sqrt()
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let k = PROBES.min(n);
    let probes: Vec<u32> = (0..k).map(|i| (i * n / k) as u32).collect();
    let probe_rows = Gathered::of(&all, dim, probes.clone());
    // The probes' screening values against every row: per block of rows,
    // one column of the block's values per probe.
    let keys = map_seed_keys(&all, &probe_rows.view(), dim, &NoProgress, &|_, block| {
        block.to_vec()
    });
    let width = choices.len();
    (0..k)
        .into_par_iter()
        .map(|i| {
            let u = probes[i] as usize;
            let mut mine: Vec<f32> = keys
                .chunks(BLOCK * k)
                .flat_map(|block| {
                    let m = block.len() / k;
                    block[i * m..(i + 1) * m].iter().copied()
                })
                .collect();
            let kth = *mine.select_nth_unstable_by(cap - 1, f32::total_cmp).1;
            let threshold = (kth as f64 + 2.0 * screen.slack_any(u)) as f32;
            let (cu, rho_u) = (
                &y[u * most..(u + 1) * most],
                &rho[u * width..(u + 1) * width],
            );
            let mut passed = vec![0usize; width];
            for v in 0..n {
                let cv = &y[v * most..(v + 1) * most];
                let rho_v = &rho[v * width..(v + 1) * width];
                let mut lead = 0.0f32;
                let mut from = 0;
                for (c, &p) in choices.iter().enumerate() {
                    lead += cu[from..p]
                        .iter()
                        .zip(&cv[from..p])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f32>();
                    from = p;
                    let gap = rho_u[c] - rho_v[c];
                    passed[c] += usize::from(lead + gap * gap < threshold);
                }
            }
            passed
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::distance::ExactRows;
    use crate::knn::screening_tile;
    use rand::{Rng, SeedableRng};

    /// Rows of a 3-D walk lifted linearly to `dim` columns, with a small
    /// isotropic noise, a large common offset (the hard case for rounding)
    /// and every `repeat`-th row repeated 40 times (a pause: ties).
    fn lifted_walks(n: usize, dim: usize, repeat: usize, seed: u64) -> ExactRows {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let lift: Vec<f64> = (0..3 * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut at = [0.0f64; 3];
        let mut x = Vec::with_capacity(n * dim);
        while x.len() < n * dim {
            if rng.random_range(0.0..1.0) < 0.02 {
                at = [0.0; 3].map(|_: f64| rng.random_range(-1.0..1.0));
            }
            at.iter_mut()
                .for_each(|a| *a += rng.random_range(-0.05..0.05));
            let row: Vec<f64> = (0..dim)
                .map(|k| {
                    let lifted: f64 = (0..3).map(|l| lift[l * dim + k] * at[l]).sum();
                    300.0 + lifted + rng.random_range(-0.003..0.003)
                })
                .collect();
            let copies = if (x.len() / dim).is_multiple_of(repeat) {
                40
            } else {
                1
            };
            for _ in 0..copies {
                x.extend_from_slice(&row);
            }
        }
        x.truncate(n * dim);
        ExactRows::F64(x)
    }

    #[test]
    fn bounding_rows_bound_every_pair_from_below() {
        let (n, dim) = (700, 48);
        let exact = lifted_walks(n, dim, 97, 1);
        let screen = Screening::new(&exact, n, dim);
        let q = principal_directions(&screen, dim, 12).expect("orthonormal directions");
        for p in [1, 4, 12] {
            let proj = project(&screen, dim, q.subcols(0, p));
            let view = proj.view();
            let mut tile = vec![0.0f32; n * n];
            screening_tile(
                view.block(0, n, proj.cols),
                view.sq,
                view.block(0, n, proj.cols),
                view.sq,
                &mut tile,
            );
            let mut tight = 0;
            for u in 0..n {
                for v in 0..n {
                    let truth = exact.d2(dim, u, v) * screen.scale2;
                    let bound = tile[v * n + u] as f64;
                    let slack = screen.slack(screen.norms[u], screen.norms[v]);
                    assert!(bound - slack <= truth, "p = {p}, pair {u}, {v}");
                    tight += usize::from(bound >= 0.5 * truth);
                }
            }
            if p == 12 {
                // Three latent directions: the bound is close to the value.
                assert!(tight > n * n * 9 / 10, "loose bounds: {tight}");
            }
        }
    }

    #[test]
    fn projected_lists_are_the_smallest_screening_values() {
        let (n, dim, cap) = (1500, 64, 32);
        let exact = lifted_walks(n, dim, 113, 2);
        let screen = Screening::new(&exact, n, dim);
        let (whole, whole_lens) = screen_pairs(
            &all_rows(&screen),
            dim,
            cap,
            &Spans::new(n, 0),
            None,
            &NoProgress,
        );
        let q = principal_directions(&screen, dim, 8).expect("orthonormal directions");
        // Depth 1 rescans nearly every row, depth 3 few; a single column
        // (`p = 0`: `rho` alone) bounds loosely.
        for (p, depth) in [(6, 3), (6, 1), (2, 2), (0, 2)] {
            let (lists, lens, how) =
                lists_on(&screen, dim, cap, q.subcols(0, p), depth, &NoProgress);
            let PairScreen::Projected { columns, rescanned } = how else {
                panic!("not projected: {how:?}");
            };
            assert_eq!(columns, p + 1);
            if depth == 1 {
                assert!(rescanned > n / 2, "depth 1 should rescan: {rescanned}");
            }
            assert_eq!(lens, whole_lens);
            for u in 0..n {
                let got = &lists[u * cap..(u + 1) * cap];
                let want = &whole[u * cap..(u + 1) * cap];
                let slack_any = screen.slack_any(u);
                for c in got {
                    let truth = exact.d2(dim, u, c.idx as usize) * screen.scale2;
                    let slack = screen.slack(screen.norms[u], screen.norms[c.idx as usize]);
                    assert!(
                        (c.key as f64 - truth).abs() <= slack,
                        "value of {u}, {}",
                        c.idx
                    );
                }
                // Every row left out is at least the last value less the slack.
                let last = got[cap - 1].key as f64;
                let held: std::collections::BTreeSet<u32> = got.iter().map(|c| c.idx).collect();
                for v in 0..n as u32 {
                    if !held.contains(&v) {
                        let truth = exact.d2(dim, u, v as usize) * screen.scale2;
                        assert!(truth >= last - slack_any, "p = {p}: {v} left out of {u}");
                    }
                }
                // The full pass's lists, but for values tied within rounding
                // (its GEMM orders the repeated rows by their rounding).
                let want_ids: std::collections::BTreeSet<u32> =
                    want.iter().map(|c| c.idx).collect();
                if held != want_ids {
                    for &v in held.symmetric_difference(&want_ids) {
                        let truth = exact.d2(dim, u, v as usize) * screen.scale2;
                        assert!((truth - last).abs() <= 4.0 * slack_any, "{u}: {v}");
                    }
                }
            }
        }
    }

    #[test]
    fn spread_variance_keeps_the_full_pass() {
        // Rows with no leading directions: no projection saves enough.
        let (n, dim) = (2000, 64);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f32> = (0..n * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let screen = Screening::new(&ExactRows::F32(x), n, dim);
        assert!(nearest_lists(&screen, dim, 64, &NoProgress).is_none());
        // Low-rank rows of many columns take it, once there are enough of
        // them to pay for the deeper lists.
        let (n, dim) = (12_000, 256);
        let exact = lifted_walks(n, dim, 101, 4);
        let screen = Screening::new(&exact, n, dim);
        let (_, _, how) = nearest_lists(&screen, dim, 64, &NoProgress).expect("projected");
        assert!(matches!(how, PairScreen::Projected { columns, .. } if columns <= 33));
    }
}
