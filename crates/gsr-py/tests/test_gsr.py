"""Tests of the gsr Python module against the gsr command line.

Run by scripts/test after `maturin develop`; GSR_BIN names the gsr binary
(default: the shared build directory's release binary).
"""

import json
import os
import subprocess
import threading
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

import gsr

GSR_BIN = os.environ.get("GSR_BIN", "target/release/gsr")


def cli(*args, check=True):
    res = subprocess.run([GSR_BIN, *map(str, args)], capture_output=True, text=True)
    if check:
        assert res.returncode == 0, res.stderr
    return res


def walks(frames=1200, episodes=6, dim=5, seed=0):
    """Random walks of different speeds towards a common goal region."""
    rng = np.random.default_rng(seed)
    ends = np.linspace(0, frames, episodes + 1).astype(np.int64)[1:]
    x = np.empty((frames, dim))
    start = 0
    for e, end in enumerate(ends):
        n = end - start
        speed = 0.5 + e % 3
        t = np.linspace(0, 1, n)[:, None] ** (1 / speed)
        x[start:end] = t + 0.05 * rng.normal(size=(n, dim)).cumsum(0) / np.sqrt(n)
        start = end
    return x, ends


@pytest.fixture(scope="module")
def npz(tmp_path_factory):
    x, ends = walks()
    path = tmp_path_factory.mktemp("npz") / "walks.npz"
    np.savez(path, features=x, episode_ends=ends)
    return path, x, ends


@pytest.fixture(scope="module")
def maze(tmp_path_factory):
    d = tmp_path_factory.mktemp("maze")
    path = d / "maze.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=5,worse=5", "--out", path)
    return path


def test_weights_equal_the_command_line(npz, tmp_path):
    path, x, ends = npz
    out = tmp_path / "w.npy"
    cli("weight", path, "--out", out, "--beta1", "1.5")
    w, report = gsr.compute_weights(x, ends, beta1=1.5)
    assert w.dtype == np.float32 and w.shape == (len(x),)
    np.testing.assert_array_equal(w, np.load(out))
    assert report["frames"] == len(x) and report["episodes"] == len(ends)
    assert report["vertices"] > 0 and "seconds" in report


def test_hindsight_equals_the_command_line_and_is_checked(maze, tmp_path):
    """hindsight= is `gsr weight --hindsight`; the default is
    default_params()'s; 0 (the definition's value) gives other weights; out
    of [0, 1] it is refused by name."""
    data = gsr.load_dataset(maze)
    x, ends = data["features"], data["episode_ends"]
    out = tmp_path / "w.npy"
    cli("weight", maze, "--hindsight", "0", "--out", out)
    w, _ = gsr.compute_weights(x, ends, hindsight=0.0)
    np.testing.assert_array_equal(w, np.load(out))
    default = gsr.default_params()["hindsight"]
    assert default == 0.5
    plain, _ = gsr.compute_weights(x, ends)
    np.testing.assert_array_equal(gsr.compute_weights(x, ends, hindsight=default)[0], plain)
    assert not np.array_equal(w, plain)
    with pytest.raises(ValueError, match="hindsight"):
        gsr.compute_weights(x, ends, hindsight=1.5)


def test_auto_share_equals_the_command_line_and_is_checked(maze, tmp_path):
    """auto_share= is `gsr weight --auto-share`: the report's target, the
    command line's weights; a fixed beta2 or a share out of (0, 1] is refused
    by name, in compute_weights and in rank_demos alike."""
    data = gsr.load_dataset(maze)
    x, ends = data["features"], data["episode_ends"]
    out = tmp_path / "w.npy"
    cli("weight", maze, "--auto-share", "0.3", "--out", out)
    w, report = gsr.compute_weights(x, ends, auto_share=0.3)
    np.testing.assert_array_equal(w, np.load(out))
    assert report["beta2_choice"]["target"] == 0.3
    plain, plain_report = gsr.compute_weights(x, ends)
    assert plain_report["beta2_choice"]["target"] == 0.4 and report["beta2"] > plain_report["beta2"]
    for call in (gsr.compute_weights, gsr.rank_demos):
        for kwargs in ({"auto_share": 0.3, "beta2": 1.0}, {"auto_share": 0.0}, {"auto_share": 1.5}):
            with pytest.raises(ValueError, match="auto_share"):
                call(x, ends, **kwargs)


