//! The numbers behind the graph views: how long the augmented edges are
//! compared with the demos' own steps, how many each vertex has, which ones
//! look suspicious, and the mean weight of each group of episodes.

use gsr_core::alpha::step_ratio;
use gsr_core::rank::rejected_share;
use gsr_core::search::UNREACHABLE;
use gsr_core::{Episodes, Features, GsrOutput};
use gsr_env::MethodSummary;
use serde::Serialize;

use crate::canvas::ReportError;
use crate::figures::Bar;

/// An augmented edge worth a look when choosing alpha.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SuspiciousEdge {
    /// Episode (position in the input) and frame within it of one end.
    pub from: (usize, usize),
    /// The same for the other end.
    pub to: (usize, usize),
    /// `dist(u, v)`.
    pub distance: f64,
    /// [`gsr_core::alpha::step_ratio`]: how many of its ends' own steps the
    /// edge spans (infinite when both ends are stationary). Above 1 the edge
    /// over-reaches: it jumps further than either demo moves in a step and
    /// exists only because the neighbours' tolerances are larger (the
    /// ranking key, and the error proxy of `--alpha auto`).
    pub step_ratio: f64,
    /// `dist(u, v) / min(|Tol(u)|, |Tol(v)|)`: the edge exists while this is
    /// below alpha, so values near alpha are the first to go when it shrinks.
    pub tolerance_ratio: f64,
    /// How many steps the edge shortens the path to the goal, `|d(u) - d(v)|`
    /// (`None` where an end cannot reach it).
    pub shortcut: Option<u32>,
}

/// What the graph looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphStats {
    /// Length of every augmented edge.
    pub edge_lengths: Vec<f64>,
    /// Distance between consecutive vertices of each episode (the temporal edges).
    pub step_lengths: Vec<f64>,
    /// Augmented edges per vertex.
    pub degrees: Vec<u64>,
    /// Share of augmented edges joining different episodes.
    pub cross_episode_share: f64,
    /// `d(v)` of every vertex that reaches the goal.
    pub distances_to_goal: Vec<u64>,
    /// Vertices that do not.
    pub unreachable: usize,
    /// The augmented edges longest compared with their ends' own steps,
    /// most suspicious first (step ratio, then shortcut).
    pub suspicious: Vec<SuspiciousEdge>,
}

/// Measures the graph of `out` on the `features` it was computed from,
/// keeping the `top` most suspicious edges; an error for a run that did not
/// list its edges (`edges = layered`).
pub fn graph_stats(
    out: &GsrOutput,
    features: Features<'_>,
    episodes: &Episodes,
    top: usize,
) -> Result<GraphStats, ReportError> {
    let v = &out.vertices;
    let Some(edges) = &out.edges else {
        return Err(ReportError::Input(
            "the run did not list its edges (edges = layered), and the graph figures draw them; \
             weigh with edges = listed"
                .into(),
        ));
    };
    let pairs = &edges.pairs;
    let edge_lengths: Vec<f64> = pairs
        .iter()
        .map(|&(a, b)| features.distance(v.frame[a as usize], v.frame[b as usize]))
        .collect();
    let step_lengths: Vec<f64> = (1..v.frame.len())
        .filter(|&i| v.episode[i] == v.episode[i - 1])
        .map(|i| features.distance(v.frame[i - 1], v.frame[i]))
        .collect();
    let mut degrees = vec![0u64; v.frame.len()];
    for &(a, b) in pairs {
        degrees[a as usize] += 1;
        degrees[b as usize] += 1;
    }
    let cross = pairs
        .iter()
        .filter(|&&(a, b)| v.episode[a as usize] != v.episode[b as usize])
        .count();
    let d = &out.distance_to_goal;
    let local = |i: usize| {
        let e = v.episode[i] as usize;
        (e, v.frame[i] - episodes.frame_range(e).start)
    };
    let mut suspicious: Vec<SuspiciousEdge> = pairs
        .iter()
        .zip(&edge_lengths)
        .map(|(&(a, b), &distance)| {
            let (a, b) = (a as usize, b as usize);
            let raw = &out.raw_tolerance;
            let tol = &out.tolerance;
            SuspiciousEdge {
                from: local(a),
                to: local(b),
                distance,
                step_ratio: step_ratio(distance, raw[a], raw[b]),
                tolerance_ratio: distance / tol[a].abs().min(tol[b].abs()).max(gsr_core::TOL_EPS),
                shortcut: (d[a] != UNREACHABLE && d[b] != UNREACHABLE).then(|| d[a].abs_diff(d[b])),
            }
        })
        .collect();
    suspicious.sort_by(|x, y| {
        y.step_ratio
            .total_cmp(&x.step_ratio)
            .then(y.shortcut.cmp(&x.shortcut))
    });
    suspicious.truncate(top);
    Ok(GraphStats {
        edge_lengths,
        step_lengths,
        degrees,
        cross_episode_share: if pairs.is_empty() {
            0.0
        } else {
            cross as f64 / pairs.len() as f64
        },
        distances_to_goal: d
            .iter()
            .filter(|&&x| x != UNREACHABLE)
            .map(|&x| x as u64)
            .collect(),
        unreachable: d.iter().filter(|&&x| x == UNREACHABLE).count(),
        suspicious,
    })
}

/// The SR and NP bars (mean ± std over seeds) of per-method summaries
/// ([`gsr_env::Results::summary`]), in their order.
pub fn method_bars(summary: &[MethodSummary]) -> (Vec<Bar>, Vec<Bar>) {
    let bar = |label: &str, (value, error): (f64, f64)| Bar {
        label: label.to_string(),
        value,
        error,
    };
    summary
        .iter()
        .map(|s| {
            (
                bar(&s.method, s.success_rate),
                bar(&s.method, s.normalised_proficiency),
            )
        })
        .unzip()
}

