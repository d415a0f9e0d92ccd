"""Training, evaluation, subsets and results from Python: the same code path
as the command line (the same job gives the same checkpoint bytes), and one
source of the GSR defaults."""

import inspect
import json
import os
import re

import numpy as np
import pytest

import gsr
from test_gsr import cli

STUBS = os.path.join(os.path.dirname(gsr.__file__), "_gsr.pyi")


@pytest.fixture(scope="module")
def maze(tmp_path_factory):
    path = tmp_path_factory.mktemp("maze") / "maze.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=5,worse=5", "--out", path)
    return path


def files(d):
    return {f: open(os.path.join(d, f), "rb").read() for f in ("model.safetensors", "config.json", "train_log.json")}


@pytest.mark.parametrize("weights", ["none", "gsr", "iql", "labels"])
def test_the_same_job_gives_the_same_checkpoint_through_both_doors(maze, tmp_path, weights):
    flags = ["--weights", weights, "--steps", "30", "--seed", "3", "--filter-key", "worse_better20",
             "--iql-steps", "20", "--hidden", "32", "--layers", "1"]
    cli("train", maze, *flags, "--out", tmp_path / "cli")
    # The IQL settings go with IQL weights only (elsewhere they would be dropped).
    iql = {"steps": 20} if weights == "iql" else None
    job = gsr.TrainJob(maze, weights=weights, steps=30, seed=3, filter_key="worse_better20",
                       iql=iql, policy={"net": {"kind": "mlp", "hidden": 32, "layers": 1}})
    out = gsr.train(job, tmp_path / "py", progress=False)
    assert os.path.isdir(out)
    assert files(tmp_path / "cli") == files(tmp_path / "py")
    # The job a checkpoint stores, and the TOML the CLI prints, are this job.
    assert gsr.TrainJob.from_dict(gsr.Policy.load(out).config["job"]) == job
    printed = cli("train", maze, *flags, "--print-config").stdout
    (tmp_path / "job.toml").write_text(printed)
    assert gsr.TrainJob.load(tmp_path / "job.toml") == job
    assert job.to_toml() == printed


def test_jobs_refuse_bad_settings_by_name(maze, tmp_path):
    with pytest.raises(ValueError, match="learning rate"):
        gsr.TrainJob(maze, lr=float("nan"))
    with pytest.raises(ValueError, match="beta3"):
        gsr.TrainJob(maze, weights="gsr", gsr={"beta3": 1.0})
    with pytest.raises(ValueError, match="not none, gsr, iql"):
        gsr.TrainJob(maze, weights="bogus")
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="already exists"):
        gsr.train(gsr.TrainJob(maze, steps=5), tmp_path / "taken", progress=False)
    with pytest.raises(ValueError, match="TrainJob, a dict or a job file"):
        gsr.train(3, tmp_path / "x")


def test_evaluate_scores_as_gsr_eval(maze, tmp_path):
    ckpt = gsr.train(gsr.TrainJob(maze, steps=30), tmp_path / "ckpt", progress=False)
    scores = gsr.evaluate(ckpt, rollouts=4, dataset=maze)
    out = cli("eval", "--checkpoint", ckpt, "--rollouts", "4", maze, "--report", tmp_path / "r.json").stdout
    assert scores["task"] == "maze" and scores["rollouts"] == 4
    assert f"SR {scores['success_rate']:.3f}" in out
    op = gsr.evaluate(operator="better", task="maze", rollouts=3)
    assert op["success_rate"] == 1.0
    with pytest.raises(ValueError, match="cannot act in pick-place"):
        gsr.evaluate(ckpt, task="pick-place", rollouts=2)


def test_policy_actions_stay_in_the_training_range(maze, tmp_path):
    ckpt = gsr.train(gsr.TrainJob(maze, steps=30), tmp_path / "ckpt", progress=False)
    policy = gsr.Policy.load(ckpt)
    norm = policy.config["action_norm"]
    lo, hi = np.array(norm["lo"]), np.array(norm["hi"])
    for t in range(8):
        policy.reset(t)
        a = policy.act({"pos": np.array([1e3 * t, -1e3]), "vel": np.array([50.0, -50.0 * t])})
        assert np.all(a >= lo - 1e-6) and np.all(a <= hi + 1e-6), (a, lo, hi)
    with pytest.raises(ValueError, match="trained on 2"):
        policy.act({"pos": np.zeros(3), "vel": np.zeros(2)})
    with pytest.raises(ValueError, match="not finite"):
        policy.act({"pos": np.array([np.nan, 0.0]), "vel": np.zeros(2)})


