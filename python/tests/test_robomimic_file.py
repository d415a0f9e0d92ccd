"""The benchmark's robomimic writer produces files gsr reads as `gsr gen`'s."""

import os
import sys

import h5py
import numpy as np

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
    data = gsr.load_dataset(path, filter_key="worse_better20")
    assert len(data["episode_ends"]) == 4
    assert data["features"].shape == (sum(len(demos[int(n[5:])]["actions"]) for n in masks["worse_better20"]), 6)
    assert data["episode_names"] == masks["worse_better20"]
