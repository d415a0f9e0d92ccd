"""Writes the same small demonstration set in every format gsr reads, with the
libraries users write them with (h5py, pyarrow, zarr), plus .npz files holding
the feature matrices gsr should build from them.

usage: make_datasets.py OUT_DIR
"""
import json
import os
import sys

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import zarr

out = sys.argv[1]
rng = np.random.default_rng(0)

# Episodes of a point moving to a goal at different speeds, an object pose with
# a quaternion whose sign flips between episodes, a small camera image.
lengths = [23, 41, 17, 35, 29, 52, 19, 33]
episodes = []
for e, n in enumerate(lengths):
    t = np.linspace(0.0, 1.0, n)[:, None]
    start = rng.uniform(-0.2, 0.2, size=3)
    pos = start + t * (np.array([1.0, 0.5, 0.2]) - start) + 0.01 * rng.standard_normal((n, 3))
    angle = 0.3 * t[:, 0] + 0.1 * e
    quat = np.stack([np.zeros(n), np.zeros(n), np.sin(angle / 2), np.cos(angle / 2)], axis=1)
    sign = -1.0 if e % 2 else 1.0
    gripper = (t > 0.5).astype(np.float64) * 0.04
    episodes.append(
        dict(
            pos=pos.astype(np.float32),
            quat=quat.astype(np.float64),
            quat_flipped=(sign * quat).astype(np.float64),
            gripper=gripper.astype(np.float32),
            image=rng.integers(0, 255, size=(n, 8, 8, 3), dtype=np.uint8),
            actions=rng.uniform(-1, 1, size=(n, 7)).astype(np.float32),
        )
    )
ends = np.cumsum(lengths).astype(np.int64)


def features(keys, flip=False):
    cols = []
    for ep in episodes:
        cols.append(np.concatenate([ep["quat_flipped" if (k == "quat" and flip) else k].astype(np.float64) for k in keys], axis=1))
    return np.concatenate(cols, axis=0)


def zscore(x):
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    return np.where(std > 0, (x - mean) / np.where(std > 0, std, 1.0), 0.0)


# robomimic HDF5: demos created out of numeric order, gzip chunks, masks as bytes.
def write_robomimic(path, flip):
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "PointReach", "type": 1})
        order = [3, 0, 7, 1, 6, 2, 5, 4]
        for e in order:
            ep = episodes[e]
            g = data.create_group(f"demo_{e * 5}")
            g.attrs["num_samples"] = lengths[e]
            obs = g.create_group("obs")
            obs.create_dataset("robot0_eef_pos", data=ep["pos"], compression="gzip")
            obs.create_dataset("object_quat", data=ep["quat_flipped"] if flip else ep["quat"])
            obs.create_dataset("robot0_gripper_qpos", data=ep["gripper"])
            obs.create_dataset("agentview_image", data=ep["image"], compression="gzip")
            g.create_dataset("actions", data=ep["actions"])
            g.create_dataset("rewards", data=np.zeros(lengths[e]))
            g.create_dataset("dones", data=np.zeros(lengths[e], dtype=np.int64))
        mask = f.create_group("mask")
        mask.create_dataset("first_half", data=np.array([f"demo_{e * 5}".encode() for e in range(4)], dtype="S"))
        mask.create_dataset("odd", data=np.array([f"demo_{e * 5}".encode() for e in range(1, 8, 2)], dtype="S"))


write_robomimic(os.path.join(out, "robomimic.hdf5"), flip=False)
write_robomimic(os.path.join(out, "robomimic_flipped.hdf5"), flip=True)
keys = ["quat", "gripper", "pos"]  # robomimic keys sorted by name: object_quat, robot0_eef_pos, robot0_gripper_qpos
robomimic_order = ["quat", "pos", "gripper"]
raw = features(robomimic_order)
np.savez(os.path.join(out, "robomimic_raw.npz"), features=raw, episode_ends=ends)
np.savez(os.path.join(out, "robomimic_zscore.npz"), features=zscore(raw), episode_ends=ends)
odd = [1, 3, 5, 7]
np.savez(
    os.path.join(out, "robomimic_odd_raw.npz"),
    features=np.concatenate([np.concatenate([episodes[e][k].astype(np.float64) for k in robomimic_order], axis=1) for e in odd]),
    episode_ends=np.cumsum([lengths[e] for e in odd]).astype(np.int64),
)


# LeRobot: observation.state = pos ++ gripper, v2.1 one file per episode, v3.0 one file for all.
def lerobot_table(e, first_index):
    ep = episodes[e]
    n = lengths[e]
    state = np.concatenate([ep["pos"], ep["gripper"]], axis=1).astype(np.float32)
    success = np.zeros(n, dtype=bool)
    success[-1] = True
    return pa.table(
        {
            "observation.state": pa.array(list(state), type=pa.list_(pa.float32())),
            "action": pa.array(list(ep["actions"]), type=pa.list_(pa.float32())),
            "timestamp": pa.array(np.arange(n, dtype=np.float32) / 10.0),
            "frame_index": pa.array(np.arange(n, dtype=np.int64)),
            "episode_index": pa.array(np.full(n, e, dtype=np.int64)),
            "index": pa.array(np.arange(first_index, first_index + n, dtype=np.int64)),
            "task_index": pa.array(np.zeros(n, dtype=np.int64)),
            "next.success": pa.array(success),
        }
    )


