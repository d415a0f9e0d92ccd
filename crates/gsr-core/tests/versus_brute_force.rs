//! The library against the brute-force transcription on random data of many
//! shapes: small and large (several GEMM tiles, candidate lists that are not
//! complete), ties and duplicate frames, failed episodes, f32 and f64, caps,
//! still frames.

use gsr_core::knn::PairScreen;
use gsr_core::search::UNREACHABLE;
use gsr_core::{Alpha, Episodes, Features, GsrParams, KnnMethod, NoProgress, compute_weights};

use crate::brute::{BruteParams, brute};
use crate::common::{Data, assert_close, lifted_walks, random_walks};

fn check(data: &Data, params: &GsrParams, label: &str) {
    let out = data.run(params);
    let b = brute(
        &data.x,
        &data.ends,
        &data.success,
        &BruteParams::of(
            params,
            params.alpha.value().expect("a fixed alpha"),
            out.report.beta2.expect("the beta2 used"),
        ),
    );
    assert_eq!(out.vertices.frame, b.vertex_frames, "{label}: vertices");
    assert_close(&out.tolerance, &b.tol, 1e-12, &format!("{label}: Tol"));
    assert_eq!(out.edges.as_ref().unwrap().pairs, b.edges, "{label}: edges");
    let d: Vec<Option<u32>> = out
        .distance_to_goal
        .iter()
        .map(|&d| (d != UNREACHABLE).then_some(d))
        .collect();
    assert_eq!(d, b.d, "{label}: d");
    assert_eq!(out.q, b.q, "{label}: Q");
    assert_close(
        &out.vertex_weights,
        &b.vertex_weights,
        1e-9,
        &format!("{label}: w"),
    );
    assert_close(
        &out.frame_weights,
        &b.frame_weights,
        1e-9,
        &format!("{label}: frames"),
    );
    assert_eq!(out.report.dropped_units, b.dropped, "{label}: dropped");
    let expected_total = (b.vertex_frames.len() - b.dropped) as f64;
    let total: f64 = out.vertex_weights.iter().sum();
    assert!((total - expected_total).abs() < 1e-8, "{label}: weight sum");
}

#[test]
fn small_datasets_all_parameters() {
    let mut case = 0;
    for seed in 0..6u64 {
        for (stride, m, k, alpha) in [
            (1, 1, 1, 1.0),
            (2, 3, 4, 1.0),
            (3, 10, 16, 1.5),
            (5, 2, 30, 0.5),
        ] {
            let data = random_walks(seed, 4, 4..15, 1 + (seed as usize % 3), 0.0, 0);
            let params = GsrParams {
                stride,
                tol_neighbors: m,
                neighbors: k,
                alpha: Alpha::Value(alpha),
                beta1: 0.5 + seed as f64,
                beta2: (0.25 * seed as f64).into(),
                auto_share: None,
                max_aug_degree: None,
                knn: KnnMethod::Exact,
                failed: gsr_core::FailedEpisodes::Reach,
                hindsight: [0.0, 0.5, 1.0][seed as usize % 3],
                edges: gsr_core::EdgeSearch::Auto,
                still: [None, Some(0.25), Some(1.0)][(seed as usize / 3 + case) % 3],
            };
            check(&data, &params, &format!("small case {case}"));
            case += 1;
        }
    }
}

#[test]
fn many_vertices_cross_tiles_and_candidate_lists() {
    // ~700 vertices: several 256-row tiles, lists of 64 that must be proven.
    for (seed, dim) in [(10u64, 3usize), (11, 16), (12, 37)] {
        let data = random_walks(seed, 25, 60..140, dim, 0.0, 0);
        check(&data, &GsrParams::default(), &format!("large seed {seed}"));
    }
}

/// Parameters whose edge balls (alpha 3 in low dimension) hold far more
/// vertices than the 64 candidates each vertex keeps.
fn wide_balls(stride: usize) -> GsrParams {
    GsrParams {
        stride,
        alpha: Alpha::Value(3.0),
        ..GsrParams::default()
    }
}

