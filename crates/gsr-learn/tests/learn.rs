//! Weighted BC: the loss, what zero weights mean, learning, checkpoints.

use std::ops::ControlFlow;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use gsr_env::{ObsLayout, Observation, Policy};
use gsr_learn::checkpoint::{CheckpointConfig, FORMAT};
use gsr_learn::normalize::MinMax;
use gsr_learn::policies::Objective;
use gsr_learn::train::weighted_mean;
use gsr_learn::{
    Agent, Checkpoint, DemoSet, DiffusionConfig, Horizons, MlpConfig, NetConfig, PolicyConfig,
    PolicyNet, Provenance, Samples, TrainConfig, Weighting, train,
};
use rand::SeedableRng;

/// One episode per row pattern: obs = (sin t, cos t), action = 0.5 x0 - 0.3 x1.
fn mapping_demos() -> DemoSet {
    let episodes = (0..4)
        .map(|e| {
            let obs: Vec<Vec<f32>> = (0..60)
                .map(|t| {
                    let a = (t as f32 * 0.1) + e as f32;
                    vec![a.sin(), a.cos()]
                })
                .collect();
            let act = obs.iter().map(|o| vec![0.5 * o[0] - 0.3 * o[1]]).collect();
            (obs, act)
        })
        .collect();
    DemoSet {
        episodes,
        cameras: Vec::new(),
    }
}

fn small_policy() -> PolicyConfig {
    PolicyConfig {
        horizons: Horizons {
            obs: 1,
            pred: 1,
            action: 1,
        },
        net: NetConfig::Mlp(MlpConfig {
            hidden: 64,
            layers: 2,
        }),
        vision: None,
    }
}

fn small_diffusion() -> PolicyConfig {
    PolicyConfig {
        horizons: Horizons {
            obs: 2,
            pred: 4,
            action: 2,
        },
        net: NetConfig::Diffusion(DiffusionConfig {
            embed: 32,
            layers: 2,
            heads: 2,
            ..DiffusionConfig::default()
        }),
        vision: None,
    }
}

fn checkpoint(
    policy: PolicyConfig,
    model: PolicyNet,
    d: &DemoSet,
    train: TrainConfig,
) -> Checkpoint {
    let (obs_norm, action_norm) = norms(d);
    Checkpoint {
        config: CheckpointConfig {
            format: FORMAT.into(),
            policy,
            obs_layout: ObsLayout::new([("x".to_string(), d.obs_dim())]),
            obs_dim: d.obs_dim(),
            image_keys: Vec::new(),
            frozen: Vec::new(),
            action_dim: d.action_dim(),
            obs_norm,
            action_norm,
            train,
            weights: "none".into(),
            alpha_used: None,
            beta2_used: None,
            task: None,
            job: None,
        },
        model,
        frozen: None,
    }
}

/// The agent's first action for each of `n` observations on the mapping's circle,
/// against the mapping's value, after a reset with `seed`.
fn worst_error(agent: &mut Agent, n: usize) -> f32 {
    let mut worst = 0.0f32;
    for t in 0..n {
        let a = t as f32 * 0.37;
        let obs = Observation {
            images: Vec::new(),
            keys: vec![("x", vec![a.sin(), a.cos()])],
        };
        agent.reset(t as u64);
        let got = agent.act(&obs)[0];
        worst = worst.max((got - (0.5 * a.sin() - 0.3 * a.cos())).abs());
    }
    worst
}

/// Saves `ckpt`, loads it back and checks both act alike.
fn assert_round_trip(ckpt: Checkpoint, log: &gsr_learn::TrainLog) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt");
    ckpt.save(&path, log).unwrap();
    let loaded = Checkpoint::load(&path).unwrap();
    assert_eq!(loaded.config, ckpt.config);
    let (mut a, mut b) = (Agent::new(ckpt), Agent::new(loaded));
    a.reset(3);
    b.reset(3);
    for t in 0..10 {
        let obs = Observation {
            images: Vec::new(),
            keys: vec![("x", vec![t as f32 * 0.1, 1.0 - t as f32 * 0.05])],
        };
        assert_eq!(a.act(&obs), b.act(&obs));
    }
    let again = Checkpoint::load(&path).unwrap();
    assert!(
        again.save(&path, log).is_err(),
        "existing directories are refused"
    );
}

fn norms(d: &DemoSet) -> (MinMax, MinMax) {
    let obs = MinMax::fit(
        d.episodes
            .iter()
            .flat_map(|e| e.0.iter().map(|r| r.as_slice())),
        d.obs_dim(),
    );
    let act = MinMax::fit(
        d.episodes
            .iter()
            .flat_map(|e| e.1.iter().map(|r| r.as_slice())),
        d.action_dim(),
    );
    (obs, act)
}

