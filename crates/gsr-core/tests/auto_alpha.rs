//! The automatic alpha: a hand-worked curve, and every curve point against
//! the brute-force edges with an over-reach count written out here.

use gsr_core::alpha::{AUTO_ALPHA_GRID, OVER_REACH_LIMIT};
use gsr_core::{Alpha, Episodes, Features, GsrParams, NoProgress, compute_weights};

use crate::brute::{BruteParams, brute, dist};
use crate::common::{Data, random_walks};

#[test]
fn two_interleaved_lines_choose_the_alpha_before_the_long_edges() {
    // Demo A at 0, 1, ..., 10 and demo B at 0.5, 1.5, ..., 10.5 (stride 1):
    // every one-step motion and every tolerance is 1. Edges of length 0.5
    // (A_i-B_i, B_i-A_i+1: 21) appear above alpha 0.5, of length 1 (within
    // a demo: 20) above 1, of length 1.5 (A_i-B_i+1, B_i-A_i+2: 19) above
    // 1.5 - the first that over-reach (19 of 60 > 10%).
    let mut x: Vec<f64> = (0..=10).map(f64::from).collect();
    x.extend((0..=10).map(|t| f64::from(t) + 0.5));
    let features = ndarray::Array2::from_shape_vec((22, 1), x).unwrap();
    let episodes = Episodes::new(&[11, 22], 22, None).unwrap();
    let params = GsrParams {
        stride: 1,
        alpha: Alpha::Auto,
        ..GsrParams::default()
    };
    let out = compute_weights(
        Features::F64(features.view()),
        &episodes,
        &params,
        &NoProgress,
    )
    .unwrap();
    let choice = out
        .report
        .alpha_choice
        .as_ref()
        .expect("auto reports its choice");
    let points: Vec<(f64, usize, usize)> = choice
        .curve
        .iter()
        .map(|p| (p.alpha, p.edges, p.over_reaching))
        .collect();
    assert_eq!(
        points,
        [
            (0.25, 0, 0),
            (0.375, 0, 0),
            (0.5, 0, 0),
            (0.625, 21, 0),
            (0.75, 21, 0),
            (0.875, 21, 0),
            (1.0, 21, 0),
            (1.125, 41, 0),
            (1.25, 41, 0),
            (1.375, 41, 0),
            (1.5, 41, 0),
            (1.625, 60, 19),
        ]
    );
    assert_eq!((choice.alpha, choice.within_limit), (1.5, true));
    assert_eq!(out.report.alpha, 1.5);
    let fixed = GsrParams {
        alpha: Alpha::Value(1.5),
        edges: gsr_core::EdgeSearch::Listed,
        ..params
    };
    let at_chosen = compute_weights(
        Features::F64(features.view()),
        &episodes,
        &fixed,
        &NoProgress,
    )
    .unwrap();
    assert_eq!(out.frame_weights, at_chosen.frame_weights);
    assert_eq!(out.edges, at_chosen.edges);
    assert!(at_chosen.report.alpha_choice.is_none());
}

/// Raw tolerances of the spec's vertices (every `stride`-th frame and the last).
fn vertex_steps(data: &Data, frames: &[usize]) -> Vec<f64> {
    let episode_of = |f: usize| data.ends.iter().position(|&e| f < e).unwrap();
    (0..frames.len())
        .map(|i| {
            let e = episode_of(frames[i]);
            let mut step: f64 = 0.0;
            for j in [i.wrapping_sub(1), i + 1] {
                if j < frames.len() && episode_of(frames[j]) == e {
                    step = step.max(dist(&data.x[frames[i]], &data.x[frames[j]]));
                }
            }
            step
        })
        .collect()
}

#[test]
fn every_curve_point_matches_brute_force_edges() {
    for (seed, dim, cap) in [(30u64, 2usize, None), (31, 5, None), (32, 3, Some(4))] {
        let data = random_walks(seed, 12, 20..60, dim, 0.0, 4);
        let params = GsrParams {
            stride: 2,
            alpha: Alpha::Auto,
            max_aug_degree: cap,
            ..GsrParams::default()
        };
        let out = data.run(&params);
        let choice = out.report.alpha_choice.clone().unwrap();
        let steps = vertex_steps(&data, &out.vertices.frame);
        for p in &choice.curve {
            let b = brute(
                &data.x,
                &data.ends,
                &data.success,
                &BruteParams::of(&params, p.alpha, out.report.beta2.unwrap()),
            );
            let over = b
                .edges
                .iter()
                .filter(|&&(u, v)| {
                    let (u, v) = (u as usize, v as usize);
                    let d = dist(&data.x[b.vertex_frames[u]], &data.x[b.vertex_frames[v]]);
                    d > steps[u].max(steps[v])
                })
                .count();
            let label = format!("seed {seed}, alpha {}", p.alpha);
            assert_eq!(p.edges, b.edges.len(), "{label}: edges");
            assert_eq!(p.over_reaching, over, "{label}: over-reaching edges");
        }
        // The rule: the walk stops at the first share above the limit, and
        // the choice is the last grid value before it.
        let last = choice.curve.last().unwrap();
        let before = &choice.curve[..choice.curve.len() - 1];
        assert!(
            before
                .iter()
                .all(|p| p.over_reach_share <= OVER_REACH_LIMIT)
        );
        assert!(
            last.over_reach_share > OVER_REACH_LIMIT || choice.curve.len() == AUTO_ALPHA_GRID.len()
        );
        let expected = if last.over_reach_share > OVER_REACH_LIMIT {
            before.last().map_or(AUTO_ALPHA_GRID[0], |p| p.alpha)
        } else {
            last.alpha
        };
        assert_eq!(choice.alpha, expected, "seed {seed}");
        let fixed = data.run(&GsrParams {
            alpha: Alpha::Value(choice.alpha),
            ..params.clone()
        });
        assert_eq!(out.frame_weights, fixed.frame_weights, "seed {seed}");
    }
}
