"""The benchmark's robomimic writer produces files gsr reads as `gsr gen`'s."""

import os
import sys

import h5py
import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import gsr  # noqa: E402
from gsr_bench import robomimic_file  # noqa: E402


def demo(operator, frames, seed):
    rng = np.random.default_rng(seed)
    return {
        "obs": {"object": rng.normal(size=(frames, 3)), "robot0_eef_pos": rng.normal(size=(frames, 3))},
        "actions": rng.normal(size=(frames, 2)),
        "rewards": np.r_[np.zeros(frames - 1), 1.0],
        "success": True,
        "operator": operator,
        "seed": seed,
    }


def camera_demos(operators, frames, seed):
    """`demo`s of `operators` with random 16 px `agentview_image` frames."""
    rng = np.random.default_rng(seed)
    demos = [demo(op, frames, i) for i, op in enumerate(operators)]
    for d in demos:
        d["obs"]["agentview_image"] = rng.integers(0, 256, size=(frames, 16, 16, 3), dtype=np.uint8)
    return demos


def test_written_files_read_back_with_filter_keys(tmp_path):
    skills = ["better"] * 5 + ["okay"] * 2 + ["worse"] * 3
    demos = [demo(op, 20 + 3 * i, i) for i, op in enumerate(skills)]
    path = tmp_path / "demos.hdf5"
    robomimic_file.write(str(path), demos, {"type": "test", "env_name": "none"})
    assert [p.name for p in tmp_path.iterdir()] == ["demos.hdf5"], "no temporary file left"
    with h5py.File(path) as f:
        masks = {k: [n.decode() for n in f["mask"][k][()]] for k in f["mask"]}
        assert f["data/demo_3"].attrs["operator"] == "better"
        assert f["data"].attrs["total"] == sum(len(d["actions"]) for d in demos)
    assert masks["worse"] == ["demo_7", "demo_8", "demo_9"]
    assert masks["worse_okay"] == ["demo_5", "demo_6", "demo_7", "demo_8", "demo_9"]
    # All worse demos and the first 20% of the better ones, as `gsr gen` picks them.
    assert masks["worse_better20"] == ["demo_0", "demo_7", "demo_8", "demo_9"]
    assert dict(gsr.subsets(skills))["worse_better20"] == [0, 7, 8, 9]
    # The same mix as a count subset, and its better-only ceiling.
    assert masks["worse3_better1"] == masks["worse_better20"]
    assert masks["worse0_better1"] == ["demo_0"]
    data = gsr.load_dataset(path, filter_key="worse_better20")
    assert len(data["episode_ends"]) == 4
    assert data["features"].shape == (sum(len(demos[int(n[5:])]["actions"]) for n in masks["worse_better20"]), 6)
    assert data["episode_names"] == masks["worse_better20"]


def test_step_labels_are_stored_and_give_the_sweep_its_waste_auc(tmp_path):
    from test_cli_outputs import cli

    demos = [demo(op, 20 + 3 * i, i) for i, op in enumerate(["better"] * 3 + ["worse"] * 3)]
    for d in demos:
        n = len(d["actions"])
        d["step_labels"] = np.r_[np.full(5, 2), np.zeros(n - 5)] if d["operator"] == "worse" else np.zeros(n)
    path = tmp_path / "demos.hdf5"
    robomimic_file.write(str(path), demos, {"type": "test", "env_name": "none"})
    with h5py.File(path) as f:
        labels = f["data/demo_4/step_labels"]
        assert labels.dtype == np.uint8 and list(labels[()]) == [2] * 5 + [0] * 27
    cli("sweep", path, "--out", tmp_path / "sweep", "--alpha", "1", "--beta1", "2", "--beta2", "1")
    table = (tmp_path / "sweep" / "sweep.md").read_text()
    assert "waste AUC" in table
    # The mean weight of each kind of step the demos hold, nothing of the others.
    assert "mean progress" in table and "mean failed attempt" in table and "mean pause" not in table


