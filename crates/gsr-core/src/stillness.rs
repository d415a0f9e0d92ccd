//! Still frames, an option beyond the paper (docs/definition.md, "Still
//! frames"): a frame whose step to the next frame of its episode, in the
//! features the graph is built on, is below `still` times the median step
//! weighs 0 ([`GsrParams::still`](crate::GsrParams::still)).
//!
//! Why: the values charge a pause only the few steps it lasts, so its
//! frames keep most of a useful frame's weight, and a policy that learns
//! them learns to stand still. The labelled pauses of the scripted
//! operators are the frames of smallest step (docs/studies.md), which this
//! finds without labels. Retries and failed attempts move, so they keep the
//! weight the graph gives them.

use serde::{Deserialize, Serialize};

use crate::input::{Episodes, Features};
use crate::report::Summary;

/// The Euclidean step `|x(f+1) - x(f)|` from every frame to the next row of
/// the feature matrix, gathered block by block as the features are read
/// once ([`crate::distance::ExactRows::gather`]). The step from an
/// episode's last frame crosses into the next episode and is never used.
#[derive(Debug, Clone, Default)]
pub struct FrameSteps {
    /// `steps[f]` for `f < frames - 1`.
    steps: Vec<f64>,
    /// The last row seen, in f64, to continue across a block boundary.
    last: Vec<f64>,
    /// The row being read, in f64 (kept to reuse its allocation).
    row: Vec<f64>,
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

    /// The still frames at threshold `still` (a multiple of the median step
    /// over every frame that has a next frame in its episode): a frame is
    /// still when its step is below `still * median`. An episode's last
    /// frame is never still; a zero median (most frames repeat the one
    /// before) finds none.
    pub fn still_frames(&self, episodes: &Episodes, still: f64) -> StillFrames {
        let mut has_next = vec![true; episodes.frames()];
        for e in 0..episodes.len() {
            has_next[episodes.frame_range(e).end - 1] = false;
        }
        let median = Summary::of(
            self.steps
                .iter()
                .zip(&has_next)
                .filter(|&(_, &n)| n)
                .map(|(&s, _)| s),
        )
        .median
        .unwrap_or(0.0);
        let threshold = still * median;
        let frames: Vec<bool> = has_next
            .iter()
            .enumerate()
            .map(|(f, &n)| n && self.steps[f] < threshold)
            .collect();
        StillFrames {
            summary: StillSummary {
                still,
                median_step: median,
                threshold,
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
    /// The threshold as a multiple of the median step ([`crate::GsrParams::still`]).
    pub still: f64,
    /// The median step between consecutive frames of an episode.
    pub median_step: f64,
    /// `still * median_step`: frames whose step is below it weigh 0.
    pub threshold: f64,
    /// How many frames are still.
    pub frames: usize,
}

impl StillSummary {
    /// One line for the printed summary.
    pub fn describe(&self) -> String {
        format!(
            "{} still frames weigh 0 (step below {} x the median step {:.4})",
            self.frames, self.still, self.median_step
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
    fn a_pause_is_still_and_an_episode_end_never_is() {
        // Episode 0 moves by 1 per frame but stands still at frames 2-3;
        // episode 1 moves by 1 but stops at its end (frame 9 repeats 8).
        let x = [0., 1., 2., 2., 2., 3., 10., 11., 12., 12.];
        let episodes = Episodes::new(&[6, 10], 10, None).unwrap();
        let still = steps_of(&x, &[10]).still_frames(&episodes, 0.25);
        // Steps with a next frame: 1 1 0 0 1 | 1 1 0 (frame 5 and 9 are last).
        assert_eq!(still.summary.median_step, 1.0);
        assert_eq!(still.summary.threshold, 0.25);
        let expected = [
            false, false, true, true, false, false, false, false, true, false,
        ];
        assert_eq!(still.frames, expected);
        assert_eq!(still.summary.frames, 3);
        let mut w = vec![1.0; 10];
        still.zero(&mut w);
        assert_eq!(w, [1., 1., 0., 0., 1., 1., 1., 1., 0., 1.]);
    }

    #[test]
    fn blocks_give_the_steps_of_the_whole_matrix() {
        let x: Vec<f32> = (0..50).map(|t| ((t * 7) % 11) as f32 * 0.3).collect();
        let episodes = Episodes::new(&[20, 50], 50, None).unwrap();
        let whole = steps_of(&x, &[50]);
        let split = steps_of(&x, &[1, 7, 20, 21, 50]);
        assert_eq!(whole.steps, split.steps);
        assert_eq!(
            whole.still_frames(&episodes, 0.5),
            split.still_frames(&episodes, 0.5)
        );
    }

    #[test]
    fn a_zero_median_finds_no_still_frame() {
        let x = [1., 1., 1., 1., 2.];
        let episodes = Episodes::new(&[5], 5, None).unwrap();
        let still = steps_of(&x, &[5]).still_frames(&episodes, 1.0);
        assert_eq!(still.summary.median_step, 0.0);
        assert_eq!(still.summary.frames, 0);
    }
}
