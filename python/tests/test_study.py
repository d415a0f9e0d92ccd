"""The simulator study's bookkeeping: setting names, demo lengths from a
recorded file, the report's table and margins, its figures, and the alpha
an automatic choice settled on, read from the checkpoint."""

import json
import os
import sys

import gsr
import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from gsr_bench import protocol, robomimic_file, study  # noqa: E402
from test_cli_outputs import cli  # noqa: E402
from test_robomimic_file import demo  # noqa: E402


def test_setting_names_and_demo_lengths(tmp_path):
    assert study.setting_name(0.5, 1.0, 1.0) == "GSR b1=0.5"
    assert study.setting_name(2.0, 0.25, "auto") == "GSR b2=0.25 a=auto"
    assert study.setting_name(2.0, 1.0, 1.0) == "GSR"
    named = study.setting_name(2.0, "auto", 0.5, 0.5, None, 0.25)
    assert named == "GSR b2=auto a=0.5 h=0.5 still=0.25"
    assert study.setting_of(named)["still"] == 0.25
    demos = [demo("better", 10, 0), demo("better", 20, 1), demo("worse", 40, 2)]
    path = tmp_path / "demos.hdf5"
    robomimic_file.write(str(path), demos, {"type": "test", "env_name": "none"})
    assert protocol.demo_lengths(str(path)) == {"better": 15.0, "worse": 40.0}


def run(method, seed, sr, np_):
    return {"subset": "worse_better20", "method": method, "seed": seed, "success_rate": sr,
            "time_to_success": 100.0 if sr else None, "normalised_proficiency": np_,
            "rollouts": 50, "train_seconds": 1.0, "checkpoint": "c"}


def test_the_report_names_the_best_setting_and_its_margins(tmp_path):
    default = study.setting_name(2.0, 1.0, 1.0)
    low = study.setting_name(0.5, 1.0, 1.0)
    runs = [run("BC", s, 0.2, 0.1) for s in range(3)]
    runs += [run(default, s, 0.4, 0.3) for s in range(3)]
    runs += [run(low, s, 0.5 + 0.1 * s, None if s == 0 else 0.6) for s in range(3)]
    notes = {"task": "can", "commit": "abc", "date": "today", "seeds": 3, "rollouts": 50,
             "steps": 4000, "seconds": 10, "workers": 2, "demos": "d.hdf5"}
    text = study.report(str(tmp_path), "worse_better20", runs, ["BC", default, low], notes)
    assert "| GSR b1=0.5 | 0.60 ± 0.08 | 0.40 ± 0.28 | 3 |" in text, text
    assert f"**{low}**: SR +0.40 and NP +0.30 over BC; SR +0.20 and NP +0.10 over the defaults." in text
    assert (tmp_path / "results.md").read_text() == text
    # The better-only ceiling, trained beside the mix, is reported apart.
    runs = [dict(r, subset="worse50_better10") for r in runs]
    runs += [dict(run("BC", s, 0.8, 0.9), subset="worse0_better10") for s in range(3)]
    text = study.report(str(tmp_path), "worse50_better10", runs, ["BC", default, low],
                        dict(notes, ceiling=study.ceiling_of("worse50_better10")))
    assert "| BC | 0.20 ± 0.00 | 0.10 ± 0.00 | 3 |" in text, text
    assert "BC on the better demos alone (worse0_better10, 3 seeds): SR 0.80 ± 0.00, NP 0.90 ± 0.00." in text
    with pytest.raises(ValueError, match="count subset worse<W>_better<B> as --filter-key, not worse_better20"):
        study.ceiling_of("worse_better20")


def test_setting_names_read_back_and_the_figures_of_the_paper_are_drawn(tmp_path):
    for b1, b2, a in [(0.5, 1.0, 1.0), (2.0, 0.25, "auto"), (2.0, 1.0, 1.0), (8.0, 4.0, 0.75)]:
        assert study.setting_of(study.setting_name(b1, b2, a)) == {"beta1": b1, "beta2": b2, "alpha": a, "hindsight": 0.0}
    assert study.setting_of("BC") is None and study.setting_of("GSR x=1") is None
    share = study.setting_name(2.0, "auto", 0.5, 0.5, 0.3)
    assert share == "GSR b2=auto share=0.3 a=0.5 h=0.5"
    assert study.setting_of(share) == {"beta1": 2.0, "beta2": "auto", "auto_share": 0.3, "alpha": 0.5,
                                       "hindsight": 0.5}
    hindsight = study.setting_name(2.0, "auto", 0.5, 0.5)
    assert hindsight == "GSR b2=auto a=0.5 h=0.5"
    assert study.setting_of(hindsight) == {"beta1": 2.0, "beta2": "auto", "alpha": 0.5, "hindsight": 0.5}
    runs = [run("BC", s, 0.2, 0.1) for s in range(2)]
    for b1 in (0.5, 2.0, 8.0):
        for b2 in (1.0, 4.0):
            runs += [run(study.setting_name(b1, b2, 1.0), s, 0.1 * b1, 0.1 * b2) for s in range(2)]
    runs += [run(study.setting_name(2.0, 1.0, "auto"), s, 0.5, 0.5) for s in range(2)]
    study.write(str(tmp_path), "can", runs, {"worse": 400, "better": 100}, {})
    # Two beta2 lines of three beta1 points each; the default alpha alone is
    # no line, and the auto setting has no place without the alpha it chose.
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["beta-worse_better20.png"]
    assert (tmp_path / "beta-worse_better20.png").read_bytes()[:4] == b"\x89PNG"
    # With the alpha it chose (which the driver records in the notes) the
    # auto setting is a point of the alpha figure.
    study.write(str(tmp_path), "can", runs, {"worse": 400, "better": 100},
                {"alpha_used": {study.setting_name(2.0, 1.0, "auto"): 1.125}})
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["alpha-worse_better20.png", "beta-worse_better20.png"]
    runs += [run(study.setting_name(2.0, 1.0, 0.5), s, 0.3, 0.3) for s in range(2)]
    study.write(str(tmp_path), "can", runs, {"worse": 400, "better": 100}, {})
    assert (tmp_path / "alpha-worse_better20.png").exists()
    with pytest.raises(ValueError, match="settings of GSR b1=0.5"):
        gsr.plot_study(tmp_path / "results.json", {"GSR b1=0.5": {"beta3": 1.0}})


