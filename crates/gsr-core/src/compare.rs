//! How far one GSR run is from another on the same data: the approximate
//! search against the exact one (`gsr bench weights --versus-exact`), or any
//! two settings.

use serde::{Deserialize, Serialize};

use crate::GsrOutput;
use crate::error::GsrError;

/// Agreement of a run with a reference run on the same frames and vertices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunComparison {
    /// Mean share of each vertex's reference `N_K` (self excluded, §7) that
    /// the run also has.
    pub recall_k: f64,
    /// The same for `N_M` (self included, §3).
    pub recall_m: f64,
    /// Share of the run's augmented edges that the reference has.
    pub edge_precision: f64,
    /// Share of the reference's augmented edges that the run has.
    pub edge_recall: f64,
    /// Largest `|w - w_ref|` over frames.
    pub max_abs_dw: f64,
    /// Mean `|w - w_ref|` over frames.
    pub mean_abs_dw: f64,
    /// Spearman rank correlation of the frame weights (ties share their mean rank).
    pub spearman: f64,
}

/// Share of the first `n` entries of each row of `got` that are among the
/// first `n` of the same row of `want` (`skip` leading entries left out).
fn neighbour_recall(want: &GsrOutput, got: &GsrOutput, skip: usize, n: usize) -> f64 {
    let vertices = want.vertices.len();
    if n == 0 || vertices == 0 {
        return 1.0;
    }
    let mut hits = 0usize;
    let mut total = 0usize;
    for v in 0..vertices {
        let (w, _) = want.knn.row(v);
        let (g, _) = got.knn.row(v);
        let w = &w[skip.min(w.len())..(skip + n).min(w.len())];
        let g = &g[skip.min(g.len())..(skip + n).min(g.len())];
        hits += w.iter().filter(|i| g.contains(i)).count();
        total += w.len();
    }
    if total == 0 {
        1.0
    } else {
        hits as f64 / total as f64
    }
}

/// Pairs in both sorted, duplicate-free lists.
fn common(a: &[(u32, u32)], b: &[(u32, u32)]) -> usize {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                i += 1;
                j += 1;
            }
        }
    }
    n
}

/// Ranks `0..n-1` of `values`, ties sharing their mean rank.
fn mean_ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&i, &j| values[i].total_cmp(&values[j]));
    let mut ranks = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        let rank = (start + end - 1) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

/// Spearman rank correlation of `a` and `b` (equal lengths; ties share their
/// mean rank, so it is the Pearson correlation of the ranks). 1 when either
/// side is constant and both are equal, else 0 for a constant side.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "spearman of unequal lengths");
    let (ra, rb) = (mean_ranks(a), mean_ranks(b));
    let n = a.len() as f64;
    let mean = (n - 1.0) / 2.0;
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - mean) * (y - mean);
        va += (x - mean).powi(2);
        vb += (y - mean).powi(2);
    }
    if va == 0.0 || vb == 0.0 {
        return if a == b { 1.0 } else { 0.0 };
    }
    cov / (va * vb).sqrt()
}

/// Compares `run` with `reference` (same frames and vertices), for `K` and `M`
/// of the runs' parameters.
pub fn compare_runs(
    reference: &GsrOutput,
    run: &GsrOutput,
    neighbors: usize,
    tol_neighbors: usize,
) -> Result<RunComparison, GsrError> {
    if reference.frame_weights.len() != run.frame_weights.len()
        || reference.vertices.frame != run.vertices.frame
    {
        return Err(GsrError::InvalidParameter {
            name: "run",
            value: format!(
                "{} frames / {} vertices vs {} / {}",
                run.frame_weights.len(),
                run.vertices.len(),
                reference.frame_weights.len(),
                reference.vertices.len()
            ),
            reason: "runs compared must share their frames and vertices",
        });
    }
    let (Some(ref_edges), Some(run_edges)) = (&reference.edges, &run.edges) else {
        return Err(GsrError::InvalidParameter {
            name: "edges",
            value: "layered".into(),
            reason: "runs compared must list their edges (edges = listed)",
        });
    };
    let shared = common(&ref_edges.pairs, &run_edges.pairs) as f64;
    let share = |part: f64, whole: usize| {
        if whole == 0 { 1.0 } else { part / whole as f64 }
    };
    let dw: Vec<f64> = reference
        .frame_weights
        .iter()
        .zip(&run.frame_weights)
        .map(|(a, b)| (a - b).abs())
        .collect();
    Ok(RunComparison {
        recall_k: neighbour_recall(reference, run, 1, neighbors),
        recall_m: neighbour_recall(reference, run, 0, tol_neighbors),
        edge_precision: share(shared, run_edges.pairs.len()),
        edge_recall: share(shared, ref_edges.pairs.len()),
        max_abs_dw: dw.iter().copied().fold(0.0, f64::max),
        mean_abs_dw: dw.iter().sum::<f64>() / dw.len().max(1) as f64,
        spearman: spearman(&reference.frame_weights, &run.frame_weights),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_known_orders() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // Ties take their mean rank: ranks (0.5, 0.5, 2) against (0, 1, 2).
        let r = spearman(&[1.0, 1.0, 2.0], &[1.0, 2.0, 3.0]);
        assert!((r - 0.75f64.sqrt() * 1.0).abs() < 1e-12, "{r}");
        assert_eq!(spearman(&[1.0, 1.0], &[1.0, 1.0]), 1.0);
    }

    #[test]
    fn common_pairs_of_sorted_lists() {
        assert_eq!(
            common(&[(0, 1), (0, 3), (2, 4)], &[(0, 3), (1, 2), (2, 4)]),
            2
        );
        assert_eq!(common(&[], &[(0, 1)]), 0);
    }
}
