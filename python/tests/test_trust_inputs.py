"""Inputs written the way users write them (h5py, numpy, pyarrow, tfrecord)
that used to be taken silently: identifiers that repeat, success flags that
are no flags, settings a job would drop, sidecars with two rows for one
frame, cameras whose frames change size. Each is now an error naming the
file and the value at fault, from the command line and from Python alike."""

import os
import shutil
import subprocess

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import gsr
from test_cli_outputs import GSR_BIN, HERE

FIXTURES = os.path.join(HERE, "..", "..", "crates", "gsr-data", "tests", "fixtures")
RESNET = os.path.join(HERE, "..", "..", "crates", "gsr-learn", "tests", "fixtures", "resnet18_w4.safetensors")


def refused(*args, match):
    """Runs gsr and checks that it fails with one line holding `match`."""
    res = subprocess.run([GSR_BIN, *map(str, args)], capture_output=True, text=True)
    assert res.returncode == 1, res.stderr
    assert match in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "panicked" not in res.stderr


def robomimic(path, names, success=None, images=None):
    """A robomimic file with demos `names` (4 frames each)."""
    with h5py.File(path, "w") as f:
        for i, name in enumerate(names):
            g = f.create_group(f"data/{name}")
            g.create_dataset("actions", data=np.zeros((4, 2)))
            g.create_dataset("obs/pos", data=np.arange(12.0).reshape(4, 3) + i)
            if success is not None:
                g.attrs["success"] = success[i]
            if images is not None:
                g.create_dataset("obs/agentview_image", data=np.zeros((4, *images[i], 3), np.uint8))


def test_demo_numbers_and_episode_indices_must_be_unique(tmp_path):
    robomimic(tmp_path / "twins.hdf5", ["demo_0", "demo_1", "demo_01", "demo_2"])
    with pytest.raises(ValueError, match="data/demo_01 and data/demo_1 have the same demo number"):
        gsr.load_dataset(tmp_path / "twins.hdf5")
    refused("weight", tmp_path / "twins.hdf5", "--out", tmp_path / "w.parquet", match="same demo number")
    x = np.random.default_rng(0).normal(size=(20, 3)).astype(np.float32)
    np.savez(tmp_path / "f.npz", features=x, episode_ends=[10, 20], episode_index=[0, 0])
    refused("weight", tmp_path / "f.npz", "--out", tmp_path / "w.parquet", match="episode_index")
    assert not (tmp_path / "w.parquet").exists()


def test_a_lerobot_index_that_repeats_is_refused(tmp_path):
    copy = tmp_path / "lerobot"
    shutil.copytree(os.path.join(FIXTURES, "lerobot_v3.0"), copy)
    data = sorted(copy.glob("data/**/*.parquet"))[0]
    table = pq.read_table(data)
    index = table["index"].to_numpy().copy()
    episodes = table["episode_index"].to_numpy()
    # The second episode's frames take the first episode's indices.
    first, second = np.unique(episodes)[:2]
    n = min((episodes == first).sum(), (episodes == second).sum())
    index[np.flatnonzero(episodes == second)[:n]] = index[np.flatnonzero(episodes == first)[:n]]
    table = table.set_column(table.column_names.index("index"), "index", pa.array(index))
    pq.write_table(table, data)
    with pytest.raises(ValueError, match="'index' repeats"):
        gsr.load_dataset(copy)


