//! Running a policy in a task, one episode or many in parallel.

use rayon::prelude::*;

use gsr_env::{Camera, Env, Image, ImageKey, Observation, Policy, StepLabel, clip_action};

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
    /// What each action was, for scripted operators that know
    /// ([`Policy::step_labels`]; recorded episodes only).
    pub labels: Option<Vec<StepLabel>>,
}

/// Runs `policy` in `env` from the state drawn from `seed` until success or
/// the horizon. Observations are kept when `record` is set.
/// The policy's camera frames are rendered into every observation it sees.
pub fn rollout(env: &mut dyn Env, policy: &mut dyn Policy, seed: u64, record: bool) -> Episode {
    let cameras = policy.image_keys();
    let mut obs = env.reset(seed);
    render_into(env, &cameras, &mut obs);
    policy.reset(seed);
    let mut ep = Episode::default();
    for _ in 0..env.horizon() {
        let action = clip_action(&policy.act(&obs));
        let mut step = env.step(&action);
        render_into(env, &cameras, &mut step.obs);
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
        ep.labels = policy.step_labels();
    }
    ep
}

/// Renders the frames of `keys` that the task's cameras can make (an RGB key
/// of a built-in camera, square) into `obs`; any other key is left out, for
/// the policy's own check to name.
pub fn render_into(env: &dyn Env, keys: &[ImageKey], obs: &mut Observation) {
    for key in keys {
        let Some(camera) = renders(key) else {
            continue;
        };
        let image = Image {
            height: key.height,
            width: key.width,
            channels: 3,
            pixels: env.render(camera, key.height),
        };
        obs.images.push((key.name.clone(), image));
    }
}

/// The built-in camera that renders frames of `key`, if one does (an RGB
/// key of [`Camera::image_key`], square).
pub fn renders(key: &ImageKey) -> Option<Camera> {
    Camera::from_image_key(&key.name).filter(|_| key.height == key.width && key.channels == 3)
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
