//! Image policies: encoder shapes, learning a mapping from frames, crops in
//! the checkpoint and when acting, checkpoints that act identically.

use std::ops::ControlFlow;
use std::sync::Arc;

use burn::nn::GroupNorm;
use burn::prelude::*;
use gsr_env::{Image, ImageKey, ObsLayout, Observation, Policy};
use gsr_learn::policies::images::{Backbone, VisionConfig};
use gsr_learn::vision::conv::ConvEncoderConfig;
use gsr_learn::vision::frozen::FrozenNet;
use gsr_learn::vision::resnet::ResNetLayout;
use gsr_learn::{
    Agent, CameraFrames, Checkpoint, DemoSet, Horizons, MlpConfig, NetConfig, PolicyConfig,
    Provenance, TrainConfig,
};
use rand::{Rng, SeedableRng};

const SIDE: usize = 16;

/// A dark frame with a bright 4x4 square whose top-left corner is at `(row, col)`.
fn frame(row: usize, col: usize) -> Vec<u8> {
    let mut pixels = vec![20u8; SIDE * SIDE * 3];
    for y in row..row + 4 {
        for x in col..col + 4 {
            for c in 0..3 {
                pixels[(y * SIDE + x) * 3 + c] = 230;
            }
        }
    }
    pixels
}

/// The action for a square at `(row, col)`: where it is, in [-1, 1].
fn target(row: usize, col: usize) -> Vec<f32> {
    let scale = |v: usize| v as f32 / (SIDE - 4) as f32 * 2.0 - 1.0;
    vec![scale(col), scale(row)]
}

fn key() -> ImageKey {
    ImageKey {
        name: "agentview_image".into(),
        height: SIDE,
        width: SIDE,
        channels: 3,
    }
}

/// Episodes whose only view of the square is the camera: the low-dim key
/// is a constant.
fn square_demos(episodes: usize, seed: u64) -> (DemoSet, Vec<(usize, usize)>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut set = DemoSet::default();
    let mut pixels = Vec::new();
    let mut positions = Vec::new();
    for _ in 0..episodes {
        let (mut obs, mut act) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let (r, c) = (
                rng.random_range(0..=SIDE - 4),
                rng.random_range(0..=SIDE - 4),
            );
            pixels.extend(frame(r, c));
            positions.push((r, c));
            obs.push(vec![0.5]);
            act.push(target(r, c));
        }
        set.episodes.push((obs, act));
    }
    set.cameras.push(CameraFrames {
        key: key(),
        pixels: Arc::new(pixels),
    });
    (set, positions)
}

fn image_policy(crop: Option<[usize; 2]>) -> PolicyConfig {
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
        vision: Some(VisionConfig {
            backbone: Backbone::Patches {
                patch: 2,
                channels: vec![8, 16],
            },
            keypoints: 8,
            feature_dim: 16,
            crop,
            ..VisionConfig::default()
        }),
    }
}

fn about() -> Provenance {
    Provenance {
        obs_layout: ObsLayout::new([("constant".to_string(), 1)]),
        weights: "none".into(),
        alpha_used: None,
        beta2_used: None,
        task: None,
        job: None,
        frozen: None,
    }
}

/// The tests' training settings, for `steps` steps.
fn training(steps: usize) -> TrainConfig {
    TrainConfig {
        steps,
        batch_size: 32,
        lr: 3e-3,
        warmup: 20,
        seed: 4,
        ..TrainConfig::default()
    }
}

fn train(demos: &DemoSet, policy: &PolicyConfig, steps: usize) -> Checkpoint {
    let config = training(steps);
    let weights = vec![1.0; demos.frames()];
    Checkpoint::train(demos, &weights, policy, &config, about(), |_, _| {
        ControlFlow::Continue(())
    })
    .unwrap()
    .0
}

fn observation(pixels: Vec<u8>) -> Observation {
    Observation {
        keys: vec![("constant", vec![0.5])],
        images: vec![(
            "agentview_image".into(),
            Image {
                height: SIDE,
                width: SIDE,
                channels: 3,
                pixels,
            },
        )],
    }
}

fn act(agent: &mut Agent, pixels: Vec<u8>) -> Vec<f32> {
    agent.reset(0);
    agent.act(&observation(pixels))
}

