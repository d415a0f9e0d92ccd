//! Pair scans that skip far groups of rows, proven far by the triangle
//! inequality.
//!
//! Both all-pairs scans of the exact search mostly compute pairs that cannot
//! matter: pass 1 ([`crate::knn`]) keeps each vertex's `L = 64` smallest
//! screening values, and the edge rescan ([`crate::edges`]) wants the pairs
//! within both vertices' radii, while a demonstration set spreads its
//! vertices over states far apart. So the rows are grouped first. Each row
//! joins the nearest of `n / 64` seed rows spaced evenly through the (index
//! ordered) rows, and `R_s` bounds the distance of seed `s`'s rows from it.
//! For a row `u` and any row `v` of seed `s`,
//! `dist(u, v) >= dist(u, s) - R_s`. A row needs no pair with `s`'s rows once
//! that bound passes what matters to it:
//!
//! * for the edge rescan, its limit (a pair of groups is skipped when either
//!   group proves all its pairs with the other far: an edge needs both ends);
//! * for pass 1, an upper bound on its `L`-th smallest screening value, the
//!   smallest radius `dist(u, s) + R_s` whose balls hold `L` rows (a pair of
//!   groups is computed when either group may need it: both lists take it).
//!
//! Every bound is on the exact distance: screening values are widened by
//! their slack ([`Screening::slack`]) in the direction that keeps the bound
//! safe, so a skipped pair is one the exact test would reject, or one that
//! could never enter a list. The scans then run over the kept tiles as over
//! all of them.
//!
//! Cost: two GEMMs of the rows against the seeds (`n^2 D / 64` each, about
//! 1/16 of the whole scan's `n^2 D / 2`), then the kept tiles. Where the
//! groups do not separate (more than 60% of the pairs kept) the whole scan
//! runs; for pass 1 a sample of one group in eight decides that before the
//! second seed pass.

use std::ops::Range;

use rayon::prelude::*;

use crate::distance::Screening;
use crate::knn::{
    BLOCK, Cand, Gathered, PairScreen, RowView, Spans, all_rows, scan_pairs_of, screen_pairs,
    screening_tile,
};
use crate::progress::Progress;

/// Rows per seed: groups near the tile size of the GEMM kernels would prune
/// less, much smaller ones make the seed passes cost more than they save.
const ROWS_PER_SEED: usize = 64;

/// Sets smaller than this are scanned whole (the seed passes would not pay).
const MIN_ROWS: usize = 4 * BLOCK;

/// Above this share of the pairs in computed tiles, grouping costs more than
/// it saves (smaller tiles, the seed passes) and the whole scan runs. A pair
/// of a grouped tile costs 1.5-1.6 times one of the whole scan (measured on
/// 64- and 512-D data), so grouping breaks even near 0.6-0.65; keeping 0.515
/// of the pairs, pass 1 ran 20% faster grouped (docs/BENCHMARKS.md).
const MAX_KEPT_SHARE: f64 = 0.6;

/// Relative margin on the squared bounds against the rounding of `sqrt`.
const MARGIN: f64 = 1e-9;

/// What a grouped scan found and how much of the pair set it computed.
pub(crate) struct CloseScan<T> {
    /// Outputs of the computed tiles (see [`crate::knn::concat`]).
    pub parts: Vec<Vec<T>>,
    /// Share of the row pairs that lay in computed tiles (1 for a whole scan).
    pub computed_share: f64,
}

/// The rows of a close-pair scan in the order it scans them, and which
/// pairs of their spans it computes.
pub(crate) struct PairPlan {
    /// The rows (global indices ascending inside each span).
    pub rows: Gathered,
    /// Each row's limit, in the order of `rows`.
    pub limits: Vec<f32>,
    /// Row spans of at most [`crate::knn::BLOCK`] rows and the span pairs to compute.
    pub spans: Spans,
    /// Share of the row pairs inside the computed tiles (1 for a whole scan).
    pub share: f64,
}

