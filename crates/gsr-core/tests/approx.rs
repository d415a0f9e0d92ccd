//! The approximate neighbour search (`KnnMethod::Approx`) against the exact
//! one: it may miss, keeps only edges that hold for its own tolerances, is
//! exact where its lists are complete, and is deterministic.

use gsr_core::{Alpha, GsrParams, KnnMethod, ann::prefer_approx, compare_runs, compute_weights};

use crate::brute::dist;
use crate::common::random_walks;

/// Every edge of `out` satisfies §4 for the run's own tolerances, by the
/// exact distance.
fn assert_own_edges_hold(x: &[Vec<f64>], out: &gsr_core::GsrOutput, alpha: f64) {
    for &(u, v) in &out.edges.as_ref().unwrap().pairs {
        let (u, v) = (u as usize, v as usize);
        let d = dist(&x[out.vertices.frame[u]], &x[out.vertices.frame[v]]);
        let r = alpha * out.tolerance[u].abs().min(out.tolerance[v].abs());
        assert!(u < v && d < r, "edge {u}-{v}: {d} vs {r}");
    }
}

fn approx(p: GsrParams) -> GsrParams {
    GsrParams {
        knn: KnnMethod::Approx,
        ..p
    }
}

#[test]
fn approximate_neighbours_and_edges_are_exact_where_found() {
    // About 1,500 vertices in 6 dimensions: candidate lists far from complete.
    let data = random_walks(11, 60, 80..160, 6, 0.0, 5);
    let params = GsrParams::default();
    let exact = data.run(&params);
    let out = data.run(&approx(params.clone()));
    assert_eq!(out.report.knn, KnnMethod::Approx);
    assert_eq!(exact.report.knn, KnnMethod::Exact);
    let c = compare_runs(&exact, &out, params.neighbors, params.tol_neighbors).unwrap();
    assert_own_edges_hold(&data.x, &out, 1.0);
    assert!(c.edge_precision > 0.99 && c.edge_recall > 0.99, "{c:?}");
    assert!(c.recall_k > 0.99 && c.recall_m > 0.99, "{c:?}");
    assert!(c.mean_abs_dw < 1e-2 && c.spearman > 0.99, "{c:?}");
    // Neighbour distances are exact f64 distances, sorted, self first.
    let rows: Vec<&Vec<f64>> = out.vertices.frame.iter().map(|&f| &data.x[f]).collect();
    for v in 0..out.vertices.len() {
        let (idx, d2) = out.knn.row(v);
        assert_eq!(idx[0] as usize, v);
        for (&u, &d) in idx.iter().zip(d2) {
            let want = dist(rows[v], rows[u as usize]).powi(2);
            assert!(
                (d - want).abs() <= 1e-12 * (1.0 + want),
                "{v}-{u}: {d} vs {want}"
            );
        }
        assert!(d2.windows(2).all(|w| w[0] <= w[1]));
    }
}

#[test]
fn approximate_equals_exact_when_the_lists_hold_every_vertex() {
    // 3 episodes of 30-45 frames at stride 5: fewer vertices than a list holds.
    let data = random_walks(3, 3, 30..45, 4, 0.0, 0);
    for alpha in [0.5, 1.0, 2.0] {
        let params = GsrParams {
            alpha: Alpha::Value(alpha),
            ..GsrParams::default()
        };
        let exact = data.run(&params);
        assert!(exact.vertices.len() <= gsr_core::ann::CANDIDATES);
        let out = data.run(&approx(params));
        assert_eq!(out.frame_weights, exact.frame_weights, "alpha {alpha}");
        assert_eq!(
            out.edges.as_ref().unwrap().pairs,
            exact.edges.as_ref().unwrap().pairs,
            "alpha {alpha}"
        );
    }
}

#[test]
fn wide_balls_are_widened_not_cut() {
    // Rounded coordinates give duplicate frames and, at a large alpha,
    // balls of far more vertices than the candidate lists hold.
    let data = random_walks(5, 50, 60..140, 3, 20.0, 0);
    let params = GsrParams {
        alpha: Alpha::Value(2.0),
        ..GsrParams::default()
    };
    let exact = data.run(&params);
    let out = data.run(&approx(params.clone()));
    assert!(out.report.edge_rescanned > 0, "no ball was widened");
    let c = compare_runs(&exact, &out, params.neighbors, params.tol_neighbors).unwrap();
    assert_own_edges_hold(&data.x, &out, 2.0);
    assert!(c.edge_precision > 0.99 && c.edge_recall > 0.99, "{c:?}");
}

#[test]
fn approximate_runs_repeat_for_any_thread_count() {
    let data = random_walks(7, 40, 60..120, 5, 0.0, 4);
    let a = data.array_f64();
    let ends = data.ends_i64();
    let episodes = gsr_core::Episodes::new(&ends, data.x.len(), Some(&data.success)).unwrap();
    let runs: Vec<_> = [1usize, 2, 2]
        .iter()
        .map(|&t| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap();
            pool.install(|| {
                compute_weights(
                    gsr_core::Features::F64(a.view()),
                    &episodes,
                    &approx(GsrParams::default()),
                    &gsr_core::NoProgress,
                )
                .unwrap()
            })
        })
        .collect();
    for r in &runs[1..] {
        assert_eq!(r.frame_weights, runs[0].frame_weights);
        assert_eq!(
            r.edges.as_ref().unwrap().pairs,
            runs[0].edges.as_ref().unwrap().pairs
        );
        assert_eq!(r.knn.idx, runs[0].knn.idx);
    }
}

#[test]
fn auto_runs_exact_until_the_exact_pass_is_long() {
    let data = random_walks(2, 20, 40..80, 4, 0.0, 0);
    let out = data.run(&GsrParams {
        knn: KnnMethod::Auto,
        ..GsrParams::default()
    });
    assert_eq!(out.report.knn, KnnMethod::Exact);
    assert!(!prefer_approx(50_000, 64, 2));
    // The measured runs: exact at 861k x 128 (2.15x slower than approx,
    // under the 3x the rule asks), approx at 2.15M x 128 (about 5.6x).
    assert!(!prefer_approx(861_000, 128, 2));
    assert!(prefer_approx(2_152_982, 128, 2));
    // A run compared with itself agrees everywhere.
    let c = compare_runs(&out, &out, 16, 10).unwrap();
    assert_eq!(
        (c.recall_k, c.edge_recall, c.max_abs_dw, c.spearman),
        (1.0, 1.0, 0.0, 1.0)
    );
}
