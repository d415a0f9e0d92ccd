//! Validated input: the feature matrix and the episode layout (docs/definition.md "Input").

use ndarray::ArrayView2;

use crate::error::GsrError;

/// Per-frame features, `frames x D`, in the caller's precision and memory layout
/// (any strides: C order, Fortran order or a slice of a larger array).
///
/// Distances are computed in f64 from these values, so f64 input keeps its
/// precision; the fast screening pass works on an f32 copy of the vertex rows.
#[derive(Debug, Clone, Copy)]
pub enum Features<'a> {
    /// Single-precision features.
    F32(ArrayView2<'a, f32>),
    /// Double-precision features.
    F64(ArrayView2<'a, f64>),
}

impl Features<'_> {
    /// Number of frames (rows).
    pub fn frames(&self) -> usize {
        match self {
            Features::F32(a) => a.nrows(),
            Features::F64(a) => a.nrows(),
        }
    }

    /// Feature dimension `D` (columns).
    pub fn dim(&self) -> usize {
        match self {
            Features::F32(a) => a.ncols(),
            Features::F64(a) => a.ncols(),
        }
    }

    /// Frame `i`'s features in single precision (inputs of other models,
    /// such as the IQL critics, that train in f32).
    pub fn row_f32(&self, i: usize) -> Vec<f32> {
        match self {
            Features::F32(a) => a.row(i).to_vec(),
            Features::F64(a) => a.row(i).iter().map(|&v| v as f32).collect(),
        }
    }

    /// The Euclidean distance `dist(f_i, f_j)` of two frames, accumulated in
    /// f64 (for diagnostics such as the lengths of augmented edges).
    pub fn distance(&self, i: usize, j: usize) -> f64 {
        fn d<T: Copy + Into<f64>>(a: &ArrayView2<'_, T>, i: usize, j: usize) -> f64 {
            a.row(i)
                .iter()
                .zip(a.row(j))
                .map(|(&x, &y)| {
                    let t = x.into() - y.into();
                    t * t
                })
                .sum::<f64>()
                .sqrt()
        }
        match self {
            Features::F32(a) => d(a, i, j),
            Features::F64(a) => d(a, i, j),
        }
    }

    /// Rejects NaN or infinite values, naming the first one in frame order.
    pub fn check_finite(&self) -> Result<(), GsrError> {
        self.check_finite_from(0)
    }

    /// [`Features::check_finite`] for rows that start at global frame `first`
    /// (a block of a larger matrix), naming the global frame.
    pub(crate) fn check_finite_from(&self, first: usize) -> Result<(), GsrError> {
        fn scan<T: Copy + Into<f64>>(a: &ArrayView2<'_, T>, first: usize) -> Result<(), GsrError> {
            for (row_index, row) in a.outer_iter().enumerate() {
                if let Some((column, value)) = row
                    .iter()
                    .map(|&x| x.into())
                    .enumerate()
                    .find(|(_, x): &(usize, f64)| !x.is_finite())
                {
                    return Err(GsrError::NonFiniteFeature {
                        frame: first + row_index,
                        column,
                        value: value.to_string(),
                    });
                }
            }
            Ok(())
        }
        match self {
            Features::F32(a) => scan(a, first),
            Features::F64(a) => scan(a, first),
        }
    }
}

/// A feature matrix that arrives as consecutive row blocks: one that lives
/// in a file larger than memory and is read out of core.
///
/// The engine reads the blocks once, in order: it checks every value
/// ([`Features::check_finite`]) and keeps only the vertex rows (every
/// `stride`-th frame and each episode's last), so its memory is `O(V D)`
/// however large the matrix is. An in-memory [`Features`] is one block; its
/// results are identical to the same values read in blocks of any size.
pub trait FrameBlocks {
    /// Number of frames (rows) the blocks cover.
    fn frames(&self) -> usize;

    /// Feature dimension `D` of every block.
    fn dim(&self) -> usize;

    /// Calls `visit(first, block)` for consecutive blocks of rows, the first
    /// starting at frame 0, each at the frame after the previous one, the
    /// last ending at [`FrameBlocks::frames`], all in one precision. Returns
    /// the first error of `visit` or of reading (as
    /// [`GsrError::FeatureBlocks`], naming the file and the frame).
    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, Features<'_>) -> Result<(), GsrError>,
    ) -> Result<(), GsrError>;
}

impl FrameBlocks for Features<'_> {
    fn frames(&self) -> usize {
        Features::frames(self)
    }

    fn dim(&self) -> usize {
        Features::dim(self)
    }

    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, Features<'_>) -> Result<(), GsrError>,
    ) -> Result<(), GsrError> {
        visit(0, *self)
    }
}

impl<T: FrameBlocks + ?Sized> FrameBlocks for &T {
    fn frames(&self) -> usize {
        (**self).frames()
    }

    fn dim(&self) -> usize {
        (**self).dim()
    }

