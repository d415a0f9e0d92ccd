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

    /// Undoes [`MinMax::apply`] in place, clipping to the fitted range
    /// first: a policy's actions stay within the range of the actions it was
    /// trained on (as robomimic clips), however far its output strays.
    pub fn invert(&self, x: &mut [f32]) {
        for (k, v) in x.iter_mut().enumerate() {
            let span = self.hi[k] - self.lo[k];
            let clipped = if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) };
            *v = if span > 0.0 {
                (clipped + 1.0) / 2.0 * span + self.lo[k]
            } else {
                self.lo[k]
            };
        }
    }
}

impl MinMax {
    /// Checks a normaliser read from a file: `dim` finite ranges with `lo <= hi`.
    pub fn check(&self, dim: usize) -> Result<(), String> {
        if self.lo.len() != dim || self.hi.len() != dim {
            return Err(format!(
                "{} lo and {} hi values for {dim} dimensions",
                self.lo.len(),
                self.hi.len()
            ));
        }
        match (0..dim).find(|&k| {
            !(self.lo[k].is_finite() && self.hi[k].is_finite() && self.lo[k] <= self.hi[k])
        }) {
            Some(k) => Err(format!(
                "dimension {k} has the range [{}, {}]",
                self.lo[k], self.hi[k]
            )),
            None => Ok(()),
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
        // Outputs beyond the normalised range are clipped to the fitted range.
        let mut far = [-2.9f32, 7.0];
        n.invert(&mut far);
        assert_eq!(far, [0.0, 5.0]);
        assert!(n.check(2).is_ok());
        assert!(n.check(3).is_err());
        let bad = MinMax {
            lo: vec![1.0],
            hi: vec![0.0],
        };
        assert!(bad.check(1).is_err());
    }
}