def lerobot_info(version, data_path):
    return {
        "codebase_version": version,
        "robot_type": "point",
        "total_episodes": len(lengths),
        "total_frames": int(ends[-1]),
        "fps": 10,
        "data_path": data_path,
        "features": {
            "observation.state": {"dtype": "float32", "shape": [4], "names": None},
            "observation.images.front": {"dtype": "video", "shape": [8, 8, 3], "names": ["height", "width", "channel"]},
            "action": {"dtype": "float32", "shape": [7], "names": None},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
            "next.success": {"dtype": "bool", "shape": [1], "names": None},
        },
    }


firsts = np.concatenate([[0], ends[:-1]])
for version in ["v2.1", "v3.0"]:
    root = os.path.join(out, f"lerobot_{version}")
    os.makedirs(os.path.join(root, "meta"), exist_ok=True)
    os.makedirs(os.path.join(root, "data", "chunk-000"), exist_ok=True)
    if version == "v2.1":
        path = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
        for e in range(len(lengths)):
            pq.write_table(lerobot_table(e, int(firsts[e])), os.path.join(root, f"data/chunk-000/episode_{e:06d}.parquet"))
        with open(os.path.join(root, "meta", "episodes.jsonl"), "w") as f:
            for e, n in enumerate(lengths):
                f.write(json.dumps({"episode_index": e, "tasks": ["reach"], "length": n}) + "\n")
    else:
        path = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
        # Episodes stored out of order across two files, as appends produce.
        t1 = pa.concat_tables([lerobot_table(e, int(firsts[e])) for e in [4, 5, 6, 7]])
        t0 = pa.concat_tables([lerobot_table(e, int(firsts[e])) for e in [0, 1, 2, 3]])
        pq.write_table(t1, os.path.join(root, "data/chunk-000/file-001.parquet"))
        pq.write_table(t0, os.path.join(root, "data/chunk-000/file-000.parquet"), row_group_size=50)
    with open(os.path.join(root, "meta", "info.json"), "w") as f:
        json.dump(lerobot_info(version, path), f, indent=2)
state = features(["pos", "gripper"])
np.savez(os.path.join(out, "lerobot_raw.npz"), features=state, episode_ends=ends, success=np.ones(len(lengths), dtype=bool))

# diffusion_policy zarr replay buffer (zarr v2, default Blosc compressor).
root = zarr.open(os.path.join(out, "replay.zarr"), mode="w")
data = root.create_group("data")
meta = root.create_group("meta")
data.array("state", np.concatenate([ep["pos"] for ep in episodes]), chunks=(50, 3))
data.array("gripper", np.concatenate([ep["gripper"] for ep in episodes]), chunks=(64, 1))
data.array("img", np.concatenate([ep["image"] for ep in episodes]), chunks=(50, 8, 8, 3))
data.array("action", np.concatenate([ep["actions"] for ep in episodes]), chunks=(50, 7))
meta.array("episode_ends", ends)
np.savez(os.path.join(out, "zarr_raw.npz"), features=features(["gripper", "pos"]), episode_ends=ends)


# Broken variants for the error tests.
import shutil

with h5py.File(os.path.join(out, "bad_frames.hdf5"), "w") as f:
    g = f.create_group("data/demo_0")
    g.create_dataset("obs/robot0_eef_pos", data=episodes[0]["pos"][:-1])
    g.create_dataset("obs/robot0_gripper_qpos", data=episodes[0]["gripper"])
    g.create_dataset("actions", data=episodes[0]["actions"])
    g2 = f.create_group("data/demo_1")
    g2.create_dataset("obs/robot0_eef_pos", data=episodes[1]["pos"])
    g2.create_dataset("obs/robot0_gripper_qpos", data=episodes[1]["gripper"])
    g2.create_dataset("actions", data=episodes[1]["actions"])
with h5py.File(os.path.join(out, "no_actions.hdf5"), "w") as f:
    f.create_dataset("data/demo_0/obs/robot0_eef_pos", data=episodes[0]["pos"])
    f.create_dataset("data/demo_0/actions", data=episodes[0]["actions"])
    f.create_dataset("data/demo_1/obs/robot0_eef_pos", data=episodes[1]["pos"])
bad = os.path.join(out, "lerobot_bad_info")
shutil.copytree(os.path.join(out, "lerobot_v2.1"), bad)
info = json.load(open(os.path.join(bad, "meta", "info.json")))
info["total_frames"] += 3
json.dump(info, open(os.path.join(bad, "meta", "info.json"), "w"))
print("ok")