#[test]
fn learns_a_deterministic_mapping_and_loss_decreases() {
    let demos = mapping_demos();
    let (on, an) = norms(&demos);
    let policy = small_policy();
    let samples = Samples::build(&demos, 1, 1, &on, &an);
    let weights = vec![1.0; samples.len()];
    let config = TrainConfig {
        steps: 600,
        batch_size: 64,
        lr: 3e-3,
        ..TrainConfig::default()
    };
    let (model, log) = train(&policy, &samples, &weights, 2, 1, &config, |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let first = log.loss.first().unwrap().1;
    let last = log.loss.last().unwrap().1;
    assert!(last < first / 20.0, "loss {first} -> {last}");
    let ckpt = checkpoint(policy, model, &demos, config);
    let worst = worst_error(&mut Agent::new(ckpt.clone()), 50);
    assert!(worst < 0.05, "max error {worst}");
    assert_round_trip(ckpt, &log);
}

#[test]
fn diffusion_policy_learns_the_mapping_and_round_trips() {
    let demos = mapping_demos();
    let (on, an) = norms(&demos);
    let policy = small_diffusion();
    let samples = Samples::build(&demos, 2, 4, &on, &an);
    let weights = vec![1.0; samples.len()];
    let config = TrainConfig {
        steps: 1600,
        batch_size: 64,
        lr: 2e-3,
        ..TrainConfig::for_policy(&policy)
    };
    assert!(config.ema);
    let (model, log) = train(&policy, &samples, &weights, 2, 1, &config, |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let first = log.loss.first().unwrap().1;
    let last = log.loss.last().unwrap().1;
    assert!(last < first / 4.0, "loss {first} -> {last}");
    let ckpt = checkpoint(policy, model, &demos, config);
    let worst = worst_error(&mut Agent::new(ckpt.clone()), 30);
    assert!(worst < 0.1, "max error {worst}");
    assert_round_trip(ckpt, &log);
}

#[test]
fn ddim_sampling_is_deterministic_given_a_seed() {
    let demos = mapping_demos();
    let policy = small_diffusion();
    let model = policy.init_seeded(2, &[], 1, &Device::flex(), 9).unwrap();
    let PolicyNet::Diffusion(net) = &model else {
        panic!("a diffusion policy")
    };
    let obs = Tensor::<2>::from_data(
        TensorData::new(vec![0.1f32, 0.2, 0.3, 0.4], [1, 4]),
        &Device::flex(),
    );
    let draw = |seed: u64| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        net.head
            .sample(obs.clone(), &mut rng)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(draw(4), draw(4));
    assert_ne!(draw(4), draw(5), "different noise, different actions");
    assert!(
        draw(4).iter().all(|a| a.abs() <= 1.0),
        "clipped to the normalised range"
    );
    // Through the agent: the same reset seed, the same actions.
    let mut agent = Agent::new(checkpoint(policy, model, &demos, TrainConfig::default()));
    let run = |agent: &mut Agent, seed| {
        agent.reset(seed);
        (0..6)
            .map(|t| {
                agent.act(&Observation {
                    images: Vec::new(),
                    keys: vec![("x", vec![t as f32 * 0.1, 0.5])],
                })
            })
            .collect::<Vec<_>>()
    };
    let a = run(&mut agent, 1);
    assert_eq!(a, run(&mut agent, 1));
    assert_ne!(a, run(&mut agent, 2));
}

#[test]
fn zero_weight_frames_do_not_move_the_gradient() {
    // One AdamW step on 4 samples weighted (1, 2, 0, 0) equals one step on
    // the first 2 samples alone with weights (1, 2).
    let device = Device::flex().autodiff();
    let policy = small_policy();
    let step = |obs: Vec<f32>, act: Vec<f32>, w: Vec<f32>| {
        let PolicyNet::Mlp(model) = policy.init_seeded(2, &[], 1, &device, 5).unwrap() else {
            panic!("an MLP")
        };
        let model = model.head;
        let n = w.len();
        let x = Tensor::<2>::from_data(TensorData::new(obs, [n, 2]), &device);
        let y = Tensor::<2>::from_data(TensorData::new(act, [n, 1]), &device);
        let wt = Tensor::<1>::from_data(TensorData::new(w, [n]), &device);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let loss = weighted_mean(model.sample_losses(x, y, &mut rng), wt);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let mut optim = AdamWConfig::new().init();
        let model = optim.step(1e-2, model, grads);
        let probe = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, -0.7], [1, 2]), &device);
        model
            .forward(probe)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    let four = step(
        vec![0.1, 0.2, -0.4, 0.9, 5.0, 5.0, -3.0, 2.0],
        vec![0.3, -0.2, 9.0, -9.0],
        vec![1.0, 2.0, 0.0, 0.0],
    );
    let two = step(vec![0.1, 0.2, -0.4, 0.9], vec![0.3, -0.2], vec![1.0, 2.0]);
    let other = step(
        vec![0.1, 0.2, -0.4, 0.9, 5.0, 5.0, -3.0, 2.0],
        vec![0.3, -0.2, 9.0, -9.0],
        vec![1.0, 2.0, 0.5, 0.0],
    );
    assert!((four[0] - two[0]).abs() < 1e-6, "{four:?} vs {two:?}");
    assert!(
        (four[0] - other[0]).abs() > 1e-4,
        "a nonzero weight must matter"
    );
}