/// Plans the scan of every pair of the rows `ids` (global vertex indices,
/// ascending) whose screening value is below both rows' `limit` (indexed
/// like `ids`, in screening units): grouped, skipping pairs whose exact
/// distance is proven to be at least one of the two limits, or the whole
/// scan where groups would not pay.
pub(crate) fn close_pair_plan(
    screen: &Screening,
    dim: usize,
    ids: &[u32],
    limit: &[f32],
    progress: &dyn Progress,
) -> PairPlan {
    debug_assert_eq!(ids.len(), limit.len());
    let rows = Gathered::new(screen, dim, ids.to_vec());
    match GroupPlan::new(screen, dim, &rows.view(), Reach::Within(limit), progress) {
        None => PairPlan {
            rows,
            limits: limit.to_vec(),
            spans: Spans::new(ids.len(), 0),
            share: 1.0,
        },
        Some(plan) => PairPlan {
            rows: plan.grouped,
            limits: plan.order.iter().map(|&l| limit[l]).collect(),
            spans: Spans::listed(plan.spans, plan.tiles),
            share: plan.share,
        },
    }
}

/// Visits every pair of the rows `ids` (global vertex indices, ascending)
/// whose screening value is below both rows' `limit` (indexed like `ids`, in
/// screening units), except pairs whose exact distance is proven to be at
/// least one of the two limits ([`close_pair_plan`]); `visit(u, v, key, out)`
/// gets `u < v` (global). Incomplete once `progress` is cancelled (the
/// caller must check).
pub(crate) fn scan_close_pairs<T: Send>(
    screen: &Screening,
    dim: usize,
    ids: &[u32],
    limit: &[f32],
    stage: &'static str,
    progress: &dyn Progress,
    visit: impl Fn(usize, usize, f32, &mut Vec<T>) + Sync,
) -> CloseScan<T> {
    let ordered = |u: usize, v: usize, key: f32, out: &mut Vec<T>| {
        visit(u.min(v), u.max(v), key, out);
    };
    let plan = close_pair_plan(screen, dim, ids, limit, progress);
    CloseScan {
        parts: scan_pairs_of(
            &plan.rows.view(),
            &plan.limits,
            dim,
            &plan.spans,
            stage,
            progress,
            ordered,
        ),
        computed_share: plan.share,
    }
}

/// Pass 1 of a fresh exact search ([`crate::knn`]) over grouped rows: the
/// `cap` smallest screening values of every vertex (lists in vertex order,
/// and their lengths), computing only the tiles of groups that can hold one
/// of them. A skipped pair's screening value exceeds an upper bound on the
/// vertex's `cap`-th smallest, so the lists are those of the whole pass.
/// `None` where grouping would not pay (few vertices, or groups that do not
/// separate): the caller runs the whole pass.
pub(crate) fn nearest_lists(
    screen: &Screening,
    dim: usize,
    cap: usize,
    progress: &dyn Progress,
) -> Option<(Vec<Cand>, Vec<usize>, PairScreen)> {
    let n = screen.sq_norms.len();
    let plan = GroupPlan::new(
        screen,
        dim,
        &all_rows(screen),
        Reach::Nearest(cap),
        progress,
    )?;
    let how = PairScreen::Grouped { share: plan.share };
    let spans = Spans::listed(plan.spans, plan.tiles);
    let (mut lists, mut lens) =
        screen_pairs(&plan.grouped.view(), dim, cap, &spans, None, progress);
    // Row p of the grouped order is vertex order[p]: move each list there
    // (each swap puts one list in its place).
    let mut dest = plan.order;
    for p in 0..n {
        while dest[p] != p {
            let to = dest[p];
            lens.swap(p, to);
            swap_rows(&mut lists, cap, p, to);
            dest.swap(p, to);
        }
    }
    Some((lists, lens, how))
}

/// Swaps rows `a` and `b` of the row-major `lists` of width `cap`.
fn swap_rows(lists: &mut [Cand], cap: usize, a: usize, b: usize) {
    let (lo, hi) = (a.min(b), a.max(b));
    let (head, tail) = lists.split_at_mut(hi * cap);
    head[lo * cap..(lo + 1) * cap].swap_with_slice(&mut tail[..cap]);
}

