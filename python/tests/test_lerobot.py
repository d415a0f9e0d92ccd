"""gsr with LeRobot itself: `LeRobotDataset` loads `gsr gen --format
lerobot` with the episodes, frames, task and statistics of the recording
(and with `delta_timestamps` as Diffusion Policy asks for them), and
`python -m gsr.lerobot.train` runs lerobot-train's own loop drawing frames
by their GSR weight. Skipped where lerobot is not installed (the ecosystem
venv has it; CI does not)."""

import json
import os
import subprocess

import numpy as np
import pytest

lerobot_dataset = pytest.importorskip("lerobot.datasets.lerobot_dataset")

import gsr

GSR_BIN = os.environ.get("GSR_BIN", "target/release/gsr")


RECORDING = ["gen", "--task", "pick-place", "--operators", "better=4,worse=4", "--seed", "2"]


def lerobot_recording(tmp_path):
    root = tmp_path / "lr"
    subprocess.run([GSR_BIN, *RECORDING, "--format", "lerobot", "--out", str(root)], check=True)
    weights = tmp_path / "w.parquet"
    subprocess.run([GSR_BIN, "weight", str(root), "--out", str(weights)], check=True)
    return root, weights


def test_lerobot_loads_a_gsr_recording(tmp_path):
    root, _ = lerobot_recording(tmp_path)
    robomimic = tmp_path / "rm.hdf5"
    subprocess.run([GSR_BIN, *RECORDING, "--out", str(robomimic)], check=True)
    ds = lerobot_dataset.LeRobotDataset("gsr/pick-place", root=root)
    ours = gsr.load_dataset(robomimic, feature_norm="none")
    ends = ours["episode_ends"]
    assert ds.num_episodes == len(ends) and ds.num_frames == ends[-1]
    # The gripper (3 columns, first in the robomimic order) is the robot's
    # state, the object and target its environment.
    for i in (0, int(ends[0]), int(ends[-1]) - 1):
        item = ds[i]
        row = np.concatenate([item["observation.state"].numpy(), item["observation.environment_state"].numpy()])
        np.testing.assert_allclose(row, ours["features"][i], rtol=1e-6)
        assert item["task"] == "gsr built-in task pick-place"
    stats = ds.meta.stats
    means = np.concatenate([stats["observation.state"]["mean"], stats["observation.environment_state"]["mean"]])
    np.testing.assert_allclose(means, ours["features"].mean(0), rtol=1e-5)
    last = ds[int(ends[0]) - 1]
    assert bool(last["next.success"]) and bool(last["next.done"])
    # Diffusion Policy's windows: two observations back, eight actions ahead.
    fps = ds.fps
    windows = lerobot_dataset.LeRobotDataset(
        "gsr/pick-place",
        root=root,
        delta_timestamps={"observation.state": [-1 / fps, 0.0], "action": [t / fps for t in range(8)]},
    )
    item = windows[int(ends[0]) + 1]
    assert tuple(item["observation.state"].shape) == (2, 3) and tuple(item["action"].shape) == (8, 3)
    assert not bool(item["action_is_pad"].any())
    subsets = json.loads((root / "meta" / "gsr_subsets.json").read_text())
    assert sorted(subsets["better"] + subsets["worse"]) == list(range(ds.num_episodes))


