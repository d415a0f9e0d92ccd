"""gsr with robomimic itself (0.3): the sample positions of its
``SequenceDataset`` map to the frames ``(demo, t)`` its ``__getitem__`` reads,
the weighted sampler draws them as often as their weight, and ``python -m
gsr.robomimic.train`` runs robomimic's own train.py (BC) with it, writing a
checkpoint that acts in the built-in task. Skipped where robomimic is not
installed (the ecosystem venv has it; CI does not)."""

import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("robomimic")
pytest.importorskip("torch")

GSR_BIN = os.environ.get("GSR_BIN", "target/release/gsr")
KEYS = ["gripper", "object", "object_vel", "target"]
SUBSET = "worse_better"


def recording(tmp_path):
    data = tmp_path / "rm.hdf5"
    subprocess.run([GSR_BIN, "gen", "--task", "pick-place", "--operators", "better=4,worse=4", "--seed", "2",
                    "--out", str(data)], check=True)
    sidecar = tmp_path / "w.parquet"
    subprocess.run([GSR_BIN, "weight", str(data), "--filter-key", SUBSET, "--out", str(sidecar)], check=True)
    return data, sidecar


def sequence_dataset(data, **kwargs):
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": KEYS, "rgb": []}})
    return SequenceDataset(hdf5_path=str(data), obs_keys=KEYS, dataset_keys=("actions",),
                           filter_by_attribute=SUBSET, hdf5_cache_mode="low_dim", **kwargs)


@pytest.mark.parametrize("stack", [dict(frame_stack=1, seq_length=1),
                                   dict(frame_stack=3, seq_length=4, pad_frame_stack=False, pad_seq_length=False)])
def test_sample_positions_are_the_frames_robomimic_reads_and_drawn_by_weight(tmp_path, stack):
    import h5py
    import torch
    from gsr.robomimic import sample_frames, sample_weights, weighted_sampler_for
    from gsr.torch import FrameWeights

    data, sidecar = recording(tmp_path)
    ds = sequence_dataset(data, **stack)
    demo, t = sample_frames(ds)
    with h5py.File(data) as f:
        for i in np.linspace(0, len(ds) - 1, 25).astype(int):
            item = ds[int(i)]
            frame_stack = stack["frame_stack"]
            # Sequences are the stacked history, then frame t and what
            # follows: slot frame_stack - 1 is frame t of the demo.
            for key, group in (("object", "obs/object"), ("actions", "actions")):
                got = item["obs"][key] if key == "object" else item[key]
                np.testing.assert_allclose(got[frame_stack - 1], f[f"data/{demo[i]}/{group}"][t[i]])
    weights = FrameWeights.load(sidecar, data, filter_key=SUBSET)
    w = sample_weights(weights, ds)
    np.testing.assert_array_equal(w, weights.by_demo(demo, t))
    sampler = weighted_sampler_for(weights, ds, seed=5)
    draws = sum(np.bincount(list(sampler), minlength=len(w)) for _ in range(20))
    expected = w / w.sum() * draws.sum()
    keep = expected > 5
    chi2 = (((draws - expected) ** 2)[keep] / expected[keep]).sum()
    assert chi2 < 1.3 * keep.sum(), (chi2, keep.sum())
    assert draws[w == 0].sum() == 0
    np.testing.assert_array_equal(list(weighted_sampler_for(weights, ds, seed=5)),
                                  list(weighted_sampler_for(weights, ds, seed=5)))
    assert isinstance(sampler, torch.utils.data.Sampler)


def test_robomimic_train_runs_bc_with_gsr_weights(tmp_path):
    from robomimic.config import config_factory

    data, sidecar = recording(tmp_path)
    config = config_factory("bc")
    with config.values_unlocked():
        config.experiment.name = "gsr"
        config.experiment.validate = False
        config.experiment.rollout.enabled = False
        config.experiment.logging.log_tb = False
        config.experiment.epoch_every_n_steps = 5
        config.experiment.save.enabled = True
        config.experiment.save.every_n_epochs = 2
        config.train.data = str(data)
        config.train.hdf5_filter_key = SUBSET
        config.train.output_dir = str(tmp_path / "out")
        config.train.num_epochs = 2
        config.train.batch_size = 16
        config.train.cuda = False
        config.algo.actor_layer_dims = [32, 32]
        config.observation.modalities.obs.low_dim = KEYS
    config.dump(str(tmp_path / "bc.json"))
    run = subprocess.run([sys.executable, "-m", "gsr.robomimic.train", "--gsr.weights", str(sidecar),
                          "--config", str(tmp_path / "bc.json")], capture_output=True, text=True)
    assert run.returncode == 0 and "finished run successfully" in run.stdout, run.stdout[-3000:] + run.stderr[-3000:]
    (checkpoint,) = (tmp_path / "out").glob("gsr/*/models/model_epoch_2.pth")
    # The checkpoint acts in the built-in task, scored as gsr eval scores.
    import gsr.envs
    from gsr.robomimic import RobomimicPolicy

    scores = gsr.envs.evaluate(RobomimicPolicy(checkpoint), "pick-place", rollouts=1)
    assert 0.0 <= scores["success_rate"] <= 1.0 and scores["rollouts"] == 1
    # A sidecar of another file is refused before robomimic starts.
    other = tmp_path / "other.hdf5"
    subprocess.run([GSR_BIN, "gen", "--task", "pick-place", "--operators", "better=3", "--out", str(other)], check=True)
    bad = subprocess.run([sys.executable, "-m", "gsr.robomimic.train", "--gsr.weights", str(sidecar),
                          "--config", str(tmp_path / "bc.json"), "--dataset", str(other)],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "finished run successfully" not in bad.stdout