/// Which pairs of a row a grouped scan must compute.
#[derive(Clone, Copy)]
enum Reach<'a> {
    /// Pairs closer than both rows' limits (screening units, indexed like
    /// the rows): a pair is skipped when either row proves it far.
    Within(&'a [f32]),
    /// Pairs that can be among a row's `count` smallest screening values
    /// (itself included): a pair is computed when either row may need it.
    Nearest(usize),
}

/// The rows regrouped by nearest seed and the tiles of groups to compute.
struct GroupPlan {
    /// Local row indices in group order (by seed, then by index).
    order: Vec<usize>,
    /// The rows in group order.
    grouped: Gathered,
    /// Each group's range in `order` (at most [`BLOCK`] rows).
    spans: Vec<Range<usize>>,
    /// Group pairs `(g, h)`, `g <= h`, that may hold close pairs.
    tiles: Vec<(usize, usize)>,
    /// Share of the unordered row pairs inside those tiles.
    share: f64,
}

impl GroupPlan {
    /// Groups the rows of `rows` (ascending global indices) and finds the
    /// tiles that `reach` needs; `None` when they would hold more than
    /// [`MAX_KEPT_SHARE`] of the pairs, for fewer than [`MIN_ROWS`] rows, or
    /// once `progress` is cancelled (the
    /// whole scan the caller then runs stops at its first tile).
    fn new(
        screen: &Screening,
        dim: usize,
        rows: &RowView<'_>,
        reach: Reach<'_>,
        progress: &dyn Progress,
    ) -> Option<Self> {
        let n = rows.len();
        if n < MIN_ROWS {
            return None;
        }
        let (seeds, seed_of) = SeedBalls::around(screen, dim, rows, progress)?;
        let groups = Grouping::by_seed(&seed_of, &seeds.members);
        let grouped = Gathered::new(
            screen,
            dim,
            groups
                .order
                .iter()
                .map(|&l| rows.global(l) as u32)
                .collect(),
        );
        let reaching = Reaching {
            screen,
            dim,
            rows,
            seeds: &seeds,
            grouped: &grouped,
            order: &groups.order,
            reach,
            progress,
        };

        // Where either row's need computes a tile, the share is at least
        // what a sample of groups needs: stop early when that is too much.
        const SAMPLE_EVERY: usize = 8;
        let sampled: Vec<Vec<u64>> = groups
            .spans
            .par_iter()
            .step_by(SAMPLE_EVERY)
            .map_init(Vec::new, |buf, span| reaching.near_bits(span, buf))
            .collect();
        if progress.cancelled() {
            return None;
        }
        if matches!(reach, Reach::Nearest(_)) {
            let (mut needed, mut all) = (0.0, 0.0);
            for (s, bits) in sampled.iter().enumerate() {
                let g = s * SAMPLE_EVERY;
                all += groups.len(g) * n as f64;
                needed += (0..groups.spans.len())
                    .filter(|&h| has(bits, groups.seed[h]))
                    .map(|h| groups.len(g) * groups.len(h))
                    .sum::<f64>();
            }
            if needed > MAX_KEPT_SHARE * all {
                tracing::debug!(rows = n, sample = needed / all, "groups do not separate");
                return None;
            }
        }
        let mut sampled = sampled.into_iter();
        let near: Vec<Vec<u64>> = (0..groups.spans.len())
            .map(|g| (g % SAMPLE_EVERY == 0).then(|| sampled.next().expect("one per sample")))
            .collect::<Vec<_>>()
            .into_par_iter()
            .zip(groups.spans.par_iter())
            .map_init(Vec::new, |buf, (known, span)| {
                known.unwrap_or_else(|| reaching.near_bits(span, buf))
            })
            .collect();
        if progress.cancelled() {
            return None;
        }
        let tiles = groups.tiles(&near, reach);
        let share = groups.pair_share(&tiles, n);
        tracing::debug!(
            rows = n,
            groups = groups.spans.len(),
            tiles = tiles.len(),
            share,
            "grouped pairs"
        );
        (share <= MAX_KEPT_SHARE).then_some(Self {
            order: groups.order,
            grouped,
            spans: groups.spans,
            tiles,
            share,
        })
    }
}

