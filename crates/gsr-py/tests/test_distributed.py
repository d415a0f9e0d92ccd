"""gsr.distributed on a local Ray cluster: `ray start --head` with two worker
CPUs, started by the tests and stopped after them. The weights must be
bit-identical to the single-machine run, also when a worker dies mid-run.
"""

import subprocess
import sys

import numpy as np
import pytest

import gsr
import gsr.distributed as gd

from test_gsr import cli, walks

@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local cluster whose first task kills its own worker once."""
    marker = tmp_path_factory.mktemp("ray") / "crashed-once"
    with gd.local_cluster(2, env={gd.CRASH_ONCE_ENV: str(marker)}) as address:
        yield address, marker


def test_a_worker_killed_mid_run_is_retried_and_the_weights_stay_exact(cluster):
    address, marker = cluster
    x, ends = walks(frames=6000, episodes=40, dim=6, seed=3)
    fresh, fresh_report = gsr.compute_weights(x, ends)
    w, report = gd.compute_weights(x, ends, address=address, blocks=4)
    assert marker.exists(), "the first task must have killed its worker"
    np.testing.assert_array_equal(w, fresh)
    dist = report["distributed"]
    assert dist["blocks"] == 4 and dist["tasks"] == 10
    assert len(dist["task_seconds"]) == 10 and dist["cluster_cpus"] == 2
    assert report["augmented_edges"] == fresh_report["augmented_edges"]
    # The overflowing edge balls were rescanned by tasks too.
    assert fresh_report["edge_rescanned"] > 0
    assert dist["edge_rescan_rows"] == fresh_report["edge_rescanned"]
    assert len(dist["edge_task_seconds"]) == 10


def test_every_setting_matches_the_single_machine_run(cluster, tmp_path):
    address, _ = cluster
    x, ends = walks(frames=3000, episodes=20, dim=4, seed=4)
    success = [e % 7 != 3 for e in range(len(ends))]
    for blocks, kw in [
        (1, {}),
        (3, dict(stride=2, alpha="auto", beta1=1.0, beta2=4.0)),
        (None, dict(neighbors=8, tol_neighbors=12, max_aug_degree=5)),
    ]:
        for features in (x, x.astype(np.float32)):
            want, _ = gsr.compute_weights(features, ends, success, normalize="mean1", **kw)
            got, _ = gd.compute_weights(
                features, ends, success, address=address, blocks=blocks, normalize="mean1", **kw
            )
            np.testing.assert_array_equal(got, want, err_msg=f"{blocks} {kw} {features.dtype}")
    # A distributed search saved is continued on one machine.
    cut = ends[14]
    state = tmp_path / "search.npz"
    gd.compute_weights(x[:cut], ends[:15], address=address, save_search=state)
    w, report = gsr.compute_weights(x, ends, update_search=state)
    np.testing.assert_array_equal(w, gsr.compute_weights(x, ends)[0])
    assert report["reused_vertices"] > 0
    with pytest.raises(TypeError, match="unknown GSR parameter"):
        gd.compute_weights(x, ends, address=address, beta3=1.0)
    with pytest.raises(ValueError, match="exact"):
        gd.compute_weights(x, ends, address=address, knn="approx")
    with pytest.raises(ValueError, match="episode_ends"):
        gd.compute_weights(x, ends[:-1], address=address)


def test_the_module_command_writes_the_weights_gsr_weight_writes(cluster, tmp_path):
    address, _ = cluster
    x, ends = walks(frames=2000, episodes=12, dim=5, seed=5)
    path = tmp_path / "walks.npz"
    np.savez(path, features=x, episode_ends=ends)
    cli("weight", path, "--out", tmp_path / "cli.npy", "--beta1", "1.5")
    res = subprocess.run(
        [sys.executable, "-m", "gsr.distributed", path, "--out", tmp_path / "ray.npy",
         "--address", address, "--beta1", "1.5"],
        capture_output=True, text=True,
    )
    assert res.returncode == 0, res.stderr
    assert "tasks over 2 CPUs" in res.stdout, res.stdout
    assert (tmp_path / "ray.npy").read_bytes() == (tmp_path / "cli.npy").read_bytes()


def test_gsr_weight_with_ray_writes_what_a_local_run_writes(cluster, tmp_path):
    address, _ = cluster
    x, ends = walks(frames=2500, episodes=15, dim=4, seed=6)
    success = np.array([e % 5 != 2 for e in range(len(ends))])
    path = tmp_path / "walks.npz"
    np.savez(path, features=x, episode_ends=ends, success=success)
    settings = ["--stride", "2", "--alpha", "auto", "--beta2", "4", "--normalize", "mean1"]
    out = tmp_path / "out"
    out.mkdir()
    cli("weight", path, "--out", out / "local.npy", "--save-search", out / "local-search.npz", *settings)
    res = cli("weight", path, "--out", out / "ray.npy", "--save-search", out / "ray-search.npz",
              "--ray", address, "--ray-python", sys.executable, "--ray-blocks", "3", *settings)
    assert f"Ray cluster at {address}" in res.stdout, res.stdout
    assert "6 tasks over 2 CPUs" in res.stderr, res.stderr
    assert (out / "ray.npy").read_bytes() == (out / "local.npy").read_bytes()
    # The search it saves continues as the local one does.
    assert (out / "ray-search.npz").read_bytes() == (out / "local-search.npz").read_bytes()
    # The temporary features and search beside the output are gone.
    assert sorted(p.name for p in out.iterdir()) == ["local-search.npz", "local.npy", "ray-search.npz", "ray.npy"]
    # A Python without the module fails in one message and writes nothing.
    res = cli("weight", path, "--out", out / "none.npy", "--ray", address,
              "--ray-python", tmp_path / "no-python", check=False)
    assert res.returncode == 1 and "--ray-python names a Python" in res.stderr, res.stderr
    assert not (out / "none.npy").exists()
