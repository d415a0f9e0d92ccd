//! Transition values and retrieval reweighting (docs/definition.md §6-7; paper
//! §IV-C, `Q~(v_i) = -1 - d(v_{i+1})` and Eq. 5-6).

use rayon::prelude::*;

use crate::input::Episodes;
use crate::knn::Knn;
use crate::params::{FailedEpisodes, GsrParams, TOL_EPS};
use crate::search::UNREACHABLE;
use crate::vertices::Vertices;

/// `Q(v_i) = -1 - d(v_{i+1})`; `-1` for the final vertex of a successful
/// episode (its next is `g`), `-inf` for the final vertex of a failed one and
/// wherever `d(v_{i+1})` is infinite; with [`FailedEpisodes::Exclude`],
/// `-inf` for every vertex of a failed episode.
///
/// With `hindsight = h > 0` (docs/definition.md §6, "Hindsight") the value
/// also pays `h` times the waste the episode's own continuation shows from
/// `v_{i+1}`: `Q = -1 - d(v_{i+1}) - h (R(v_{i+1}) - d(v_{i+1}))`, where
/// `R(u) = (last - u) + d(last)` follows the episode from `u` to its last
/// vertex and then the shortest path (`d(last) = 1` for a successful
/// episode; an infinite `d(last)` makes `R` and, for `h > 0`, `Q` infinite).
pub fn transition_values(
    vertices: &Vertices,
    episodes: &Episodes,
    d: &[u32],
    failed: FailedEpisodes,
    hindsight: f64,
) -> Vec<f64> {
    (0..vertices.len())
        .map(|v| {
            let episode = vertices.episode[v] as usize;
            let succeeded = episodes.success(episode);
            if !succeeded && failed == FailedEpisodes::Exclude {
                f64::NEG_INFINITY
            } else if vertices.is_last(v) {
                if succeeded { -1.0 } else { f64::NEG_INFINITY }
            } else if d[v + 1] == UNREACHABLE {
                f64::NEG_INFINITY
            } else {
                let best = d[v + 1] as f64;
                if hindsight == 0.0 {
                    return -1.0 - best;
                }
                let last = vertices.first[episode + 1] - 1;
                if d[last] == UNREACHABLE {
                    return f64::NEG_INFINITY;
                }
                let own = (last - (v + 1)) as f64 + d[last] as f64;
                -1.0 - best - hindsight * (own - best)
            }
        })
        .collect()
}

/// The softmax shares of `exp(beta1 S + beta2 Q)` over `terms` `(u, S, Q)`
/// (all `Q` finite), by log-sum-exp. Where huge temperatures overflow a
/// logit, the exact softmax is one-hot on the largest logit (distinct logits
/// then differ by far more than `exp` can resolve): the largest is found on
/// the logits divided by the larger temperature, and exact ties share.
fn shares_of(terms: &[(u32, f64, f64)], beta1: f64, beta2: f64) -> Vec<(u32, f64)> {
    let logits: Vec<f64> = terms.iter().map(|t| beta1 * t.1 + beta2 * t.2).collect();
    let Some(max) = logits.iter().copied().reduce(f64::max) else {
        return Vec::new();
    };
    if logits.iter().all(|l| l.is_finite()) {
        let total: f64 = logits.iter().map(|l| (l - max).exp()).sum();
        let log_z = max + total.ln();
        return terms
            .iter()
            .zip(&logits)
            .map(|(t, l)| (t.0, (l - log_z).exp()))
            .collect();
    }
    let c = beta1.max(beta2);
    let scaled: Vec<f64> = terms
        .iter()
        .map(|t| (beta1 / c) * t.1 + (beta2 / c) * t.2)
        .collect();
    let top = scaled.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let winners = scaled.iter().filter(|&&l| l == top).count() as f64;
    terms
        .iter()
        .zip(&scaled)
        .map(|(t, &l)| (t.0, if l == top { 1.0 / winners } else { 0.0 }))
        .collect()
}

/// Result of the retrieval step.
#[derive(Debug, Clone, PartialEq)]
pub struct VertexWeights {
    /// `w[v]` for every vertex; sums to `V - dropped`.
    pub weights: Vec<f64>,
    /// Vertices whose whole retrieval set had `Q = -inf`, so their unit of
    /// weight went to nobody.
    pub dropped: usize,
}

/// Algorithm 1, lines 3-8: every vertex `v` shares its unit of weight over
/// `N(v) = {v} ∪ N_K(v)` in proportion to `exp(beta1 S(u, v) + beta2 Q(u))`,
/// with `S(u, v) = -0.5 (1/|Tol(u)| + 1/|Tol(v)|) dist(u, v)` (floored at
/// [`TOL_EPS`]), by log-sum-exp; terms with `Q = -inf` get nothing.
///
/// `K` is `params.neighbors`, beta1 `params.beta1`; beta2 is given
/// (`params.beta2` may be `auto`, which [`crate::beta2`] resolves by
/// calling this at several values).
///
/// The shares are computed in parallel and summed in vertex order, so the
/// result does not depend on the thread count. Complexity: O(V K).
pub fn retrieval_weights(
    knn: &Knn,
    tol: &[f64],
    q: &[f64],
    params: &GsrParams,
    beta2: f64,
) -> VertexWeights {
    let n = tol.len();
    let inv_tol: Vec<f64> = tol.iter().map(|t| 1.0 / t.abs().max(TOL_EPS)).collect();
    let k = params.neighbors;
    let shares: Vec<Vec<(u32, f64)>> = (0..n)
        .into_par_iter()
        .map(|v| {
            let (idx, d2) = knn.row(v);
            let set = std::iter::once((v as u32, 0.0)).chain(
                idx.iter()
                    .zip(d2)
                    .filter(|&(&u, _)| u as usize != v)
                    .take(k)
                    .map(|(&u, &d2)| (u, d2.sqrt())),
            );
            let terms: Vec<(u32, f64, f64)> = set
                .filter(|&(u, _)| q[u as usize] != f64::NEG_INFINITY)
                .map(|(u, dist)| {
                    let s = -0.5 * (inv_tol[u as usize] + inv_tol[v]) * dist;
                    (u, s, q[u as usize])
                })
                .collect();
            shares_of(&terms, params.beta1, beta2)
        })
        .collect();
    let mut weights = vec![0.0; n];
    let mut dropped = 0;
    for list in &shares {
        if list.is_empty() {
            dropped += 1;
        }
        for &(u, share) in list {
            weights[u as usize] += share;
        }
    }
    VertexWeights { weights, dropped }
}
