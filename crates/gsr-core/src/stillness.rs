//! Still frames, an option beyond the paper (docs/definition.md, "Still
//! frames"): a frame whose step to the next frame of its episode, in the
//! features the graph is built on, is below `still` times the median step
//! of the states near it (the frames of its vertex's retrieval neighbours)
//! weighs 0
//! ([`GsrParams::still`](crate::GsrParams::still)).
//!
//! Why: the values charge a pause only the few steps it lasts, so its
//! frames keep most of a useful frame's weight, and a policy that learns
//! them learns to stand still. The reference is local because how fast a
//! demo moves depends on where it is: a slow approach, where only the
//! gripper moves, is the task's pace there, not a pause, and a median over
//! the whole dataset would call it still. Retries and failed attempts move,
//! so they keep the weight the graph gives them.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::input::{Episodes, Features};
use crate::knn::Knn;
use crate::report::Summary;
use crate::vertices::Vertices;

/// The Euclidean step `|x(f+1) - x(f)|` from every frame to the next row of
/// the feature matrix, gathered block by block as the features are read
/// once ([`crate::distance::ExactRows::gather`]), then closed on the
/// search's vertices and neighbours ([`FrameSteps::finish`]): the step from
/// an episode's last frame crosses into the next episode and is never used.
#[derive(Debug, Clone, Default)]
pub struct FrameSteps {
    /// `steps[f]` for `f < frames - 1`.
    steps: Vec<f64>,
    /// The last row seen, in f64, to continue across a block boundary.
    last: Vec<f64>,
    /// The row being read, in f64 (kept to reuse its allocation).
    row: Vec<f64>,
    /// Whether frame `f` has a next frame in its episode (so a step);
    /// filled by [`FrameSteps::finish`].
    has_next: Vec<bool>,
    /// The median of the steps within episodes, 0 without any; filled by
    /// [`FrameSteps::finish`].
    median: f64,
    /// Each vertex's reference step, `None` without one; filled by
    /// [`FrameSteps::finish`].
    reference: Vec<Option<f64>>,
}

impl FrameSteps {
    /// Steps of a matrix of `frames` rows, none read yet.
    pub fn new(frames: usize) -> Self {
        Self {
            steps: Vec::with_capacity(frames.saturating_sub(1)),
            ..Self::default()
        }
    }

    /// Reads the next block of rows (blocks come in frame order).
    pub fn observe(&mut self, block: Features<'_>) {
        fn rows<T: Copy + Into<f64>>(s: &mut FrameSteps, a: &ndarray::ArrayView2<'_, T>) {
            for row in a.outer_iter() {
                s.row.clear();
                s.row.extend(row.iter().map(|&x| x.into()));
                if !s.last.is_empty() {
                    let d2: f64 = s
                        .row
                        .iter()
                        .zip(&s.last)
                        .map(|(x, y)| (x - y).powi(2))
                        .sum();
                    s.steps.push(d2.sqrt());
                }
                std::mem::swap(&mut s.row, &mut s.last);
            }
        }
        match block {
            Features::F32(a) => rows(self, &a),
            Features::F64(a) => rows(self, &a),
        }
    }

    /// Closes the reading on the search's vertices and neighbour lists,
    /// once for every setting that asks for still frames: marks the frames
    /// that have a step, takes the dataset's median step, and each vertex's
    /// reference, the median step of the frames owned by its `neighbors`
    /// nearest other vertices (§7's retrieval set, of any episode). Only
    /// frames with a next frame in their episode have a step; a vertex whose
    /// neighbours own none has no reference.
    pub fn finish(
        &mut self,
        episodes: &Episodes,
        vertices: &Vertices,
        knn: &Knn,
        neighbors: usize,
    ) {
        self.last = Vec::new();
        self.row = Vec::new();
        let mut has_next = vec![true; episodes.frames()];
        for e in 0..episodes.len() {
            has_next[episodes.frame_range(e).end - 1] = false;
        }
        let steps = &self.steps;
        self.median = Summary::of(
            steps
                .iter()
                .zip(&has_next)
                .filter(|&(_, &n)| n)
                .map(|(&s, _)| s),
        )
        .median
        .unwrap_or(0.0);
        self.reference = (0..vertices.len())
            .into_par_iter()
            .map(|v| {
                let near = knn
                    .row(v)
                    .0
                    .iter()
                    .map(|&u| u as usize)
                    .filter(|&u| u != v)
                    .take(neighbors)
                    .flat_map(|u| vertices.owned_frames(u))
                    .filter(|&f| has_next[f])
                    .map(|f| steps[f]);
                Summary::of(near).median
            })
            .collect();
        self.has_next = has_next;
    }

