//! A search updated after adding episodes ([`gsr_core::SavedSearch`]) gives
//! exactly the fresh run on the grown dataset, and refuses a dataset whose
//! first episodes are not the saved ones.

use gsr_core::{
    Alpha, Episodes, Features, GsrError, GsrOutput, GsrParams, KnnMethod, NeighbourSearch,
    NoProgress, SavedSearch,
};
use ndarray::{Array2, s};

use crate::common::{Data, random_walks};

/// The first `episodes` episodes of `data`.
fn prefix(data: &Data, episodes: usize) -> Data {
    let frames = data.ends[episodes - 1];
    Data {
        x: data.x[..frames].to_vec(),
        ends: data.ends[..episodes].to_vec(),
        success: data.success[..episodes].to_vec(),
    }
}

fn episodes_of(data: &Data) -> Episodes {
    Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap()
}

/// The saved search of `data` (f64 features), as a run that saves it keeps it.
fn save(data: &Data, params: &GsrParams) -> SavedSearch {
    let (a, ep) = (data.array_f64(), episodes_of(data));
    let (_, kept) = NeighbourSearch::weigh(
        Features::F64(a.view()),
        &ep,
        params,
        None,
        true,
        None,
        &NoProgress,
    )
    .unwrap();
    kept.expect("a kept search")
}

/// `data` updated from `saved`: the search (to save again) and the weights.
fn update(data: &Data, params: &GsrParams, saved: &SavedSearch) -> (SavedSearch, GsrOutput) {
    let (a, ep) = (data.array_f64(), episodes_of(data));
    let (out, kept) = NeighbourSearch::weigh(
        Features::F64(a.view()),
        &ep,
        &GsrParams {
            edges: gsr_core::EdgeSearch::Listed,
            ..params.clone()
        },
        Some(saved),
        true,
        None,
        &NoProgress,
    )
    .unwrap();
    (kept.expect("a kept search"), out)
}

fn update_error(data: &Data, params: &GsrParams, saved: &SavedSearch) -> String {
    let (a, ep) = (data.array_f64(), episodes_of(data));
    match NeighbourSearch::update(Features::F64(a.view()), &ep, params, saved, &NoProgress) {
        Ok(_) => panic!("the update should be refused"),
        Err(e) => e.to_string(),
    }
}

/// Every computed quantity of the two runs is identical.
fn assert_same(fresh: &GsrOutput, updated: &GsrOutput, what: &str) {
    assert_eq!(
        fresh.frame_weights, updated.frame_weights,
        "{what}: frame weights"
    );
    assert_eq!(
        fresh.vertex_weights, updated.vertex_weights,
        "{what}: vertex weights"
    );
    assert_eq!(
        fresh.raw_tolerance, updated.raw_tolerance,
        "{what}: Tol_raw"
    );
    assert_eq!(fresh.tolerance, updated.tolerance, "{what}: Tol");
    assert_eq!(fresh.knn.idx, updated.knn.idx, "{what}: neighbours");
    assert_eq!(fresh.knn.d2, updated.knn.d2, "{what}: neighbour distances");
    // Runs that list their edges list the same; the counts agree always.
    if let (Some(a), Some(b)) = (&fresh.edges, &updated.edges) {
        assert_eq!(a.pairs, b.pairs, "{what}: edges");
    }
    assert_eq!(
        fresh.report.augmented_edges_cross_episode,
        updated.report.augmented_edges_cross_episode
    );
    assert_eq!(
        fresh.distance_to_goal, updated.distance_to_goal,
        "{what}: d"
    );
    assert_eq!(fresh.q, updated.q, "{what}: Q");
    assert_eq!(fresh.report.augmented_edges, updated.report.augmented_edges);
}

