//! # gsr-pipeline: the gsr pipeline as a library
//!
//! One code path under both doors, the command line and the Python module:
//!
//! * [`job`]: [`TrainJob`], a serde value holding everything that decides a
//!   checkpoint (data, [`WeightSource`], policy, optimisation and seed),
//!   read from and printed as TOML or JSON; [`TrainJob::run`] trains it.
//! * [`weigh`]: [`WeighJob`], the same for a weighting run (dataset,
//!   features, GSR parameters, search, outputs); [`WeighJob::run`] is what
//!   `gsr weight`, `gsr report` and `gsr.weigh` run.
//! * [`demos`]: training demonstrations read through the one feature
//!   builder, with the [`gsr_env::ObsLayout`] the checkpoint keeps.
//! * [`weights`]: per-frame weights from a [`WeightSource`] (none, GSR,
//!   IQL, a sidecar).
//! * [`evaluate`]: SR / TTS / NP of a checkpoint or operator on a built-in
//!   task, refusing a checkpoint that does not fit the task.
//! * [`protocol`]: the paper's Table I protocol (subsets x methods x seeds x
//!   rollouts) producing the shared [`gsr_env::Results`].
//! * [`study`]: the paper's hyperparameter and demo-count studies (GSR
//!   settings x subsets x seeds beside BC), resumable.
//! * [`labels`]: the scripted operators' record of their own waste, and
//!   how well weights rank it (the waste AUC).
//! * [`fingerprint`]: what a results file records of each dataset it read.
//! * [`builtin`]: datasets of the built-in tasks (`gsr gen`) and their NP
//!   reference times.
//! * [`observer`] and [`progress`]: what a long run reports, and the
//!   indicatif bars that show it.

pub mod builtin;
pub mod demos;
pub mod embed;
pub mod embed_cache;
pub mod error;
pub mod evaluate;
pub mod fingerprint;
pub mod job;
pub mod labels;
pub mod observer;
pub mod progress;
pub mod protocol;
pub mod study;
pub mod train;
pub mod weigh;
pub mod weights;

pub use crate::demos::{TrainData, read_demos, read_demos_observed};
pub use crate::error::PipelineError;
pub use crate::evaluate::{Actor, BuiltIn, Evaluation, Scorer, Scores, proficiency};
pub use crate::fingerprint::fingerprint;
pub use crate::job::{DataSpec, FeatureSpec, TrainJob, WeightSource};
pub use crate::observer::{Observer, Quiet, Stoppable};
pub use crate::progress::Bars;
pub use crate::protocol::{Method, Protocol, ProtocolRun};
pub use crate::train::{Trained, check_new_dir, train_resolved};
pub use crate::weigh::{WeighJob, Weighed};