/// Frame-weight statistics of one group of episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupStat {
    /// Group name.
    pub name: String,
    /// Episodes in the group.
    pub episodes: usize,
    /// Frames in the group.
    pub frames: usize,
    /// Mean frame weight.
    pub mean: f64,
    /// Standard deviation of the frame weights.
    pub std: f64,
    /// Share of frames below [`gsr_core::rank::REJECTED_BELOW`] (effectively dropped).
    pub rejected: f64,
}

/// Statistics per group; `group[e]` names episode `e`'s group. Groups come
/// out in order of first appearance.
pub fn group_stats(weights: &[f64], episodes: &Episodes, group: &[String]) -> Vec<GroupStat> {
    let mut order: Vec<&String> = Vec::new();
    for g in group {
        if !order.contains(&g) {
            order.push(g);
        }
    }
    order
        .into_iter()
        .map(|name| {
            let members: Vec<usize> = (0..episodes.len()).filter(|&e| &group[e] == name).collect();
            let w: Vec<f64> = members
                .iter()
                .flat_map(|&e| weights[episodes.frame_range(e)].iter().copied())
                .collect();
            let (mean, std) = gsr_env::mean_population_sd(&w);
            GroupStat {
                name: name.clone(),
                episodes: members.len(),
                frames: w.len(),
                mean,
                std,
                rejected: rejected_share(w.iter().copied()),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use gsr_core::{GsrParams, NoProgress, compute_weights};

    /// Two 1-D episodes from 0 to 1, one twice as slow: every frame of the
    /// slow one lies on the quick one's path.
    fn two_speeds() -> (ndarray::Array2<f64>, Episodes) {
        let mut x: Vec<f64> = (0..=10).map(|t| t as f64 / 10.0).collect();
        x.extend((0..=20).map(|t| t as f64 / 20.0));
        let n = x.len();
        let features = ndarray::Array2::from_shape_vec((n, 1), x).unwrap();
        (features, Episodes::new(&[11, 32], 32, None).unwrap())
    }

    #[test]
    fn graph_stats_measure_the_edges_by_hand() {
        let (x, episodes) = two_speeds();
        let params = GsrParams {
            stride: 1,
            edges: gsr_core::EdgeSearch::Listed,
            ..GsrParams::default()
        };
        let run = |p: &GsrParams| {
            compute_weights(Features::F64(x.view()), &episodes, p, &NoProgress).unwrap()
        };
        let layered = run(&GsrParams {
            edges: gsr_core::EdgeSearch::Layered,
            ..params.clone()
        });
        let err = graph_stats(&layered, Features::F64(x.view()), &episodes, 5).unwrap_err();
        assert!(err.to_string().contains("did not list its edges"), "{err}");
        let out = run(&params);
        let s = graph_stats(&out, Features::F64(x.view()), &episodes, 5).unwrap();
        assert_eq!(
            s.edge_lengths.len(),
            out.edges.as_ref().unwrap().pairs.len()
        );
        assert_eq!(s.step_lengths.len(), 10 + 20);
        assert!((s.step_lengths[0] - 0.1).abs() < 1e-12);
        assert!((s.step_lengths[10] - 0.05).abs() < 1e-12);
        assert_eq!(
            s.degrees.iter().sum::<u64>(),
            2 * out.edges.as_ref().unwrap().pairs.len() as u64
        );
        assert!(s.cross_episode_share > 0.0 && s.cross_episode_share <= 1.0);
        assert_eq!(s.unreachable, 0);
        assert_eq!(s.distances_to_goal.len(), 32);
        assert!(s.suspicious.len() <= 5);
        assert!(
            s.suspicious
                .windows(2)
                .all(|w| w[0].step_ratio >= w[1].step_ratio)
        );
        assert!(
            s.suspicious
                .iter()
                .all(|e| e.tolerance_ratio < out.report.alpha)
        );
        // Ends are reported as (episode, frame within the episode).
        assert!(s.suspicious.iter().all(|e| e.from.1 <= 20 && e.to.1 <= 20));
    }

    #[test]
    fn method_bars_follow_the_summary() {
        let summary = [MethodSummary {
            method: "GSR".into(),
            runs: 3,
            success_rate: (0.8, 0.1),
            normalised_proficiency: (0.3, 0.05),
            rollouts: 150,
            successes: 120,
            success_interval: (0.73, 0.86),
        }];
        let (sr, np) = method_bars(&summary);
        assert_eq!(
            (sr[0].label.as_str(), sr[0].value, sr[0].error),
            ("GSR", 0.8, 0.1)
        );
        assert_eq!((np[0].value, np[0].error), (0.3, 0.05));
    }

    #[test]
    fn group_stats_by_hand() {
        let episodes = Episodes::new(&[2, 5], 5, None).unwrap();
        let w = [1.0, 3.0, 0.0, 0.05, 2.0];
        let g = group_stats(&w, &episodes, &["b".into(), "a".into()]);
        assert_eq!(g[0].name, "b");
        assert_eq!((g[0].mean, g[0].std, g[0].rejected), (2.0, 1.0, 0.0));
        assert_eq!(g[1].frames, 3);
        assert!((g[1].mean - 2.05 / 3.0).abs() < 1e-12);
        assert!((g[1].rejected - 2.0 / 3.0).abs() < 1e-12);
    }
}
