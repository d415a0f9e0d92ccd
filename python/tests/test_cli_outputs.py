"""Files the gsr command line writes, read back with the libraries users
read them with (h5py, pyarrow), and the readers checked against files those
libraries write fresh (the Rust tests use committed copies of them)."""

import glob
import json
import os
import subprocess
import sys

import h5py
import pytest
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import gsr

GSR_BIN = os.environ.get("GSR_BIN", "target/release/gsr")
HERE = os.path.dirname(os.path.abspath(__file__))
MAKE = os.path.join(HERE, "..", "..", "crates", "gsr-data", "tests", "fixtures", "make_fixtures.py")


def cli(*args):
    res = subprocess.run([GSR_BIN, *map(str, args)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return res


def fixtures(tmp_path):
    out = tmp_path / "fixtures"
    out.mkdir()
    subprocess.run([sys.executable, MAKE, str(out)], check=True, capture_output=True)
    return out


def test_readers_match_fresh_files_of_the_writers(tmp_path):
    d = fixtures(tmp_path)
    cases = [
        ("robomimic.hdf5", "robomimic_raw.npz", {}),
        ("robomimic.hdf5", "robomimic_odd_raw.npz", {"filter_key": "odd"}),
        ("lerobot_v2.1", "lerobot_raw.npz", {}),
        ("lerobot_v3.0", "lerobot_raw.npz", {}),
        ("replay.zarr", "zarr_raw.npz", {}),
    ]
    for data, want, options in cases:
        got = gsr.load_dataset(d / data, feature_norm="none", **options)
        ref = np.load(d / want)
        np.testing.assert_array_equal(got["features"], ref["features"], err_msg=data)
        np.testing.assert_array_equal(got["episode_ends"], ref["episode_ends"], err_msg=data)


def test_robomimic_copy_carries_the_weights(tmp_path):
    d = fixtures(tmp_path)
    copy, npy = tmp_path / "copy.hdf5", tmp_path / "w.npy"
    cli("weight", d / "robomimic.hdf5", "--out", npy, "--write-copy", copy)
    w = np.load(npy)
    with h5py.File(copy, "r") as f:
        names = sorted(f["data"].keys(), key=lambda n: int(n.split("_")[1]))
        got = np.concatenate([f["data"][n]["weights"][()] for n in names])
        assert got.dtype == np.float32 and np.array_equal(got, w)
        assert "obs" in f["data/demo_0"] and f["mask/odd"].shape == (4,)


def test_lerobot_copy_has_a_weight_column(tmp_path):
    d = fixtures(tmp_path)
    copy, side = tmp_path / "copy", tmp_path / "w.parquet"
    cli("weight", d / "lerobot_v3.0", "--out", side, "--write-copy", copy)
    t = pa.concat_tables([pq.read_table(p) for p in sorted(glob.glob(f"{copy}/data/*/*.parquet"))])
    s = pq.read_table(side)
    got = dict(zip(zip(t["episode_index"].to_pylist(), t["frame_index"].to_pylist()), t["weight"].to_pylist()))
    want = dict(zip(zip(s["episode_index"].to_pylist(), s["frame_index"].to_pylist()), s["weight"].to_pylist()))
    assert got == want and len(got) == 249
    assert json.load(open(f"{copy}/meta/info.json"))["features"]["weight"]["dtype"] == "float32"


def test_generated_demos_are_robomimic_files(tmp_path):
    f = tmp_path / "pp.hdf5"
    cli("gen", "--task", "pick-place", "--operators", "better=10,okay=4,worse=10", "--seed", "3",
        "--keep-failed", "--out", f)
    with h5py.File(f, "r") as h:
        masks = {k: [n.decode() for n in h["mask"][k][()]] for k in h["mask"]}
        assert len(masks["worse_better20"]) == 12 and len(masks["better"]) == 10, masks
        assert {h["data"][d].attrs["operator"] for d in masks["worse"]} == {"worse"}
        assert all(not h["data"][d].attrs["success"] for d in masks["failed"])
        demo = h["data/demo_0"]
        assert demo.attrs["num_samples"] == demo["actions"].shape[0] == demo["obs/gripper"].shape[0]
        assert demo["rewards"][-1] == 1.0 and demo["dones"][-1] == 1
        assert json.loads(h["data"].attrs["env_args"])["env_name"] == "pick-place"
        operators = [h["data"][f"demo_{i}"].attrs["operator"] for i in range(len(h["data"]))]
        success = [bool(h["data"][f"demo_{i}"].attrs["success"]) for i in range(len(h["data"]))]
    # The masks are the one definition of the subsets, as the Python side gets it.
    for key, ids in gsr.subsets(operators, success):
        assert masks[key] == [f"demo_{i}" for i in ids], key


def test_generated_demos_have_robomimics_next_obs(tmp_path):
    # What each action led to, as robomimic's trainer loads it: frame t + 1's
    # observation, and after the last action the state the task reaches
    # when the demo is replayed from its seed (cameras rendered there too).
    from gsr._gsr import TaskEnv

    f = tmp_path / "pp.hdf5"
    cli("gen", "--task", "pick-place", "--operators", "better=2,worse=1", "--seed", "4", "--images", "16",
        "--out", f)
    with h5py.File(f, "r") as h:
        for name in h["data"]:
            demo = h["data"][name]
            assert sorted(demo["next_obs"]) == sorted(demo["obs"]), name
            env = TaskEnv("pick-place", image_size=16, cameras=["agentview_image"])
            obs = env.reset(int(demo.attrs["seed"]))
            for action in demo["actions"][()]:
                obs, _ = env.step(action)
            for key in demo["obs"]:
                now, after = demo["obs"][key][()], demo["next_obs"][key][()]
                assert after.shape == now.shape and after.dtype == now.dtype, key
                np.testing.assert_array_equal(after[:-1], now[1:], err_msg=key)
                np.testing.assert_array_equal(after[-1], np.asarray(obs[key]).astype(after.dtype), err_msg=key)


def test_lerobot_sidecar_keeps_each_frames_own_index(tmp_path):
    d = fixtures(tmp_path)
    root = d / "lerobot_v2.1"
    # Renumber `index` with gaps inside episodes, as merged datasets have it.
    for path in sorted(glob.glob(f"{root}/data/*/*.parquet")):
        t = pq.read_table(path)
        index = (t["index"].to_numpy() * 3 + 7).astype(np.int64)
        pq.write_table(t.set_column(t.schema.get_field_index("index"), "index", pa.array(index)), path)
    side = tmp_path / "w.parquet"
    cli("weight", root, "--out", side)
    t = pa.concat_tables([pq.read_table(p) for p in sorted(glob.glob(f"{root}/data/*/*.parquet"))])
    want = dict(zip(zip(t["episode_index"].to_pylist(), t["frame_index"].to_pylist()), t["index"].to_pylist()))
    s = pq.read_table(side)
    got = dict(zip(zip(s["episode_index"].to_pylist(), s["frame_index"].to_pylist()), s["index"].to_pylist()))
    assert got == want


def test_fractional_episode_ends_and_indices_are_refused(tmp_path):
    import zarr

    d = fixtures(tmp_path)
    root = zarr.open(str(d / "replay.zarr"), mode="r+")
    ends = root["meta/episode_ends"][:].astype(np.float64)
    ends[2] += 0.5
    del root["meta/episode_ends"]
    root["meta"].array("episode_ends", ends)
    res = subprocess.run([GSR_BIN, "weight", d / "replay.zarr", "--out", tmp_path / "w.npy"],
                         capture_output=True, text=True)
    assert res.returncode == 1 and "episode_ends" in res.stderr and "whole number" in res.stderr, res.stderr
    with pytest.raises(ValueError, match="whole number"):
        gsr.load_dataset(d / "replay.zarr")


def test_python_errors_are_ordinary_exceptions(tmp_path):
    d = fixtures(tmp_path)
    # A robomimic demo with no frames and a quaternion key (a panic before).
    path = tmp_path / "empty.hdf5"
    with h5py.File(path, "w") as f:
        for i, n in enumerate([5, 0]):
            g = f.create_group(f"data/demo_{i}")
            g.create_dataset("actions", data=np.zeros((n, 2)))
            g.create_dataset("obs/object_quat", data=np.full((n, 4), 0.5))
    with pytest.raises(ValueError, match="no frames"):
        gsr.load_dataset(path)
    with pytest.raises(ValueError, match="no frames"):
        gsr.train(gsr.TrainJob(path, steps=5), tmp_path / "ckpt", progress=False)
    assert not (tmp_path / "ckpt").exists()
    with pytest.raises(ValueError, match="inside an input"):
        gsr.train(gsr.TrainJob(d / "lerobot_v3.0", steps=5), d / "lerobot_v3.0" / "ckpt", progress=False)


def test_out_of_core_reads_what_numpy_writes(tmp_path):
    # Features numpy writes in the forms large embedding files take: float16
    # in np.savez_compressed, big-endian float32 in np.savez, and a memory
    # map handed to the Python module. Each gives the weights of the same
    # values in memory.
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(300, 6)), axis=0).astype(np.float16)
    ends = np.array([80, 150, 230, 300])
    want, _ = gsr.compute_weights(x.astype(np.float32), ends)
    half = tmp_path / "half.npz"
    np.savez_compressed(half, features=x, episode_ends=ends)
    big = tmp_path / "big.npz"
    np.savez(big, features=x.astype(">f4"), episode_ends=ends)
    for src in (half, big):
        out = tmp_path / (src.stem + ".npy")
        res = cli("weight", src, "--out", out, "--out-of-core")
        assert "peak resident memory" in res.stdout, res.stdout
        np.testing.assert_array_equal(np.load(out), want, err_msg=src.name)
        # Read whole, the same weights.
        cli("weight", src, "--out", tmp_path / "whole.npy")
        np.testing.assert_array_equal(np.load(tmp_path / "whole.npy"), want, err_msg=src.name)
    np.save(tmp_path / "f.npy", x.astype(np.float32))
    mapped = np.load(tmp_path / "f.npy", mmap_mode="r")
    got, _ = gsr.compute_weights(mapped, ends)
    np.testing.assert_array_equal(got, want)