/// Saves the first `saved` episodes, updates to all of `data`, compares with
/// a fresh run; returns the updated run.
fn check(data: &Data, saved: usize, params: &GsrParams, what: &str) -> GsrOutput {
    let state = save(&prefix(data, saved), params);
    let (_, updated) = update(data, params, &state);
    assert_eq!(updated.report.reused_vertices, state.vertices(), "{what}");
    assert_eq!(updated.report.knn, KnnMethod::Exact);
    let fresh = data.run(params);
    assert_eq!(fresh.report.reused_vertices, 0);
    assert_same(&fresh, &updated, what);
    updated
}

#[test]
fn added_episodes_give_the_fresh_run_across_tiles() {
    // ~700 vertices in several 256-row tiles; the saved vertices end inside a tile.
    for (seed, dim, saved) in [(10u64, 3usize, 17usize), (11, 16, 9), (12, 37, 24)] {
        let data = random_walks(seed, 25, 60..140, dim, 0.0, 0);
        check(&data, saved, &GsrParams::default(), &format!("seed {seed}"));
    }
}

/// A run that keeps or continues a search runs the exact one: `auto` is
/// exact there (the same weights as `exact`), `approx` is refused; a run
/// that keeps nothing returns nothing to save.
#[test]
fn kept_searches_are_exact() {
    let data = random_walks(21, 12, 40..80, 3, 0.0, 0);
    let (a, ep) = (data.array_f64(), episodes_of(&data));
    let weigh = |knn, keep| {
        let params = GsrParams {
            knn,
            ..GsrParams::default()
        };
        NeighbourSearch::weigh(
            Features::F64(a.view()),
            &ep,
            &params,
            None,
            keep,
            None,
            &NoProgress,
        )
    };
    let (auto, kept) = weigh(KnnMethod::Auto, true).unwrap();
    assert!(kept.is_some());
    assert_eq!(auto.report.knn, KnnMethod::Exact);
    let (exact, none) = weigh(KnnMethod::Exact, false).unwrap();
    assert!(none.is_none());
    assert_same(&exact, &auto, "auto kept");
    let Err(refused) = weigh(KnnMethod::Approx, true) else {
        panic!("a kept approximate search should be refused");
    };
    assert!(matches!(refused, GsrError::SavedSearch(_)), "{refused}");
}

#[test]
fn a_chain_of_updates_gives_the_fresh_run() {
    let data = random_walks(13, 30, 40..120, 5, 0.0, 4);
    let params = GsrParams::default();
    let first = save(&prefix(&data, 8), &params);
    let (second, _) = update(&prefix(&data, 19), &params, &first);
    let (third, updated) = update(&data, &params, &second);
    assert_same(&data.run(&params), &updated, "chain");
    // The state after the chain equals the one saved from the fresh run's
    // search in everything but the screening units and lists (its centre is
    // the first run's), and updates on with the same results.
    let fresh_state = save(&data, &params);
    assert_eq!(third.episode_digests, fresh_state.episode_digests);
    assert_eq!(third.episode_frames, fresh_state.episode_frames);
    let (_, again) = update(&data, &params, &third);
    assert_same(&updated, &again, "no new episodes");
}

#[test]
fn ties_duplicates_and_overflowing_balls() {
    // A coarse grid makes exact ties and duplicate vertices (rescans).
    let data = random_walks(30, 30, 30..90, 2, 8.0, 0);
    let params = GsrParams {
        stride: 1,
        ..GsrParams::default()
    };
    let out = check(&data, 21, &params, "ties");
    assert!(out.report.knn_rescanned > 0, "ties must force rescans");
    // Wide balls in 2-D overflow the candidate lists.
    let data = random_walks(20, 30, 80..120, 2, 0.0, 0);
    let params = GsrParams {
        stride: 2,
        alpha: Alpha::Value(3.0),
        ..GsrParams::default()
    };
    let out = check(&data, 12, &params, "dense balls");
    assert!(
        out.report.edge_rescanned > 0,
        "the overflow path must be exercised"
    );
}