def test_lerobot_loads_the_cameras_of_a_gsr_recording(tmp_path):
    import h5py

    cameras = [*RECORDING[:4], "better=1,worse=1", "--images", "24", "--cameras", "agentview,eye_in_hand"]
    root, robomimic = tmp_path / "lr", tmp_path / "rm.hdf5"
    subprocess.run([GSR_BIN, *cameras, "--format", "lerobot", "--out", str(root)], check=True)
    subprocess.run([GSR_BIN, *cameras, "--out", str(robomimic)], check=True)
    ds = lerobot_dataset.LeRobotDataset("gsr/pick-place", root=root)
    assert sorted(ds.meta.camera_keys) == ["observation.images.agentview", "observation.images.robot0_eye_in_hand"]
    with h5py.File(robomimic) as f:
        frames = np.concatenate([f[f"data/demo_{i}/obs/agentview_image"][()] for i in range(2)])
    assert len(ds) == len(frames)
    for i in (0, len(frames) // 2, len(frames) - 1):
        # LeRobot gives channels first, on [0, 1].
        image = ds[i]["observation.images.agentview"].numpy()
        np.testing.assert_allclose(image.transpose(1, 2, 0) * 255, frames[i], atol=1e-3)
    stats = ds.meta.stats["observation.images.agentview"]
    assert stats["mean"].shape == (3, 1, 1)
    np.testing.assert_allclose(stats["mean"].ravel(), frames.reshape(-1, 3).mean(0) / 255, rtol=1e-6)


@pytest.mark.parametrize("codec", ["av1", "h264"])
def test_lerobot_decodes_the_video_cameras_of_a_gsr_recording(tmp_path, codec):
    import h5py

    cameras = [*RECORDING[:4], "better=1,worse=1", "--images", "64"]
    root, robomimic = tmp_path / "lr", tmp_path / "rm.hdf5"
    subprocess.run([GSR_BIN, *cameras, "--format", "lerobot", "--video", codec, "--out", str(root)], check=True)
    subprocess.run([GSR_BIN, *cameras, "--out", str(robomimic)], check=True)
    with h5py.File(robomimic) as f:
        frames = np.concatenate([f[f"data/demo_{i}/obs/agentview_image"][()] for i in range(2)])
        first = len(f["data/demo_0/actions"])
    for backend in ("torchcodec", "pyav"):
        ds = lerobot_dataset.LeRobotDataset("gsr/pick-place", root=root, video_backend=backend)
        assert ds.meta.video_keys == ["observation.images.agentview"] and len(ds) == len(frames)
        for i in (0, 1, first - 1, first, first + 1, len(frames) - 1):
            image = ds[i]["observation.images.agentview"].numpy().transpose(1, 2, 0) * 255
            error = np.abs(image - frames[i]).mean()
            # Lossy (yuv420p, quality 30), but this frame and not the next.
            assert error < 12, (backend, i, error)
            if i + 1 < len(frames) and np.abs(frames[i + 1].astype(float) - frames[i]).mean() > 2 * error:
                assert np.abs(image - frames[i + 1]).mean() > error, (backend, i)


def record_with_lerobot(root, camera_dtype, episodes):
    """Writes `episodes` (states, actions, 64 x 64 camera frames) through
    LeRobot's own recorder (`LeRobotDataset.create`, `add_frame`,
    `save_episode`, `finalize`), the camera as `camera_dtype` (`video`:
    LeRobot's mp4 encoding; `image`: PNG in the parquet), with files of at
    most 1 MB and two files per chunk, so LeRobot splits the data or the
    videos over several files and chunks as it does a large dataset's."""
    features = {
        "observation.state": {"dtype": "float32", "shape": (4,), "names": ["x", "y", "z", "gripper"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["dx", "dy"]},
        "observation.images.front": {"dtype": camera_dtype, "shape": (64, 64, 3),
                                     "names": ["height", "width", "channels"]},
    }
    ds = lerobot_dataset.LeRobotDataset.create("test/recorded", fps=10, features=features, root=root,
                                               use_videos=camera_dtype == "video")
    ds.meta.update_chunk_settings(chunks_size=2, data_files_size_in_mb=1, video_files_size_in_mb=1)
    for states, actions, frames in episodes:
        for state, action, frame in zip(states, actions, frames):
            ds.add_frame({"observation.state": state, "action": action, "observation.images.front": frame,
                          "task": "push the block"})
        ds.save_episode()
    ds.finalize()


def test_gsr_reads_a_dataset_lerobots_recorder_split_over_files(tmp_path):
    """Not only gsr's own LeRobot writer: a dataset recorded through LeRobot's
    API, its videos split over several mp4 files (and, recorded again as PNG
    images, its data over several parquet files in two chunks), reads with
    its states, episodes and frame identities; its weights key on LeRobot's
    `index`; and gsr decodes each camera frame as LeRobot's own loader does
    (the video recording's embeddings equal those of a PNG recording of
    LeRobot's decoded frames)."""
    import torch
    import torchvision
    from safetensors.torch import save_file
    from gsr.torch import FrameWeights

    rng = np.random.default_rng(0)
    # Noise frames: large enough files for LeRobot to split at 1 MB.
    episodes = [(rng.normal(size=(n, 4)).astype(np.float32), rng.normal(size=(n, 2)).astype(np.float32),
                 rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8)) for n in (120, 90, 130, 110)]
    ends = np.cumsum([len(e[0]) for e in episodes])
    record_with_lerobot(tmp_path / "video", "video", episodes)
    ds = lerobot_dataset.LeRobotDataset("test/recorded", root=tmp_path / "video")
    decoded = (ds[i]["observation.images.front"].numpy().transpose(1, 2, 0) * 255 for i in range(len(ds)))
    decoded = np.round(np.stack(list(decoded))).astype(np.uint8)
    record_with_lerobot(tmp_path / "image", "image",
                        [(s, a, f) for (s, a, _), f in zip(episodes, np.split(decoded, ends[:-1]))])
    assert len(list((tmp_path / "video" / "videos").rglob("*.mp4"))) > 1
    assert len(list((tmp_path / "image" / "data").glob("chunk-*"))) > 1
    states = np.concatenate([e[0] for e in episodes])
    for kind in ("video", "image"):
        root = tmp_path / kind
        data = gsr.load_dataset(root, feature_norm="none")
        np.testing.assert_array_equal(data["episode_ends"], ends)
        np.testing.assert_array_equal(data["features"], states)
        subprocess.run([GSR_BIN, "weight", str(root), "--out", str(tmp_path / f"{kind}.parquet")], check=True)
    video, image = (gsr.read_weights(tmp_path / f"{kind}.parquet") for kind in ("video", "image"))
    for column in ("index", "episode_index", "frame_index"):
        np.testing.assert_array_equal(video[column], np.asarray(ds.hf_dataset[column]))
    # The camera is not a low-dim key: both recordings weigh alike.
    np.testing.assert_array_equal(video["weight"], image["weight"])
    weights = FrameWeights.load(tmp_path / "video.parquet", tmp_path / "video")
    np.testing.assert_array_equal(weights.by_index(np.asarray(ds.hf_dataset["index"])), video["weight"])
    torch.manual_seed(0)
    save_file(torchvision.models.resnet18(weights=None).state_dict(), tmp_path / "r18.safetensors")
    embedded = {}
    for kind in ("video", "image"):
        out = tmp_path / f"{kind}.npz"
        subprocess.run([GSR_BIN, "embed", str(tmp_path / kind), "--encoder", f"resnet18={tmp_path / 'r18.safetensors'}",
                        "--no-embed-cache", "--out", str(out)], check=True)
        embedded[kind] = np.load(out)["features"]
    assert embedded["video"].shape == (len(states), 512)
    # Equal here (the same decoder); a decoder that converts colour otherwise
    # may round a pixel differently, hence the tolerance.
    np.testing.assert_allclose(embedded["video"], embedded["image"], rtol=1e-3, atol=1e-3)


def test_the_launchers_loader_draws_frames_as_often_as_their_weight(tmp_path):
    import torch
    from gsr.lerobot.train import position_weights, weighted_training_loader
    from gsr.torch import FrameWeights

    root, sidecar = lerobot_recording(tmp_path)
    ds = lerobot_dataset.LeRobotDataset("gsr/pick-place", root=root)
    weights = FrameWeights.load(sidecar, root)
    w = position_weights(weights, ds)
    np.testing.assert_array_equal(w, weights.by_index(np.arange(ds.num_frames)))
    with weighted_training_loader(weights, seed=3) as made:
        loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True)
        # Where LeRobot would skip episode ends, they stay skipped.
        allowed = list(range(0, ds.num_frames, 2))
        skipping = torch.utils.data.DataLoader(ds, batch_size=4, sampler=type("S", (), {"indices": allowed})())
    assert torch.utils.data.DataLoader is not type(loader), "the patch is undone"
    assert len(made) == 2 and loader.sampler is made[0]
    first = np.array(list(made[0]))
    draws = np.bincount(first, minlength=len(w))
    draws += sum(np.bincount(list(made[0]), minlength=len(w)) for _ in range(19))
    expected = w / w.sum() * draws.sum()
    keep = expected > 5
    chi2 = (((draws - expected) ** 2)[keep] / expected[keep]).sum()
    # Chi-square with about keep.sum() degrees of freedom: far below 2x.
    assert chi2 < 1.3 * keep.sum(), (chi2, keep.sum())
    assert draws[w == 0].sum() == 0
    odd = np.fromiter(iter(made[1]), int, count=len(w))
    assert (odd % 2 == 0).all() and len(set(odd.tolist())) > 100
    # The same seed draws the same frames.
    with weighted_training_loader(weights, seed=3) as again:
        torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True)
    np.testing.assert_array_equal(list(again[0]), first)


