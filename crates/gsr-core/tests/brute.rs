//! A direct O(V^2) transcription of docs/definition.md, section by section
//! (§1 vertices ... §8 frame weights), sharing no code with the
//! library, to compare against (the per-vertex loops run on rayon's threads).

use rayon::prelude::*;

pub struct Brute {
    pub vertex_frames: Vec<usize>,
    pub tol: Vec<f64>,
    pub edges: Vec<(u32, u32)>,
    pub d: Vec<Option<u32>>,
    pub q: Vec<f64>,
    pub vertex_weights: Vec<f64>,
    pub frame_weights: Vec<f64>,
    pub dropped: usize,
}

pub struct BruteParams {
    pub stride: usize,
    pub m: usize,
    pub k: usize,
    pub alpha: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub cap: Option<usize>,
    pub exclude_failed: bool,
    pub hindsight: f64,
    pub still: Option<f64>,
}

impl BruteParams {
    /// The library's parameters, with `alpha` and `beta2` as the numbers a
    /// run used (the chosen ones where the parameters say `auto`).
    pub fn of(p: &gsr_core::GsrParams, alpha: f64, beta2: f64) -> Self {
        Self {
            stride: p.stride,
            m: p.tol_neighbors,
            k: p.neighbors,
            alpha,
            beta1: p.beta1,
            beta2,
            cap: p.max_aug_degree,
            exclude_failed: p.failed == gsr_core::FailedEpisodes::Exclude,
            hindsight: p.hindsight,
            still: p.still,
        }
    }
}

pub fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The first `count` vertices by (distance to `v`, index).
fn ranked(x: &[Vec<f64>], v: usize, count: usize) -> Vec<(f64, usize)> {
    let mut r: Vec<(f64, usize)> = (0..x.len()).map(|u| (dist(&x[v], &x[u]), u)).collect();
    let order =
        |a: &(f64, usize), b: &(f64, usize)| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1));
    let count = count.min(r.len());
    if count < r.len() {
        r.select_nth_unstable_by(count, order);
        r.truncate(count);
    }
    r.sort_by(order);
    r
}

/// §1: every vertex's frame and episode.
fn vertices(ends: &[usize], stride: usize) -> (Vec<usize>, Vec<usize>) {
    let mut vf = Vec::new();
    let mut ep = Vec::new();
    let mut start = 0;
    for (e, &end) in ends.iter().enumerate() {
        let last = end - 1;
        let mut t = start;
        while t <= last {
            vf.push(t);
            ep.push(e);
            t += stride;
        }
        if *vf.last().unwrap() != last {
            vf.push(last);
            ep.push(e);
        }
        start = end;
    }
    (vf, ep)
}

/// "Still frames" of docs/definition.md: a frame with a next frame in its
/// episode whose step to it is below `still` times the median step of the
/// frames (with a next frame) owned by its vertex's `k` nearest other
/// vertices.
pub fn still_frames(
    features: &[Vec<f64>],
    ends: &[usize],
    stride: usize,
    k: usize,
    still: f64,
) -> Vec<bool> {
    let (vf, _) = vertices(ends, stride);
    let frames = features.len();
    let x: Vec<Vec<f64>> = vf.iter().map(|&f| features[f].clone()).collect();
    let owner: Vec<usize> = (0..frames)
        .map(|f| vf.iter().rposition(|&t| t <= f).unwrap())
        .collect();
    let has_next: Vec<bool> = (0..frames).map(|f| !ends.contains(&(f + 1))).collect();
    let step = |f: usize| dist(&features[f], &features[f + 1]);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        (n > 0).then(|| {
            if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            }
        })
    };
    let reference: Vec<Option<f64>> = (0..vf.len())
        .into_par_iter()
        .map(|v| {
            let others: Vec<usize> = ranked(&x, v, k + 1)
                .into_iter()
                .map(|(_, u)| u)
                .filter(|&u| u != v)
                .take(k)
                .collect();
            median(
                (0..frames)
                    .filter(|&f| has_next[f] && others.contains(&owner[f]))
                    .map(step)
                    .collect(),
            )
        })
        .collect();
    (0..frames)
        .map(|f| has_next[f] && reference[owner[f]].is_some_and(|r| step(f) < still * r))
        .collect()
}