#[test]
fn small_saved_searches_grow_past_their_complete_lists() {
    // 3 short episodes: fewer vertices than a list holds, so the saved lists
    // are complete and shorter than the grown search's.
    let data = random_walks(14, 20, 8..16, 3, 0.0, 0);
    let state = save(&prefix(&data, 3), &GsrParams::default());
    assert_eq!(state.cap, state.vertices());
    check(&data, 3, &GsrParams::default(), "complete lists");
    check(&data, 1, &GsrParams::default(), "one episode");
}

#[test]
fn new_episodes_far_outside_the_saved_range() {
    // Added episodes at 100x the scale and offset: the saved centre and scale
    // no longer fit them, the results must not change.
    let mut data = random_walks(15, 16, 30..60, 4, 0.0, 0);
    let saved_frames = data.ends[9];
    for row in &mut data.x[saved_frames..] {
        row.iter_mut().for_each(|x| *x = 100.0 * *x + 250.0);
    }
    check(&data, 10, &GsrParams::default(), "far range");
}

#[test]
fn float32_features_and_other_settings() {
    let data = random_walks(16, 22, 30..80, 6, 0.0, 3);
    let a = data.array_f32();
    let cut = data.ends[11];
    let old = prefix(&data, 12);
    let params = GsrParams {
        stride: 3,
        neighbors: 8,
        tol_neighbors: 12,
        ..GsrParams::default()
    };
    let (ep_old, ep) = (episodes_of(&old), episodes_of(&data));
    let state = NeighbourSearch::new(
        Features::F32(a.slice(s![..cut, ..])),
        &ep_old,
        &params,
        &NoProgress,
    )
    .unwrap()
    .saved()
    .unwrap();
    assert!(!state.f64_rows);
    let fresh =
        gsr_core::compute_weights(Features::F32(a.view()), &ep, &params, &NoProgress).unwrap();
    // Other beta, alpha and the degree cap reuse the same updated search.
    let search =
        NeighbourSearch::update(Features::F32(a.view()), &ep, &params, &state, &NoProgress)
            .unwrap();
    assert_same(
        &fresh,
        &search.weights(&params, &NoProgress).unwrap(),
        "f32",
    );
    let other = GsrParams {
        beta1: 0.5,
        beta2: 4.0.into(),
        alpha: Alpha::Value(1.5),
        max_aug_degree: Some(3),
        ..params.clone()
    };
    let fresh =
        gsr_core::compute_weights(Features::F32(a.view()), &ep, &other, &NoProgress).unwrap();
    assert_same(
        &fresh,
        &search.weights(&other, &NoProgress).unwrap(),
        "other settings",
    );
    // A smaller K than saved is served by the saved lists.
    let fewer = GsrParams {
        neighbors: 4,
        tol_neighbors: 5,
        ..params.clone()
    };
    let search =
        NeighbourSearch::update(Features::F32(a.view()), &ep, &fewer, &state, &NoProgress).unwrap();
    let fresh =
        gsr_core::compute_weights(Features::F32(a.view()), &ep, &fewer, &NoProgress).unwrap();
    assert_same(
        &fresh,
        &search.weights(&fewer, &NoProgress).unwrap(),
        "smaller K",
    );
}

#[test]
fn success_flags_of_saved_episodes_may_change() {
    // The neighbour search does not depend on success; the graph does.
    let mut data = random_walks(17, 14, 30..60, 3, 0.0, 0);
    let state = save(&prefix(&data, 8), &GsrParams::default());
    data.success[2] = false;
    let (_, updated) = update(&data, &GsrParams::default(), &state);
    assert_same(
        &data.run(&GsrParams::default()),
        &updated,
        "success changed",
    );
}