/// The seeds rows are grouped around (every [`ROWS_PER_SEED`]-th row), and
/// for each the radius of the ball holding its rows and how many they are.
struct SeedBalls {
    seeds: Gathered,
    /// Each seed's norm (screening units).
    norms: Vec<f64>,
    /// An upper bound on the exact distance from the seed to any of its rows.
    ball: Vec<f64>,
    members: Vec<usize>,
}

impl SeedBalls {
    /// Picks the seeds of `rows` and gives every row the seed nearest it;
    /// returns them with each row's seed, or `None` once `progress` is
    /// cancelled.
    fn around(
        screen: &Screening,
        dim: usize,
        rows: &RowView<'_>,
        progress: &dyn Progress,
    ) -> Option<(Self, Vec<usize>)> {
        let n = rows.len();
        let seeds_n = n.div_ceil(ROWS_PER_SEED);
        let seed_ids: Vec<u32> = (0..seeds_n)
            .map(|j| rows.global(j * n / seeds_n) as u32)
            .collect();
        let seeds = Gathered::new(screen, dim, seed_ids);
        let norms: Vec<f64> = seeds
            .ids
            .iter()
            .map(|&s| screen.norms[s as usize])
            .collect();
        // Nearest seed of every row and an upper bound on its exact distance.
        let nearest: Vec<(usize, f64)> =
            map_seed_keys(rows, &seeds.view(), dim, progress, &|start, keys| {
                let m = keys.len() / seeds_n;
                let mut best = vec![(0usize, f32::INFINITY); m];
                for (j, col) in keys.chunks_exact(m).enumerate() {
                    for (b, &key) in best.iter_mut().zip(col) {
                        if key < b.1 {
                            *b = (j, key);
                        }
                    }
                }
                best.iter()
                    .enumerate()
                    .map(|(i, &(j, key))| {
                        let row_norm = screen.norms[rows.global(start + i)];
                        let up = key as f64 + screen.slack(row_norm, norms[j]);
                        (j, up.max(0.0).sqrt() * (1.0 + MARGIN))
                    })
                    .collect()
            });
        if progress.cancelled() {
            return None;
        }
        let mut ball = vec![0.0f64; seeds_n];
        let mut members = vec![0usize; seeds_n];
        for &(j, up) in &nearest {
            ball[j] = ball[j].max(up);
            members[j] += 1;
        }
        let seed_of = nearest.into_iter().map(|(j, _)| j).collect();
        Some((
            Self {
                seeds,
                norms,
                ball,
                members,
            },
            seed_of,
        ))
    }

    fn len(&self) -> usize {
        self.members.len()
    }
}

/// Rows in group order: ordered by seed (a counting sort keeps index order
/// inside), each seed's rows cut into groups of at most [`BLOCK`].
struct Grouping {
    /// Local row indices in group order.
    order: Vec<usize>,
    /// Each group's range in `order`.
    spans: Vec<Range<usize>>,
    /// Each group's seed.
    seed: Vec<usize>,
}

impl Grouping {
    /// The groups of rows whose seeds are `seed_of`, `members[j]` of them
    /// with seed `j`.
    fn by_seed(seed_of: &[usize], members: &[usize]) -> Self {
        let seeds_n = members.len();
        let mut start_of = vec![0usize; seeds_n + 1];
        for j in 0..seeds_n {
            start_of[j + 1] = start_of[j] + members[j];
        }
        let mut order = vec![0usize; seed_of.len()];
        let mut next = start_of.clone();
        for (local, &j) in seed_of.iter().enumerate() {
            order[next[j]] = local;
            next[j] += 1;
        }
        let mut spans = Vec::new();
        let mut seed = Vec::new();
        for j in 0..seeds_n {
            for s in (start_of[j]..start_of[j + 1]).step_by(BLOCK) {
                spans.push(s..(s + BLOCK).min(start_of[j + 1]));
                seed.push(j);
            }
        }
        Self { order, spans, seed }
    }