    /// The still frames at threshold `still`: frame `f`, owned by vertex
    /// `v` (§1), is still when its step is below `still` times `v`'s
    /// reference ([`FrameSteps::finish`], which must come first). An
    /// episode's last frame is never still, nor is a frame whose vertex has
    /// no reference, and a zero reference finds none (a pause longer than
    /// about half the neighbourhood, whose own vertices then make up most
    /// of it).
    pub fn still_frames(&self, vertices: &Vertices, still: f64) -> StillFrames {
        let mut frames = vec![false; self.has_next.len()];
        for (v, reference) in self.reference.iter().enumerate() {
            if let Some(r) = reference {
                for f in vertices.owned_frames(v) {
                    frames[f] = self.has_next[f] && self.steps[f] < still * r;
                }
            }
        }
        StillFrames {
            summary: StillSummary {
                still,
                median_step: self.median,
                unreferenced_vertices: self.reference.iter().filter(|r| r.is_none()).count(),
                frames: frames.iter().filter(|&&s| s).count(),
            },
            frames,
        }
    }
}

/// Which frames are still at one threshold ([`FrameSteps::still_frames`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StillFrames {
    /// `true` for a still frame, in frame order.
    pub frames: Vec<bool>,
    /// What the report says of them.
    pub summary: StillSummary,
}

impl StillFrames {
    /// Sets the weight of every still frame to 0.
    pub fn zero(&self, frame_weights: &mut [f64]) {
        for (w, &still) in frame_weights.iter_mut().zip(&self.frames) {
            if still {
                *w = 0.0;
            }
        }
    }
}

/// What a run with still frames reports of them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StillSummary {
    /// The threshold as a multiple of the neighbours' median step
    /// ([`crate::GsrParams::still`]).
    pub still: f64,
    /// The median step between consecutive frames of an episode over the
    /// whole dataset (for scale; the threshold of each frame is its
    /// neighbours').
    pub median_step: f64,
    /// Vertices whose retrieval set owns no frame with a step: their
    /// frames are never still.
    pub unreferenced_vertices: usize,
    /// How many frames are still.
    pub frames: usize,
}

impl StillSummary {
    /// One line for the printed summary.
    pub fn describe(&self) -> String {
        format!(
            "{} still frames weigh 0 (step below {} x their neighbours' median step)",
            self.frames, self.still
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn steps_of(x: &[f32], blocks: &[usize]) -> FrameSteps {
        let a = Array2::from_shape_vec((x.len(), 1), x.to_vec()).unwrap();
        let mut steps = FrameSteps::new(x.len());
        let mut start = 0;
        for &end in blocks {
            steps.observe(Features::F32(a.slice(ndarray::s![start..end, ..])));
            start = end;
        }
        steps
    }

    #[test]
    fn blocks_give_the_steps_of_the_whole_matrix() {
        let x: Vec<f32> = (0..50).map(|t| ((t * 7) % 11) as f32 * 0.3).collect();
        let whole = steps_of(&x, &[50]);
        let split = steps_of(&x, &[1, 7, 20, 21, 50]);
        assert_eq!(whole.steps, split.steps);
        assert_eq!(whole.steps.len(), 49);
        assert_eq!(whole.steps[0], (x[1] as f64 - x[0] as f64).abs());
    }
}