def test_lerobot_train_runs_with_gsr_weights(tmp_path):
    from gsr.lerobot import train

    root, sidecar = lerobot_recording(tmp_path)
    out = tmp_path / "out"
    train.main([
        "--gsr.weights", str(sidecar), "--policy.type=diffusion", "--policy.down_dims=[16,32]",
        "--policy.diffusion_step_embed_dim=16", "--policy.horizon=8", "--policy.n_action_steps=4",
        "--policy.num_inference_steps=2", "--dataset.repo_id=gsr/pick-place", f"--dataset.root={root}",
        "--steps=2", "--batch_size=4", f"--output_dir={out}", "--policy.device=cpu",
        "--policy.push_to_hub=false", "--wandb.enable=false", "--save_freq=2", "--num_workers=0",
        "--eval_freq=0",
    ])
    (model,) = out.glob("checkpoints/last/pretrained_model")
    assert (model / "model.safetensors").is_file()
    # The checkpoint acts in the built-in task, scored as gsr eval scores.
    import gsr.envs
    from gsr.lerobot import LeRobotPolicy

    policy = LeRobotPolicy(model, root)
    scores = gsr.envs.evaluate(policy, "pick-place", rollouts=1)
    assert 0.0 <= scores["success_rate"] <= 1.0 and scores["rollouts"] == 1
    with pytest.raises(SystemExit):
        train.split_arguments(["--policy.type=diffusion"])  # no --gsr.weights


