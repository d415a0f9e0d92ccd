"""gsr.run_protocol: the Table I protocol of `gsr demo` from Python, scored
on a built-in task or by a Python callable (another simulator)."""

import json

import pytest

import gsr
from test_gsr import cli


@pytest.fixture(scope="module")
def maze(tmp_path_factory):
    path = tmp_path_factory.mktemp("maze") / "maze.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=5,worse=5", "--out", path)
    return path


SMALL = {"net": {"kind": "mlp", "hidden": 32, "layers": 1}}


def methods(maze, **gsr_settings):
    job = dict(filter_key="worse_better20", steps=20, policy=SMALL)
    return {"BC": gsr.TrainJob(maze, **job),
            "GSR": gsr.TrainJob(maze, weights="gsr", gsr=gsr_settings or None, **job)}


def test_each_run_is_the_job_trained_and_scored_alone(maze, tmp_path):
    results = gsr.run_protocol(methods(maze), seeds=[0, 3], rollouts=4, reference="dataset",
                               out=tmp_path / "p", progress=False)
    assert results["task"] == "maze" and results["schema"] == gsr.RESULTS_SCHEMA
    assert [(r["method"], r["seed"]) for r in results["runs"]] == [("BC", 0), ("BC", 3), ("GSR", 0), ("GSR", 3)]
    assert results["provenance"]["datasets"], "the protocol fingerprints what it trained on"
    for run, (name, job) in zip(results["runs"], [(m, j) for m, j in methods(maze).items() for _ in (0, 3)]):
        alone = job.to_dict()
        alone["train"]["seed"] = run["seed"]
        ckpt = gsr.train(gsr.TrainJob.from_dict(alone), tmp_path / f"{name}-{run['seed']}", progress=False)
        scores = gsr.evaluate(ckpt, rollouts=4, dataset=maze)
        assert run["success_rate"] == scores["success_rate"], (name, run)
        assert run["normalised_proficiency"] == scores["normalised_proficiency"], (name, run)
        saved = tmp_path / "p" / run["checkpoint"]
        assert (saved / "model.safetensors").read_bytes() == (ckpt / "model.safetensors").read_bytes()
    # The results dict is the shared schema: written, tabled and plotted as gsr demo's.
    gsr.write_results(tmp_path / "results.json", results)
    assert "| GSR |" in gsr.results_table(results, "worse_better20")


def test_a_python_evaluator_scores_each_saved_checkpoint(maze, tmp_path):
    seen = []

    def evaluate(checkpoint):
        seen.append(checkpoint)
        assert gsr.Policy.load(checkpoint).config["job"]["data"]["filter_key"] == "worse_better20"
        return [(True, 40), (False, 100), (True, 60), (False, 100)]

    out = tmp_path / "p"
    results = gsr.run_protocol(methods(maze), seeds=2, rollouts=4, task="elsewhere", evaluate=evaluate,
                               reference={"worse": 100.0, "better": 50.0}, out=out, progress=False)
    assert results["task"] == "elsewhere" and len(seen) == 4
    for run in results["runs"]:
        # SR, TTS and NP from the outcomes, NP as gsr eval computes it.
        assert run["success_rate"] == 0.5 and run["time_to_success"] == 50.0
        assert run["normalised_proficiency"] == gsr.normalised_proficiency(50.0, 100.0, 50.0) == 1.0
    # Run again, the protocol reads its recorded runs back: nothing trains or rolls out.
    again = gsr.run_protocol(methods(maze), seeds=2, rollouts=4, task="elsewhere", evaluate=evaluate,
                             reference={"worse": 100.0, "better": 50.0}, out=out, progress=False)
    assert len(seen) == 4 and again["runs"] == results["runs"]
    records = sorted(p.name for p in (out / "runs").iterdir())
    assert records == ["worse_better20-bc-0.json", "worse_better20-bc-1.json",
                       "worse_better20-gsr-0.json", "worse_better20-gsr-1.json"]
    assert json.loads((out / "runs" / records[0]).read_text())["result"]["rollouts"] == 4


class Broken(Exception):
    pass


def test_the_evaluators_mistakes_and_bad_settings_are_named(maze, tmp_path):
    def broken(checkpoint):
        raise Broken("the simulator fell over")

    with pytest.raises(Broken, match="fell over"):
        gsr.run_protocol(methods(maze), seeds=1, rollouts=2, task="x", evaluate=broken,
                         out=tmp_path / "a", progress=False)
    with pytest.raises(ValueError, match="scored 1 rollouts; the protocol asks for 2"):
        gsr.run_protocol(methods(maze), seeds=1, rollouts=2, task="x", evaluate=lambda c: [(True, 5)],
                         out=tmp_path / "b", progress=False)
    with pytest.raises(ValueError, match="no list of"):
        gsr.run_protocol(methods(maze), seeds=1, rollouts=2, task="x", evaluate=lambda c: 0.5,
                         out=tmp_path / "c", progress=False)
    with pytest.raises(ValueError, match="give out="):
        gsr.run_protocol(methods(maze), seeds=1, task="x", evaluate=lambda c: [], progress=False)
    with pytest.raises(ValueError, match="name the task evaluate= scores"):
        gsr.run_protocol(methods(maze), seeds=1, evaluate=lambda c: [], out=tmp_path / "d", progress=False)
    with pytest.raises(ValueError, match="not a built-in task"):
        gsr.run_protocol(methods(maze), seeds=1, task="can", progress=False)
    other = dict(methods(maze), Slow=gsr.TrainJob(maze, filter_key="worse_better20", steps=40, policy=SMALL))
    with pytest.raises(ValueError, match="'Slow' trains another policy or on other data than 'BC'"):
        gsr.run_protocol(other, seeds=1, progress=False)
    with pytest.raises(ValueError, match="subsets: give the training subsets"):
        gsr.run_protocol({"BC": gsr.TrainJob(maze, steps=5)}, seeds=1, progress=False)
    with pytest.raises(ValueError, match="reference 'operators'"):
        gsr.run_protocol(methods(maze), seeds=1, reference="operators", progress=False)


def test_runs_another_scorer_recorded_are_not_read_back(maze, tmp_path):
    out = tmp_path / "p"
    first = gsr.run_protocol(methods(maze), seeds=1, rollouts=2, out=out, progress=False)
    assert first["task"] == "maze"
    with pytest.raises(ValueError, match="recorded with other settings"):
        gsr.run_protocol(methods(maze), seeds=1, rollouts=2, task="maze", out=out, progress=False,
                         evaluate=lambda checkpoint: [(True, 5), (True, 5)])