    fn for_each_block(
        &self,
        visit: &mut dyn FnMut(usize, Features<'_>) -> Result<(), GsrError>,
    ) -> Result<(), GsrError> {
        (**self).for_each_block(visit)
    }
}

/// Episode boundaries and outcomes, checked against the frame count.
///
/// Built from diffusion_policy-style cumulative `episode_ends` (exclusive end
/// index of each episode in the concatenated frame order).
#[derive(Debug, Clone, PartialEq)]
pub struct Episodes {
    ends: Vec<usize>,
    success: Vec<bool>,
}

impl Episodes {
    /// Checks `episode_ends` and `success` for `frames` frames.
    ///
    /// Errors name the episode at fault: ends not strictly increasing, the last
    /// end differing from `frames`, an episode with fewer than 2 frames, or a
    /// `success` array of the wrong length. `success = None` means every episode
    /// succeeded, as the paper assumes.
    pub fn new(
        episode_ends: &[i64],
        frames: usize,
        success: Option<&[bool]>,
    ) -> Result<Self, GsrError> {
        if episode_ends.is_empty() {
            return Err(GsrError::NoEpisodes);
        }
        let mut ends = Vec::with_capacity(episode_ends.len());
        let mut previous = 0i64;
        for (episode, &end) in episode_ends.iter().enumerate() {
            if end <= previous {
                return Err(GsrError::EpisodeEndsNotIncreasing {
                    episode,
                    end,
                    previous,
                });
            }
            previous = end;
            ends.push(end as usize);
        }
        if previous as u64 != frames as u64 {
            return Err(GsrError::EpisodeEndsMismatch {
                last: previous,
                frames,
            });
        }
        let episodes = Self {
            success: match success {
                Some(s) if s.len() != ends.len() => {
                    return Err(GsrError::SuccessLength {
                        expected: ends.len(),
                        got: s.len(),
                    });
                }
                Some(s) => s.to_vec(),
                None => vec![true; ends.len()],
            },
            ends,
        };
        for episode in 0..episodes.len() {
            let frames = episodes.frame_range(episode).len();
            if frames < 2 {
                return Err(GsrError::EpisodeTooShort { episode, frames });
            }
        }
        Ok(episodes)
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// Always false: a valid layout has at least one episode.
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// Total number of frames.
    pub fn frames(&self) -> usize {
        *self.ends.last().expect("validated: at least one episode")
    }

    /// Global frame indices of episode `e`.
    pub fn frame_range(&self, e: usize) -> std::ops::Range<usize> {
        let start = if e == 0 { 0 } else { self.ends[e - 1] };
        start..self.ends[e]
    }

    /// Whether episode `e` ended in task success.
    pub fn success(&self, e: usize) -> bool {
        self.success[e]
    }

    /// The episode of every frame, in frame order.
    pub fn episode_of_frames(&self) -> Vec<u32> {
        let mut out = Vec::with_capacity(self.frames());
        for e in 0..self.len() {
            out.extend(std::iter::repeat_n(e as u32, self.frame_range(e).len()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_each_bad_layout_by_name() {
        assert_eq!(
            Episodes::new(&[3, 3, 6], 6, None),
            Err(GsrError::EpisodeEndsNotIncreasing {
                episode: 1,
                end: 3,
                previous: 3
            })
        );
        assert_eq!(
            Episodes::new(&[3, 5], 6, None),
            Err(GsrError::EpisodeEndsMismatch { last: 5, frames: 6 })
        );
        assert_eq!(
            Episodes::new(&[3, 4, 6], 6, None),
            Err(GsrError::EpisodeTooShort {
                episode: 1,
                frames: 1
            })
        );
        assert_eq!(
            Episodes::new(&[3, 6], 6, Some(&[true])),
            Err(GsrError::SuccessLength {
                expected: 2,
                got: 1
            })
        );
        assert_eq!(Episodes::new(&[], 0, None), Err(GsrError::NoEpisodes));
        assert!(matches!(
            Episodes::new(&[0, 6], 6, None),
            Err(GsrError::EpisodeEndsNotIncreasing { episode: 0, .. })
        ));
    }

    #[test]
    fn frames_map_to_their_episodes() {
        let ep = Episodes::new(&[2, 5], 5, Some(&[true, false])).unwrap();
        assert_eq!(ep.episode_of_frames(), vec![0, 0, 1, 1, 1]);
        assert_eq!(ep.frame_range(1), 2..5);
        assert!(!ep.success(1));
    }

    #[test]
    fn finds_first_non_finite_feature() {
        let a = ndarray::arr2(&[[0.0f32, 1.0], [2.0, f32::NAN]]);
        let err = Features::F32(a.view()).check_finite().unwrap_err();
        assert_eq!(
            err,
            GsrError::NonFiniteFeature {
                frame: 1,
                column: 1,
                value: "NaN".into()
            }
        );
    }
}
