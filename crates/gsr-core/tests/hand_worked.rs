//! Small graphs worked out by hand from docs/definition.md.

use gsr_core::search::UNREACHABLE;
use gsr_core::{Alpha, GsrParams, KnnMethod};

use crate::common::Data;

/// Episode 0 moves 0, 2, 4 (steps of 2); episode 1 moves 0.25 ... 4.25 (steps of 1).
fn two_speeds(success1: bool) -> Data {
    let xs: [&[f64]; 2] = [&[0.0, 2.0, 4.0], &[0.25, 1.25, 2.25, 3.25, 4.25]];
    Data {
        x: xs.iter().flat_map(|e| e.iter().map(|&v| vec![v])).collect(),
        ends: vec![3, 8],
        success: vec![true, success1],
    }
}

fn params() -> GsrParams {
    GsrParams {
        stride: 1,
        tol_neighbors: 1,
        neighbors: 1,
        alpha: Alpha::Value(1.0),
        beta1: 2.0,
        beta2: 1.0.into(),
        auto_share: None,
        max_aug_degree: None,
        knn: KnnMethod::Exact,
        failed: gsr_core::FailedEpisodes::Reach,
        hindsight: 0.0,
        edges: gsr_core::EdgeSearch::Auto,
        still: None,
    }
}

/// `e^a / (e^a + e^b)`.
fn share(a: f64, b: f64) -> f64 {
    1.0 / (1.0 + (b - a).exp())
}

#[test]
fn tolerance_edges_distances_q_and_weights() {
    let out = two_speeds(true).run(&params());
    // Tol_raw: steps of 2 in episode 0, 1 in episode 1; M = 1 keeps it.
    assert_eq!(
        out.tolerance,
        vec![-2.0, -2.0, -2.0, -1.0, -1.0, -1.0, -1.0, -1.0]
    );
    // Edges need dist < min(|Tol|): < 1 across episodes, none inside
    // (inside distances equal the tolerance; the inequality is strict).
    assert_eq!(
        out.edges.as_ref().unwrap().pairs,
        vec![(0, 3), (1, 4), (1, 5), (2, 6), (2, 7)]
    );
    assert_eq!(out.report.augmented_edges_cross_episode, 5);
    assert_eq!(out.distance_to_goal, vec![3, 2, 1, 4, 3, 3, 2, 1]);
    assert_eq!(out.q, vec![-3.0, -2.0, -1.0, -4.0, -4.0, -3.0, -2.0, -1.0]);
    // N_1 of each vertex and the logits beta1*S + beta2*Q, with
    // S = -0.5 (1/2 + 1) d = -0.75 d across episodes.
    let (near, far) = (-0.75 * 0.25 * 2.0, -0.75 * 0.75 * 2.0);
    let mut w = [0.0; 8];
    let mut give = |v: usize, u: usize, self_logit: f64, other_logit: f64| {
        w[v] += share(self_logit, other_logit);
        w[u] += share(other_logit, self_logit);
    };
    give(0, 3, -3.0, near - 4.0);
    give(1, 5, -2.0, near - 3.0);
    give(2, 7, -1.0, near - 1.0);
    give(3, 0, -4.0, near - 3.0);
    give(4, 1, -4.0, far - 2.0); // 1.25: nearest other is 2.0 (0.75), before 0.25 and 2.25 (1.0)
    give(5, 1, -3.0, near - 2.0);
    give(6, 2, -2.0, far - 1.0);
    give(7, 2, -1.0, near - 1.0);
    for (v, (got, want)) in out.vertex_weights.iter().zip(w).enumerate() {
        assert!((got - want).abs() < 1e-12, "w[{v}] = {got}, want {want}");
    }
    assert!((out.vertex_weights.iter().sum::<f64>() - 8.0).abs() < 1e-12);
    // stride 1: frame weights are the vertex weights.
    assert_eq!(out.frame_weights, out.vertex_weights);
    assert_eq!(out.report.dataset_edges, 6 + 2);
    assert_eq!(out.report.reachable_vertices, 8);
}

