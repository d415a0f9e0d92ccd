//! Datasets from scripted operators, and the seeds that keep training and
//! evaluation apart.

use rayon::prelude::*;

use crate::rollout::{Episode, rollout};
use crate::tasks::Task;
use gsr_env::Skill;

/// SplitMix64: decorrelates seeds derived from one base seed.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Seed of the `i`-th demonstration attempt of operator `skill` (training data).
pub fn demo_seed(base: u64, skill: Skill, i: u64) -> u64 {
    mix(mix(base ^ 0x6465_6d6f) ^ mix(skill as u64 + 1) ^ i.wrapping_mul(0x1000_0001))
}

/// The `n` fixed evaluation seeds for `base`: a stream separate from every
/// [`demo_seed`], so no evaluation starts from a training demo's initial state.
pub fn eval_seeds(base: u64, n: usize) -> Vec<u64> {
    (0..n as u64)
        .map(|i| mix(mix(base ^ 0x6576_616c) ^ i.wrapping_mul(0x2000_0003)))
        .collect()
}

/// One generated demonstration.
#[derive(Debug, Clone)]
pub struct Demo {
    /// Its operator.
    pub skill: Skill,
    /// Seed of its initial state.
    pub seed: u64,
    /// The recorded rollout.
    pub episode: Episode,
}

/// An operator that did not succeed as often as [`generate`] was asked to.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the {} operator succeeded {successes} times in {attempts} attempts, fewer than the {asked} asked for",
    operator.name()
)]
pub struct TooFewSuccesses {
    /// The operator.
    pub operator: Skill,
    /// Its successful rollouts.
    pub successes: usize,
    /// The attempts it was given.
    pub attempts: u64,
    /// The successes asked for.
    pub asked: usize,
}

/// Records demonstrations of `task`: for each `(skill, count)`, rollouts from
/// successive [`demo_seed`]s until `count` succeed (attempts run in parallel;
/// the result depends only on the seeds). Failed attempts are kept too, after
/// the successes of their operator, when `keep_failed` is set.
///
/// # Errors
/// When an operator cannot produce `count` successes in `20 * count + 20` attempts.
pub fn generate(
    task: Task,
    operators: &[(Skill, usize)],
    base_seed: u64,
    keep_failed: bool,
) -> Result<Vec<Demo>, TooFewSuccesses> {
    let mut demos = Vec::new();
    for &(skill, count) in operators {
        let mut wins = Vec::new();
        let mut losses = Vec::new();
        let limit = 20 * count as u64 + 20;
        let mut next = 0u64;
        while wins.len() < count && next < limit {
            let batch: Vec<u64> = (next..(next + 2 * count as u64 + 2).min(limit)).collect();
            next = batch.last().map_or(limit, |b| b + 1);
            let episodes: Vec<Demo> = batch
                .par_iter()
                .map(|&i| {
                    let seed = demo_seed(base_seed, skill, i);
                    let mut env = task.env();
                    let mut op = task.operator(skill);
                    Demo {
                        skill,
                        seed,
                        episode: rollout(&mut env, &mut op, seed, true),
                    }
                })
                .collect();
            for d in episodes {
                if d.episode.success {
                    if wins.len() < count {
                        wins.push(d);
                    }
                } else if wins.len() < count {
                    losses.push(d);
                }
            }
        }
        if wins.len() < count {
            return Err(TooFewSuccesses {
                operator: skill,
                successes: wins.len(),
                attempts: limit,
                asked: count,
            });
        }
        demos.extend(wins);
        if keep_failed {
            demos.extend(losses);
        }
    }
    Ok(demos)
}

/// The robomimic-style filter keys of a generated set ([`gsr_env::subsets`]).
pub fn filter_keys(demos: &[Demo]) -> Vec<(String, Vec<usize>)> {
    let episodes: Vec<(Skill, bool)> = demos.iter().map(|d| (d.skill, d.episode.success)).collect();
    gsr_env::subsets(&episodes)
}
