//! Neighbourhood tolerance (docs/definition.md §3; paper §IV-B, Tol_raw and Tol).

use crate::distance::ExactRows;
use crate::knn::Knn;
use crate::vertices::Vertices;

/// `Tol_raw(v) = -max(dist(v, prev(v)), dist(v, next(v)))` over the temporal
/// neighbours of `v` in its episode (the goal vertex is not one).
///
/// Every episode has at least two vertices (checked by [`crate::Episodes`]), so
/// each vertex has at least one temporal neighbour. Complexity: O(V D).
pub fn raw_tolerances(vertices: &Vertices, exact: &ExactRows, dim: usize) -> Vec<f64> {
    let n = vertices.len();
    // step[v] = dist(v, v + 1) when both are in one episode.
    let step: Vec<f64> = (0..n.saturating_sub(1))
        .map(|v| {
            if vertices.is_last(v) {
                f64::NAN
            } else {
                exact.d2(dim, v, v + 1).sqrt()
            }
        })
        .collect();
    (0..n)
        .map(|v| {
            let prev = (!vertices.is_first(v)).then(|| step[v - 1]);
            let next = (!vertices.is_last(v)).then(|| step[v]);
            let worst = match (prev, next) {
                (Some(a), Some(b)) => a.max(b),
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => unreachable!("episodes have at least two vertices"),
            };
            -worst
        })
        .collect()
}

/// `Tol(v)`: mean of `Tol_raw(u)` over the `m` nearest vertices `u` of `v`,
/// `v` itself included (ties by smaller index), summed nearest first.
pub fn tolerances(raw: &[f64], knn: &Knn, m: usize) -> Vec<f64> {
    (0..raw.len())
        .map(|v| {
            let (idx, _) = knn.row(v);
            let take = &idx[..m.min(idx.len())];
            take.iter().map(|&u| raw[u as usize]).sum::<f64>() / take.len() as f64
        })
        .collect()
}
