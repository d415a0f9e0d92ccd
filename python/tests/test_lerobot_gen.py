"""`gsr gen --format lerobot` as LeRobot itself reads it: `LeRobotDataset`
loads the directory with the episodes, frames, task and statistics of the
recording, and with `delta_timestamps` as Diffusion Policy asks for them.
Skipped where lerobot is not installed (the ecosystem venv has it; CI does
not)."""

import json
import os
import subprocess

import numpy as np
import pytest

lerobot_dataset = pytest.importorskip("lerobot.datasets.lerobot_dataset")

import gsr

GSR_BIN = os.environ.get("GSR_BIN", "target/release/gsr")


def test_lerobot_loads_a_gsr_recording(tmp_path):
    recording = ["gen", "--task", "pick-place", "--operators", "better=4,worse=4", "--seed", "2"]
    root, robomimic = tmp_path / "lr", tmp_path / "rm.hdf5"
    subprocess.run([GSR_BIN, *recording, "--format", "lerobot", "--out", str(root)], check=True)
    subprocess.run([GSR_BIN, *recording, "--out", str(robomimic)], check=True)
    ds = lerobot_dataset.LeRobotDataset("gsr/pick-place", root=root)
    ours = gsr.load_dataset(robomimic, feature_norm="none")
    ends = ours["episode_ends"]
    assert ds.num_episodes == len(ends) and ds.num_frames == ends[-1]
    for i in (0, int(ends[0]), int(ends[-1]) - 1):
        item = ds[i]
        np.testing.assert_allclose(item["observation.state"].numpy(), ours["features"][i], rtol=1e-6)
        assert item["task"] == "gsr built-in task pick-place"
    np.testing.assert_allclose(ds.meta.stats["observation.state"]["mean"], ours["features"].mean(0), rtol=1e-5)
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
    assert tuple(item["observation.state"].shape) == (2, 10) and tuple(item["action"].shape) == (8, 3)
    assert not bool(item["action_is_pad"].any())
    subsets = json.loads((root / "meta" / "gsr_subsets.json").read_text())
    assert sorted(subsets["better"] + subsets["worse"]) == list(range(ds.num_episodes))
