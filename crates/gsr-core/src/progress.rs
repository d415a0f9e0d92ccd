//! Progress reporting hooks for long stages, so callers can draw a bar.

/// Receives progress of the long stages of a run (the neighbour search mostly).
///
/// The engine calls `begin`, then `advance` from any worker thread, then `end`.
/// Implementations must be cheap and thread-safe; the CLI draws an indicatif bar.
pub trait Progress: Sync {
    /// A stage starts with `total` units of work.
    fn begin(&self, _stage: &'static str, _total: u64) {}
    /// `units` more units are done.
    fn advance(&self, _units: u64) {}
    /// The current stage is finished.
    fn end(&self) {}
    /// A named stage of the pipeline (see [`crate::StageTimes`]) has finished;
    /// lets benchmarks sample memory between stages.
    fn stage_done(&self, _stage: &'static str) {}
    /// Whether the caller wants the run stopped (an interrupt): the engine
    /// looks between blocks of work and then returns [`crate::GsrError::Cancelled`].
    fn cancelled(&self) -> bool {
        false
    }
}

/// A [`Progress`] that shows nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {}
