//! The per-value passes of the CPU inference paths
//! ([`super::vit::CpuVit`], [`super::resnet::CpuResNet`]): the exact
//! GELU, the attention softmax, layer norm, the layer-scaled residuals and
//! the layers' epilogues (bias, shortcut, ReLU), each compiled for the
//! widest vector instructions the CPU has (through [`pulp::Arch::dispatch`];
//! the workspace itself builds for baseline x86-64).
//!
//! `exp` and `erf` are branch-free polynomials here, so the compiler turns
//! each pass into vector code. libm evaluates them one value at a time, and
//! they were 17% of the ViT's time at 224 px (`erff` 9%, `expf` 8%).
//! Sums run over [`LANES`] partial sums, which vectorise where one running
//! total cannot (float addition is not reassociated).

use std::f32::consts::{FRAC_1_SQRT_2, LN_2, LOG2_E};

/// Partial sums of [`lane_sum`]: two 8-wide AVX registers, enough to hide
/// the latency of the additions.
const LANES: usize = 16;

/// The low part of ln 2 beyond the f32 [`LN_2`] (Cody and Waite's split).
const LN_2_LOW: f32 = (std::f64::consts::LN_2 - LN_2 as f64) as f32;

/// Below this, `e^x` is not a normal f32: arguments are clamped to
/// `[EXP_MIN, EXP_MAX]`, and the softmax sets weights below it to zero.
const EXP_MIN: f32 = -87.0;
const EXP_MAX: f32 = 88.0;

/// Runs `pass` compiled for the widest vector instructions the CPU has.
/// Everything `pass` calls must be `#[inline(always)]` to be compiled so.
#[inline(always)]
fn vectorised<R>(pass: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(pass)
}

/// `e^x`, for `x` clamped to `[EXP_MIN, EXP_MAX]`, to a relative error
/// below 2.5e-7 (tested over the whole range): `x = n ln 2 + r` with
/// `|r| <= ln 2 / 2`, `e^r` by its Taylor polynomial of degree 7 (relative
/// remainder below 5e-9), `2^n` written into the exponent bits.
#[inline(always)]
fn exp(x: f32) -> f32 {
    let x = x.clamp(EXP_MIN, EXP_MAX);
    let n = (x * LOG2_E).round_ties_even();
    let r = n.mul_add(-LN_2_LOW, n.mul_add(-LN_2, x));
    // 1/7!, 1/6!, ..., 1/1!: Horner from the highest power.
    const INVERSE_FACTORIALS: [f32; 7] = [
        1.0 / 5040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
    ];
    let e_r = INVERSE_FACTORIALS
        .iter()
        .fold(0.0f32, |p, &c| p.mul_add(r, c))
        .mul_add(r, 1.0);
    // n is in [-126, 127]: 2^n is a normal f32.
    e_r * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// Abramowitz and Stegun 7.1.26: `erfc(u) = t (a1 + a2 t + ... + a5 t^4)
/// e^(-u^2)`, `t = 1 / (1 + p u)`, for `u >= 0`, with `|error| <= 1.5e-7`
/// (the published digits, rounded to f32).
const ERFC_P: f32 = 0.327_591_1_f64 as f32;
const ERFC_A: [f32; 5] = [
    0.254_829_592_f64 as f32,
    -0.284_496_736_f64 as f32,
    1.421_413_741_f64 as f32,
    -1.453_152_027_f64 as f32,
    1.061_405_429_f64 as f32,
];

/// Beyond this `u`, `erfc(u) < 1.6e-8` is taken as zero (its products
/// would leave f32's normal range further out).
const ERFC_ZERO_BEYOND: f32 = 4.0;

/// `erfc(u)` for `u >= 0` (see [`ERFC_A`]).
#[inline(always)]
fn erfc_nonnegative(u: f32) -> f32 {
    let within = u.min(ERFC_ZERO_BEYOND);
    let t = 1.0 / ERFC_P.mul_add(within, 1.0);
    let poly = ERFC_A.iter().rev().fold(0.0f32, |p, &a| p.mul_add(t, a));
    let tail = t * poly * exp(-within * within);
    if u > ERFC_ZERO_BEYOND { 0.0 } else { tail }
}

/// The exact GELU, `x Phi(x) = x (1 + erf(x / sqrt 2)) / 2`, as DINOv2 was
/// trained with (not the tanh approximation); `Phi` from `erfc(|x| / sqrt
/// 2)`. Absolute error below `2e-7 max(1, |x|)` (half of [`ERFC_A`]'s
/// times `|x|`, and the rounding); libm's `erff` is within an ulp, and the
/// difference is far below that between two GEMMs' summation orders.
#[inline(always)]
fn gelu(x: f32) -> f32 {
    let half_tail = 0.5 * erfc_nonnegative((x * FRAC_1_SQRT_2).abs());
    x * if x >= 0.0 { 1.0 - half_tail } else { half_tail }
}

/// GELU of every value, in place.
pub(crate) fn gelu_in_place(values: &mut [f32]) {
    vectorised(
        #[inline(always)]
        || {
            for v in values.iter_mut() {
                *v = gelu(*v);
            }
        },
    );
}

/// `sum f(v)` over `values`, in [`LANES`] partial sums.
#[inline(always)]
fn lane_sum(values: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut partial = [0.0f32; LANES];
    let chunks = values.chunks_exact(LANES);
    let rest: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    for chunk in chunks {
        for (p, &v) in partial.iter_mut().zip(chunk) {
            *p += f(v);
        }
    }
    partial.iter().sum::<f32>() + rest
}

/// The largest of `values` (minus infinity for none), in [`LANES`] partial
/// maxima.
#[inline(always)]
fn lane_max(values: &[f32]) -> f32 {
    let mut partial = [f32::NEG_INFINITY; LANES];
    let chunks = values.chunks_exact(LANES);
    let rest = chunks
        .remainder()
        .iter()
        .fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    for chunk in chunks {
        for (p, &v) in partial.iter_mut().zip(chunk) {
            *p = p.max(v);
        }
    }
    partial.iter().fold(rest, |m, &v| m.max(v))
}

/// The softmax of each `width`-long row of `scores`, in place. Weights
/// below f32's normal range (`e^-87`) are zero: subnormal arithmetic costs
/// tens of cycles a value.
pub(crate) fn softmax_rows(scores: &mut [f32], width: usize) {
    vectorised(
        #[inline(always)]
        || {
            for row in scores.chunks_exact_mut(width) {
                let peak = lane_max(row);
                for v in row.iter_mut() {
                    let z = *v - peak;
                    *v = if z < EXP_MIN { 0.0 } else { exp(z) };
                }
                let total = lane_sum(row, |v| v);
                for v in row.iter_mut() {
                    *v /= total;
                }
            }
        },
    );
}

/// Each `gamma.len()`-wide row of `x` layer-normalised (biased variance,
/// `epsilon` inside the root, as torch) into the same row of `out`.
pub(crate) fn layer_norm_rows(
    x: &[f32],
    out: &mut [f32],
    gamma: &[f32],
    beta: &[f32],
    epsilon: f32,
) {
    let d = gamma.len();
    vectorised(
        #[inline(always)]
        || {
            for (row, dst) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
                let mean = lane_sum(row, |v| v) / d as f32;
                let var = lane_sum(row, |v| (v - mean) * (v - mean)) / d as f32;
                let inv = 1.0 / (var + epsilon).sqrt();
                for (((o, &v), g), b) in dst.iter_mut().zip(row).zip(gamma).zip(beta) {
                    *o = (v - mean) * inv * g + b;
                }
            }
        },
    );
}

