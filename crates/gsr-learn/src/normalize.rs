//! Per-dimension scaling to [-1, 1] (the paper's input and action normalisation).

use serde::{Deserialize, Serialize};

/// `x -> 2 (x - lo) / (hi - lo) - 1` per dimension; constant dimensions map to 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    /// Smallest value seen per dimension.
    pub lo: Vec<f32>,
    /// Largest value seen per dimension.
    pub hi: Vec<f32>,
}

impl MinMax {
    /// Fits the ranges of `rows` (each of the same width).
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a [f32]>, width: usize) -> Self {
        let mut lo = vec![f32::INFINITY; width];
        let mut hi = vec![f32::NEG_INFINITY; width];
        for row in rows {
            for (k, &x) in row.iter().enumerate() {
                lo[k] = lo[k].min(x);
                hi[k] = hi[k].max(x);
            }
        }
        for k in 0..width {
            if !lo[k].is_finite() {
                (lo[k], hi[k]) = (0.0, 0.0);
            }
        }
        Self { lo, hi }
    }

    /// Scales `x` in place.
    pub fn apply(&self, x: &mut [f32]) {
        for (k, v) in x.iter_mut().enumerate() {
            let span = self.hi[k] - self.lo[k];
            *v = if span > 0.0 {
                2.0 * (*v - self.lo[k]) / span - 1.0
            } else {
                0.0
            };
        }
    }

    /// Undoes [`MinMax::apply`] in place.
    pub fn invert(&self, x: &mut [f32]) {
        for (k, v) in x.iter_mut().enumerate() {
            let span = self.hi[k] - self.lo[k];
            *v = if span > 0.0 {
                (*v + 1.0) / 2.0 * span + self.lo[k]
            } else {
                self.lo[k]
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_range() {
        let rows = [[0.0f32, 5.0], [2.0, 5.0], [1.0, 5.0]];
        let n = MinMax::fit(rows.iter().map(|r| r.as_slice()), 2);
        let mut x = [2.0f32, 5.0];
        n.apply(&mut x);
        assert_eq!(x, [1.0, 0.0]);
        n.invert(&mut x);
        assert_eq!(x, [2.0, 5.0]);
    }
}