#[test]
fn training_is_deterministic_and_rejects_bad_weights() {
    let demos = mapping_demos();
    let (on, an) = norms(&demos);
    let samples = Samples::build(&demos, 1, 1, &on, &an);
    let w: Vec<f32> = (0..samples.len()).map(|i| (i % 3) as f32).collect();
    let config = TrainConfig {
        steps: 30,
        batch_size: 16,
        weighting: Weighting::Sampling,
        ..TrainConfig::default()
    };
    let run = || {
        train(&small_policy(), &samples, &w, 2, 1, &config, |_, _| {
            ControlFlow::Continue(())
        })
        .unwrap()
        .1
        .loss
    };
    assert_eq!(run(), run());
    let zeros = vec![0.0; samples.len()];
    assert!(
        train(&small_policy(), &samples, &zeros, 2, 1, &config, |_, _| {
            ControlFlow::Continue(())
        })
        .is_err()
    );
    let mut nan = vec![1.0; samples.len()];
    nan[7] = f32::NAN;
    let err = train(&small_policy(), &samples, &nan, 2, 1, &config, |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap_err();
    assert!(err.to_string().contains("frame 7"), "{err}");
}

#[test]
fn expectile_loss_weights_the_two_sides() {
    use gsr_learn::iql::expectile_loss;
    let device = Device::flex();
    let u = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, -1.0, 2.0], [3]), &device);
    let got = expectile_loss(u, 0.7)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()[0];
    assert!((got - (0.7 + 0.3 + 0.7 * 4.0) / 3.0).abs() < 1e-6, "{got}");
}

#[test]
fn iql_prefers_the_direct_action_on_a_tiny_mdp() {
    use gsr_learn::iql::{IqlConfig, Transitions, iql_weights};
    // A line from 0 to the goal at 3. The good demo steps +1 every time; the
    // bad one first steps back to -1 and returns. Both succeed.
    let episode = |states: &[f32], actions: &[f32]| {
        (
            states.iter().map(|&s| vec![s / 3.0]).collect::<Vec<_>>(),
            actions.iter().map(|&a| vec![a]).collect::<Vec<_>>(),
            true,
        )
    };
    let good = episode(&[0.0, 1.0, 2.0, 3.0], &[1.0, 1.0, 1.0, 0.0]);
    let bad = episode(
        &[0.0, -1.0, 0.0, 1.0, 2.0, 3.0],
        &[-1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
    );
    let t = Transitions::new(&[good, bad]);
    assert_eq!(t.len(), 10);
    assert_eq!(t.reward.iter().sum::<f32>(), 2.0);
    assert_eq!(t.done, vec![0., 0., 0., 1., 0., 0., 0., 0., 0., 1.]);
    let cfg = IqlConfig {
        hidden: 32,
        steps: 1500,
        batch_size: 10,
        lr: 3e-3,
        discount: 0.9,
        beta: 10.0,
        ..IqlConfig::default()
    };
    let (w, _) = iql_weights(&t, &cfg, &|| false).unwrap();
    // From state 0: stepping +1 (good demo, frame 0) beats stepping -1 (bad demo, frame 0).
    assert!(w[0] > w[4], "direct {} vs detour {}", w[0], w[4]);
    assert!(w.iter().all(|&x| x > 0.0 && x <= cfg.max_weight));
    // Asked to stop at the sixth step, the critic training stops there.
    let asked = std::sync::atomic::AtomicUsize::new(0);
    let stop = || asked.fetch_add(1, std::sync::atomic::Ordering::SeqCst) >= 5;
    assert!(matches!(
        iql_weights(&t, &cfg, &stop),
        Err(gsr_learn::LearnError::Cancelled)
    ));
    assert_eq!(asked.load(std::sync::atomic::Ordering::SeqCst), 6);
}

/// The provenance of a policy trained on the two-wide `x` of [`mapping_demos`] with no weights.
fn about_x() -> Provenance {
    Provenance {
        obs_layout: ObsLayout::new([("x".to_string(), 2)]),
        weights: "none".into(),
        alpha_used: None,
        beta2_used: None,
        task: None,
        job: None,
        frozen: None,
    }
}
#[test]
fn the_same_training_writes_the_same_bytes_with_plain_permissions() {
    let demos = mapping_demos();
    let policy = small_policy();
    let config = TrainConfig {
        steps: 20,
        batch_size: 16,
        ..TrainConfig::default()
    };
    let weights = vec![1.0; demos.frames()];
    let dir = tempfile::tempdir().unwrap();
    for name in ["a", "b"] {
        let (c, log) = Checkpoint::train(&demos, &weights, &policy, &config, about_x(), |_, _| {
            ControlFlow::Continue(())
        })
        .unwrap();
        c.save(&dir.path().join(name), &log).unwrap();
    }
    for file in ["model.safetensors", "config.json", "train_log.json"] {
        let read = |d: &str| std::fs::read(dir.path().join(d).join(file)).unwrap();
        assert_eq!(
            read("a"),
            read("b"),
            "{file} differs between equal trainings"
        );
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        let plain = dir.path().join("plain");
        std::fs::write(&plain, b"").unwrap();
        let model = dir.path().join("a/model.safetensors");
        assert_eq!(mode(&model), mode(&plain));
    }
    // Settings that cannot train are refused before any step.
    for (bad, needle) in [
        (
            TrainConfig {
                lr: f64::NAN,
                ..config.clone()
            },
            "learning rate",
        ),
        (
            TrainConfig {
                steps: 0,
                ..config.clone()
            },
            "training steps",
        ),
        (
            TrainConfig {
                batch_size: 0,
                ..config.clone()
            },
            "batch size",
        ),
    ] {
        let err = Checkpoint::train(&demos, &weights, &policy, &bad, about_x(), |_, _| {
            ControlFlow::Continue(())
        })
        .unwrap_err()
        .to_string();
        assert!(err.contains(needle), "{err}");
    }
    // A config.json whose normalisers do not fit is refused by name.
    let cfg_path = dir.path().join("a/config.json");
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cfg_path).unwrap()).unwrap();
    cfg["obs_norm"]["lo"] = serde_json::json!([0.0]);
    std::fs::write(&cfg_path, cfg.to_string()).unwrap();
    let err = Checkpoint::load(&dir.path().join("a"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("obs_norm"), "{err}");
}