def test_still_equals_the_command_line_and_zeroes_only_still_frames(maze, tmp_path):
    """still= is `gsr weight --still`: the command line's weights; the only
    weights it changes become 0, and they are frames that move less than
    the frame before the next (crates/gsr-core/tests/still.rs checks the
    definition itself); a threshold out of (0, 1] is refused by name."""
    data = gsr.load_dataset(maze)
    x, ends = data["features"], np.asarray(data["episode_ends"])
    out = tmp_path / "w.npy"
    cli("weight", maze, "--still", "1", "--out", out)
    w, report = gsr.compute_weights(x, ends, still=1.0)
    np.testing.assert_array_equal(w, np.load(out))
    plain, plain_report = gsr.compute_weights(x, ends, still=None)
    changed = w != plain
    assert 0 < changed.sum() <= report["still"]["frames"] and "still" not in plain_report
    np.testing.assert_array_equal(w[changed], 0)
    step = np.r_[np.linalg.norm(np.diff(np.asarray(x, float), axis=0), axis=1), np.inf]
    step[ends - 1] = np.inf
    assert np.median(step[changed]) < np.median(step[np.isfinite(step)])
    # "off" is None, as a sidecar's parameters write it; the default is 0.25.
    cli("weight", maze, "--still", "off", "--out", tmp_path / "off.parquet")
    written = gsr.read_weights(tmp_path / "off.parquet")["params"]
    assert written["still"] == "off"
    np.testing.assert_array_equal(gsr.compute_weights(x, ends, **written)[0], plain)
    np.testing.assert_array_equal(gsr.compute_weights(x, ends)[0], gsr.compute_weights(x, ends, still=0.25)[0])
    for call in (gsr.compute_weights, gsr.rank_demos):
        for bad in (0.0, 1.5, "auto"):
            with pytest.raises(ValueError, match="still"):
                call(x, ends, still=bad)


def test_paper_params_are_the_definitions_and_give_its_weights(npz, tmp_path):
    """paper_params() is the definition's setting (alpha 1, beta2 1, failed
    episodes valued, no hindsight, no still frames), the other keys the
    defaults', and its weights are what `gsr weight` gives with the paper's
    flags."""
    paper, default = gsr.paper_params(), gsr.default_params()
    assert (paper["alpha"], paper["beta1"], paper["beta2"]) == (1.0, 2.0, 1.0)
    assert (paper["failed"], paper["hindsight"], paper["still"]) == ("reach", 0.0, None)
    assert default["still"] == 0.25
    ours = ("alpha", "beta2", "failed", "hindsight", "still")
    assert {k: v for k, v in paper.items() if k not in ours} == {
        k: v for k, v in default.items() if k not in ours}
    path, x, ends = npz
    out = tmp_path / "w.npy"
    cli("weight", path, "--out", out, "--alpha", "1", "--beta2", "1", "--failed", "reach", "--hindsight", "0",
        "--still", "off")
    np.testing.assert_array_equal(gsr.compute_weights(x, ends, **paper)[0], np.load(out))


def test_a_weighing_job_gives_the_cli_bytes(maze, tmp_path):
    """gsr.weigh runs the job `gsr weight --print-config` prints, with the
    same outputs as the command line; a dict and a job file alike."""
    (tmp_path / "cli").mkdir()
    flags = [
        "weight", maze, "--alpha", "0.75", "--beta1", "4", "--normalize", "mean1",
        "--out", tmp_path / "cli" / "w.parquet", "--report", tmp_path / "cli" / "r.json",
    ]
    import tomllib

    job_text = cli(*flags, "--print-config").stdout
    cli(*flags)
    job = tomllib.loads(job_text.replace(str(tmp_path / "cli"), str(tmp_path / "py")))
    (tmp_path / "py").mkdir()
    out = gsr.weigh(job, progress=False)
    assert out["params"]["alpha"] == 0.75 and out["params"]["beta1"] == 4.0
    assert out["report"]["vertices"] > 0
    a = pq.read_table(tmp_path / "cli" / "w.parquet")
    b = pq.read_table(tmp_path / "py" / "w.parquet")
    assert a.equals(b)
    reports = [json.loads((tmp_path / run / "r.json").read_text()) for run in ("cli", "py")]
    for r in reports:
        r.pop("seconds")
        r.pop("memory")
    assert reports[0] == reports[1]
    # A job file too; a job that writes nothing is refused before any work.
    path = tmp_path / "job.toml"
    path.write_text(job_text.replace(str(tmp_path / "cli"), str(tmp_path / "file")))
    (tmp_path / "file").mkdir()
    gsr.weigh(str(path), progress=False)
    assert pq.read_table(tmp_path / "file" / "w.parquet").equals(a)
    with pytest.raises(ValueError, match="writes nothing"):
        gsr.weigh({"data": {"path": str(maze)}, "outputs": {}}, progress=False)


