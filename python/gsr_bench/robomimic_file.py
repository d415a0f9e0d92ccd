"""Writing demonstrations as a robomimic HDF5 file, the layout `gsr gen`
writes and `gsr` reads: `data/demo_<i>/{obs/<key>, actions, rewards, dones}`
(low-dim keys float32, camera frames uint8 `N x H x W x C` chunked by frame;
`step_labels`, uint8 codes of what each action was, when the operator gave them)
with attributes `num_samples`, `success`, `operator`, `seed`; `data`
attributes `total` and `env_args` (JSON); `mask/<filter key>` lists.
"""

from __future__ import annotations

import json
import os
import tempfile

import gsr
import h5py
import numpy as np

#: The operators whose names the subsets are made of.
OPERATORS = ("better", "okay", "worse")


def filter_keys(operators: list[str]) -> dict[str, list[int]]:
    """The training subsets of demos by operator, as ``gsr gen`` defines
    them (:func:`gsr.subsets`; all demos here are successful), leaving out
    the mixes that name an operator with no demos (without okay demos,
    ``worse_okay`` would hold the worse ones alone), and the paper's mix as
    a count subset with its better-only ceiling (:func:`gsr.count_subset`:
    ``worse50_better10`` and ``worse0_better10`` for 50 demos per skill),
    the names ``gsr results benchmark`` pairs."""
    absent = [op for op in OPERATORS if op not in operators]
    keys = {key: ids for key, ids in gsr.subsets(operators)
            if not any(op in key.split("_") for op in absent) or key in absent}
    worse, better = operators.count("worse"), round(0.2 * operators.count("better"))
    if worse and better:
        keys.update(gsr.count_subset(operators, w, better) for w in (worse, 0))
    return keys


def write(path: str, demos: list[dict], env_args: dict) -> None:
    """Writes `demos` (dicts with `obs` {key: frames x ...}, `actions`,
    `rewards`, `success`, `operator`, `seed`, optional `step_labels`)
    atomically to `path`."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=".hdf5.tmp", dir=directory)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            data.attrs["env_args"] = json.dumps(env_args)
            data.attrs["total"] = int(sum(len(d["actions"]) for d in demos))
            for i, d in enumerate(demos):
                g = data.create_group(f"demo_{i}")
                n = len(d["actions"])
                g.attrs["num_samples"] = n
                g.attrs["success"] = bool(d["success"])
                g.attrs["operator"] = d["operator"]
                g.attrs["seed"] = int(d["seed"])
                g.create_dataset("actions", data=np.asarray(d["actions"], dtype=np.float32))
                g.create_dataset("rewards", data=np.asarray(d["rewards"], dtype=np.float32))
                dones = np.zeros(n, dtype=np.int64)
                dones[-1] = 1
                g.create_dataset("dones", data=dones)
                if d.get("step_labels") is not None:
                    g.create_dataset("step_labels", data=np.asarray(d["step_labels"], dtype=np.uint8))
                obs = g.create_group("obs")
                for key, value in d["obs"].items():
                    if np.asarray(value).dtype == np.uint8:
                        # Camera frames: uint8 N x H x W x C, one chunk per frame.
                        value = np.asarray(value)
                        obs.create_dataset(key, data=value, chunks=(1, *value.shape[1:]))
                    else:
                        obs.create_dataset(key, data=np.asarray(value, dtype=np.float32))
            mask = f.create_group("mask")
            for key, ids in filter_keys([d["operator"] for d in demos]).items():
                mask.create_dataset(key, data=np.array([f"demo_{i}".encode() for i in ids], dtype="S"))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