/// `x += scale * y`, row by row, `scale` as wide as a row (a layer-scaled
/// residual).
pub(crate) fn add_scaled_rows(x: &mut [f32], y: &[f32], scale: &[f32]) {
    vectorised(
        #[inline(always)]
        || {
            for (row, add) in x
                .chunks_exact_mut(scale.len())
                .zip(y.chunks_exact(scale.len()))
            {
                for ((v, a), s) in row.iter_mut().zip(add).zip(scale) {
                    *v += a * s;
                }
            }
        },
    );
}

/// A layer's epilogue over its `bias.len()`-wide output rows `x`: the bias
/// added, then the same rows of `shortcut` where given (a residual), then a
/// ReLU where `relu`.
pub(crate) fn finish_rows(x: &mut [f32], bias: &[f32], shortcut: Option<&[f32]>, relu: bool) {
    let n = bias.len();
    vectorised(
        #[inline(always)]
        || {
            for (r, row) in x.chunks_exact_mut(n).enumerate() {
                for (v, b) in row.iter_mut().zip(bias) {
                    *v += b;
                }
                if let Some(added) = shortcut {
                    for (v, a) in row.iter_mut().zip(&added[r * n..(r + 1) * n]) {
                        *v += a;
                    }
                }
                if relu {
                    for v in row.iter_mut() {
                        *v = v.max(0.0);
                    }
                }
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `count + 1` evenly spaced values from `low` to `high`.
    fn grid(low: f32, high: f32, count: usize) -> Vec<f32> {
        (0..=count)
            .map(|i| low + (high - low) * i as f32 / count as f32)
            .collect()
    }

    #[test]
    fn exp_is_within_its_error_bound_over_the_normal_range() {
        for x in grid(EXP_MIN, EXP_MAX, 400_000) {
            let want = (x as f64).exp();
            let got = exp(x) as f64;
            assert!(
                ((got - want) / want).abs() < 2.5e-7,
                "exp({x}) = {got}, want {want}"
            );
        }
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-1e4), exp(EXP_MIN));
        assert!(exp(1e4).is_finite());
    }

    /// The exact GELU in f64, through libm's `erf`.
    fn gelu_f64(x: f32) -> f64 {
        let x = x as f64;
        0.5 * x * (1.0 + libm::erf(x * std::f64::consts::FRAC_1_SQRT_2))
    }

    #[test]
    fn gelu_is_the_exact_one_within_its_error_bound() {
        for x in grid(-12.0, 12.0, 240_000) {
            let want = gelu_f64(x);
            let got = gelu(x) as f64;
            // Half the error of erf, times |x|, and f32's rounding (the
            // largest measured is 1.78e-7 at x = 1.145).
            let bound = 2e-7 * (x.abs() as f64).max(1.0);
            assert!(
                (got - want).abs() <= bound,
                "gelu({x}) = {got}, want {want}"
            );
        }
        assert_eq!(gelu(0.0), 0.0);
        assert_eq!(gelu(-100.0), 0.0);
        assert_eq!(gelu(100.0), 100.0);
        assert!(gelu(f32::NAN).is_nan());
        // The pass gives what the function gives, value by value.
        let mut values = grid(-6.0, 6.0, 1001);
        let want: Vec<f32> = values.iter().map(|&v| gelu(v)).collect();
        gelu_in_place(&mut values);
        for (g, w) in values.iter().zip(&want) {
            assert!((g - w).abs() <= 2e-7 * w.abs().max(1.0));
        }
    }

    #[test]
    fn softmax_rows_match_f64_and_sum_to_one() {
        // Odd widths exercise the partial sums' remainders.
        for width in [1, 7, 16, 37, 257] {
            let mut scores: Vec<f32> = (0..3 * width)
                .map(|i| ((i * 7919) % 101) as f32 * 0.37 - 20.0)
                .collect();
            // A weight that underflows to zero (a row's only value is 1).
            scores[width - 1] = -1e4;
            let original = scores.clone();
            softmax_rows(&mut scores, width);
            for (row, raw) in scores.chunks(width).zip(original.chunks(width)) {
                let peak = raw.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
                let total: f64 = raw.iter().map(|&v| (v as f64 - peak).exp()).sum();
                for (&got, &v) in row.iter().zip(raw) {
                    let want = (v as f64 - peak).exp() / total;
                    assert!(
                        (got as f64 - want).abs() < 1e-6 * want.max(1e-3),
                        "{got} vs {want}"
                    );
                }
                let sum: f32 = row.iter().sum();
                assert!((sum - 1.0).abs() < 1e-5);
            }
            assert_eq!(scores[width - 1], if width == 1 { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn layer_norm_rows_match_f64() {
        for d in [5, 16, 384] {
            let x: Vec<f32> = (0..2 * d).map(|i| ((i * 31) % 17) as f32 - 3.5).collect();
            let gamma: Vec<f32> = (0..d).map(|i| 0.5 + i as f32 / d as f32).collect();
            let beta: Vec<f32> = (0..d).map(|i| i as f32 * 0.01).collect();
            let mut out = vec![0.0; x.len()];
            layer_norm_rows(&x, &mut out, &gamma, &beta, 1e-6);
            for (row, got) in x.chunks(d).zip(out.chunks(d)) {
                let mean = row.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
                let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
                for (i, (&v, &o)) in row.iter().zip(got).enumerate() {
                    let want =
                        (v as f64 - mean) / (var + 1e-6).sqrt() * gamma[i] as f64 + beta[i] as f64;
                    assert!((o as f64 - want).abs() < 1e-5, "{o} vs {want}");
                }
            }
        }
    }

    #[test]
    fn row_additions() {
        let mut x = vec![1.0f32; 6];
        finish_rows(&mut x, &[1.0, 2.0, 3.0], None, false);
        assert_eq!(x, [2.0, 3.0, 4.0, 2.0, 3.0, 4.0]);
        add_scaled_rows(&mut x, &[1.0, 1.0, 1.0, 2.0, 2.0, 2.0], &[0.5, 0.0, -1.0]);
        assert_eq!(x, [2.5, 3.0, 3.0, 3.0, 3.0, 2.0]);
        let shortcut = [-3.0, 0.0, -4.0, 1.0, 1.0, 1.0];
        finish_rows(&mut x, &[0.0, 1.0, 0.0], Some(&shortcut), true);
        assert_eq!(x, [0.0, 4.0, 0.0, 4.0, 5.0, 3.0]);
    }
}