def test_a_ranking_job_gives_the_bytes_of_gsr_rank(maze, tmp_path):
    """gsr.weigh with a ranking output writes what `gsr rank` writes (a
    params table names failed, hindsight and still, which old job files
    left out meaning the definition's values; without them it is refused)."""
    cli("rank", maze, "--out", tmp_path / "cli.csv", "--beta1", "4")
    defaults = gsr.default_params()
    job = {
        "data": {"path": str(maze)},
        "params": {"beta1": 4.0, "failed": defaults["failed"], "hindsight": defaults["hindsight"],
                   "still": defaults["still"]},
        "outputs": {"ranking": str(tmp_path / "py.csv")},
    }
    out = gsr.weigh(job, progress=False)
    assert out["report"]["episodes"] > 0
    assert (tmp_path / "py.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    job["params"] = {"beta1": 4.0}
    job["outputs"] = {"ranking": str(tmp_path / "partial.csv")}
    with pytest.raises(ValueError, match="leave out failed, hindsight, still:"):
        gsr.weigh(job, progress=False)
    assert not (tmp_path / "partial.csv").exists()


def test_layouts_and_precisions(npz):
    _, x, ends = npz
    w64, _ = gsr.compute_weights(x, ends)
    np.testing.assert_array_equal(w64, gsr.compute_weights(np.asfortranarray(x), ends)[0])
    x32 = x.astype(np.float32)
    w32, _ = gsr.compute_weights(x32, list(ends))
    np.testing.assert_array_equal(w32, gsr.compute_weights(np.asfortranarray(x32), ends)[0])
    # A strided view (every column of a wider array) is read in place.
    wide = np.zeros((len(x), 2 * x.shape[1]))
    wide[:, ::2] = x
    np.testing.assert_array_equal(w64, gsr.compute_weights(wide[:, ::2], ends)[0])
    np.testing.assert_allclose(w32, w64, atol=1e-4)


def test_options(npz, tmp_path):
    _, x, ends = npz
    w, _ = gsr.compute_weights(x, ends, normalize="mean1")
    assert abs(w.mean() - 1) < 1e-5
    a, _ = gsr.compute_weights(x, ends, threads=1)
    b, _ = gsr.compute_weights(x, ends, threads=2)
    np.testing.assert_array_equal(a, b)
    # beta1 -> inf is BC: every frame 1, or, with the default still frames,
    # every frame that moves 1 and the still ones 0.
    bc, _ = gsr.compute_weights(x, ends, beta1=1e9, still=None)
    np.testing.assert_allclose(bc, 1.0, atol=1e-6)
    bc_moving, report = gsr.compute_weights(x, ends, beta1=1e9)
    still = bc_moving == 0
    assert still.sum() == report["still"]["frames"]
    np.testing.assert_allclose(bc_moving[~still], 1.0, atol=1e-6)
    success = [True] * 5 + [False]
    failed, report = gsr.compute_weights(x, ends, success=success)
    assert report["failed_episodes"] == 1
    path = tmp_path / "failed.npz"
    np.savez(path, features=x, episode_ends=ends, success=np.array(success))
    cli("weight", path, "--out", tmp_path / "f.npy")
    np.testing.assert_array_equal(failed, np.load(tmp_path / "f.npy"))
    assert not np.array_equal(failed, gsr.compute_weights(x, ends)[0])
    # Either edge search gives the same weights; a budget is kept to.
    listed, r_listed = gsr.compute_weights(x, ends, edges="listed")
    layered, r_layered = gsr.compute_weights(x, ends, edges="layered", memory=8.0)
    np.testing.assert_array_equal(listed, layered)
    assert (r_listed["edge_search"], r_layered["edge_search"]) == ("listed", "layered")
    assert r_layered["memory"]["budget_gb"] == 8.0 and r_layered["memory"]["budget_set"]
    assert not gsr.compute_weights(x, ends)[1]["memory"]["budget_set"], "the budget ends with the call"
    with pytest.raises(ValueError, match="more than the 1 kB memory budget"):
        gsr.compute_weights(x, ends, memory=1e-6)
    with pytest.raises(ValueError, match="memory: -1 is not a number of GB above 0"):
        gsr.compute_weights(x, ends, memory=-1)
    with pytest.raises(ValueError, match="edges"):
        gsr.compute_weights(x, ends, edges="sometimes")


def test_float16_features_and_0_1_success_flags_are_taken(npz):
    _, x, ends = npz
    half = x.astype(np.float16)
    np.testing.assert_array_equal(gsr.compute_weights(half, ends)[0],
                                  gsr.compute_weights(half.astype(np.float32), ends)[0])
    flags = [True, False, True, True, True, False]
    want = gsr.compute_weights(x, ends, success=flags)[0]
    for given in ([int(f) for f in flags], np.array(flags), np.array(flags, dtype=np.int8)):
        np.testing.assert_array_equal(gsr.compute_weights(x, ends, success=given)[0], want)
    with pytest.raises(ValueError, match="value 2 at episode 1"):
        gsr.compute_weights(x, ends, success=[1, 2, 1, 1, 1, 1])
    with pytest.raises(TypeError, match="success must be"):
        gsr.compute_weights(x, ends, success=[0.5] * 6)
    with pytest.raises(TypeError, match="float16, float32 or float64"):
        gsr.compute_weights(x.astype(np.int32), ends)


def test_all_failed_episodes_warn_in_python_and_on_the_command_line(npz, tmp_path):
    _, x, ends = npz
    success = [False] * len(ends)
    with pytest.warns(UserWarning, match="every episode is marked failed"):
        w, report = gsr.compute_weights(x, ends, success=success)
    assert report["reachable_vertices"] == 0 and not w.any()
    path = tmp_path / "all_failed.npz"
    np.savez(path, features=x, episode_ends=ends, success=np.array(success))
    res = cli("weight", path, "--out", tmp_path / "w.npy")
    # A warning on standard error; the results on standard output stay as they are.
    assert "every episode is marked failed" in res.stderr
    assert "every episode is marked failed" not in res.stdout
    np.testing.assert_array_equal(np.load(tmp_path / "w.npy"), w)


def test_saved_searches_update_to_a_fresh_run_and_match_the_cli(npz, tmp_path):
    path, x, ends = npz
    cut = ends[3]
    state = tmp_path / "search.npz"
    gsr.compute_weights(x[:cut], ends[:4], save_search=state)
    assert state.exists()
    fresh, _ = gsr.compute_weights(x, ends)
    w, report = gsr.compute_weights(x, ends, update_search=state)
    np.testing.assert_array_equal(w, fresh)
    assert report["reused_vertices"] > 0
    # The command line continues the same file to the same weights.
    cli("weight", path, "--out", tmp_path / "w.npy", "--update-search", state)
    np.testing.assert_array_equal(np.load(tmp_path / "w.npy"), fresh)
    changed = x.copy()
    changed[0] += 1.0
    with pytest.raises(ValueError, match="episode 0 differ"):
        gsr.compute_weights(changed, ends, update_search=state)
    with pytest.raises(ValueError, match="exact"):
        gsr.compute_weights(x, ends, knn="approx", save_search=tmp_path / "s.npz")
    assert not (tmp_path / "s.npz").exists()


def test_a_grown_dataset_keeps_its_normalisation_for_an_update(maze, tmp_path):
    import shutil

    import h5py

    head = tmp_path / "head.hdf5"
    shutil.copy(maze, head)
    with h5py.File(head, "a") as f:
        demos = sorted(f["data"], key=lambda k: int(k.split("_")[1]))
        for name in demos[-2:]:
            del f["data"][name]
    first = gsr.load_dataset(head)
    stats = first["feature_statistics"]
    assert stats["norm"] == "zscore" and len(stats["shift"]) == first["features"].shape[1]
    state = tmp_path / "search.npz"
    gsr.compute_weights(first["features"], first["episode_ends"], save_search=state)
    # The grown file in its own statistics changes the saved episodes' features.
    grown = gsr.load_dataset(maze)
    with pytest.raises(ValueError, match="statistics"):
        gsr.compute_weights(grown["features"], grown["episode_ends"], update_search=state)
    kept = gsr.load_dataset(maze, feature_statistics=stats)
    n = len(first["features"])
    np.testing.assert_array_equal(kept["features"][:n], first["features"])
    w, report = gsr.compute_weights(kept["features"], kept["episode_ends"], update_search=state)
    np.testing.assert_array_equal(w, gsr.compute_weights(kept["features"], kept["episode_ends"])[0])
    assert report["reused_vertices"] > 0
    with pytest.raises(ValueError, match="no 'scale'"):
        gsr.load_dataset(maze, feature_statistics={"norm": "zscore", "shift": [0.0]})


@pytest.mark.parametrize("name", ["alpha", "beta2"])
def test_auto_settings_match_the_command_line(npz, tmp_path, name):
    path, x, ends = npz
    out, report_path = tmp_path / "w.npy", tmp_path / "r.json"
    cli("weight", path, "--out", out, f"--{name}", "auto", "--report", report_path)
    w, report = gsr.compute_weights(x, ends, **{name: "auto"})
    np.testing.assert_array_equal(w, np.load(out))
    choice = f"{name}_choice"
    assert report[choice] == json.loads(report_path.read_text())[choice]
    chosen = report[name]
    assert report[choice][name] == chosen
    np.testing.assert_array_equal(w, gsr.compute_weights(x, ends, **{name: chosen})[0])
    assert choice not in gsr.compute_weights(x, ends, **{name: 1.0})[1]
    with pytest.raises(ValueError, match=f"{name}: .*auto"):
        gsr.compute_weights(x, ends, **{name: "largest"})


def test_errors_are_value_errors_with_the_cli_message(npz, tmp_path):
    _, x, ends = npz
    bad = x.copy()
    bad[17, 2] = np.nan
    path = tmp_path / "bad.npz"
    np.savez(path, features=bad, episode_ends=ends)
    res = cli("weight", path, "--out", tmp_path / "w.npy", check=False)
    assert res.returncode == 1
    with pytest.raises(ValueError) as e:
        gsr.compute_weights(bad, ends)
    assert str(e.value) in res.stderr and "17" in str(e.value)
    with pytest.raises(ValueError, match="beta1"):
        gsr.compute_weights(x, ends, beta1=-1.0)
    with pytest.raises(ValueError, match="ends at"):
        gsr.compute_weights(x, [10, 20])
    with pytest.raises(ValueError, match="threads"):
        gsr.compute_weights(x, ends, threads=0)
    with pytest.raises(TypeError, match="float32 or float64"):
        gsr.compute_weights(x.astype(np.int64), ends)
    with pytest.raises(ValueError, match="normalize"):
        gsr.compute_weights(x, ends, normalize="max")


def test_the_gil_is_released():
    x, ends = walks(frames=40_000, episodes=20, dim=32, seed=1)
    done = threading.Event()
    result = {}

    def work():
        result["w"] = gsr.compute_weights(x, ends)[0]
        done.set()

    ticks = 0
    t0 = time.perf_counter()
    thread = threading.Thread(target=work)
    thread.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    thread.join()
    elapsed = time.perf_counter() - t0
    # While the weights are computed this thread keeps running Python code.
    assert elapsed > 0.05 and ticks > 10, (elapsed, ticks)
    assert result["w"].shape == (len(x),)


def test_load_dataset_and_sidecars_match_the_cli(maze, tmp_path):
    d = gsr.load_dataset(maze, filter_key="worse")
    assert d["features"].shape[0] == d["episode_ends"][-1] == len(d["index"])
    assert len(d["episode_names"]) == len(d["episode_ends"]) == 5
    assert "pos" in d["description"]
    w, report = gsr.compute_weights(d["features"], d["episode_ends"], d["success"])
    side = tmp_path / "cli.parquet"
    cli("weight", maze, "--filter-key", "worse", "--out", side)
    ours = tmp_path / "py.parquet"
    gsr.write_weights(ours, w, d, report=report, params={"beta1": 2.0})
    a, b = pq.read_table(side), pq.read_table(ours)
    for column in ["index", "episode_index", "frame_index", "weight"]:
        np.testing.assert_array_equal(a[column].to_numpy(), b[column].to_numpy())
    meta = pq.ParquetFile(ours).metadata.metadata
    assert json.loads(meta[b"gsr.report"])["frames"] == len(w)
    # The parameters are written whole, as gsr weight writes them.
    assert json.loads(meta[b"gsr.params"]) == {**gsr.default_params(), "beta1": 2.0}
    assert json.loads(meta[b"gsr.params"]) == json.loads(pq.ParquetFile(side).metadata.metadata[b"gsr.params"])
    assert meta[b"gsr.features"] == pq.ParquetFile(side).metadata.metadata[b"gsr.features"]
    with pytest.raises(ValueError, match="params"):
        gsr.write_weights(tmp_path / "x.parquet", w, d, params={"beta1": -1.0})
    # A report is checked, and kept whole with what its writer added.
    gsr.write_weights(ours, w, d, report={**report, "distributed": {"tasks": 3}})
    assert json.loads(pq.ParquetFile(ours).metadata.metadata[b"gsr.report"])["distributed"] == {"tasks": 3}
    with pytest.raises(ValueError, match="report"):
        gsr.write_weights(tmp_path / "x.parquet", w, d, report={"frames": "many"})
    gsr.write_weights(tmp_path / "w.npy", w)
    np.testing.assert_array_equal(np.load(tmp_path / "w.npy"), w)
    with pytest.raises(ValueError, match="identities"):
        gsr.write_weights(tmp_path / "x.parquet", w)
    with pytest.raises(ValueError, match="weights for"):
        gsr.write_weights(tmp_path / "x.parquet", w[:-1], d)
    with pytest.raises(ValueError, match="mask"):
        gsr.load_dataset(maze, filter_key="nope")
    assert not (tmp_path / "x.parquet").exists()


def test_policy_acts_like_gsr_eval(maze, tmp_path):
    ckpt = tmp_path / "ckpt"
    cli("train", maze, "--steps", "30", "--hidden", "32", "--layers", "1",
        "--out", ckpt)
    policy = gsr.Policy.load(ckpt)
    assert policy.obs_keys == ["pos", "vel"] and policy.obs_dim == 4
    assert policy.action_dim == 2 and policy.config["policy"]["net"]["kind"] == "mlp"
    obs = [{"pos": np.array([0.1 * t, 0.2]), "vel": np.zeros(2)} for t in range(10)]

    def run(seed):
        policy.reset(seed)
        return np.stack([policy.act(o) for o in obs])

    first = run(0)
    assert first.shape == (10, 2) and first.dtype == np.float32
    np.testing.assert_array_equal(first, run(0))
    flat = [np.concatenate([o["pos"], o["vel"]]) for o in obs]
    policy.reset(0)
    np.testing.assert_array_equal(first, np.stack([policy.act(f) for f in flat]))
    # Actions come in chunks: 4 of each 8-action prediction are executed, so
    # the same observation gives the next planned action, not a repeat.
    policy.reset(0)
    same = np.stack([policy.act(obs[0]) for _ in range(4)])
    assert not np.all(same == same[0])
    with pytest.raises(ValueError, match="no key 'vel'"):
        policy.act({"pos": np.zeros(2)})
    with pytest.raises(ValueError, match="takes 4"):
        policy.act(np.zeros(3))
    with pytest.raises(ValueError, match="config.json"):
        gsr.Policy.load(tmp_path)


def test_any_policy_scores_in_the_python_envs_as_gsr_eval(maze, tmp_path):
    import gsr.envs

    ckpt = tmp_path / "ckpt"
    cli("train", maze, "--steps", "2000", "--out", ckpt)
    policy = gsr.Policy.load(ckpt)
    ours = gsr.envs.evaluate(policy, "maze", rollouts=6, seed=3, dataset=maze)
    theirs = gsr.evaluate(ckpt, rollouts=6, seed=3, dataset=maze)
    assert ours == theirs
    assert ours["success_rate"] > 0 and ours["normalised_proficiency"] is not None, ours
    assert ours["rollouts"] == 6 and ours["reference_tts"] is not None
    # A plain callable: standing still never reaches the goal.
    still = gsr.envs.evaluate(lambda obs: np.zeros(2), "maze", rollouts=2)
    assert still["success_rate"] == 0.0 and still["time_to_success"] is None
    env = gsr.TaskEnv("pick-place", image_size=16, cameras=["agentview", "eye_in_hand"])
    obs = env.reset(7)
    assert obs["agentview_image"].shape == (16, 16, 3) and obs["agentview_image"].dtype == np.uint8
    assert env.image_keys == ["agentview_image", "robot0_eye_in_hand_image"]
    again = gsr.TaskEnv("pick-place").reset(7)
    for key, value in again.items():
        np.testing.assert_array_equal(value, obs[key])
    with pytest.raises(ValueError, match="takes"):
        env.step(np.zeros(env.action_dim + 1))
    with pytest.raises(ValueError, match="not maze or pick-place"):
        gsr.TaskEnv("lift")
    with pytest.raises(ValueError, match="image_size"):
        gsr.TaskEnv("maze", cameras=["agentview"])
    with pytest.raises(ValueError, match="one of each"):
        gsr.score_rollouts("maze", [True], [3, 4])


def test_the_tasks_are_gymnasium_environments():
    gymnasium = pytest.importorskip("gymnasium")
    import gsr.envs
    from gymnasium.utils.env_checker import check_env

    gsr.envs.register()
    gsr.envs.register()  # again: a no-op
    for env_id in gsr.envs.TASKS:
        env = gymnasium.make(env_id, image_size=16, render_mode="rgb_array")
        check_env(env.unwrapped, skip_render_check=False)
        obs, info = env.reset(seed=gsr.eval_seeds(1)[0])
        assert not info["is_success"] and env.observation_space.contains(obs)
        assert env.render().shape == (84, 84, 3)
        steps, done = 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            steps, done = steps + 1, terminated or truncated
        assert steps <= env.unwrapped.horizon and info["is_success"] == terminated


def test_frame_weights_look_up_by_identity_and_refuse_other_recordings(maze, npz, tmp_path):
    from gsr.torch import FrameWeights

    w = tmp_path / "w.parquet"
    cli("weight", maze, "--filter-key", "worse_better20", "--out", w)
    table = pq.read_table(w).to_pydict()
    weight = np.asarray(table["weight"], dtype=np.float32)
    fw = FrameWeights.load(w, maze, filter_key="worse_better20")
    assert len(fw) == len(weight) and fw.params["alpha"] == gsr.default_params()["alpha"]
    data = gsr.load_dataset(maze, filter_key="worse_better20")
    ids = gsr.frame_ids(maze, "worse_better20")
    flat = gsr.load_dataset(npz[0])
    for key in ("index", "episode_index", "frame_index"):
        np.testing.assert_array_equal(ids[key], data[key])
        np.testing.assert_array_equal(gsr.frame_ids(npz[0])[key], flat[key])
    with pytest.raises(ValueError, match="do not apply to .npz"):
        gsr.frame_ids(npz[0], "worse")
    np.testing.assert_array_equal(fw.by_frame(data["episode_index"], data["frame_index"]), weight)
    perm = np.random.default_rng(0).permutation(len(weight))
    np.testing.assert_array_equal(fw.by_index(np.asarray(table["index"])[perm]), weight[perm])
    e, f = int(table["episode_index"][7]), int(table["frame_index"][7])
    assert fw.by_demo(f"demo_{e}", f) == weight[7]
    np.testing.assert_array_equal(fw.by_demo([f"demo_{e}", e], [f, f]), weight[[7, 7]])
    with pytest.raises(ValueError, match="not a robomimic demo name"):
        fw.by_demo("episode_3", 0)
    # The whole file holds demos the weights never saw: named, or a fallback.
    with pytest.raises(KeyError, match="no weight for episode"):
        FrameWeights.load(w, maze)
    loose = FrameWeights.load(w, maze, fallback=-1.0)
    whole = gsr.load_dataset(maze)
    looked = loose.by_frame(whole["episode_index"], whole["frame_index"])
    assert (looked == -1).sum() == len(whole["episode_index"]) - len(weight)
    with pytest.raises(KeyError, match=r"index 999999"):
        fw.by_index([999999])
    other = tmp_path / "other.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=5,worse=5", "--seed", "9", "--out", other)
    with pytest.raises(ValueError, match="another recording"):
        FrameWeights.load(w, other, filter_key="worse_better20")