#[test]
fn actions_stay_within_the_training_range() {
    // A policy whose output is far outside [-1, 1] still acts within the range of
    // its training actions.
    let demos = mapping_demos();
    let policy = small_policy();
    let model = policy.init_seeded(2, &[], 1, &Device::flex(), 1).unwrap();
    let mut ckpt = checkpoint(policy, model, &demos, TrainConfig::default());
    // Squeeze the observation range so that inputs map far outside [-1, 1].
    ckpt.config.obs_norm = MinMax {
        lo: vec![0.0, 0.0],
        hi: vec![1e-4, 1e-4],
    };
    let (lo, hi) = (ckpt.config.action_norm.lo[0], ckpt.config.action_norm.hi[0]);
    let mut agent = Agent::new(ckpt);
    for t in 0..20 {
        agent.reset(t);
        let a = agent
            .act_flat(vec![t as f32 * 50.0, -(t as f32) * 70.0], &[])
            .unwrap()[0];
        assert!((lo..=hi).contains(&a), "{a} outside [{lo}, {hi}]");
    }
    assert!(
        agent.act_flat(vec![1.0], &[]).is_err(),
        "a short observation is refused"
    );
    assert!(
        agent.act_flat(vec![f32::NAN, 0.0], &[]).is_err(),
        "NaN is refused"
    );
}

#[test]
fn frames_weighted_zero_do_not_stretch_the_ranges() {
    // An episode far outside the others (a glitch that launched the gripper),
    // weighted 0: the ranges the policy normalises by are those of the frames
    // it learns from; with every weight positive, those of every frame.
    let mut demos = mapping_demos();
    let n = demos.episodes[0].0.len();
    demos
        .episodes
        .push((vec![vec![40.0, -40.0]; n], vec![vec![0.9]; n]));
    let config = TrainConfig {
        steps: 5,
        ..TrainConfig::default()
    };
    let train_with = |weights: &[f32]| {
        Checkpoint::train(
            &demos,
            weights,
            &small_policy(),
            &config,
            about_x(),
            |_, _| ControlFlow::Continue(()),
        )
        .unwrap()
        .0
        .config
    };
    let mut weights = vec![1.0; demos.frames()];
    let all = train_with(&weights);
    assert_eq!((all.obs_norm, all.action_norm), norms(&demos));
    let last = weights.len() - n;
    weights[last..].fill(0.0);
    let learned = train_with(&weights);
    demos.episodes.pop();
    assert_eq!((learned.obs_norm, learned.action_norm), norms(&demos));
}