def test_subsets_and_results_are_the_shared_ones(tmp_path):
    keys = dict(gsr.subsets(["better"] * 5 + ["worse"] * 2, [True] * 6 + [False]))
    assert keys["worse_better20"] == [0, 5] and keys["failed"] == [6]
    # Count subsets take the first demos of each kind, in dataset order.
    operators = ["worse", "better", "better", "worse", "better"]
    assert gsr.count_subset(operators, 2, 1) == ("worse2_better1", [0, 1, 3])
    assert gsr.count_subset(operators, 0, 2) == ("worse0_better2", [1, 2])
    assert gsr.count_subset(operators, 1, 1, 1, success=[True] * 4 + [False]) == (
        "worse1_better1_failed1", [0, 1, 4])
    with pytest.raises(ValueError, match="3 successful worse demos asked for, the dataset has 2"):
        gsr.count_subset(operators, 3, 1)
    # The waste AUC: wasted frames below useful ones is 1, ties count half.
    assert gsr.waste_auc([0.1, 0.2, 0.9, 1.0], [True, True, False, False]) == 1.0
    assert gsr.waste_auc([0.5, 0.5], [True, False]) == 0.5
    assert gsr.waste_auc([0.5, 0.5], [False, False]) is None
    with pytest.raises(ValueError, match="2 weights for 1 waste flags"):
        gsr.waste_auc([0.5, 0.5], [True])
    run = {"subset": "worse_better20", "method": "BC", "seed": 0, "success_rate": 0.5,
           "time_to_success": 100.0, "normalised_proficiency": 0.25, "rollouts": 10}
    results = {"schema": gsr.RESULTS_SCHEMA, "task": "can", "policy": "mlp",
               "reference_tts": {"worse": 300.0, "better": 100.0}, "runs": [run, {**run, "seed": 1}]}
    gsr.write_results(tmp_path / "results.json", results)
    cli("plot-results", tmp_path / "results.json")
    assert (tmp_path / "results-worse_better20.png").exists()
    assert gsr.plot_results(tmp_path / "results.json") == [tmp_path / "results-worse_better20.png"]
    # n, mean ± sample std, the Wilson interval over the 20 rollouts, NP.
    assert "| BC | 2 | 0.50 ± 0.00 | [0.30, 0.70] | 0.25 ± 0.00 |" in gsr.results_table(results, "worse_better20")
    # The file carries where it came from.
    written = json.load(open(tmp_path / "results.json"))
    assert set(written["provenance"]) == {"build", "date", "cpu", "threads", "command", "datasets"}
    assert written["provenance"]["build"]["version"] == gsr.__version__
    with pytest.raises(ValueError, match="success_rate"):
        gsr.write_results(tmp_path / "bad.json", {**results, "runs": [{**run, "success_rate": 2.0}]})
    with pytest.raises(ValueError, match="gsr-results/1"):
        gsr.write_results(tmp_path / "bad.json", {"task": "can", "runs": []})
    assert not (tmp_path / "bad.json").exists()


def test_the_gsr_defaults_have_one_source():
    defaults = gsr.default_params()
    signature = inspect.signature(gsr.compute_weights).parameters
    stubs = open(STUBS).read()
    block = stubs[stubs.index("def compute_weights("):stubs.index("def load_dataset(")]
    for name, value in defaults.items():
        assert signature[name].default == value, name
        shown = "None" if value is None else repr(value)
        assert re.search(rf"\b{name}: [^=]+= {re.escape(shown)},", block), f"{name} in _gsr.pyi"


