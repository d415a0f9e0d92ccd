//! # gsr-sim: built-in tasks, scripted operators, rollouts and metrics
//!
//! Tasks that run anywhere with no Python, fast enough for tests and the
//! default demo, with demonstrators of three skill levels like robomimic's
//! multi-human data:
//!
//! * [`tasks::maze`]: a point in a 2-D maze with several routes and dead ends
//!   (GSR's stitching case).
//! * [`tasks::pick_place`]: a two-finger gripper in a side view with rapier2d
//!   contact physics that must grasp a box and put it on a target; a sloppy
//!   approach makes the grasp miss or the box slip, and the operator retries.
//!
//! Every task implements [`Env`] (the interfaces live in `gsr-env`); scripted operators and learned policies
//! implement [`Policy`], and [`rollout`] / [`evaluate`] score them the same way:
//! success rate (SR), time to success (TTS) and normalised proficiency (NP,
//! paper §V).

pub mod generate;
pub mod metrics;
pub mod rollout;
pub mod tasks;

pub use crate::metrics::{EvalSummary, normalised_proficiency};
pub use crate::rollout::{Episode, evaluate, render_into, renders, rollout};
pub use crate::tasks::{Task, TaskKind};
pub use gsr_env::{Camera, Env, Observation, Policy, Skill, StepResult};
