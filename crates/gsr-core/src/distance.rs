//! Vertex feature rows and the two distances computed on them.
//!
//! * The **exact** squared distance `d2(u, v) = sum_k (f_u[k] - f_v[k])^2`,
//!   evaluated in f64 on the caller's values with a fixed summation order (eight
//!   interleaved partial sums, then a fixed reduction). Every decision of the
//!   algorithm (neighbour ranks, edges, the `dist` inside `S(u, v)`) uses this
//!   value, so results never depend on float32 rounding or on thread count.
//! * A fast **screening** value from an f32 GEMM, `|x|^2 + |y|^2 - 2 x.y`, on rows
//!   that are centred (distances do not change) and scaled by a power of two
//!   (exact). [`Screening::slack`] bounds how far it can be from the exact value;
//!   the search uses it to prove which pairs can be skipped.

use crate::error::GsrError;
use crate::input::{Features, FrameBlocks};

/// Vertex rows in the caller's precision, used for exact distances.
#[derive(Debug, Clone)]
pub enum ExactRows {
    /// f32 input rows, row-major `V x D`.
    F32(Vec<f32>),
    /// f64 input rows, row-major `V x D`.
    F64(Vec<f64>),
}

/// Sum of squared differences with a fixed, vectorisable order: eight
/// interleaved partial sums over whole chunks of eight (lane `l` sums the
/// elements `8c + l`), reduced pairwise, plus the tail summed in order.
fn exact_d2_slices<T: Copy + Into<f64>>(a: &[T], b: &[T]) -> f64 {
    const LANES: usize = 8;
    let mut acc = [0.0f64; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        let mut d = [0.0f64; LANES];
        for l in 0..LANES {
            d[l] = x[l].into() - y[l].into();
        }
        for l in 0..LANES {
            acc[l] += d[l] * d[l];
        }
    }
    let mut tail = 0.0;
    for (&x, &y) in ta.iter().zip(tb) {
        let d = x.into() - y.into();
        tail += d * d;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

impl ExactRows {
    /// Reads `features` block by block and keeps the rows `frames` (ascending,
    /// as [`crate::Vertices`] lists them), checking every value on the way,
    /// so a matrix larger than memory costs only the kept rows. `observe`
    /// sees every block after its checks, in frame order (the one reading
    /// serves what else needs every row, such as [`crate::stillness`]).
    ///
    /// Errors: the first non-finite value (by global frame), a reading error
    /// of the source, or blocks that do not tile `0..frames()` in one
    /// precision and dimension.
    pub fn gather(
        features: &dyn FrameBlocks,
        frames: &[usize],
        observe: &mut dyn FnMut(Features<'_>),
    ) -> Result<Self, GsrError> {
        debug_assert!(frames.windows(2).all(|w| w[0] < w[1]));
        let (dim, total) = (features.dim(), features.frames());
        let bad = |what: String| GsrError::FeatureBlocks(format!("feature blocks: {what}"));
        let mut out: Option<ExactRows> = None;
        let (mut next, mut kept) = (0usize, 0usize);
        features.for_each_block(&mut |first, block| {
            let end = first + block.frames();
            if first != next || block.dim() != dim || end > total {
                return Err(bad(format!(
                    "a block of frames {first}..{end} with {} columns does not continue frames 0..{next} of {total} with {dim} columns",
                    block.dim()
                )));
            }
            block.check_finite_from(first)?;
            let rows = out.get_or_insert_with(|| match block {
                Features::F32(_) => ExactRows::F32(Vec::with_capacity(frames.len() * dim)),
                Features::F64(_) => ExactRows::F64(Vec::with_capacity(frames.len() * dim)),
            });
            if matches!(
                (&*rows, block),
                (ExactRows::F32(_), Features::F64(_)) | (ExactRows::F64(_), Features::F32(_))
            ) {
                return Err(bad(format!(
                    "the block at frame {first} changes precision"
                )));
            }
            observe(block);
            while kept < frames.len() && frames[kept] < end {
                let r = frames[kept] - first;
                match (&mut *rows, block) {
                    (ExactRows::F32(v), Features::F32(a)) => v.extend(a.row(r).iter().copied()),
                    (ExactRows::F64(v), Features::F64(a)) => v.extend(a.row(r).iter().copied()),
                    _ => unreachable!("the precision was checked for this block"),
                }
                kept += 1;
            }
            next = end;
            Ok(())
        })?;
        match out {
            Some(rows) if next == total => Ok(rows),
            _ => Err(bad(format!("they end at frame {next} of {total}"))),
        }
    }

    /// Exact squared distance between vertices `u` and `v` of dimension `dim`.
    #[inline]
    pub fn d2(&self, dim: usize, u: usize, v: usize) -> f64 {
        match self {
            ExactRows::F32(x) => {
                exact_d2_slices(&x[u * dim..(u + 1) * dim], &x[v * dim..(v + 1) * dim])
            }
            ExactRows::F64(x) => {
                exact_d2_slices(&x[u * dim..(u + 1) * dim], &x[v * dim..(v + 1) * dim])
            }
        }
    }

    /// Copies row `v` into `out` (length `dim`) as f64.
    fn row_into(&self, dim: usize, v: usize, out: &mut [f64]) {
        match self {
            ExactRows::F32(x) => {
                for (o, &x) in out.iter_mut().zip(&x[v * dim..(v + 1) * dim]) {
                    *o = x as f64;
                }
            }
            ExactRows::F64(x) => out.copy_from_slice(&x[v * dim..(v + 1) * dim]),
        }
    }
}

/// The f32 screening copy of the vertex rows, with its error bound.
#[derive(Debug, Clone)]
pub struct Screening {
    /// Centred, scaled rows, row-major `V x D`, f32.
    pub rows: Vec<f32>,
    /// `|row|^2` of each f32 row (scaled units).
    pub sq_norms: Vec<f32>,
    /// `|row|` of each centred row in scaled units, for the error bound.
    pub norms: Vec<f64>,
    /// The largest of `norms`.
    pub max_norm: f64,
    /// Multiply an exact squared distance by this to get scaled units (a power of 2).
    pub scale2: f64,
    /// The centre subtracted from every row (the vertex mean of a fresh search).
    pub centre: Vec<f64>,
    /// The power-of-two scale of the centred rows (`scale2 = scale^2`).
    pub scale: f64,
    /// Relative error constant `tau` of [`Screening::slack`].
    tau: f64,
}

impl Screening {
    /// Builds the screening rows from the exact rows (`V x dim`), centred on
    /// their mean and scaled so the largest centred value is near 1.
    pub fn new(exact: &ExactRows, vertices: usize, dim: usize) -> Self {
        let mut row = vec![0.0f64; dim];
        let mut mean = vec![0.0f64; dim];
        for v in 0..vertices {
            exact.row_into(dim, v, &mut row);
            mean.iter_mut().zip(&row).for_each(|(m, x)| *m += x);
        }
        mean.iter_mut().for_each(|m| *m /= vertices.max(1) as f64);
        let mut max_abs = 0.0f64;
        for v in 0..vertices {
            exact.row_into(dim, v, &mut row);
            for (m, x) in mean.iter().zip(&row) {
                max_abs = max_abs.max((x - m).abs());
            }
        }
        // A power of two puts the largest centred value near 1 without rounding.
        let scale = if max_abs > 0.0 {
            2f64.powi(-(max_abs.log2().ceil() as i32))
        } else {
            1.0
        };
        Self::with_transform(exact, vertices, dim, mean, scale)
    }

    /// Builds the screening rows `(x - centre) * scale` for a given centre and
    /// power-of-two scale. An updated search ([`crate::SavedSearch`]) reuses
    /// the saved transform, so the saved screening values and the new ones
    /// are in the same units and the same rows give the same f32 values. Any
    /// centre is correct (distances do not depend on it); the error bound
    /// holds for any rows.
    pub fn with_transform(
        exact: &ExactRows,
        vertices: usize,
        dim: usize,
        centre: Vec<f64>,
        scale: f64,
    ) -> Self {
        debug_assert_eq!(centre.len(), dim);
        let mean = centre;
        let mut row = vec![0.0f64; dim];
        let mut rows = Vec::with_capacity(vertices * dim);
        let mut sq_norms = Vec::with_capacity(vertices);
        let mut norms = Vec::with_capacity(vertices);
        for v in 0..vertices {
            let start = rows.len();
            exact.row_into(dim, v, &mut row);
            rows.extend(mean.iter().zip(&row).map(|(m, x)| ((x - m) * scale) as f32));
            let sq: f64 = rows[start..].iter().map(|&x| (x as f64) * (x as f64)).sum();
            sq_norms.push(sq as f32);
            norms.push(sq.sqrt());
        }
        let max_norm = norms.iter().copied().fold(0.0, f64::max);
        // |screen - exact| <= tau * (|x| + |y|)^2: f32 rounding of the rows
        // (2u relative in the distance), the f32 dot product (gamma_D |x||y|),
        // and the f32 combination |x|^2 + |y|^2 - 2 x.y (a few u each), with u =
        // 2^-24, taken with a wide safety factor.
        let u = f64::powi(2.0, -24);
        let tau = 2.0 * (dim as f64 + 24.0) * u;
        Self {
            rows,
            sq_norms,
            norms,
            max_norm,
            scale2: scale * scale,
            centre: mean,
            scale,
            tau,
        }
    }

    /// Upper bound on `|screening value - exact d2 * scale2|` for a pair of
    /// vertices with centred norms `norm_u`, `norm_v` (scaled units).
    #[inline]
    pub fn slack(&self, norm_u: f64, norm_v: f64) -> f64 {
        let s = norm_u + norm_v;
        self.tau * s * s + 1e-30
    }

    /// The slack bound for `u` against any vertex (uses the largest norm).
    #[inline]
    pub fn slack_any(&self, u: usize) -> f64 {
        self.slack(self.norms[u], self.max_norm)
    }

    /// Lower bound on `exact d2 * scale2` from a screening value of the pair `u, v`.
    #[inline]
    pub fn lower_bound(&self, screen: f32, u: usize, v: usize) -> f64 {
        screen as f64 - self.slack(self.norms[u], self.norms[v])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn exact_distance_matches_naive_sum() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for dim in [1usize, 3, 8, 13, 64] {
            let x: Vec<f32> = (0..2 * dim).map(|_| rng.random_range(-5.0..5.0)).collect();
            let rows = ExactRows::F32(x.clone());
            let naive: f64 = (0..dim)
                .map(|k| (x[k] as f64 - x[dim + k] as f64).powi(2))
                .sum();
            assert!((rows.d2(dim, 0, 1) - naive).abs() <= 1e-12 * naive.max(1.0));
            assert_eq!(rows.d2(dim, 1, 1), 0.0);
        }
    }

    #[test]
    fn screening_error_stays_within_slack() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let (v, dim) = (40, 37);
        // A large common offset is the hard case for |x|^2 + |y|^2 - 2xy.
        let x: Vec<f64> = (0..v * dim)
            .map(|_| 1e4 + rng.random_range(-1.0..1.0))
            .collect();
        let exact = ExactRows::F64(x);
        let s = Screening::new(&exact, v, dim);
        for a in 0..v {
            for b in 0..v {
                let ra = &s.rows[a * dim..(a + 1) * dim];
                let rb = &s.rows[b * dim..(b + 1) * dim];
                let dot: f32 = ra.iter().zip(rb).map(|(p, q)| p * q).sum();
                let screen = s.sq_norms[a] + s.sq_norms[b] - 2.0 * dot;
                let truth = exact.d2(dim, a, b) * s.scale2;
                assert!(
                    (screen as f64 - truth).abs() <= s.slack(s.norms[a], s.norms[b]),
                    "pair {a},{b}"
                );
            }
        }
    }
}