    /// Rows in group `g`.
    fn len(&self, g: usize) -> f64 {
        self.spans[g].len() as f64
    }

    /// The group pairs `(g, h)`, `g <= h`, `reach` must compute, from each
    /// group's `near` seeds: both groups near the other's seed for pairs
    /// within limits, either one for nearest lists.
    fn tiles(&self, near: &[Vec<u64>], reach: Reach<'_>) -> Vec<(usize, usize)> {
        let groups = self.spans.len();
        (0..groups)
            .flat_map(|g| (g..groups).map(move |h| (g, h)))
            .filter(|&(g, h)| {
                let (gh, hg) = (has(&near[g], self.seed[h]), has(&near[h], self.seed[g]));
                match reach {
                    Reach::Within(_) => gh && hg,
                    Reach::Nearest(_) => gh || hg,
                }
            })
            .collect()
    }

    /// Share of the unordered pairs of the `n` rows inside `tiles`.
    fn pair_share(&self, tiles: &[(usize, usize)], n: usize) -> f64 {
        let pairs: f64 = tiles
            .iter()
            .map(|&(g, h)| {
                if g == h {
                    self.len(g) * (self.len(g) - 1.0) / 2.0
                } else {
                    self.len(g) * self.len(h)
                }
            })
            .sum();
        pairs / (n as f64 * (n as f64 - 1.0) / 2.0)
    }
}

/// Whether seed `seed` is set in the bit set `bits`.
fn has(bits: &[u64], seed: usize) -> bool {
    bits[seed / 64] >> (seed % 64) & 1 == 1
}

/// What deciding which seeds a group may have a close pair with needs.
struct Reaching<'a> {
    screen: &'a Screening,
    dim: usize,
    rows: &'a RowView<'a>,
    seeds: &'a SeedBalls,
    /// The rows in group order.
    grouped: &'a Gathered,
    order: &'a [usize],
    reach: Reach<'a>,
    progress: &'a dyn Progress,
}

impl Reaching<'_> {
    /// The seeds (a bit set) the group `span` of `order` may have a close
    /// pair with: those whose ball some row u of the group is not proven
    /// far from, for the squared exact distance that matters to u. `buf`
    /// is scratch space.
    fn near_bits(&self, span: &Range<usize>, buf: &mut Vec<f32>) -> Vec<u64> {
        let (screen, seeds) = (self.screen, self.seeds);
        let seeds_n = seeds.len();
        let words = seeds_n.div_ceil(64);
        let m = span.len();
        if self.progress.cancelled() {
            return vec![0; words];
        }
        buf.resize(m * seeds_n, 0.0f32);
        let view = self.grouped.view();
        screening_tile(
            view.block(span.start, span.end, self.dim),
            &view.sq[span.clone()],
            seeds.seeds.view().block(0, seeds_n, self.dim),
            &seeds.seeds.view().sq[..seeds_n],
            buf,
        );
        let mut bits = vec![0u64; words];
        let mut reaching = Vec::with_capacity(seeds_n);
        for i in 0..m {
            let local = self.order[span.start + i];
            let row_norm = screen.norms[self.rows.global(local)];
            let key = |j: usize| buf[j * m + i] as f64;
            let slack = |j: usize| screen.slack(row_norm, seeds.norms[j]);
            let needed = match self.reach {
                Reach::Within(limit) => limit[local] as f64,
                Reach::Nearest(count) => {
                    // Every row of seed j is within this of u.
                    reaching.clear();
                    reaching.extend((0..seeds_n).filter(|&j| seeds.members[j] > 0).map(|j| {
                        let r = (key(j) + slack(j)).max(0.0).sqrt() + seeds.ball[j];
                        (r * (1.0 + MARGIN), seeds.members[j])
                    }));
                    let rho = covering_radius(&mut reaching, count);
                    // A pair's screening value may fall below the exact
                    // value by its slack, and the list's by as much.
                    rho * rho + 2.0 * screen.slack_any(local)
                }
            };
            for j in 0..seeds_n {
                let gap = (key(j) - slack(j)).max(0.0).sqrt() - seeds.ball[j];
                if !(gap > 0.0 && gap * gap > needed * (1.0 + MARGIN)) {
                    bits[j / 64] |= 1 << (j % 64);
                }
            }
        }
        bits
    }
}