/// The squared error of `agent`'s actions on 60 random squares, and that
/// of a policy blind to the frame (the mean action); `twin`, when given,
/// must act identically on each.
fn located_error(agent: &mut Agent, mut twin: Option<&mut Agent>) -> (f32, f32) {
    let (mut error, mut spread) = (0.0, 0.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..60 {
        let (r, c) = (
            rng.random_range(0..=SIDE - 4),
            rng.random_range(0..=SIDE - 4),
        );
        let got = act(agent, frame(r, c));
        if let Some(twin) = twin.as_deref_mut() {
            assert_eq!(got, act(twin, frame(r, c)));
        }
        let want = target(r, c);
        error += (got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2);
        spread += want[0].powi(2) + want[1].powi(2);
    }
    (error, spread)
}

#[test]
fn an_image_policy_learns_where_the_square_is() {
    let (demos, _) = square_demos(8, 1);
    let checkpoint = train(&demos, &image_policy(None), 600);
    // The crop was fixed when training started: 16 * 76 / 84, rounded.
    let vision = checkpoint.config.policy.vision.as_ref().unwrap();
    assert_eq!(vision.crop, Some([14, 14]));
    assert_eq!(checkpoint.config.image_keys, vec![key()]);
    let (error, spread) = located_error(&mut Agent::new(checkpoint), None);
    eprintln!("squared error {error:.3}, blind {spread:.3}");
    // A policy blind to the frame could do no better than the mean (spread).
    assert!(
        error < 0.05 * spread,
        "squared error {error:.2} vs {spread:.2} for a blind policy"
    );
}

#[test]
fn checkpoints_act_identically_and_look_at_the_centre_window() {
    let (demos, _) = square_demos(3, 2);
    let policy = image_policy(Some([12, 12]));
    let checkpoint = train(&demos, &policy, 30);
    // The same job gives the same bytes.
    assert_eq!(
        checkpoint.model.to_safetensors().unwrap(),
        train(&demos, &policy, 30).model.to_safetensors().unwrap()
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt");
    checkpoint
        .save(&path, &gsr_learn::TrainLog::default())
        .unwrap();
    let loaded = Checkpoint::load(&path).unwrap();
    assert_eq!(loaded.config, checkpoint.config);
    let (mut a, mut b) = (Agent::new(checkpoint), Agent::new(loaded));
    for (r, c) in [(0, 0), (5, 7), (12, 12)] {
        assert_eq!(act(&mut a, frame(r, c)), act(&mut b, frame(r, c)));
    }
    // Acting sees the centred 12 x 12 window (rows and columns 2..14): a
    // change outside it changes nothing, one inside does.
    let base = frame(5, 5);
    let mut outside = base.clone();
    for x in 0..SIDE {
        outside[x * 3] = 255;
        outside[((SIDE - 1) * SIDE + x) * 3 + 1] = 255;
    }
    assert_eq!(act(&mut a, base.clone()), act(&mut a, outside));
    assert_ne!(act(&mut a, base), act(&mut a, frame(9, 9)));
    // Frames of another size are refused by name.
    let mut small = observation(vec![0; 8 * 8 * 3]);
    small.images[0].1.height = 8;
    small.images[0].1.width = 8;
    let err = a.check(&small).unwrap_err().to_string();
    assert!(
        err.contains("'agentview_image' is 8x8x3") && err.contains("16x16x3"),
        "{err}"
    );
    let err = a.check(&Observation {
        keys: vec![("constant", vec![0.5])],
        images: Vec::new(),
    });
    assert!(
        err.unwrap_err()
            .to_string()
            .contains("no image 'agentview_image'")
    );
}

#[test]
fn crops_and_settings_that_cannot_fit_are_refused_before_training() {
    let (demos, _) = square_demos(1, 3);
    let weights = vec![1.0; demos.frames()];
    let fail = |policy: &PolicyConfig, demos: &DemoSet| {
        Checkpoint::train(
            demos,
            &weights,
            policy,
            &TrainConfig::default(),
            about(),
            |_, _| ControlFlow::Continue(()),
        )
        .unwrap_err()
        .to_string()
    };
    let err = fail(&image_policy(Some([17, 12])), &demos);
    assert!(
        err.contains("crop 17x12 is larger than the 16x16 frames of 'agentview_image'"),
        "{err}"
    );
    let mut blind = image_policy(None);
    blind.vision = None;
    assert!(fail(&blind, &demos).contains("no image encoder settings"));
    let mut no_frames = demos.clone();
    no_frames.cameras.clear();
    assert!(fail(&image_policy(None), &no_frames).contains("sees no camera"));
    let mut short = demos.clone();
    short.cameras[0].pixels = Arc::new(vec![0; 10]);
    assert!(fail(&image_policy(None), &short).contains("are not 30 frames of 16x16x3"));
}

#[test]
fn group_norm_resnet18_keeps_samples_apart_and_ends_in_keypoint_features() {
    let device = gsr_learn::device::compute_device().autodiff();
    let layout = ResNetLayout {
        depth: 18,
        width: 8,
    };
    let net = layout.init_with::<GroupNorm>(&device).unwrap();
    let x = Tensor::<4>::random([2, 3, 76, 76], burn::tensor::Distribution::Default, &device);
    let maps = net.feature_map(x.clone());
    assert_eq!(maps.dims(), [2, 64, 3, 3]);
    // Group norm normalises each sample by itself (batch norm in training
    // would mix the two): the first sample alone gives the same map.
    let alone = net.feature_map(x.clone().slice([0..1, 0..3, 0..76, 0..76]));
    let both = maps.slice([0..1, 0..64, 0..3, 0..3]);
    let diff: f32 = (alone - both).abs().max().into_scalar();
    assert!(diff < 1e-4, "{diff}");
    let vision = VisionConfig {
        backbone: Backbone::ResNet18 { width: 8 },
        ..VisionConfig::default()
    };
    let encoder = vision.init(&[key(), key()], &device);
    let out = encoder.forward(vec![x.clone(), x]);
    assert_eq!(out.dims(), [2, 2 * vision.feature_dim]);
}

/// The square demos seen through a frozen encoder: each frame's embedding
/// follows the constant low-dim key, and no frames are left in the set.
fn frozen_demos(
    episodes: usize,
    seed: u64,
    net: FrozenNet,
) -> (DemoSet, gsr_learn::vision::frozen::FrozenCameras) {
    let device = gsr_learn::device::compute_device();
    let (mut demos, _) = square_demos(episodes, seed);
    let camera = demos.cameras.remove(0);
    let frames =
        ndarray::ArrayView4::from_shape((demos.frames(), SIDE, SIDE, 3), camera.pixels.as_slice())
            .unwrap();
    let z = net.embed(frames, &device).unwrap();
    let mut rows = z.rows().into_iter();
    for (obs, _) in &mut demos.episodes {
        for row in obs.iter_mut() {
            row.extend(rows.next().unwrap().iter());
        }
    }
    let cameras =
        gsr_learn::vision::frozen::FrozenCameras::new(&[key()], vec![Arc::new(net)], &[z.ncols()])
            .unwrap();
    (demos, cameras)
}

fn low_dim_policy() -> PolicyConfig {
    PolicyConfig {
        vision: None,
        ..image_policy(None)
    }
}

fn train_frozen(
    demos: &DemoSet,
    frozen: gsr_learn::vision::frozen::FrozenCameras,
    steps: usize,
) -> Result<Checkpoint, gsr_learn::LearnError> {
    let config = training(steps);
    let about = Provenance {
        frozen: Some(frozen),
        ..about()
    };
    let weights = vec![1.0; demos.frames()];
    Checkpoint::train(
        demos,
        &weights,
        &low_dim_policy(),
        &config,
        about,
        |_, _| ControlFlow::Continue(()),
    )
    .map(|(checkpoint, _)| checkpoint)
}

fn small_tcn() -> FrozenNet {
    let config = ConvEncoderConfig {
        channels: vec![8, 16],
        embedding_dim: 16,
        image_size: SIDE,
    };
    let device = gsr_learn::device::compute_device();
    FrozenNet::Tcn {
        net: config.init_seeded((3, SIDE, SIDE), &device, 3),
        config,
    }
}

/// A policy behind a frozen encoder learns from the embeddings, embeds
/// acting frames exactly as its training frames were embedded, and acts
/// identically once written and read back.
#[test]
fn a_frozen_encoder_policy_acts_from_frames_and_identically_when_read_back() {
    let (demos, frozen) = frozen_demos(8, 1, small_tcn());
    // Acting embeds a frame as training did: the embedding of one frame is
    // its row in the training set.
    let device = gsr_learn::device::compute_device();
    let (_, positions) = square_demos(8, 1);
    let (r, c) = positions[37];
    let one = frozen.embed_one(&[&frame(r, c)], &device).unwrap();
    assert_eq!(one, demos.episodes[1].0[7][1..]);
    let checkpoint = train_frozen(&demos, frozen, 600).unwrap();
    assert_eq!(checkpoint.config.obs_dim, 1 + 16);
    assert_eq!(checkpoint.config.image_keys, vec![key()]);
    assert_eq!(checkpoint.config.frozen[0].dim, 16);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt");
    checkpoint
        .save(&path, &gsr_learn::TrainLog::default())
        .unwrap();
    assert!(path.join("frozen-encoder-0.safetensors").is_file());
    let loaded = Checkpoint::load(&path).unwrap();
    assert_eq!(loaded.config, checkpoint.config);
    let (mut a, mut b) = (Agent::new(checkpoint), Agent::new(loaded));
    let (error, spread) = located_error(&mut a, Some(&mut b));
    eprintln!("squared error {error:.3}, blind {spread:.3}");
    assert!(
        error < 0.1 * spread,
        "squared error {error:.2} vs {spread:.2} for a blind policy"
    );
    // A hand-edited config.json naming another camera is refused by name.
    let config = std::fs::read_to_string(path.join("config.json")).unwrap();
    let edited = path.with_file_name("edited");
    std::fs::create_dir(&edited).unwrap();
    for f in [
        "model.safetensors",
        "frozen-encoder-0.safetensors",
        "train_log.json",
    ] {
        std::fs::copy(path.join(f), edited.join(f)).unwrap();
    }
    let mut value: serde_json::Value = serde_json::from_str(&config).unwrap();
    value["frozen"][0]["key"] = "wrist".into();
    std::fs::write(edited.join("config.json"), value.to_string()).unwrap();
    let err = Checkpoint::load(&edited).err().unwrap().to_string();
    assert!(
        err.contains("frozen cameras (wrist) are not the image_keys (agentview_image)"),
        "{err}"
    );
    // Frames given beside frozen embeddings are refused.
    let (mut both, frozen) = frozen_demos(1, 2, small_tcn());
    both.cameras = square_demos(1, 2).0.cameras;
    let err = train_frozen(&both, frozen, 5).err().unwrap().to_string();
    assert!(err.contains("not also given as frames"), "{err}");
}

/// A pretrained encoder's file is copied into the checkpoint with its
/// SHA-256; a changed copy is refused when the checkpoint is read.
#[test]
fn a_frozen_pretrained_encoder_travels_with_the_checkpoint_and_is_checked() {
    use gsr_learn::vision::frozen::{PretrainedKind, load_pretrained};
    use gsr_learn::vision::preprocess::Preprocess;
    let device = gsr_learn::device::compute_device();
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/resnet18_w4.safetensors");
    let kind = PretrainedKind::Resnet { depth: Some(18) };
    let mut preprocess = Preprocess::imagenet();
    preprocess.resize = Some(32);
    preprocess.crop = Some(32);
    let net = FrozenNet::Pretrained {
        net: load_pretrained(&kind, &weights, &device).unwrap().net,
        kind,
        preprocess,
        weights: weights.clone(),
        sha256: gsr_learn::vision::frozen::sha256(&weights).unwrap(),
    };
    let (demos, frozen) = frozen_demos(2, 5, net);
    let checkpoint = train_frozen(&demos, frozen, 20).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt");
    checkpoint
        .save(&path, &gsr_learn::TrainLog::default())
        .unwrap();
    let copy = path.join("frozen-encoder-0.safetensors");
    assert_eq!(
        std::fs::read(&copy).unwrap(),
        std::fs::read(&weights).unwrap()
    );
    let loaded = Checkpoint::load(&path).unwrap();
    let (mut a, mut b) = (Agent::new(checkpoint), Agent::new(loaded));
    for (r, c) in [(0, 0), (6, 3), (12, 12)] {
        assert_eq!(act(&mut a, frame(r, c)), act(&mut b, frame(r, c)));
    }
    assert_ne!(act(&mut a, frame(0, 0)), act(&mut a, frame(12, 12)));
    let mut bytes = std::fs::read(&copy).unwrap();
    bytes.push(0);
    std::fs::write(&copy, bytes).unwrap();
    let err = Checkpoint::load(&path).err().unwrap().to_string();
    assert!(
        err.contains("frozen-encoder-0.safetensors: SHA-256") && err.contains("was changed"),
        "{err}"
    );
}
