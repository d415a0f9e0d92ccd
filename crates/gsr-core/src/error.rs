//! Errors of the GSR engine, each naming the input at fault.

use thiserror::Error;

/// `text` on one line: runs of whitespace (line breaks in messages of
/// libraries such as HDF5 or a parser's diagram) become one space. Every
/// error a user sees goes through it, at the command line and in Python.
pub fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// What can go wrong when computing GSR weights.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GsrError {
    /// The caller stopped the run (see [`crate::Progress::cancelled`]).
    #[error("interrupted")]
    Cancelled,
    /// The run would need more memory than its budget
    /// ([`crate::memory::Budget`]): what it needs, by part, and how to fit.
    #[error(
        "{what} need at least {} for the GSR run ({parts}), more than {limit}{hint}",
        needed.map_or("more bytes than can be counted".into(), crate::memory::format_bytes)
    )]
    TooLarge {
        /// What needs the memory: `1000000 frames x 64 columns`, or the
        /// listed edges.
        what: String,
        /// The need in bytes (`None`: more than can be counted).
        needed: Option<u64>,
        /// The need by part, in words.
        parts: String,
        /// The budget in words ([`crate::memory::Budget::describe`]).
        limit: String,
        /// How the run could fit (`; ...`), or empty.
        hint: String,
    },
    /// The feature matrix has no frames.
    #[error("the dataset has no frames")]
    NoFrames,
    /// The feature matrix has zero columns.
    #[error("features have dimension 0 (each frame needs at least one feature)")]
    NoFeatureColumns,
    /// A feature is NaN or infinite.
    #[error("feature at frame {frame}, column {column} is {value} (features must be finite)")]
    NonFiniteFeature {
        /// Global frame index (row of the feature matrix).
        frame: usize,
        /// Feature column.
        column: usize,
        /// The offending value, as text.
        value: String,
    },
    /// No episodes were given.
    #[error("episode_ends is empty (need at least one episode)")]
    NoEpisodes,
    /// `episode_ends` is not strictly increasing (or starts at or below 0).
    #[error(
        "episode_ends is not strictly increasing: episode {episode} ends at {end}, \
         not after the previous end {previous}"
    )]
    EpisodeEndsNotIncreasing {
        /// Episode index.
        episode: usize,
        /// Its end (exclusive frame index).
        end: i64,
        /// The previous episode's end (0 for the first).
        previous: i64,
    },
    /// The last episode end is not the number of frames.
    #[error(
        "episode_ends ends at {last}, but there are {frames} frames (the last end must equal the frame count)"
    )]
    EpisodeEndsMismatch {
        /// The last value of `episode_ends`.
        last: i64,
        /// Rows of the feature matrix.
        frames: usize,
    },
    /// An episode has fewer than two frames, so it has no temporal neighbour.
    #[error("episode {episode} has {frames} frame(s); every episode needs at least 2")]
    EpisodeTooShort {
        /// Episode index.
        episode: usize,
        /// Its frame count.
        frames: usize,
    },
    /// The `success` flags do not match the episodes.
    #[error("success has {got} entries, but there are {expected} episodes")]
    SuccessLength {
        /// Number of episodes.
        expected: usize,
        /// Length of the given array.
        got: usize,
    },
    /// A parameter is out of range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name as in [`crate::GsrParams`].
        name: &'static str,
        /// The value given, as text.
        value: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// Features read block by block ([`crate::FrameBlocks`]) could not be
    /// read, or the blocks do not tile the declared frames.
    #[error("{0}")]
    FeatureBlocks(String),
    /// A saved neighbour search does not fit the dataset it should update
    /// (see [`crate::SavedSearch`]).
    #[error("saved search: {0}")]
    SavedSearch(String),
    /// The approximate neighbour index (`--knn approx`) failed.
    #[error("approximate neighbour index: {what} failed: {reason}")]
    Index {
        /// The index operation (create, reserve, add, search).
        what: &'static str,
        /// The library's message.
        reason: String,
    },
}