/// The smallest of the radii `(radius, rows)` whose balls together hold at
/// least `count` rows (+inf when all of them hold fewer): every row has
/// `count` rows within that distance, so its `count`-th nearest is no
/// farther. Reorders `balls`; selects the few smallest first, so a typical
/// call costs O(len).
fn covering_radius(balls: &mut [(f64, usize)], count: usize) -> f64 {
    let by_radius = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0);
    let mut take = 8.min(balls.len());
    while take > 0 {
        if take < balls.len() {
            balls.select_nth_unstable_by(take - 1, by_radius);
        }
        let smallest = &mut balls[..take];
        smallest.sort_unstable_by(by_radius);
        let mut held = 0;
        for &(radius, rows) in smallest.iter() {
            held += rows;
            if held >= count {
                return radius;
            }
        }
        if take == balls.len() {
            break;
        }
        take = (take * 4).min(balls.len());
    }
    f64::INFINITY
}

/// Runs `per_block(first_row, keys)` on the screening values of every block
/// of [`BLOCK`] rows of `rows` against all `seeds` (column-major, one column
/// per seed) in parallel and concatenates the results in row order (blocks
/// after a cancellation of `progress` give nothing).
pub(crate) fn map_seed_keys<R: Send>(
    rows: &RowView<'_>,
    seeds: &RowView<'_>,
    dim: usize,
    progress: &dyn Progress,
    per_block: &(dyn Fn(usize, &[f32]) -> Vec<R> + Sync),
) -> Vec<R> {
    let (n, k) = (rows.len(), seeds.len());
    let starts: Vec<usize> = (0..n).step_by(BLOCK).collect();
    let parts: Vec<Vec<R>> = starts
        .par_iter()
        .map_init(Vec::new, |buf, &start| {
            if progress.cancelled() {
                return Vec::new();
            }
            let end = (start + BLOCK).min(n);
            buf.resize((end - start) * k, 0.0f32);
            screening_tile(
                rows.block(start, end, dim),
                &rows.sq[start..end],
                seeds.block(0, k, dim),
                seeds.sq,
                buf,
            );
            per_block(start, buf)
        })
        .collect();
    parts.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::distance::ExactRows;
    use crate::knn::concat;
    use crate::progress::NoProgress;
    use rand::{Rng, SeedableRng};
    use std::collections::BTreeSet;

    /// Rows along random walks of `walk` steps each (as demonstrations
    /// are), with repeats (paused frames), and limits near the step length.
    fn walks(n: usize, walk: usize, dim: usize, seed: u64) -> (ExactRows, Vec<f32>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut x = Vec::with_capacity(n * dim);
        let mut at = vec![0.0f32; dim];
        for i in 0..n {
            if i % walk == 0 {
                at.iter_mut()
                    .for_each(|a| *a = rng.random_range(-20.0..20.0));
            } else if rng.random_range(0.0..1.0) > 0.2 {
                at.iter_mut()
                    .for_each(|a| *a += rng.random_range(-0.5..0.5));
            }
            x.extend_from_slice(&at);
        }
        let rows = ExactRows::F32(x);
        let screen = Screening::new(&rows, n, dim);
        let limits = (0..n)
            .map(|_| (rng.random_range(0.2f64..1.5).powi(2) * screen.scale2) as f32)
            .collect();
        (rows, limits)
    }

    fn pairs_of(parts: Vec<Vec<(usize, usize)>>) -> BTreeSet<(usize, usize)> {
        concat(parts).into_iter().collect()
    }

    #[test]
    fn grouped_scan_keeps_every_close_pair_and_skips_far_groups() {
        let (n, dim) = (3000, 8);
        let (exact, limits) = walks(n, 200, dim, 7);
        let screen = Screening::new(&exact, n, dim);
        let ids: Vec<u32> = (0..n as u32).collect();
        let visit = |u: usize, v: usize, _key: f32, out: &mut Vec<(usize, usize)>| {
            out.push((u, v));
        };
        let all = Gathered::new(&screen, dim, ids.clone());
        let whole = pairs_of(scan_pairs_of(
            &all.view(),
            &limits,
            dim,
            &Spans::new(n, 0),
            "test",
            &NoProgress,
            visit,
        ));
        let grouped = scan_close_pairs(&screen, dim, &ids, &limits, "test", &NoProgress, visit);
        assert!(
            grouped.computed_share < 0.3,
            "the walks' groups should separate: {}",
            grouped.computed_share
        );
        let found = pairs_of(grouped.parts);
        assert!(found.iter().all(|&(u, v)| u < v));
        assert!(found.is_subset(&whole));
        // Every pair the exact test could accept is still there.
        let mut close = 0;
        for &(u, v) in &whole {
            let d2 = exact.d2(dim, u, v) * screen.scale2;
            if d2 < limits[u].min(limits[v]) as f64 {
                close += 1;
                assert!(found.contains(&(u, v)), "pair ({u}, {v}) was skipped");
            }
        }
        assert!(close > 1000, "too few close pairs to test: {close}");
    }

    #[test]
    fn grouped_neighbour_lists_equal_the_whole_pass() {
        // One long walk: each row's nearest lie in the groups along the
        // walk on either side of its own, so a bound too tight loses some.
        let (n, dim, cap) = (3000, 3, 64);
        let (exact, _) = walks(n, n, dim, 11);
        let screen = Screening::new(&exact, n, dim);
        let (lists, lens, _) =
            nearest_lists(&screen, dim, cap, &NoProgress).expect("the walks' groups separate");
        let (whole, whole_lens) = screen_pairs(
            &all_rows(&screen),
            dim,
            cap,
            &Spans::new(n, 0),
            None,
            &NoProgress,
        );
        assert_eq!(lens, whole_lens);
        assert!(lens.iter().all(|&l| l == cap));
        assert_eq!(lists, whole);
    }

    #[test]
    fn covering_radius_counts_rows_of_the_nearest_balls() {
        // Radii 1..=40, unordered, 3 rows each.
        let balls: Vec<(f64, usize)> = (0..40).map(|i| (((i * 17) % 40 + 1) as f64, 3)).collect();
        for (count, radius) in [(1, 1.0), (3, 1.0), (4, 2.0), (64, 22.0), (120, 40.0)] {
            assert_eq!(
                covering_radius(&mut balls.clone(), count),
                radius,
                "{count}"
            );
        }
        assert_eq!(covering_radius(&mut balls.clone(), 121), f64::INFINITY);
        assert_eq!(covering_radius(&mut [], 1), f64::INFINITY);
    }

    #[test]
    fn scattered_rows_fall_back_to_the_whole_scan() {
        let (n, dim) = (1200, 16);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f32> = (0..n * dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let exact = ExactRows::F32(x);
        let screen = Screening::new(&exact, n, dim);
        let ids: Vec<u32> = (0..n as u32).collect();
        // Limits as large as the set: no group is far from another.
        let limits = vec![(100.0 * screen.scale2) as f32; n];
        let scan = scan_close_pairs(
            &screen,
            dim,
            &ids,
            &limits,
            "test",
            &NoProgress,
            |u, v, _key, out: &mut Vec<(usize, usize)>| out.push((u, v)),
        );
        assert_eq!(scan.computed_share, 1.0);
        assert_eq!(concat(scan.parts).len(), n * (n - 1) / 2);
    }
}