#[test]
fn a_dataset_that_does_not_extend_the_saved_one_is_refused_by_name() {
    let data = random_walks(18, 12, 60..100, 3, 0.0, 0);
    let params = GsrParams::default();
    let state = save(&prefix(&data, 8), &params);
    let mut changed = random_walks(18, 12, 60..100, 3, 0.0, 0);
    changed.x[changed.ends[2]][1] += 1e-12;
    let msg = update_error(&changed, &params, &state);
    assert!(msg.contains("episode 3") && msg.contains("differ"), "{msg}");
    // A change in a frame that is not a vertex does not matter.
    let mut off_vertex = random_walks(18, 12, 60..100, 3, 0.0, 0);
    off_vertex.x[1][0] += 1.0;
    let (_, out) = update(&off_vertex, &params, &state);
    assert_same(&off_vertex.run(&params), &out, "non-vertex frame changed");

    let shorter = prefix(&data, 5);
    let msg = update_error(&shorter, &params, &state);
    assert!(
        msg.contains("holds 8 episodes") && msg.contains("only 5"),
        "{msg}"
    );

    // Episode 4 loses its last frame (the rest shifts).
    let mut cut = random_walks(18, 12, 60..100, 3, 0.0, 0);
    cut.x.remove(cut.ends[4] - 1);
    cut.ends.iter_mut().skip(4).for_each(|e| *e -= 1);
    let msg = update_error(&cut, &params, &state);
    assert!(msg.contains("episode 4 has"), "{msg}");

    let stride = GsrParams {
        stride: 4,
        ..params.clone()
    };
    assert!(update_error(&data, &stride, &state).contains("stride 5, this run has stride 4"));
    let approx = GsrParams {
        knn: KnnMethod::Approx,
        ..params.clone()
    };
    assert!(update_error(&data, &approx, &state).contains("exact"));
    let wide = GsrParams {
        neighbors: 100,
        ..params.clone()
    };
    assert!(update_error(&data, &wide, &state).contains("candidates per vertex"));

    let (a, ep) = (data.array_f32(), episodes_of(&data));
    let Err(err) =
        NeighbourSearch::update(Features::F32(a.view()), &ep, &params, &state, &NoProgress)
    else {
        panic!("another precision must be refused");
    };
    assert!(matches!(err, GsrError::SavedSearch(_)));
    assert!(
        err.to_string()
            .contains("float64 features, these are float32"),
        "{err}"
    );

    let wider: Array2<f64> = ndarray::concatenate![
        ndarray::Axis(1),
        data.array_f64(),
        Array2::zeros((data.x.len(), 1))
    ];
    let Err(err) = NeighbourSearch::update(
        Features::F64(wider.view()),
        &ep,
        &params,
        &state,
        &NoProgress,
    ) else {
        panic!("another dimension must be refused");
    };
    assert!(
        err.to_string()
            .contains("3 feature columns, these features have 4"),
        "{err}"
    );

    let approx_search = NeighbourSearch::new(
        Features::F64(data.array_f64().view()),
        &ep,
        &approx,
        &NoProgress,
    )
    .unwrap();
    assert!(matches!(
        approx_search.saved(),
        Err(GsrError::SavedSearch(_))
    ));
}

#[test]
fn inconsistent_saved_searches_are_refused_by_part() {
    let data = random_walks(19, 10, 20..40, 3, 0.0, 0);
    let state = save(&data, &GsrParams::default());
    assert_eq!(state.validate(), Ok(()));
    let broken = |f: &dyn Fn(&mut SavedSearch), expect: &str| {
        let mut s = state.clone();
        f(&mut s);
        let msg = s.validate().unwrap_err();
        assert!(msg.contains(expect), "{expect}: {msg}");
        let err = update_error(&data, &GsrParams::default(), &s);
        assert!(err.starts_with("saved search: "), "{err}");
    };
    broken(&|s| s.keys.swap(0, 1), "not in ascending order");
    broken(&|s| s.idx[3] = 10_000, "names vertex 10000");
    broken(&|s| s.lens[2] = 0, "holds 0 candidates");
    broken(&|s| s.scale = 0.3, "power of two");
    broken(&|s| s.centre.push(0.0), "centre has 4 values");
    broken(&|s| s.episode_frames[0] += 7, "vertices at stride");
    broken(
        &|s| {
            s.episode_digests.pop();
        },
        "episode digests",
    );
    broken(&|s| s.keys.truncate(5), "keys");
}
