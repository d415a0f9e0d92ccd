//! Limits and invariances: BC limit, thread count, episode order, memory layout.

use gsr_core::{Alpha, Episodes, Features, GsrParams, NoProgress, compute_weights};

use crate::common::{Data, assert_close, random_walks};

#[test]
fn bc_limit_gives_every_frame_weight_one() {
    let data = random_walks(1, 15, 20..60, 4, 0.0, 0);
    let bc_limit = GsrParams {
        beta1: 1e9,
        beta2: 0.0.into(),
        ..GsrParams::default()
    };
    let out = data.run(&GsrParams {
        still: None,
        ..bc_limit.clone()
    });
    for (f, w) in out.frame_weights.iter().enumerate() {
        assert!((w - 1.0).abs() < 1e-12, "frame {f}: {w}");
    }
    // With still frames: BC on the frames that move.
    let moving = data.run(&bc_limit);
    let still = moving.report.still.expect("the default has still frames");
    let zeros = moving.frame_weights.iter().filter(|&&w| w == 0.0).count();
    assert_eq!(zeros, still.frames);
    assert!(
        moving
            .frame_weights
            .iter()
            .all(|&w| w == 0.0 || (w - 1.0).abs() < 1e-12)
    );
    // And the weights do move away from 1 at the default temperatures.
    let gsr = data.run(&GsrParams::default());
    assert!(gsr.frame_weights.iter().any(|w| (w - 1.0).abs() > 0.1));
}

#[test]
fn temperatures_that_overflow_keep_the_exact_limits() {
    let data = random_walks(3, 12, 20..50, 4, 0.0, 0);
    // beta1 so large that every other neighbour's logit overflows: the BC limit.
    let bc = data.run(&GsrParams {
        beta1: 1e308,
        beta2: 0.0.into(),
        still: None,
        ..GsrParams::default()
    });
    assert!(bc.frame_weights.iter().all(|&w| w == 1.0));
    // Both huge: the weights stay finite, non-negative, and each vertex's
    // unit goes whole to its best neighbour (or is shared by exact ties).
    let failing = random_walks(3, 12, 20..50, 4, 0.0, 3);
    let sharp = failing.run(&GsrParams {
        beta1: 1e308,
        beta2: 1e308.into(),
        ..GsrParams::default()
    });
    assert!(
        sharp
            .frame_weights
            .iter()
            .all(|w| w.is_finite() && *w >= 0.0)
    );
    let total: f64 = sharp.vertex_weights.iter().sum();
    let expected = (sharp.vertices.len() - sharp.report.dropped_units) as f64;
    assert!((total - expected).abs() < 1e-9, "{total} vs {expected}");
}

#[test]
fn identical_for_any_thread_count() {
    let data = random_walks(2, 30, 50..120, 8, 0.0, 4);
    let runs: Vec<_> = [1usize, 2, 3]
        .iter()
        .map(|&t| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap();
            pool.install(|| data.run(&GsrParams::default()))
        })
        .collect();
    for r in &runs[1..] {
        assert_eq!(r.frame_weights, runs[0].frame_weights);
        assert_eq!(r.edges, runs[0].edges);
        assert_eq!(r.knn.idx, runs[0].knn.idx);
    }
}

#[test]
fn episode_order_does_not_change_episode_weights() {
    let data = random_walks(3, 12, 20..70, 3, 0.0, 4);
    let out = data.run(&GsrParams::default());
    let order: Vec<usize> = (0..data.ends.len()).rev().collect();
    let starts: Vec<usize> = std::iter::once(0)
        .chain(data.ends.iter().copied())
        .collect();
    let mut permuted = Data {
        x: Vec::new(),
        ends: Vec::new(),
        success: Vec::new(),
    };
    for &e in &order {
        permuted
            .x
            .extend_from_slice(&data.x[starts[e]..starts[e + 1]]);
        permuted.ends.push(permuted.x.len());
        permuted.success.push(data.success[e]);
    }
    let pout = permuted.run(&GsrParams::default());
    let mut pos = 0;
    for &e in &order {
        let n = starts[e + 1] - starts[e];
        assert_close(
            &pout.frame_weights[pos..pos + n],
            &out.frame_weights[starts[e]..starts[e + 1]],
            1e-9,
            &format!("episode {e}"),
        );
        pos += n;
    }
}

#[test]
fn fortran_order_gives_the_same_weights() {
    let data = random_walks(4, 8, 20..40, 6, 0.0, 0);
    let c = data.array_f32();
    let mut f = ndarray::Array2::<f32>::zeros(ndarray::ShapeBuilder::f(c.raw_dim()));
    f.assign(&c);
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), None).unwrap();
    let p = GsrParams::default();
    let oc = compute_weights(Features::F32(c.view()), &ep, &p, &NoProgress).unwrap();
    let of = compute_weights(Features::F32(f.view()), &ep, &p, &NoProgress).unwrap();
    assert_eq!(oc.frame_weights, of.frame_weights);
}

#[test]
fn translation_and_large_offsets_do_not_change_weights() {
    // Centring makes the f32 screening robust to a large common offset.
    let data = random_walks(5, 10, 20..60, 4, 0.0, 0);
    let mut shifted = Data {
        x: data
            .x
            .iter()
            .map(|r| r.iter().map(|v| v + 1e5).collect())
            .collect(),
        ends: data.ends.clone(),
        success: data.success.clone(),
    };
    let a = data.run(&GsrParams::default());
    let b = shifted.run(&GsrParams::default());
    assert_eq!(
        a.edges.as_ref().unwrap().pairs,
        b.edges.as_ref().unwrap().pairs
    );
    assert_close(&a.frame_weights, &b.frame_weights, 1e-6, "shifted");
    shifted.x.clear();
}

#[test]
fn a_reused_neighbour_search_gives_the_weights_of_fresh_runs() {
    use gsr_core::NeighbourSearch;
    let data = random_walks(8, 20, 30..90, 4, 0.0, 5);
    let a = data.array_f64();
    let ep = Episodes::new(&data.ends_i64(), data.x.len(), Some(&data.success)).unwrap();
    let base = GsrParams::default();
    let search = NeighbourSearch::new(Features::F64(a.view()), &ep, &base, &NoProgress).unwrap();
    let mut distinct = Vec::new();
    for (alpha, beta1, beta2, cap) in [
        (1.0, 2.0, 1.0, None),
        (0.5, 2.0, 1.0, None),
        (2.0, 0.5, 3.0, None),
        (1.0, 8.0, 0.25, Some(3)),
    ] {
        let params = GsrParams {
            alpha: Alpha::Value(alpha),
            beta1,
            beta2: beta2.into(),
            max_aug_degree: cap,
            edges: gsr_core::EdgeSearch::Listed,
            ..base.clone()
        };
        let reused = search.weights(&params, &NoProgress).unwrap();
        let fresh = data.run(&params);
        assert_eq!(
            reused.frame_weights, fresh.frame_weights,
            "alpha {alpha} beta {beta1}/{beta2}"
        );
        assert_eq!(reused.edges, fresh.edges);
        assert_eq!(reused.distance_to_goal, fresh.distance_to_goal);
        distinct.push(reused.frame_weights);
    }
    assert_ne!(distinct[0], distinct[1], "alpha changes the weights");
    let other = GsrParams {
        neighbors: 8,
        ..base
    };
    let err = search.weights(&other, &NoProgress).unwrap_err().to_string();
    assert!(err.contains("stride/neighbors/tol_neighbors"), "{err}");
}