def test_camera_frames_are_stored_as_images_and_weight_the_image_method(tmp_path, monkeypatch):
    from gsr_bench import protocol

    monkeypatch.setenv("GSR_CACHE_DIR", str(tmp_path / "cache"))
    demos = camera_demos(["better", "okay", "worse", "worse"], 30, 0)
    path = tmp_path / "demos.hdf5"
    robomimic_file.write(str(path), demos, {"type": "test", "env_name": "none"})
    with h5py.File(path) as f:
        frames = f["data/demo_1/obs/agentview_image"]
        assert frames.dtype == np.uint8 and frames.chunks == (1, 16, 16, 3)
        np.testing.assert_array_equal(frames[()], demos[1]["obs"]["agentview_image"])
    # The low-dim features leave the camera out; the image method's job
    # weights from its frames (the policy still sees the low-dim keys).
    assert gsr.load_dataset(path)["features"].shape[1] == 6
    job = protocol.train_job(str(path), "worse_okay", protocol.IMAGE_METHOD, "gsr", 5, 0, ["agentview_image"])
    spec = job.to_dict()
    assert spec["weights"]["features"]["encoder"]["kind"] == "tcn"
    assert spec["weights"]["features"]["image_keys"] == ["agentview_image"]
    spec["weights"]["features"]["encoder"]["train"] = {"steps": 5}
    spec["weights"]["params"]["stride"] = 2
    ckpt = gsr.train(gsr.TrainJob.from_dict(spec), tmp_path / "ckpt", progress=False)
    assert os.path.isdir(ckpt)
    plain = protocol.train_job(str(path), "worse_okay", "GSR", "gsr", 5, 0, ["agentview_image"]).to_dict()
    assert plain["weights"]["features"]["encoder"] is None
    # With the robot's state appended, and an alpha for frame weights only.
    robot = protocol.train_job(str(path), "worse_okay", protocol.IMAGE_ROBOT_METHOD, "gsr", 5, 0,
                               ["agentview_image"], None, ("robot0_eef_pos",), 0.75).to_dict()
    assert robot["weights"]["features"]["obs_keys"] == ["robot0_eef_pos"]
    assert robot["weights"]["params"]["alpha"] == 0.75
    state = protocol.train_job(str(path), "worse_okay", "GSR", "gsr", 5, 0, ["agentview_image"], None,
                               ("robot0_eef_pos",), 0.75).to_dict()
    # State weights keep the default alpha.
    assert state["weights"]["params"]["alpha"] == gsr.default_params()["alpha"]
    assert state["weights"]["features"]["obs_keys"] is None
    # From pixels: every policy sees the camera and the proprioception only,
    # and IQL and GSR weigh by the frames; BC has no features to weigh by.
    for method, weights in protocol.METHODS:
        spec = protocol.train_job(str(path), "worse_okay", method, weights, 5, 0, ["agentview_image"],
                                  ["robot0_eef_pos"]).to_dict()
        assert spec["data"]["obs_keys"] == ["robot0_eef_pos"]
        assert spec["data"]["image_keys"] == ["agentview_image"]
        assert spec["policy"]["vision"]["backbone"]["kind"] == "patches"
        assert spec["train"]["batch_size"] == 64
        if weights != "none":
            assert spec["weights"]["features"]["encoder"]["kind"] == "tcn"
    bc = protocol.train_job(str(path), "worse_okay", "BC", "none", 5, 0, ["agentview_image"], ["robot0_eef_pos"])
    policy = gsr.Policy.load(gsr.train(bc, tmp_path / "pixels", progress=False))
    assert policy.image_keys == ["agentview_image"] and policy.obs_keys == ["robot0_eef_pos"]
    frame = demos[0]["obs"]["agentview_image"][0]
    assert policy.act({"robot0_eef_pos": np.zeros(3), "agentview_image": frame}).shape == (2,)


def test_the_protocol_trains_the_policy_it_is_asked_for(tmp_path, monkeypatch):
    from gsr_bench import protocol

    monkeypatch.setenv("GSR_CACHE_DIR", str(tmp_path / "cache"))
    demos = camera_demos(["better", "worse", "worse"], 24, 1)
    path = str(tmp_path / "demos.hdf5")
    robomimic_file.write(path, demos, {"type": "test", "env_name": "none"})

    def flags(*argv, pixels=True):
        p = protocol.parser("test", {"fake": None}, "fake", "worse_better20")
        return protocol.PolicyChoice.of(p.parse_args(["--out", "x", *argv]), pixels)

    # The paper's policy: the 256 / 8 / 4 denoiser behind ResNet-18 per camera.
    paper = flags("--paper-size")
    assert paper == protocol.PolicyChoice("diffusion", "resnet18", True, None)
    spec = protocol.train_job(path, "worse_better20", "BC", "none", 5, 0, ["agentview_image"], ["robot0_eef_pos"],
                              policy=paper).to_dict()
    assert spec["policy"]["net"]["kind"] == "diffusion"
    assert {k: spec["policy"]["net"][k] for k in ("embed", "layers", "heads")} == protocol.PAPER_DENOISER
    assert spec["policy"]["vision"]["backbone"] == {"kind": "resnet18", "width": 64}
    assert spec["train"]["batch_size"] == 64
    # From the state the paper's size keeps the low-dim inputs; a backbone there is refused.
    assert flags("--paper-size", pixels=False).backbone == "patches"
    with pytest.raises(SystemExit, match="--backbone is for --pixels"):
        flags("--backbone", "resnet18", pixels=False)
    # A small Diffusion Policy from pixels trains and acts on a frame.
    small = flags("--policy", "diffusion", "--batch-size", "8")
    job = protocol.train_job(path, "worse_better20", "BC", "none", 3, 0, ["agentview_image"], ["robot0_eef_pos"],
                             policy=small)
    assert job.to_dict()["train"]["batch_size"] == 8
    policy = gsr.Policy.load(gsr.train(job, tmp_path / "dp", progress=False))
    assert policy.config["policy"]["net"]["kind"] == "diffusion"
    frame = demos[0]["obs"]["agentview_image"][0]
    assert policy.act({"robot0_eef_pos": np.zeros(3), "agentview_image": frame}).shape == (2,)
    assert small.describe(True) == "diffusion from pixels (patches)"
    assert paper.describe(False) == "diffusion (the paper's size)"
    # A frozen encoder in place of the trained ones: the policy's own minibatch.
    frozen = flags("--policy-encoder", "tcn")
    assert frozen.describe(True) == "mlp from pixels (frozen tcn)"
    spec = protocol.train_job(path, "worse_better20", "BC", "none", 3, 0, ["agentview_image"], ["robot0_eef_pos"],
                              policy=frozen).to_dict()
    assert spec["data"]["frozen_encoder"]["kind"] == "tcn" and spec["policy"].get("vision") is None
    assert spec["train"]["batch_size"] == 256
    spec["data"]["frozen_encoder"]["train"]["steps"] = 5
    policy = gsr.Policy.load(gsr.train(gsr.TrainJob.from_dict(spec), tmp_path / "frozen", progress=False))
    assert policy.config["frozen"][0]["key"] == "agentview_image"
    assert policy.act({"robot0_eef_pos": np.zeros(3), "agentview_image": frame}).shape == (2,)
    for argv, pixels, message in ((("--policy-encoder", "tcn"), False, "--policy-encoder is for --pixels"),
                                  (("--policy-encoder", "tcn", "--backbone", "resnet18"), True, "give one")):
        with pytest.raises(SystemExit, match=message):
            flags(*argv, pixels=pixels)