#[test]
fn failed_episode_reaches_goal_only_through_augmented_edges() {
    let out = two_speeds(false).run(&params());
    // Vertex 7 has no edge to g, but an augmented edge to 2 (d = 1): d(7) = 2.
    assert_eq!(out.distance_to_goal, vec![3, 2, 1, 4, 3, 3, 2, 2]);
    // Its own transition leads nowhere.
    assert_eq!(out.q[7], f64::NEG_INFINITY);
    assert_eq!(out.q[6], -3.0);
    assert_eq!(out.report.failed_episodes, 1);
    assert_eq!(out.report.dataset_edges, 7);
    // Vertex 7's retrieval set {7, 2}: 7 gets nothing, 2 gets the whole unit.
    assert_eq!(out.report.dropped_units, 0);
}

#[test]
fn excluded_failed_episodes_hand_their_weight_to_successful_neighbours() {
    use gsr_core::FailedEpisodes;
    let reach = two_speeds(false).run(&params());
    let exclude = two_speeds(false).run(&GsrParams {
        failed: FailedEpisodes::Exclude,
        ..params()
    });
    // The graph and the search are the same; only the failed episode's
    // values go: every one of its vertices (3..8) has none and weighs 0.
    assert_eq!(exclude.distance_to_goal, reach.distance_to_goal);
    assert_eq!(&reach.q[3..7], &[-4.0, -4.0, -3.0, -3.0]);
    assert!(exclude.q[3..].iter().all(|&q| q == f64::NEG_INFINITY));
    assert_eq!(&exclude.q[..3], &reach.q[..3]);
    assert!(exclude.vertex_weights[3..].iter().all(|&w| w == 0.0));
    // With K = 1, each failed vertex's one neighbour takes its whole unit
    // where it is a successful vertex, and the unit is dropped where it is
    // another failed one; nothing else is lost.
    let total: f64 = exclude.vertex_weights.iter().sum();
    assert!((total - (8 - exclude.report.dropped_units) as f64).abs() < 1e-12);
    assert!(
        exclude.vertex_weights[..3].iter().sum::<f64>()
            > reach.vertex_weights[..3].iter().sum::<f64>()
    );
    // On successful episodes alone, the two are the same run.
    let ok = two_speeds(true);
    assert_eq!(
        ok.run(&GsrParams {
            failed: FailedEpisodes::Exclude,
            ..params()
        })
        .frame_weights,
        ok.run(&params()).frame_weights
    );
}

#[test]
fn hindsight_charges_the_waste_of_the_own_continuation() {
    let with = |h: f64| GsrParams {
        hindsight: h,
        ..params()
    };
    // Successful slow episode: d = [3, 2, 1, 4, 3, 3, 2, 1]. Its own path
    // from u runs (7 - u) hops to vertex 7, then 1 to g: R(4) = 4 where
    // d(4) = 3 (4 -> 1 shortcuts), and R = d from vertex 5 on. So only
    // vertex 3's move (into 4) pays: Q(3) = -1 - 3 - h (4 - 3).
    let plain = two_speeds(true).run(&params());
    let half = two_speeds(true).run(&with(0.5));
    assert_eq!(half.distance_to_goal, plain.distance_to_goal);
    assert_eq!(half.q, vec![-3.0, -2.0, -1.0, -4.5, -4.0, -3.0, -2.0, -1.0]);
    assert!(half.vertex_weights[3] < plain.vertex_weights[3]);
    // Failed slow episode (valued by the graph): d = [.., 4, 3, 3, 2, 2];
    // its own path ends at 7 and goes on from there (d(7) = 2), so R(u) =
    // (7 - u) + 2: R(4) = 5, R(5) = 4, R(6) = 3, R(7) = 2.
    let failed = two_speeds(false).run(&with(1.0));
    assert_eq!(&failed.q[3..], &[-6.0, -5.0, -4.0, -3.0, f64::NEG_INFINITY]);
    // 0 is the definition's value, bit for bit.
    assert_eq!(
        two_speeds(true).run(&with(0.0)).frame_weights,
        plain.frame_weights
    );
    for bad in [-0.1, 1.5, f64::NAN] {
        assert!(with(bad).validate().is_err(), "hindsight {bad}");
    }
}