def test_the_alpha_auto_chose_is_read_from_the_checkpoint(tmp_path):
    data = tmp_path / "maze.hdf5"
    cli("gen", "--task", "maze", "--operators", "better=4,worse=4", "--out", data)
    chosen = {}
    for alpha in ("auto", 1.0):
        job = gsr.TrainJob(str(data), weights="gsr", steps=5, gsr={"alpha": alpha})
        ckpt = tmp_path / f"alpha-{alpha}"
        gsr.train(job, str(ckpt), progress=False)
        chosen[alpha] = study.chosen_alpha(str(ckpt))
    d = gsr.load_dataset(str(data))
    _, report = gsr.compute_weights(d["features"], d["episode_ends"], d["success"], alpha="auto")
    assert chosen == {"auto": report["alpha"], 1.0: None}


def test_the_protocol_trains_on_earlier_demos_and_keeps_each_finished_run(tmp_path):
    import fake_suite

    demos = [demo(op, 30 + 5 * i, i) for i, op in enumerate(["better", "better", "worse", "worse"])]
    path = tmp_path / "demos.hdf5"
    robomimic_file.write(str(path), demos, {"type": "test", "env_name": "none"})
    out = tmp_path / "run"
    p = protocol.parser("test", {"fake": None}, "fake", "worse_better20")
    a = p.parse_args(["--out", str(out), "--demos-from", str(path), "--seeds", "2", "--rollouts", "4",
                      "--steps", "20", "--workers", "1", "--methods", "BC"])
    protocol.run(fake_suite, "fake", a)
    assert not (out / "demos.hdf5").exists(), "the demos are read where they are, not copied"
    with open(out / "results.json") as f:
        results = json.load(f)
    assert [(r["method"], r["seed"]) for r in results["runs"]] == [("BC", 0), ("BC", 1)]
    # Of the evaluation seeds 1,000,000 ... 1,000,003 the even ones succeed in 10 steps.
    assert all(r["success_rate"] == 0.5 and r["time_to_success"] == 10.0 for r in results["runs"])
    assert results["reference_tts"] == {"worse": 42.5, "better": 32.5}
    assert results["notes"]["demos_from"] == str(path)
    assert "2 runs of 2 seeds x 4 rollouts" in (out / "results.md").read_text()


def test_a_study_with_its_ceiling_gives_a_benchmark_row(tmp_path, monkeypatch):
    import fake_suite

    monkeypatch.setattr(fake_suite, "TASKS", {"fake": None}, raising=False)
    monkeypatch.setitem(study.SUITES, "fake", "fake_suite")
    skills = ["better"] * 5 + ["worse"] * 3
    demos = [demo(op, 30 + 5 * i, i) for i, op in enumerate(skills)]
    for d in demos:
        # The worse operator's first 10 steps are waste.
        n = len(d["actions"])
        d["step_labels"] = np.r_[np.full(10, 1), np.zeros(n - 10)] if d["operator"] == "worse" else np.zeros(n)
    path = tmp_path / "demos.hdf5"
    robomimic_file.write(str(path), demos, {"type": "test", "env_name": "none"})
    out = tmp_path / "study"
    monkeypatch.setattr(sys, "argv", [
        "study", "--suite", "fake", "--task", "fake", "--out", str(out), "--demos-from", str(path),
        "--filter-key", "worse3_better1", "--beta1", "2", "--beta2", "1", "--alpha", "0.5",
        "--seeds", "2", "--rollouts", "4", "--steps", "20", "--workers", "1", "--ceiling"])
    study.main()
    with open(out / "results.json") as f:
        results = json.load(f)
    runs = results["runs"]
    assert [(r["subset"], r["method"], r["seed"]) for r in runs] == [
        ("worse3_better1", "BC", 0), ("worse3_better1", "BC", 1),
        ("worse3_better1", "GSR a=0.5", 0), ("worse3_better1", "GSR a=0.5", 1),
        ("worse0_better1", "BC", 0), ("worse0_better1", "BC", 1)]
    assert "BC on the better demos alone (worse0_better1, 2 seeds)" in (out / "results.md").read_text()
    table = cli("results", "benchmark", out / "results.json", "--method", "GSR a=0.5").stdout
    # Half the evaluation seeds succeed for every policy: SR 0.50 everywhere, the ceiling's too.
    assert "| study worse3_better1 | 0.50 | 0.50 | +0.00" in table and "0.50 / " in table, table
    # The waste AUC is the sweep's for the same setting.
    cli("sweep", path, "--filter-key", "worse3_better1", "--alpha", "0.5", "--beta1", "2", "--beta2", "1",
        "--hindsight", "0", "--out", tmp_path / "sweep")
    with open(tmp_path / "sweep" / "sweep.json") as f:
        swept = json.load(f)["runs"][0]["waste_auc"]
    auc = results["notes"]["waste_auc"]["worse3_better1"]["GSR a=0.5"]
    assert auc == pytest.approx(swept, abs=1e-12) and f"| {auc:.2f} |" in table, table