def test_lerobot_batch_weights_sum_to_the_batch_size(maze, tmp_path):
    from gsr.lerobot import batch_weights
    from gsr.torch import FrameWeights

    w = tmp_path / "w.parquet"
    cli("weight", maze, "--out", w)
    fw = FrameWeights.load(w)
    index = np.asarray(pq.read_table(w).column("index"))[[3, 40, 41, 200, 7]]
    got = batch_weights(fw, index)
    assert got.dtype == np.float32 and abs(got.sum() - 5) < 1e-4
    np.testing.assert_allclose(got, fw.by_index(index) * 5 / fw.by_index(index).sum(), rtol=1e-6)
    zero = FrameWeights({"weight": np.zeros(2, np.float32), "episode_index": [0, 0],
                         "frame_index": [0, 1], "index": [0, 1]})
    np.testing.assert_array_equal(batch_weights(zero, [0, 1]), [1.0, 1.0])


def test_the_lerobot_weighter_gives_the_batch_weights_as_a_tensor(maze, tmp_path):
    torch = pytest.importorskip("torch")
    from gsr.lerobot import GsrWeighter, batch_weights
    from gsr.torch import FrameWeights

    w = tmp_path / "w.parquet"
    cli("weight", maze, "--out", w)
    index = np.asarray(pq.read_table(w).column("index"))[[3, 40, 41, 200, 7]]
    got = batch_weights(FrameWeights.load(w), index)
    weighter = GsrWeighter(w, maze)
    weights, stats = weighter.compute_batch_weights({"index": torch.from_numpy(index)})
    np.testing.assert_allclose(weights.numpy(), got)
    raw = FrameWeights.load(w).by_index(index)
    # The keys LeRobot's update_policy reads from a weighter's stats.
    assert stats == {"raw_mean_weight": pytest.approx(float(raw.mean())),
                     "num_zero_weight": int((raw == 0).sum()), "num_full_weight": int((raw >= 1).sum())}
    assert weighter.get_stats()["batches"] == 1


