//! Running a policy in a task, one episode or many in parallel.

use rayon::prelude::*;

use gsr_env::{Env, Observation, Policy, clip_action};

/// One recorded episode.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Episode {
    /// Observation before each action (`steps` of them, plus the final one).
    pub observations: Vec<Observation>,
    /// The (clipped) actions taken.
    pub actions: Vec<Vec<f32>>,
    /// Whether the task was solved.
    pub success: bool,
    /// Steps taken (to success, or the horizon).
    pub steps: usize,
}

/// Runs `policy` in `env` from the state drawn from `seed` until success or
/// the horizon. Observations are kept when `record` is set.
pub fn rollout(env: &mut dyn Env, policy: &mut dyn Policy, seed: u64, record: bool) -> Episode {
    let mut obs = env.reset(seed);
    policy.reset(seed);
    let mut ep = Episode::default();
    for _ in 0..env.horizon() {
        let action = clip_action(&policy.act(&obs));
        let step = env.step(&action);
        if record {
            ep.observations.push(std::mem::replace(&mut obs, step.obs));
            ep.actions.push(action);
        } else {
            obs = step.obs;
        }
        ep.steps += 1;
        if step.success {
            ep.success = true;
            break;
        }
    }
    if record {
        ep.observations.push(obs);
    }
    ep
}

/// Runs one rollout per seed in parallel (rayon), each with its own env and
/// policy from the factories; results in seed order.
pub fn evaluate<E, P>(
    seeds: &[u64],
    make_env: impl Fn() -> E + Sync,
    make_policy: impl Fn() -> P + Sync,
    record: bool,
) -> Vec<Episode>
where
    E: Env,
    P: Policy,
{
    seeds
        .par_iter()
        .map(|&seed| {
            let mut env = make_env();
            let mut policy = make_policy();
            rollout(&mut env, &mut policy, seed, record)
        })
        .collect()
}