def test_embed_keeps_its_embeddings_in_the_command_lines_cache(tmp_path):
    path = tmp_path / "img.hdf5"
    cache = tmp_path / "cache"
    cli("gen", "--task", "maze", "--operators", "better=2,worse=1", "--images", "16", "--out", path)
    first = gsr.embed(path, tcn_steps=10, progress=False, cache_dir=cache)
    (entry,) = cache.glob("*.npz")
    # The self-trained encoder's network lies beside its embeddings.
    assert {f.name for f in cache.iterdir()} == {entry.name, entry.stem + ".encoder-0.safetensors"}
    # Read back, not made again: the stage timings are the stored ones.
    again = gsr.embed(path, tcn_steps=10, progress=False, cache_dir=cache)
    assert again["provenance"] == first["provenance"]
    np.testing.assert_array_equal(again["features"], first["features"])
    # The command line reads the same entry (it says so).
    res = cli("embed", path, "--tcn-steps", "10", "--embed-cache", cache, "--out", tmp_path / "e.npz")
    assert "embeddings read from the cache" in res.stdout + res.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "e.npz")["features"], first["features"])
    # Other settings are another entry; cache=False keeps nothing.
    gsr.embed(path, tcn_steps=11, progress=False, cache_dir=cache)
    assert len(list(cache.glob("*.npz"))) == 2
    fresh = gsr.embed(path, tcn_steps=10, progress=False, cache=False, cache_dir=cache)
    assert fresh["provenance"]["seconds"] != first["provenance"]["seconds"]
    assert len(list(cache.glob("*.npz"))) == 2
    assert entry.exists()


def test_embed_equals_the_command_line(tmp_path):
    import json

    path = tmp_path / "img.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=2,worse=2", "--images", "16", "--out", path)
    cli("embed", path, "--tcn-steps", "20", "--no-embed-cache", "--out", tmp_path / "cli.npz")
    d = gsr.embed(path, tcn_steps=20, progress=False, cache=False, out=tmp_path / "py.npz")
    c = np.load(tmp_path / "cli.npz")
    np.testing.assert_array_equal(c["features"], d["features"])
    np.testing.assert_array_equal(c["episode_ends"], d["episode_ends"])
    assert d["provenance"]["encoder"]["kind"] == "tcn"
    assert json.loads(bytes(c["provenance"]).decode())["frames"] == d["features"].shape[0]
    # The npz is a feature file for the weights, with the dataset's episode numbers.
    w, _ = gsr.compute_weights(d["features"], d["episode_ends"], d["success"])
    assert len(w) == d["features"].shape[0]
    assert list(d["episode_index"]) == [0, 1, 2, 3]
    # Appended keys: normalised the same way on both sides, and scaled to the
    # embedding's spread.
    cli("embed", path, "--tcn-steps", "20", "--no-embed-cache", "--obs-keys", "pos",
        "--feature-norm", "minmax", "--out", tmp_path / "cli_pos.npz")
    p = gsr.embed(path, tcn_steps=20, progress=False, cache=False, obs_keys=["pos"], feature_norm="minmax")
    np.testing.assert_array_equal(np.load(tmp_path / "cli_pos.npz")["features"], p["features"])
    np.testing.assert_array_equal(p["features"][:, :-2], d["features"])
    appended = p["features"][:, -2:]
    assert appended.min() == 0.0 and abs(appended.max() - p["provenance"]["obs_scale"]) < 1e-6
    with pytest.raises(ValueError, match="feature_norm"):
        gsr.embed(path, obs_keys=["pos"], feature_norm="unit", progress=False)
    with pytest.raises(ValueError, match="not an image key"):
        gsr.embed(path, image_keys=["pos"], progress=False)
    with pytest.raises(ValueError, match="resnet18=PATH"):
        gsr.embed(path, encoder="resnet18", progress=False)


