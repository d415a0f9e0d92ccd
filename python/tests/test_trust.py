"""The README's guarantees from Python, one test per class of the trust
issue: every bad input is an ordinary exception (never a PanicException, an
abort or a dead interpreter), nothing is written when a call fails, and
Ctrl-C stops long calls."""

import json
import os
import shutil
import signal
import struct
import threading
import time
import zipfile

import h5py
import numpy as np
import pytest

import gsr
from test_cli_outputs import cli


@pytest.fixture(scope="module")
def maze(tmp_path_factory):
    path = tmp_path_factory.mktemp("maze") / "maze.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=4,worse=4", "--out", path)
    return path


@pytest.fixture(scope="module")
def checkpoint(maze, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "bc"
    gsr.train(gsr.TrainJob(maze, steps=20), out, progress=False)
    return out


def npy_bytes(shape, descr="<f8", body=b""):
    header = "{'descr': '%s', 'fortran_order': False, 'shape': %s, }" % (descr, shape)
    header += " " * (-(10 + len(header) + 1) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + body


def test_outputs_inside_the_input_are_refused_before_any_work(maze, checkpoint, tmp_path):
    # Class 1 and 7: the checkpoint directory is checked before training.
    for out in [checkpoint, maze, maze.parent]:
        t0 = time.perf_counter()
        with pytest.raises(ValueError):
            gsr.train(gsr.TrainJob(maze, steps=100_000), out, progress=False)
        assert time.perf_counter() - t0 < 30, "refused only after training"
    assert (checkpoint / "model.safetensors").exists()


def test_enormous_declared_sizes_are_errors_not_aborts(tmp_path):
    # Class 2: a header declaring 2^40 x 8 float64 over a few bytes of data.
    path = tmp_path / "lie.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("features.npy", npy_bytes("(1099511627776, 8)", body=b"\0" * 64))
        z.writestr("episode_ends.npy", npy_bytes("(1,)", "<i8", struct.pack("<q", 4)))
    with pytest.raises(ValueError, match="features"):
        gsr.load_dataset(path)


def test_arrays_too_large_for_memory_are_refused_before_allocating():
    # A zero-stride view declares 2^40 rows over 12 bytes: the run would need
    # terabytes, which is an error naming the size, not an aborted interpreter.
    frames = 1 << 40
    view = np.broadcast_to(np.zeros((1, 3), np.float32), (frames, 3))
    for run in (gsr.compute_weights, gsr.rank_demos):
        with pytest.raises(ValueError, match=f"{frames} frames x 3 columns need"):
            run(view, np.array([frames // 2, frames]))
    # The interpreter is alive and gsr still works.
    w, _ = gsr.compute_weights(np.zeros((4, 2)), [2, 4])
    assert len(w) == 4


def test_feature_building_errors_are_value_errors(tmp_path):
    # Class 3: a key whose width differs between demos (a panic before).
    path = tmp_path / "widths.hdf5"
    with h5py.File(path, "w") as f:
        for i, width in enumerate([3, 2]):
            g = f.create_group(f"data/demo_{i}")
            g.create_dataset("actions", data=np.zeros((5, 2)))
            g.create_dataset("obs/pos", data=np.ones((5, width)))
    with pytest.raises(ValueError, match="pos"):
        gsr.load_dataset(path)
    with pytest.raises(ValueError, match="pos"):
        gsr.train(gsr.TrainJob(path, steps=5), tmp_path / "ckpt", progress=False)
    assert not (tmp_path / "ckpt").exists()


def test_checkpoints_that_do_not_fit_are_refused_by_name(checkpoint, tmp_path):
    # Class 4: short normalisers, no task recorded, the other built-in task.
    short = tmp_path / "short"
    shutil.copytree(checkpoint, short)
    cfg = json.loads((short / "config.json").read_text())
    cfg["obs_norm"]["lo"] = [0.0]
    (short / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="obs_norm"):
        gsr.Policy.load(short)
    anonymous = tmp_path / "anonymous"
    shutil.copytree(checkpoint, anonymous)
    cfg = json.loads((anonymous / "config.json").read_text())
    cfg["task"] = None
    (anonymous / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="no built-in task"):
        gsr.evaluate(anonymous, rollouts=1)
    with pytest.raises(ValueError, match="cannot act in pick-place"):
        gsr.evaluate(checkpoint, task="pick-place", rollouts=1)
    policy = gsr.Policy.load(checkpoint)
    with pytest.raises(ValueError):
        policy.act(np.full(policy.obs_dim, np.nan))


def test_nan_observations_and_success_encodings(tmp_path):
    # Class 5: NaN is reported under the default z-score; success attributes
    # stored as integers or strings count, unknown encodings are refused.
    def write(path, success, nan=False):
        with h5py.File(path, "w") as f:
            for i, s in enumerate(success):
                g = f.create_group(f"data/demo_{i}")
                g.create_dataset("actions", data=np.zeros((4, 2)))
                x = np.arange(12.0).reshape(4, 3) + i
                if nan and i == 1:
                    x[2, 1] = np.nan
                g.create_dataset("obs/pos", data=x)
                g.attrs["success"] = s

    write(tmp_path / "nan.hdf5", [True, True], nan=True)
    with pytest.raises(ValueError, match="pos"):
        gsr.load_dataset(tmp_path / "nan.hdf5")
    write(tmp_path / "enc.hdf5", [np.int64(0), "False", "true", np.float64(1.0)])
    assert list(gsr.load_dataset(tmp_path / "enc.hdf5")["success"]) == [False, False, True, True]
    write(tmp_path / "odd.hdf5", ["maybe", True])
    with pytest.raises(ValueError, match="success"):
        gsr.load_dataset(tmp_path / "odd.hdf5")
    with pytest.raises(ValueError, match="learning rate"):
        gsr.TrainJob(tmp_path / "enc.hdf5", lr=float("nan"))


def test_a_failed_write_leaves_nothing(tmp_path):
    # Class 6: a parquet sidecar whose frame identities do not fit writes no file.
    x = np.random.default_rng(0).normal(size=(10, 2))
    w, report = gsr.compute_weights(x, [5, 10])
    target = tmp_path / "w.parquet"
    with pytest.raises(ValueError):
        gsr.write_weights(target, w[:-1], episode_ends=[5, 10], report=report)
    with pytest.raises(ValueError):
        gsr.write_weights(tmp_path / "missing" / "w.npy", w)
    assert sorted(os.listdir(tmp_path)) == []


def test_ctrl_c_stops_a_training_within_a_second(maze, tmp_path):
    # Class 8: the training loop looks for the interrupt between steps.
    # A background job of a non-interactive shell starts with SIGINT
    # ignored, and Python then raises nothing on it: act as a terminal does.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        out = tmp_path / "ckpt"
        timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
        t0 = time.perf_counter()
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            gsr.train(gsr.TrainJob(maze, steps=1_000_000), out, progress=False)
        waited = time.perf_counter() - t0
        timer.join()
        assert waited < 1.0 + 1.0, f"the interrupt took {waited - 1.0:.2f} s to act"
        assert not out.exists()
    finally:
        signal.signal(signal.SIGINT, previous)