def test_the_weighted_sampler_draws_frames_as_often_as_their_weight():
    torch = pytest.importorskip("torch")
    from gsr.torch import weighted_loss, weighted_sampler

    w = np.array([0.0, 1.0, 2.0, 5.0])
    draws = list(weighted_sampler(w, 80000, torch.Generator().manual_seed(3)))
    assert draws == list(weighted_sampler(w, 80000, torch.Generator().manual_seed(3)))
    counts = np.bincount(draws, minlength=4)
    expected = 80000 * w / w.sum()
    assert counts[0] == 0
    chi2 = (((counts - expected) ** 2)[1:] / expected[1:]).sum()
    assert chi2 < 13.8  # chi-square, 2 degrees of freedom, p = 0.001
    loss = weighted_loss(torch.tensor([1.0, 2.0, 3.0]), [0.0, 1.0, 3.0])
    assert abs(loss.item() - 11.0 / 4.0) < 1e-6
    with pytest.raises(ValueError, match="not all 0"):
        weighted_sampler([0.0, 0.0])


def test_ctrl_c_interrupts_the_weighting_within_a_second():
    import signal

    # A background job of a non-interactive shell starts with SIGINT
    # ignored, and Python then raises nothing on it: act as a terminal does.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        x, ends = walks(frames=300_000, episodes=30, dim=64, seed=2)
        timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
        t0 = time.perf_counter()
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            gsr.compute_weights(x, ends)
        waited = time.perf_counter() - t0
        timer.join()
        assert waited < 0.5 + 1.0, f"the interrupt took {waited - 0.5:.2f} s to act"
    finally:
        signal.signal(signal.SIGINT, previous)


