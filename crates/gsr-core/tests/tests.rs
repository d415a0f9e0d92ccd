//! Integration tests of gsr-core against the spec: hand-worked graphs, a
//! brute-force transcription, limits and invariances.

mod approx;
mod auto_alpha;
mod auto_beta2;
mod blocks;
mod brute;
mod cancellation;
mod common;
mod hand_worked;
mod invariance;
mod layered;
mod split;
mod still;
mod updates;
mod versus_brute_force;
