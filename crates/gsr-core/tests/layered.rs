//! The layered graph search (edges tested as the search reaches them, never
//! listed) against the listed one: the same distances, values, weights and
//! edge counts, bit for bit, on dense sets where most balls overflow their
//! candidate lists, with failed and unreachable episodes; and refused by
//! name where it cannot run.

use gsr_core::{
    Alpha, EdgeSearch, Episodes, FailedEpisodes, Features, GsrError, GsrParams, KnnMethod,
    NoProgress, compute_weights,
};

use crate::common::{Data, assert_same_run, lifted_walks, random_walks};

/// Runs `params` listed and layered on `data` (through [`Data::run`], which
/// asserts they agree) and returns the layered run's report.
fn layered_report(data: &Data, params: &GsrParams) -> gsr_core::Report {
    let layered = GsrParams {
        edges: EdgeSearch::Layered,
        ..params.clone()
    };
    data.run(&layered);
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap();
    let out = compute_weights(Features::F64(a.view()), &ep, &layered, &NoProgress).unwrap();
    assert_eq!(out.report.edge_search, EdgeSearch::Layered);
    assert!(out.edges.is_none(), "the layered search lists no edges");
    out.report
}

#[test]
fn dense_walks_give_the_listed_run() {
    for seed in 0..4 {
        // Wide balls in 2-D: most balls overflow, the groups separate.
        let data = random_walks(40 + seed, 30, 80..140, 2, 0.0, 4);
        for (stride, alpha) in [(1, 3.0), (2, 3.0), (3, 0.5)] {
            for failed in [FailedEpisodes::Exclude, FailedEpisodes::Reach] {
                let params = GsrParams {
                    stride,
                    alpha: Alpha::Value(alpha),
                    failed,
                    ..GsrParams::default()
                };
                let report = layered_report(&data, &params);
                assert!(report.augmented_edges > 0, "seed {seed}");
                if alpha == 3.0 {
                    assert!(
                        report.edge_rescanned > 500,
                        "seed {seed} alpha {alpha}: the overflow rows must be searched"
                    );
                }
            }
        }
    }
}

#[test]
fn lifted_features_that_do_not_group_give_the_listed_run() {
    // 64 columns of a 5-D state: the groups do not separate, so the layered
    // search runs over the whole scan's blocks.
    let data = lifted_walks(7, 40, 60, 64);
    let report = layered_report(
        &data,
        &GsrParams {
            stride: 1,
            alpha: Alpha::Value(6.0),
            ..GsrParams::default()
        },
    );
    assert!(report.edge_rescanned > 500, "{}", report.edge_rescanned);
    assert_eq!(report.edge_rescan_share, Some(1.0), "the whole scan");
}

#[test]
fn edges_among_vertices_that_never_reach_the_goal_are_counted() {
    // A failed episode far from every successful one: its vertices reach
    // nothing, and their edges among themselves are counted after the search.
    let mut data = random_walks(60, 12, 80..120, 2, 0.0, 0);
    let far: Vec<Vec<f64>> = (0..700)
        .map(|t| vec![100.0 + 0.002 * t as f64, 100.0])
        .collect();
    data.x.extend(far);
    data.ends.push(data.x.len());
    data.success.push(false);
    for failed in [FailedEpisodes::Exclude, FailedEpisodes::Reach] {
        let params = GsrParams {
            stride: 1,
            alpha: Alpha::Value(3.0),
            failed,
            ..GsrParams::default()
        };
        let report = layered_report(&data, &params);
        assert!(report.reachable_vertices + 700 <= report.vertices);
        let listed = data.run(&GsrParams {
            edges: EdgeSearch::Listed,
            ..params
        });
        let far_edges = listed
            .edges
            .as_ref()
            .unwrap()
            .pairs
            .iter()
            .filter(|&&(u, _)| listed.distance_to_goal[u as usize] == gsr_core::search::UNREACHABLE)
            .count();
        assert!(
            far_edges > 100,
            "the far episode must hold edges: {far_edges}"
        );
        assert_eq!(report.augmented_edges, listed.report.augmented_edges);
    }
}

#[test]
fn auto_runs_layered_where_it_applies_and_listed_elsewhere() {
    let data = random_walks(61, 10, 40..60, 3, 0.0, 0);
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let run = |p: &GsrParams| compute_weights(Features::F64(a.view()), &ep, p, &NoProgress);
    let auto = run(&GsrParams::default()).unwrap();
    assert_eq!(auto.report.edge_search, EdgeSearch::Layered);
    for (what, params) in [
        (
            "auto alpha",
            GsrParams {
                alpha: Alpha::Auto,
                ..GsrParams::default()
            },
        ),
        (
            "degree cap",
            GsrParams {
                max_aug_degree: Some(3),
                ..GsrParams::default()
            },
        ),
        (
            "approx",
            GsrParams {
                knn: KnnMethod::Approx,
                ..GsrParams::default()
            },
        ),
    ] {
        let out = run(&params).unwrap();
        assert_eq!(out.report.edge_search, EdgeSearch::Listed, "{what}");
        assert!(out.edges.is_some(), "{what}");
        let forced = GsrParams {
            edges: EdgeSearch::Layered,
            ..params
        };
        match run(&forced) {
            Err(GsrError::InvalidParameter { name: "edges", .. }) => {}
            other => panic!("{what}: layered must be refused, got {:?}", other.err()),
        }
    }
    let listed = run(&GsrParams {
        edges: EdgeSearch::Listed,
        ..GsrParams::default()
    })
    .unwrap();
    assert_same_run(&listed, &auto);
}

#[test]
fn the_edge_estimate_is_exact_without_overflow_and_close_with_it() {
    use gsr_core::NeighbourSearch;
    let estimate = |data: &Data, alpha: f64| {
        let a = data.array_f64();
        let ep = Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap();
        let params = GsrParams {
            alpha: Alpha::Value(alpha),
            stride: 1,
            ..GsrParams::default()
        };
        let search =
            NeighbourSearch::new(Features::F64(a.view()), &ep, &params, &NoProgress).unwrap();
        let out = search.weights(&params, &NoProgress).unwrap();
        (search.estimated_edges(alpha), out.report)
    };
    // Narrow balls: every one fits its candidate list, and the count is exact.
    let sparse = random_walks(70, 12, 40..60, 3, 0.0, 0);
    let (guess, report) = estimate(&sparse, 0.5);
    assert_eq!(report.edge_rescanned, 0);
    assert!(report.augmented_edges > 0);
    assert_eq!(guess, report.augmented_edges as f64);
    // Wide balls: most overflow, and 64 sampled degrees give the rest.
    for seed in 0..3 {
        let dense = random_walks(71 + seed, 30, 80..140, 2, 0.0, 4);
        let (guess, report) = estimate(&dense, 3.0);
        assert!(
            report.edge_rescanned > 500,
            "seed {seed}: {}",
            report.edge_rescanned
        );
        let ratio = guess / report.augmented_edges as f64;
        assert!(
            (0.75..1.33).contains(&ratio),
            "seed {seed}: {guess} against {}",
            report.augmented_edges
        );
    }
}