#[test]
fn unreachable_episode_gets_zero_weight_and_drops_units() {
    // A failed episode far from everything: no augmented edge reaches it.
    let data = Data {
        x: [0.0, 1.0, 2.0, 100.0, 101.0, 102.0]
            .iter()
            .map(|&v| vec![v])
            .collect(),
        ends: vec![3, 6],
        success: vec![true, false],
    };
    let out = data.run(&params());
    assert!(out.edges.as_ref().unwrap().pairs.is_empty());
    assert_eq!(&out.distance_to_goal[3..], &[UNREACHABLE; 3]);
    assert_eq!(&out.vertex_weights[3..], &[0.0; 3]);
    // Each of the failed vertices retrieves only failed vertices: 3 units lost.
    assert_eq!(out.report.dropped_units, 3);
    let total: f64 = out.vertex_weights.iter().sum();
    assert!((total - 3.0).abs() < 1e-12);
    assert_eq!(out.report.reachable_vertices, 3);
}

#[test]
fn all_failed_episodes_give_zero_weights_and_a_warning() {
    let mut data = two_speeds(false);
    data.success = vec![false, false];
    let out = data.run(&params());
    assert_eq!(out.report.reachable_vertices, 0);
    assert!(out.vertex_weights.iter().all(|&w| w == 0.0));
    assert_eq!(out.report.dropped_units, 8);
    let warnings = out.report.warnings();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("every episode is marked failed"));
    // One failed episode beside a successful one is an ordinary run.
    assert!(
        two_speeds(false)
            .run(&params())
            .report
            .warnings()
            .is_empty()
    );
}

#[test]
fn stride_owner_frames_share_their_vertex_weight() {
    // Episode of 7 frames with stride 3: vertices at 0, 3, 6.
    let data = Data {
        x: (0..7)
            .map(|t| vec![t as f64])
            .chain((0..7).map(|t| vec![t as f64 * 0.5 + 0.1]))
            .collect(),
        ends: vec![7, 14],
        success: vec![true, true],
    };
    let out = data.run(&GsrParams {
        stride: 3,
        ..GsrParams::default()
    });
    assert_eq!(out.vertices.frame, vec![0, 3, 6, 7, 10, 13]);
    let w = &out.vertex_weights;
    let fw = &out.frame_weights;
    assert_eq!(&fw[0..3], &[w[0]; 3]);
    assert_eq!(&fw[3..6], &[w[1]; 3]);
    assert_eq!(fw[6], w[2]);
    assert_eq!(&fw[7..10], &[w[3]; 3]);
    assert_eq!(&fw[10..13], &[w[4]; 3]);
    assert_eq!(fw[13], w[5]);
}

#[test]
fn self_is_in_the_tolerance_neighbourhood() {
    // M = 2: each vertex averages its own Tol_raw and its nearest other's.
    let out = two_speeds(true).run(&GsrParams {
        tol_neighbors: 2,
        ..params()
    });
    // Vertex 0 (x = 0): self (-2) and vertex 3 (x = 0.25, -1): mean -1.5.
    assert_eq!(out.tolerance[0], -1.5);
    // Vertex 4 (x = 1.25): self (-1) and vertex 1 (x = 2.0 at 0.75, -2).
    assert_eq!(out.tolerance[4], -1.5);
}

#[test]
fn stationary_frames_have_zero_tolerance_and_no_edges() {
    let data = Data {
        x: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            .iter()
            .map(|&v| vec![v])
            .collect(),
        ends: vec![3, 6],
        success: vec![true, true],
    };
    let out = data.run(&GsrParams::default());
    assert!(out.tolerance.iter().all(|&t| t == 0.0));
    assert!(out.edges.as_ref().unwrap().pairs.is_empty());
    let total: f64 = out.vertex_weights.iter().sum();
    assert!((total - out.vertices.len() as f64).abs() < 1e-9);
    assert!(out.vertex_weights.iter().all(|w| w.is_finite()));
}