# Small ACT on the state vectors, and a small Diffusion Policy seeing the
# camera of a video recording (its ResNet from scratch: nothing downloads).
SMALL_POLICIES = {
    "act": [
        "--policy.type=act", "--policy.dim_model=16", "--policy.n_heads=2", "--policy.dim_feedforward=32",
        "--policy.n_encoder_layers=1", "--policy.n_decoder_layers=1", "--policy.chunk_size=8",
        "--policy.n_action_steps=4", "--policy.use_vae=false",
    ],
    "diffusion-video": [
        "--policy.type=diffusion", "--policy.down_dims=[16,32]", "--policy.diffusion_step_embed_dim=16",
        "--policy.horizon=8", "--policy.n_action_steps=4", "--policy.num_inference_steps=2",
        "--policy.crop_shape=[56,56]", "--policy.pretrained_backbone_weights=null",
    ],
}


@pytest.mark.parametrize("policy", sorted(SMALL_POLICIES))
def test_lerobot_trains_act_and_a_camera_policy_with_gsr_weights(tmp_path, policy):
    from gsr.lerobot import train

    root = tmp_path / "lr"
    video = ["--images", "64", "--video", "h264"] if policy == "diffusion-video" else []
    subprocess.run([GSR_BIN, *RECORDING, *video, "--format", "lerobot", "--out", str(root)], check=True)
    sidecar = tmp_path / "w.parquet"
    subprocess.run([GSR_BIN, "weight", str(root), "--out", str(sidecar)], check=True)
    out = tmp_path / "out"
    train.main([
        "--gsr.weights", str(sidecar), *SMALL_POLICIES[policy], "--dataset.repo_id=gsr/pick-place",
        f"--dataset.root={root}", "--steps=2", "--batch_size=4", f"--output_dir={out}", "--policy.device=cpu",
        "--policy.push_to_hub=false", "--wandb.enable=false", "--save_freq=2", "--num_workers=0", "--eval_freq=0",
    ])
    (model,) = out.glob("checkpoints/last/pretrained_model")
    assert (model / "model.safetensors").is_file()
    # It acts in the built-in task, the camera policy on rendered frames (a
    # few steps: a whole rollout of an untrained policy runs to the limit).
    from gsr._gsr import TaskEnv
    from gsr.lerobot import LeRobotPolicy

    acting = LeRobotPolicy(model, root)
    if policy == "diffusion-video":
        assert acting.image_keys == ["agentview_image"] and acting.image_size == 64
    env = TaskEnv("pick-place", image_size=acting.image_size, cameras=acting.image_keys or None)
    obs = env.reset(0)
    acting.reset(0)
    for _ in range(6):
        action = acting(obs)
        assert action.shape == (3,) and np.isfinite(action).all()
        obs, _ = env.step(action.astype(np.float32))