def test_rank_demos_puts_the_direct_demo_first_and_finds_its_pause():
    # A direct demo along a line and one that stands still at 3 for 20 frames.
    direct = np.arange(11.0)
    hesitant = np.concatenate([np.arange(4.0), np.full(20, 3.0), np.arange(4.0, 11.0)])
    x = np.concatenate([direct, hesitant])[:, None]
    ends = [11, len(x)]
    params = dict(stride=1, tol_neighbors=2, neighbors=2)
    ranks = gsr.rank_demos(x, ends, **params)
    assert [r["episode"] for r in ranks] == [0, 1]
    weights, _ = gsr.compute_weights(x, ends, **params)
    assert ranks[0]["mean_weight"] == pytest.approx(float(weights[:11].mean()), rel=1e-6)
    assert ranks[0]["lag_share"] == 0.0 and ranks[0]["stalls"] == []
    assert ranks[1]["own_steps"] == 30 and ranks[1]["start_distance"] == 11
    assert ranks[1]["stalls"] == [[3, 22]]
    with pytest.raises(ValueError, match="episode"):
        gsr.rank_demos(x, [11, len(x) + 5])


def test_rlds_shards_written_by_the_tfrecord_package_load(tmp_path):
    tfrecord = pytest.importorskip("tfrecord")
    rng = np.random.default_rng(5)
    lengths = [9, 14, 6]
    states, ends = [], np.cumsum(lengths)
    writer = tfrecord.TFRecordWriter(str(tmp_path / "demo-train.tfrecord-00000-of-00001"))
    for e, n in enumerate(lengths):
        state = rng.standard_normal((n, 4)).astype(np.float32)
        states.append(state.astype(np.float64))
        writer.write({
            "steps/observation/state": (state.ravel().tolist(), "float"),
            "steps/action": (rng.standard_normal(n * 2).tolist(), "float"),
            "steps/is_first": ([1] + [0] * (n - 1), "int"),
            "steps/language_instruction": ([b"open the drawer"] * n, "byte"),
            "episode_metadata/success": ([int(e != 1)], "int"),
        })
    writer.close()
    d = gsr.load_dataset(tmp_path, feature_norm="none")
    np.testing.assert_array_equal(d["features"], np.concatenate(states))
    np.testing.assert_array_equal(d["episode_ends"], ends)
    np.testing.assert_array_equal(d["success"], [True, False, True])
    w, _ = gsr.compute_weights(d["features"], d["episode_ends"], d["success"])
    assert w.shape == (ends[-1],)


def test_a_lerobot_columns_keys_come_from_their_names():
    from gsr.lerobot import _key_layout

    names = ["gripper_0", "gripper_1", "gripper_2", "object_vel_0", "object_vel_1", "target_0"]
    assert _key_layout(names) == [("gripper", 3), ("object_vel", 2), ("target", 1)]
    with pytest.raises(ValueError, match="'x' is not named"):
        _key_layout(["x"])