pub fn brute(features: &[Vec<f64>], ends: &[usize], success: &[bool], p: &BruteParams) -> Brute {
    // §1 vertices.
    let (vf, ep) = vertices(ends, p.stride);
    let n = vf.len();
    let x: Vec<Vec<f64>> = vf.iter().map(|&f| features[f].clone()).collect();
    let is_last = |v: usize| v + 1 == n || ep[v + 1] != ep[v];
    let is_first = |v: usize| v == 0 || ep[v - 1] != ep[v];
    // §3 tolerance.
    let raw: Vec<f64> = (0..n)
        .map(|v| {
            let mut worst: f64 = 0.0;
            if !is_first(v) {
                worst = worst.max(dist(&x[v], &x[v - 1]));
            }
            if !is_last(v) {
                worst = worst.max(dist(&x[v], &x[v + 1]));
            }
            -worst
        })
        .collect();
    let tol: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|v| {
            let take = ranked(&x, v, p.m);
            take.iter().map(|&(_, u)| raw[u]).sum::<f64>() / take.len() as f64
        })
        .collect();
    // §4 edges.
    // Every pair `u < v` in order (rows in parallel).
    let found: Vec<(u32, u32, f64)> = (0..n)
        .into_par_iter()
        .flat_map_iter(|u| {
            let (x, tol) = (&x, &tol);
            (u + 1..n).filter_map(move |v| {
                let d = dist(&x[u], &x[v]);
                (-d > p.alpha * tol[u].max(tol[v])).then_some((u as u32, v as u32, d))
            })
        })
        .collect();
    let mut edges: Vec<(u32, u32)> = found.iter().map(|&(u, v, _)| (u, v)).collect();
    let edge_d: Vec<f64> = found.iter().map(|&(_, _, d)| d).collect();
    if let Some(cap) = p.cap {
        let mut keep = vec![false; edges.len()];
        for v in 0..n as u32 {
            let mut inc: Vec<(f64, u32, usize)> = edges
                .iter()
                .enumerate()
                .filter_map(|(e, &(a, b))| {
                    (a == v)
                        .then_some((edge_d[e], b, e))
                        .or((b == v).then_some((edge_d[e], a, e)))
                })
                .collect();
            inc.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
            for &(_, _, e) in inc.iter().take(cap) {
                keep[e] = true;
            }
        }
        edges = edges
            .into_iter()
            .zip(keep)
            .filter(|p| p.1)
            .map(|p| p.0)
            .collect();
    }
    // §5 shortest paths by Bellman-Ford relaxation (not BFS).
    let mut d: Vec<Option<u32>> = vec![None; n];
    loop {
        let mut changed = false;
        for v in 0..n {
            let mut best = d[v];
            let mut offer = |c: Option<u32>| {
                if let Some(c) = c
                    && best.is_none_or(|b| c + 1 < b)
                {
                    best = Some(c + 1);
                }
            };
            if is_last(v) && success[ep[v]] {
                offer(Some(0));
            }
            if !is_last(v) {
                offer(d[v + 1]);
            }
            for &(a, b) in &edges {
                if a as usize == v {
                    offer(d[b as usize]);
                }
                if b as usize == v {
                    offer(d[a as usize]);
                }
            }
            if best != d[v] {
                d[v] = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // §6 Q ("Failed episodes": with `exclude`, no vertex of one has a value).
    let q: Vec<f64> = (0..n)
        .map(|v| {
            if p.exclude_failed && !success[ep[v]] {
                f64::NEG_INFINITY
            } else if is_last(v) {
                if success[ep[v]] {
                    -1.0
                } else {
                    f64::NEG_INFINITY
                }
            } else if p.hindsight == 0.0 {
                d[v + 1].map_or(f64::NEG_INFINITY, |dd| -1.0 - dd as f64)
            } else {
                // "Hindsight": the waste of the own continuation, the path
                // along the episode to its last vertex and on from there.
                let last = (v..n).take_while(|&u| ep[u] == ep[v]).last().unwrap();
                match (d[v + 1], d[last]) {
                    (Some(best), Some(end)) => {
                        let own = (last - v - 1) as f64 + end as f64;
                        -1.0 - best as f64 - p.hindsight * (own - best as f64)
                    }
                    _ => f64::NEG_INFINITY,
                }
            }
        })
        .collect();
    // §7 retrieval.
    let mut w = vec![0.0; n];
    let mut dropped = 0;
    let abs_tol = |v: usize| tol[v].abs().max(1e-8);
    let nearest: Vec<Vec<(f64, usize)>> = (0..n)
        .into_par_iter()
        .map(|v| ranked(&x, v, p.k + 1))
        .collect();
    for (v, r) in nearest.into_iter().enumerate() {
        let mut set = vec![(0.0, v)];
        set.extend(r.into_iter().filter(|&(_, u)| u != v).take(p.k));
        let logit: Vec<f64> = set
            .iter()
            .map(|&(dd, u)| {
                if q[u] == f64::NEG_INFINITY {
                    f64::NEG_INFINITY
                } else {
                    let s = -0.5 * (1.0 / abs_tol(u) + 1.0 / abs_tol(v)) * dd;
                    p.beta1 * s + p.beta2 * q[u]
                }
            })
            .collect();
        let mx = logit.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if mx == f64::NEG_INFINITY {
            dropped += 1;
            continue;
        }
        let z: f64 = logit.iter().map(|l| (l - mx).exp()).sum();
        for (&(_, u), l) in set.iter().zip(&logit) {
            w[u] += (l - mx).exp() / z;
        }
    }
    // §8 frames.
    let frames = *ends.last().unwrap();
    let mut fw = vec![0.0; frames];
    for v in 0..n {
        let end = if is_last(v) { vf[v] + 1 } else { vf[v + 1] };
        fw[vf[v]..end].fill(w[v]);
    }
    if let Some(still) = p.still {
        for (w, is_still) in fw
            .iter_mut()
            .zip(still_frames(features, ends, p.stride, p.k, still))
        {
            if is_still {
                *w = 0.0;
            }
        }
    }
    Brute {
        vertex_frames: vf,
        tol,
        edges,
        d,
        q,
        vertex_weights: w,
        frame_weights: fw,
        dropped,
    }
}