def test_image_policies_act_on_frames_as_gsr_eval_scores_them(tmp_path):
    import h5py

    data = tmp_path / "maze16.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=2,worse=2", "--images", "16", "--out", data)
    vision = {"backbone": {"kind": "patches", "patch": 2, "channels": [8, 8]},
              "keypoints": 4, "feature_dim": 8}
    job = gsr.TrainJob(data, obs_keys=["vel"], image_keys=["agentview_image"], steps=10,
                       batch_size=8, policy={"net": {"kind": "mlp", "hidden": 16}, "vision": vision})
    ckpt = gsr.train(job, tmp_path / "ckpt", progress=False)
    policy = gsr.Policy.load(ckpt)
    assert policy.image_keys == ["agentview_image"] and policy.obs_keys == ["vel"]
    assert policy.config["policy"]["vision"]["crop"] == [14, 14]
    with h5py.File(data) as f:
        frames = f["data/demo_0/obs/agentview_image"][:12]
        vel = f["data/demo_0/obs/vel"][:12]

    def run():
        policy.reset(3)
        return np.stack([policy.act({"vel": v, "agentview_image": im}) for v, im in zip(vel, frames)])

    first = run()
    assert first.shape == (12, 2)
    np.testing.assert_array_equal(first, run())
    with pytest.raises(ValueError, match="no image 'agentview_image'"):
        policy.act({"vel": vel[0]})
    with pytest.raises(ValueError, match="give the observation as a dict"):
        policy.act(vel[0])
    with pytest.raises(ValueError, match="image 'agentview_image' must be a uint8 array"):
        policy.act({"vel": vel[0], "agentview_image": frames[0].astype(np.float32)})
    with pytest.raises(ValueError, match="is 8x16x3, the policy was trained on 16x16x3"):
        policy.act({"vel": vel[0], "agentview_image": frames[0][:8]})
    scores = gsr.evaluate(ckpt, rollouts=3)
    out = cli("eval", "--checkpoint", ckpt, "--rollouts", "3").stdout
    assert f"SR {scores['success_rate']:.3f}" in out


def test_frozen_encoder_policies_train_from_python_and_act_on_frames(tmp_path):
    import h5py

    data = tmp_path / "maze16.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=2,worse=2", "--images", "16", "--out", data)
    job = gsr.TrainJob(data, obs_keys=["vel"], image_keys=["agentview_image"], policy_encoder="tcn",
                       steps=10, batch_size=8, policy={"net": {"kind": "mlp", "hidden": 16}})
    spec = job.to_dict()
    assert spec["data"]["frozen_encoder"]["kind"] == "tcn"
    assert spec["policy"].get("vision") is None
    spec["data"]["frozen_encoder"]["train"]["steps"] = 20
    ckpt = gsr.train(gsr.TrainJob.from_dict(spec), tmp_path / "ckpt", progress=False)
    policy = gsr.Policy.load(ckpt)
    assert policy.image_keys == ["agentview_image"] and policy.obs_keys == ["vel"]
    assert policy.config["frozen"][0]["encoder"]["kind"] == "tcn"
    with h5py.File(data) as f:
        frames = f["data/demo_0/obs/agentview_image"][:12]
        vel = f["data/demo_0/obs/vel"][:12]

    def run(images):
        policy.reset(3)
        return np.stack([policy.act({"vel": v, "agentview_image": im}) for v, im in zip(vel, images)])

    first = run(frames)
    np.testing.assert_array_equal(first, run(frames))
    assert not np.array_equal(first, run(255 - frames)), "the actions depend on the frames"
    with pytest.raises(ValueError, match="encoder 'vgg' is not"):
        gsr.TrainJob(data, image_keys=["agentview_image"], policy_encoder="vgg")
    with pytest.raises(ValueError, match="needs the cameras to embed"):
        gsr.TrainJob(data, policy_encoder="tcn")
    scores = gsr.evaluate(ckpt, rollouts=3)
    out = cli("eval", "--checkpoint", ckpt, "--rollouts", "3").stdout
    assert f"SR {scores['success_rate']:.3f}" in out


def test_normalised_proficiency_is_the_one_gsr_eval_scores():
    # As quick as the better operator: 1; as slow as the worse: 0; quicker: above 1.
    assert gsr.normalised_proficiency(200.0, 700.0, 200.0) == 1.0
    assert gsr.normalised_proficiency(700.0, 700.0, 200.0) == 0.0
    assert gsr.normalised_proficiency(450.0, 700.0, 200.0) == 0.5
    assert gsr.normalised_proficiency(100.0, 700.0, 200.0) == 1.2
    # No success, or operators that cannot be told apart: no NP.
    assert gsr.normalised_proficiency(None, 700.0, 200.0) is None
    assert gsr.normalised_proficiency(300.0, 300.0, 300.0) is None
