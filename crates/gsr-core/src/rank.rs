//! Per-demo ranking of a GSR run: how much weight each demo keeps, how many
//! of its frames are rejected, and where it lost time against the best
//! route to the goal the graph found (docs/definition.md §5: `d(v)`), so a
//! collector knows which demos to redo.

use serde::Serialize;

use crate::GsrOutput;
use crate::input::Episodes;
use crate::search::UNREACHABLE;

/// Frames weighted below this count as rejected (as the report counts them).
pub const REJECTED_BELOW: f64 = 0.1;

/// Share of `weights` below [`REJECTED_BELOW`] (0 for none): the "rejected
/// frames" of the report, the ranking and the study tables.
pub fn rejected_share(weights: impl IntoIterator<Item = f64>) -> f64 {
    let (mut low, mut all) = (0usize, 0usize);
    for w in weights {
        all += 1;
        low += usize::from(w < REJECTED_BELOW);
    }
    low as f64 / all.max(1) as f64
}

/// One demo's place in the ranking.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoRank {
    /// The episode (index into the weighted episodes).
    pub episode: usize,
    /// Its frames.
    pub frames: usize,
    /// Whether it reached the goal.
    pub success: bool,
    /// Mean weight of its frames.
    pub mean_weight: f64,
    /// Share of its frames weighted below [`REJECTED_BELOW`].
    pub rejected_share: f64,
    /// Vertex steps from its first vertex to its last.
    pub own_steps: usize,
    /// The fewest vertex steps from its first vertex to the final vertex of
    /// a successful demo, over every demo's transitions and the augmented
    /// edges: `d - 1` (the last step of `d` enters the goal vertex; `None`:
    /// the goal is unreachable from there).
    pub start_distance: Option<u32>,
    /// `1 - start_distance / own_steps`: the share of its steps the best
    /// route from its start does without (0: it is the best route; `None`
    /// when unreachable or a single vertex).
    pub lag_share: Option<f64>,
    /// Share of its vertex steps that bring it no closer to the goal along
    /// the best route (`d` does not fall, or is infinite): hesitation,
    /// retries, detours.
    pub stalled_share: f64,
    /// The frame ranges (within the episode, inclusive) of its runs of
    /// stalled steps: where other demos overtook it.
    pub stalls: Vec<(usize, usize)>,
}

/// Ranks every episode of a run, best first: by mean frame weight
/// (descending), ties by episode index.
pub fn rank_demos(out: &GsrOutput, episodes: &Episodes) -> Vec<DemoRank> {
    let v = &out.vertices;
    let d = &out.distance_to_goal;
    let mut ranks: Vec<DemoRank> = (0..episodes.len())
        .map(|e| {
            let range = episodes.frame_range(e);
            let start = range.start;
            let w = &out.frame_weights[range.clone()];
            let verts = v.first[e]..v.first[e + 1];
            let own_steps = verts.len().saturating_sub(1);
            let dist = |u: usize| (d[u] != UNREACHABLE).then_some(d[u]);
            let start_distance = dist(verts.start).map(|s| s - 1);
            let mut stalls: Vec<(usize, usize)> = Vec::new();
            let mut stalled = 0;
            for u in verts.start..verts.end.saturating_sub(1) {
                let progress = matches!((dist(u), dist(u + 1)), (Some(a), Some(b)) if b < a);
                if progress {
                    continue;
                }
                stalled += 1;
                let (from, to) = (v.frame[u] - start, v.frame[u + 1] - start);
                match stalls.last_mut() {
                    Some(last) if last.1 == from => last.1 = to,
                    _ => stalls.push((from, to)),
                }
            }
            DemoRank {
                episode: e,
                frames: w.len(),
                success: episodes.success(e),
                mean_weight: w.iter().sum::<f64>() / w.len() as f64,
                rejected_share: rejected_share(w.iter().copied()),
                own_steps,
                start_distance,
                lag_share: start_distance
                    .filter(|_| own_steps > 0)
                    .map(|s| 1.0 - s as f64 / own_steps as f64),
                stalled_share: stalled as f64 / own_steps.max(1) as f64,
                stalls,
            }
        })
        .collect();
    ranks.sort_by(|a, b| {
        b.mean_weight
            .total_cmp(&a.mean_weight)
            .then(a.episode.cmp(&b.episode))
    });
    ranks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Features, GsrParams, NoProgress, compute_weights};
    use ndarray::Array2;

    /// Two demos on a line from 0 to 10: a direct one, and one that
    /// hesitates (stands still at 3 for 20 frames) before going on.
    fn line_demos() -> (Array2<f64>, Episodes) {
        let direct: Vec<f64> = (0..=10).map(f64::from).collect();
        let mut hesitant: Vec<f64> = (0..=3).map(f64::from).collect();
        hesitant.extend(std::iter::repeat_n(3.0, 20));
        hesitant.extend((4..=10).map(f64::from));
        let all: Vec<f64> = direct.iter().chain(&hesitant).copied().collect();
        let frames = all.len();
        let x = Array2::from_shape_vec((frames, 1), all).unwrap();
        let ends = [11, frames as i64];
        let episodes = Episodes::new(&ends, frames, Some(&[true, true])).unwrap();
        (x, episodes)
    }

    #[test]
    fn the_direct_demo_ranks_first_and_the_pause_is_where_it_was_overtaken() {
        let (x, episodes) = line_demos();
        let params = GsrParams {
            stride: 1,
            tol_neighbors: 2,
            neighbors: 2,
            ..GsrParams::default()
        };
        let out =
            compute_weights(Features::F64(x.view()), &episodes, &params, &NoProgress).unwrap();
        let ranks = rank_demos(&out, &episodes);
        assert_eq!(ranks.len(), 2);
        let (direct, hesitant) = (&ranks[0], &ranks[1]);
        assert_eq!((direct.episode, hesitant.episode), (0, 1));
        assert!(direct.mean_weight > hesitant.mean_weight);
        assert_eq!(direct.own_steps, 10);
        assert_eq!(direct.start_distance, Some(10));
        assert_eq!(direct.lag_share, Some(0.0));
        assert_eq!(direct.stalled_share, 0.0);
        assert!(direct.stalls.is_empty());
        // The hesitant demo takes 30 steps; the best route from its start
        // takes 11 (one augmented edge across the pause, or onto the direct
        // demo, and 10 steps along the line). Standing at 3 (frames 3-23),
        // every pause frame is one augmented edge from the last one, so its
        // steps from frame 3 to 22 make no progress; the step onto frame 23
        // does.
        assert_eq!(hesitant.own_steps, 30);
        assert_eq!(hesitant.start_distance, Some(11));
        assert!((hesitant.lag_share.unwrap() - 19.0 / 30.0).abs() < 1e-12);
        assert_eq!(hesitant.stalls, vec![(3, 22)]);
        assert!((hesitant.stalled_share - 19.0 / 30.0).abs() < 1e-12);
    }
}