def test_success_flags_are_flags(tmp_path):
    robomimic(tmp_path / "half.hdf5", ["demo_0", "demo_1"], success=[1.0, 0.5])
    with pytest.raises(ValueError, match="success = 0.5"):
        gsr.load_dataset(tmp_path / "half.hdf5")
    robomimic(tmp_path / "pair.hdf5", ["demo_0", "demo_1"], success=[np.array([1, 0]), True])
    with pytest.raises(ValueError, match="an array of 2 values"):
        gsr.load_dataset(tmp_path / "pair.hdf5")
    # RLDS: a success stored as text is read as text, never as a success.
    from tfrecord import TFRecordWriter

    out = tmp_path / "rlds"
    out.mkdir()
    writer = TFRecordWriter(str(out / "toy-train.tfrecord-00000-of-00001"))
    for e, flag in enumerate([b"true", b"false"]):
        n = 6
        writer.write(
            {
                "steps/observation/state": (np.linspace(e, e + 1, n * 2).astype(np.float32).tolist(), "float"),
                "steps/action/world_vector": (np.zeros(n * 2, np.float32).tolist(), "float"),
                "steps/is_first": ([1] + [0] * (n - 1), "int"),
                "steps/is_last": ([0] * (n - 1) + [1], "int"),
                "episode_metadata/success": ([flag], "byte"),
            }
        )
    writer.close()
    assert list(gsr.load_dataset(out)["success"]) == [True, False]
    writer = TFRecordWriter(str(out / "toy-train.tfrecord-00000-of-00001"))
    writer.write(
        {
            "steps/observation/state": ([0.0, 1.0, 2.0, 3.0], "float"),
            "steps/action/world_vector": ([0.0, 0.0, 0.0, 0.0], "float"),
            "steps/is_first": ([1, 0], "int"),
            "steps/is_last": ([0, 1], "int"),
            "episode_metadata/success": ([b"maybe"], "byte"),
        }
    )
    writer.close()
    with pytest.raises(ValueError, match="episode_metadata/success is not 0 / 1 or true / false"):
        gsr.load_dataset(out)


def test_job_settings_are_used_or_refused(tmp_path):
    robomimic(tmp_path / "d.hdf5", ["demo_0", "demo_1"])
    with pytest.raises(ValueError, match="gsr= sets the gsr weights"):
        gsr.TrainJob(tmp_path / "d.hdf5", weights="none", gsr={"beta1": 8.0})
    with pytest.raises(ValueError, match="iql= sets the iql weights"):
        gsr.TrainJob(tmp_path / "d.hdf5", weights="gsr", iql={"beta": 3.0})
    job = tmp_path / "job.toml"
    text = gsr.TrainJob(tmp_path / "d.hdf5", steps=5).to_toml()
    job.write_text(text.replace('kind = "none"', 'kind = "none"\nparams = { beta1 = 8.0 }'))
    refused("train", "--config", job, "--out", tmp_path / "c", match="takes no 'params'")
    (tmp_path / "job.yaml").write_text(text)
    refused("train", "--config", tmp_path / "job.yaml", "--out", tmp_path / "c", match="TOML (.toml) or JSON (.json)")
    (tmp_path / "JOB.TOML").write_text(text)
    subprocess.run([GSR_BIN, "train", "--config", tmp_path / "JOB.TOML", "--out", tmp_path / "c"], check=True, capture_output=True)


def test_a_sidecar_holds_one_row_per_frame(tmp_path):
    robomimic(tmp_path / "d.hdf5", ["demo_0", "demo_1"])
    rows = {
        "index": pa.array(np.arange(9, dtype=np.int64)),
        "episode_index": pa.array(np.array([0] * 5 + [1] * 4, dtype=np.int64)),
        "frame_index": pa.array(np.array([0, 1, 2, 3, 3, 0, 1, 2, 3], dtype=np.int64)),
        "weight": pa.array(np.array([1, 1, 1, 1, 5, 1, 1, 1, 1], dtype=np.float32)),
    }
    pq.write_table(pa.table(rows), tmp_path / "dup.parquet")
    refused(
        "train", tmp_path / "d.hdf5", "--weights", tmp_path / "dup.parquet", "--steps", "5", "--out", tmp_path / "c",
        match="episode 0 frame 3 has more than one row",
    )


def test_camera_frames_of_changing_size_are_refused(tmp_path):
    robomimic(tmp_path / "d.hdf5", ["demo_0", "demo_1"], images=[(16, 16), (20, 20)])
    refused(
        "embed", tmp_path / "d.hdf5", "--encoder", f"resnet18={RESNET}", "--out", tmp_path / "f.npz",
        match="has 20x20x3 frames, the episodes before 16x16x3",
    )
