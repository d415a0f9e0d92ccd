//! # gsr-env: what tasks, operators and policies share
//!
//! The small vocabulary every other gsr crate speaks, with no physics, no
//! neural network and no file format behind it:
//!
//! * [`env`]: the [`Env`] and [`Policy`] traits, [`Observation`] (named
//!   per-step arrays), operator [`Skill`] levels and the built-in tasks'
//!   [`Camera`]s.
//! * [`layout`]: [`ObsLayout`], the observation keys and widths in the order
//!   a policy concatenates them, checked on every observation it assembles,
//!   and [`ImageKey`], a camera a policy sees with its frame size.
//! * [`subsets`]: the training subsets (`worse_better20`, `worse_okay`, ...)
//!   of a mixed-skill dataset, defined once for `gsr gen`, the demo and the
//!   simulator suites.
//! * [`provenance`]: where a result came from (build, date, machine,
//!   command, dataset fingerprints), carried by every results file.
//! * [`results`]: the one `results.json` schema of trained-and-evaluated
//!   policies, with the per-method summary every table and figure uses.
//! * [`stats`]: sample deviations, Wilson intervals and paired
//!   differences, the uncertainty every table states.
//! * [`synthetic`]: feature matrices of synthetic mixed-skill demonstrations
//!   for benchmarks and tests of the weighting engine.

pub mod env;
pub mod layout;
pub mod provenance;
pub mod results;
pub mod stats;
pub mod subsets;
pub mod synthetic;

pub use crate::env::{
    Camera, Env, Image, Observation, Policy, Skill, StepLabel, StepResult, clip_action,
};
pub use crate::layout::{ImageKey, KeyWidth, LayoutError, ObsLayout};
pub use crate::provenance::{DatasetFingerprint, Provenance};
pub use crate::results::{
    MethodSummary, PairedComparison, ReferenceTts, Results, ResultsError, RunResult,
};
pub use crate::stats::{PairedDifference, mean_population_sd, mean_sd};
pub use crate::subsets::{ShortSubset, count_subset, count_subset_name, subsets};
