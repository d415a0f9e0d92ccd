//! What a long run tells the person waiting for it: the weighting's stages,
//! training steps with their loss, and one line per finished run. The CLI
//! and the Python module show it with [`crate::progress::Bars`]; tests use
//! [`Quiet`].

/// Receives a run's progress. Every method has an empty default.
pub trait Observer: Sync {
    /// Where the GSR weighting reports its stages.
    fn weights_progress(&self) -> &dyn gsr_core::Progress {
        &gsr_core::NoProgress
    }
    /// A training of `steps` steps starts; `label` names it.
    fn training(&self, _label: &str, _steps: usize) {}
    /// A training step finished with this minibatch loss.
    fn step(&self, _step: usize, _loss: f32) {}
    /// The training finished.
    fn trained(&self) {}
    /// A line worth printing (a finished run's scores).
    fn line(&self, _text: &str) {}
}

/// An [`Observer`] that shows nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct Quiet;

impl Observer for Quiet {}
