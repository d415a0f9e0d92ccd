//! Shared helpers: random trajectory-like datasets and a run wrapper.

use gsr_core::{EdgeSearch, Episodes, Features, GsrOutput, GsrParams, NoProgress, compute_weights};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A dataset as plain vectors.
pub struct Data {
    pub x: Vec<Vec<f64>>,
    pub ends: Vec<usize>,
    pub success: Vec<bool>,
}

impl Data {
    pub fn dim(&self) -> usize {
        self.x[0].len()
    }

    pub fn array_f64(&self) -> ndarray::Array2<f64> {
        ndarray::Array2::from_shape_fn((self.x.len(), self.dim()), |(i, j)| self.x[i][j])
    }

    pub fn array_f32(&self) -> ndarray::Array2<f32> {
        ndarray::Array2::from_shape_fn((self.x.len(), self.dim()), |(i, j)| self.x[i][j] as f32)
    }

    pub fn ends_i64(&self) -> Vec<i64> {
        self.ends.iter().map(|&e| e as i64).collect()
    }

    /// Runs the library on f64 features with the edges listed, and, unless
    /// `params` ask for the listed search, as they ask (the layered search
    /// where it applies), checking that both give the same run.
    pub fn run(&self, params: &GsrParams) -> GsrOutput {
        let a = self.array_f64();
        let ep = Episodes::new(&self.ends_i64(), self.x.len(), Some(&self.success)).unwrap();
        let run = |p: &GsrParams| compute_weights(Features::F64(a.view()), &ep, p, &NoProgress);
        let listed = run(&GsrParams {
            edges: EdgeSearch::Listed,
            ..params.clone()
        })
        .unwrap();
        if params.edges != EdgeSearch::Listed {
            assert_same_run(&listed, &run(params).unwrap());
        }
        listed
    }
}

/// Asserts that a run with the edges listed and one as `other` ran (the
/// layered search, say) agree bit for bit on everything but the edge list
/// and the timings.
pub fn assert_same_run(listed: &GsrOutput, other: &GsrOutput) {
    assert_eq!(listed.distance_to_goal, other.distance_to_goal, "d");
    assert_eq!(listed.q, other.q, "Q");
    assert_eq!(listed.vertex_weights, other.vertex_weights, "w");
    assert_eq!(listed.frame_weights, other.frame_weights, "frame weights");
    let comparable = |out: &GsrOutput| {
        let mut r = out.report.clone();
        r.seconds = Default::default();
        r.memory = Default::default();
        r.edge_search = EdgeSearch::Auto;
        r
    };
    assert_eq!(comparable(listed), comparable(other), "report");
    if other.report.edge_search == EdgeSearch::Layered {
        assert!(other.edges.is_none());
    } else {
        assert_eq!(listed.edges, other.edges);
    }
}

/// Random walks from a shared start region towards a shared goal, with step
/// size varying per episode; `grid > 0` rounds coordinates to multiples of
/// `1 / grid` (creating exact ties and duplicate frames).
pub fn random_walks(
    seed: u64,
    episodes: usize,
    len: std::ops::Range<usize>,
    dim: usize,
    grid: f64,
    fail_every: usize,
) -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = Vec::new();
    let mut ends = Vec::new();
    let mut success = Vec::new();
    for e in 0..episodes {
        let t_len = rng.random_range(len.clone());
        let step = rng.random_range(0.02..0.1);
        let mut p: Vec<f64> = (0..dim).map(|_| rng.random_range(-0.1..0.1)).collect();
        for _ in 0..t_len {
            let mut q = p.clone();
            if grid > 0.0 {
                q.iter_mut().for_each(|c| *c = (*c * grid).round() / grid);
            }
            x.push(q);
            for c in p.iter_mut() {
                *c += step * (1.0 + rng.random_range(-1.5..1.5));
            }
        }
        ends.push(x.len());
        success.push(fail_every == 0 || e % fail_every != fail_every - 1);
    }
    Data { x, ends, success }
}

pub fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let ok = (x == y) || (x - y).abs() <= tol * (1.0 + x.abs().max(y.abs()));
        assert!(ok, "{what}[{i}]: {x} vs {y}");
    }
}

/// Random walks in a 5-D latent space lifted to `dim` columns by random
/// Fourier features (`sin(f . z + phase)`, as the benchmark's synthetic
/// demonstrations): features of a low-dimensional state, whose variance lies
/// in a few dozen directions and whose distances between far states all look
/// alike (groups of rows do not separate).
pub fn lifted_walks(seed: u64, episodes: usize, len: usize, dim: usize) -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let lift: Vec<([f64; 5], f64)> = (0..dim)
        .map(|_| {
            let f = [0.0; 5].map(|_: f64| rng.random_range(-3.0..3.0));
            (f, rng.random_range(0.0..std::f64::consts::TAU))
        })
        .collect();
    let mut x = Vec::with_capacity(episodes * len);
    let mut ends = Vec::with_capacity(episodes);
    for _ in 0..episodes {
        let mut at: [f64; 5] = [0.0; 5].map(|_: f64| rng.random_range(-0.5..0.5));
        for _ in 0..len {
            x.push(
                lift.iter()
                    .map(|(f, phase)| {
                        let a: f64 = f.iter().zip(&at).map(|(a, b)| a * b).sum();
                        (a + phase).sin()
                    })
                    .collect(),
            );
            at.iter_mut()
                .for_each(|a| *a = (*a + rng.random_range(-0.03..0.03)).clamp(-0.5, 0.5));
        }
        ends.push(x.len());
    }
    let success = vec![true; episodes];
    Data { x, ends, success }
}