#[test]
fn dense_balls_overflow_candidate_lists() {
    // Wide tolerance in low dimension: each ball holds far more than 64 vertices.
    let data = random_walks(20, 30, 80..120, 2, 0.0, 0);
    let params = wide_balls(2);
    let out = data.run(&params);
    assert!(
        out.report.edge_rescanned > 0,
        "the overflow path must be exercised"
    );
    check(&data, &params, "dense balls");
}

#[test]
fn grouped_edge_rescan_of_many_overflowing_balls() {
    // Thousands of overflowing balls along long walks: the rescan groups
    // them and skips groups proven far apart, and must still find every edge.
    let data = random_walks(21, 36, 110..150, 2, 0.0, 0);
    let params = wide_balls(1);
    let out = data.run(&params);
    assert!(
        out.report.edge_rescanned >= 2000,
        "too few overflowing balls: {}",
        out.report.edge_rescanned
    );
    let share = out.report.edge_rescan_share.expect("a local rescan");
    assert!(share < 0.5, "the groups should separate: {share}");
    check(&data, &params, "grouped rescan");
}

#[test]
fn pass_one_on_principal_columns() {
    // Many columns whose variance lies in three directions, episodes that
    // overlap (groups do not separate): pass 1 runs on bounding rows.
    let data = lifted_walks(40, 120, 100, 256);
    let params = GsrParams {
        stride: 1,
        ..GsrParams::default()
    };
    let out = data.run(&params);
    assert!(
        matches!(out.report.knn_screen, PairScreen::Projected { .. }),
        "pass 1 should project: {:?}",
        out.report.knn_screen
    );
    check(&data, &params, "projected pass 1");
}

#[test]
fn exact_ties_and_duplicate_frames() {
    // Coordinates on a coarse grid: many equal distances and identical vertices,
    // so neighbour ranks hinge on the index tie rule and the exact rescans.
    for seed in [30u64, 31, 32] {
        let data = random_walks(seed, 30, 30..90, 2, 8.0, 0);
        let params = GsrParams {
            stride: 1,
            ..GsrParams::default()
        };
        let out = data.run(&params);
        assert!(out.report.knn_rescanned > 0, "ties must force rescans");
        check(&data, &params, &format!("ties seed {seed}"));
    }
}

#[test]
fn failed_episodes() {
    for seed in [40u64, 41] {
        let data = random_walks(seed, 12, 10..40, 3, 0.0, 3);
        assert!(data.success.contains(&false));
        for failed in [
            gsr_core::FailedEpisodes::Reach,
            gsr_core::FailedEpisodes::Exclude,
        ] {
            for hindsight in [0.0, 0.3, 1.0] {
                check(
                    &data,
                    &GsrParams {
                        stride: 2,
                        failed,
                        hindsight,
                        ..GsrParams::default()
                    },
                    &format!("failed, {failed}, hindsight {hindsight}"),
                );
            }
        }
    }
}

#[test]
fn degree_cap() {
    let data = random_walks(50, 20, 40..80, 2, 0.0, 0);
    for cap in [1usize, 3, 8] {
        let params = GsrParams {
            stride: 2,
            alpha: Alpha::Value(2.0),
            max_aug_degree: Some(cap),
            ..GsrParams::default()
        };
        check(&data, &params, &format!("cap {cap}"));
    }
}

#[test]
fn fewer_vertices_than_neighbours() {
    let data = random_walks(60, 2, 2..4, 2, 0.0, 0);
    check(&data, &GsrParams::default(), "tiny");
}

#[test]
fn f32_input_matches_f64_of_the_same_values() {
    let mut data = random_walks(70, 10, 20..50, 5, 0.0, 0);
    // Round to f32 so both precisions hold the same numbers.
    data.x
        .iter_mut()
        .flatten()
        .for_each(|v| *v = *v as f32 as f64);
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let a32 = data.array_f32();
    let a64 = data.array_f64();
    let p = GsrParams::default();
    let o32 = compute_weights(Features::F32(a32.view()), &ep, &p, &NoProgress).unwrap();
    let o64 = compute_weights(Features::F64(a64.view()), &ep, &p, &NoProgress).unwrap();
    assert_eq!(o32.frame_weights, o64.frame_weights);
    assert_eq!(o32.edges, o64.edges);
}
