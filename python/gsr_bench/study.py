"""The paper's hyperparameter study (Figs 7-9) on a real simulator: BC and
GSR-weighted policies for a grid of beta1 x beta2 x alpha, each with the
Table I protocol (3 seeds x 50 rollouts, the same MLP and budget), on one
recorded demo set:

    cd python && python -m gsr_bench.study --task can --out ../results/can-study \\
        [--demos-from ../results/can/demos.hdf5] [--filter-key worse_better20] \\
        [--beta1 0.5,1,2,4,8] [--beta2 0.25,1,4] [--alpha 1] [--ceiling] [--labels] [--resume]

`--alpha` takes numbers and `auto` (gsr's automatic alpha, so the study
shows where it lands). Results go to `results.json` (the shared schema; one
method per setting, named by what differs from the defaults: `GSR b1=0.5`,
`GSR a=auto`, and `GSR` for the paper's settings) through
:func:`gsr.run_protocol`, which records every finished run under `runs/`,
so `--resume` continues a killed study without redoing finished runs; and
to `results.md`: SR and NP per setting, the best setting's margins over BC and
over the defaults (beta1 2, beta2 1, alpha 1); `beta-<subset>.png` and
`alpha-<subset>.png` draw SR and NP against beta1 (one line per beta2) and
against alpha, as the paper's Figs 7-9 and `gsr study` do. With
`--ceiling` and a count subset (`--filter-key worse50_better10`, which new
recordings hold beside the paper's `worse_better20`), BC is also trained on
its better demos alone (`worse0_better10`), so `gsr results benchmark`
prints the ceiling a perfect weighting would reach with the same trainer.
With `--labels`, BC is also trained with the operators' step labels as
weights (method `labels`: every wasted step and failed episode weighs 0), what a perfect
ranking of the recorded waste reaches (`gsr train --weights labels`).
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import itertools
import json
import multiprocessing
import os
import subprocess
import sys
import time

import gsr
import numpy as np

from . import protocol, robomimic_file

#: The suites whose backend the study can drive.
SUITES = {"robosuite": "gsr_bench.robosuite_suite", "metaworld": "gsr_bench.metaworld_suite"}
#: The base of setting names: the paper's settings (its Can task), fixed so
#: that a name in a results file keeps its meaning when gsr's defaults move.
DEFAULTS = {key: gsr.paper_params()[key] for key in ("beta1", "beta2", "alpha", "hindsight")}


def setting_of(method: str) -> dict | None:
    """The GSR parameters of a method that `setting_name` named (`None` for
    BC and other methods)."""
    words = method.split()
    if not words or words[0] != "GSR":
        return None
    params = dict(DEFAULTS)
    keys = {"b1": "beta1", "b2": "beta2", "share": "auto_share", "a": "alpha", "h": "hindsight",
            "still": "still"}
    for word in words[1:]:
        name, _, value = word.partition("=")
        if name not in keys:
            return None
        params[keys[name]] = value if value == "auto" else float(value)
    return params


def _numbers(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def _settings(text: str) -> list[float | str]:
    """Comma-separated numbers or `auto` (alpha and beta2 take both)."""
    return [x if x == "auto" else float(x) for x in text.split(",") if x]


def setting_name(beta1: float, beta2: float | str, alpha: float | str,
                 hindsight: float = DEFAULTS["hindsight"], auto_share: float | None = None,
                 still: float | None = None) -> str:
    """The method name of a GSR setting in results.json: `GSR` and the
    parameters that differ from the paper's (`GSR` alone is the paper's
    settings, as in the Table I runs; `h=` is the hindsight of the values,
    0 in the paper; `share=` the effective share of `b2=auto` where it is
    not the default 40%; `still=` the threshold of the still frames, which
    weigh 0, where they are asked for)."""
    parts = [f"{name}={value if value == 'auto' else f'{value:g}'}"
             for name, value, default in (("b1", beta1, DEFAULTS["beta1"]), ("b2", beta2, DEFAULTS["beta2"]),
                                          ("share", auto_share, None),
                                          ("a", alpha, DEFAULTS["alpha"]), ("h", hindsight, DEFAULTS["hindsight"]),
                                          ("still", still, None))
             if value != default]
    return " ".join(["GSR"] + parts)


def summary(runs: list[dict], key: str, method: str) -> tuple[float, float, float, float, int]:
    """Mean and std of SR and NP over a method's seeds on subset `key` (NP 0
    without success)."""
    mine = [r for r in runs if r["method"] == method and r["subset"] == key]
    sr = np.array([r["success_rate"] for r in mine])
    np_ = np.array([r["normalised_proficiency"] or 0.0 for r in mine])
    return sr.mean(), sr.std(), np_.mean(), np_.std(), len(mine)


def ceiling_of(key: str) -> str:
    """The better-only subset of the count subset `key`
    (`worse50_better10` -> `worse0_better10`); an error for other keys."""
    worse, _, better = key.partition("_")
    if not (worse.startswith("worse") and worse[5:].isdigit() and better.startswith("better")
            and better[6:].isdigit()):
        raise ValueError(f"--ceiling needs a count subset worse<W>_better<B> as --filter-key, not {key}")
    return f"worse0_{better}"


def write(out: str, task: str, runs: list[dict], length: dict, notes: dict,
          provenance: dict | None = None) -> dict:
    """Writes results.json (checked by gsr.write_results, with the
    protocol's `provenance` when given) and the study figures; returns the
    results."""
    results = {
        "schema": gsr.RESULTS_SCHEMA,
        "task": task,
        "policy": "mlp",
        "reference_tts": {"worse": length["worse"], "better": length["better"]},
        "runs": runs,
        "notes": notes,
    }
    if provenance is not None:
        results["provenance"] = provenance
    path = os.path.join(out, "results.json")
    gsr.write_results(path, results)
    chosen = notes.get("alpha_used", {})
    settings = {m: p | ({"alpha_used": chosen[m]} if m in chosen else {})
                for m in dict.fromkeys(r["method"] for r in runs) if (p := setting_of(m))}
    gsr.plot_study(path, settings, base=DEFAULTS)
    return results


def chosen_alpha(checkpoint: str) -> float | None:
    """The alpha that `alpha: auto` chose for the run whose checkpoint
    directory is `checkpoint` (its `config.json` records it; None for a
    fixed alpha), so the study's alpha figure can place the setting at the
    alpha it used."""
    with open(os.path.join(checkpoint, "config.json")) as f:
        return json.load(f).get("alpha_used")


def report(out: str, key: str, runs: list[dict], methods: list[str], notes: dict) -> str:
    """results.md: a table of the settings and the margins of the best one."""
    lines = [f"# GSR study on {notes['task']} ({key})", "",
             f"Commit {notes['commit'] or '?'}, {notes['date']}; {notes['seeds']} seeds x "
             f"{notes['rollouts']} rollouts, MLP policy, {notes['steps']} steps; "
             f"{notes['seconds']} s in all with {notes['workers']} workers; demos: {notes['demos']}.", "",
             "| method | SR | NP | seeds |", "|---|---|---|---|"]
    stats = {m: summary(runs, key, m) for m in methods}
    for m in methods:
        sr, srs, np_, nps, n = stats[m]
        if n:
            lines.append(f"| {m} | {sr:.2f} ± {srs:.2f} | {np_:.2f} ± {nps:.2f} | {n} |")
    gsr_methods = [m for m in methods if m.startswith("GSR") and stats[m][4]]
    if "BC" in stats and stats["BC"][4] and gsr_methods:
        best = max(gsr_methods, key=lambda m: (stats[m][0], stats[m][2]))
        bc = stats["BC"]
        lines += ["", f"Best setting by SR (then NP): **{best}**: SR {stats[best][0] - bc[0]:+.2f} "
                  f"and NP {stats[best][2] - bc[2]:+.2f} over BC"]
        default = setting_name(DEFAULTS["beta1"], DEFAULTS["beta2"], DEFAULTS["alpha"])
        if default in stats and stats[default][4] and best != default:
            d = stats[default]
            lines[-1] += f"; SR {stats[best][0] - d[0]:+.2f} and NP {stats[best][2] - d[2]:+.2f} over the defaults"
        lines[-1] += "."
    if notes.get("ceiling"):
        sr, srs, np_, nps, n = summary(runs, notes["ceiling"], "BC")
        if n:
            lines += ["", f"BC on the better demos alone ({notes['ceiling']}, {n} seeds): "
                      f"SR {sr:.2f} ± {srs:.2f}, NP {np_:.2f} ± {nps:.2f}."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(text)
    return text


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", choices=sorted(SUITES), default="robosuite", help="simulator suite (default: robosuite)")
    p.add_argument("--task", default="can", help="the suite's task (default: can)")
    p.add_argument("--out", required=True, help="output directory (new, or an earlier study's with --resume)")
    p.add_argument("--demos-from", help="an existing demos.hdf5 of the suite (default: record new demos)")
    p.add_argument("--demos", type=int, default=50, help="successful demos per skill when recording (default: 50)")
    p.add_argument("--filter-key", default="worse_better20", help="training subset (default: worse_better20)")
    p.add_argument("--beta1", default="0.5,1,2,4,8", help="beta1 values (default: 0.5,1,2,4,8)")
    p.add_argument("--beta2", default="0.25,1,4", help="beta2 values, numbers or auto (default: 0.25,1,4)")
    p.add_argument("--alpha", default="1", help="alpha values, numbers or auto (default: 1)")
    p.add_argument("--hindsight", type=float, default=0.0,
                   help="hindsight of every GSR setting's values, 0 to 1 (gsr weight --hindsight; default: 0)")
    p.add_argument("--auto-share", type=float,
                   help="effective share the settings with beta2 auto aim at, above 0 and at most 1 "
                        "(gsr weight --auto-share; default: 0.4)")
    p.add_argument("--still", type=float,
                   help="still frames weigh 0 in every GSR setting: a step to the next frame below this multiple "
                        "of the neighbours' median step, above 0 and at most 1 (gsr weight --still; default: off)")
    p.add_argument("--no-bc", action="store_true", help="leave out the BC baseline")
    p.add_argument("--ceiling", action="store_true",
                   help="also train BC on the better demos of --filter-key alone, the better-only ceiling "
                        "(needs a count subset such as worse50_better10; default: off)")
    p.add_argument("--labels", action="store_true",
                   help="also train BC weighted by the operators' step labels (method labels: wasted steps "
                        "and failed episodes weigh 0), what a perfect ranking of the recorded waste reaches (default: off)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per setting (default: 3)")
    p.add_argument("--rollouts", type=int, default=50, help="evaluation rollouts per policy (default: 50)")
    p.add_argument("--steps", type=int, default=4000, help="training steps per policy (default: 4000)")
    p.add_argument("--workers", type=int, default=2, help="simulator processes (default: 2)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out, skipping finished runs")
    a = p.parse_args()
    try:
        ceiling = ceiling_of(a.filter_key) if a.ceiling else None
    except ValueError as e:
        sys.exit(str(e))
    backend = importlib.import_module(SUITES[a.suite])
    if a.task not in backend.TASKS:
        sys.exit(f"--task {a.task}: not a {a.suite} task ({', '.join(sorted(backend.TASKS))})")
    if a.no_bc and ceiling:
        sys.exit("--ceiling trains BC on the better demos: leave --no-bc out")
    settings = [(b1, b2, al, h, a.auto_share if b2 == "auto" else None) for b1, b2, al, h in
                itertools.product(_numbers(a.beta1), _settings(a.beta2), _settings(a.alpha), [a.hindsight])]
    if a.auto_share is not None and all(s[4] is None for s in settings):
        sys.exit(f"--auto-share {a.auto_share} is the target of --beta2 auto, and no setting's beta2 is auto")
    methods = ([] if a.no_bc else ["BC"]) + (["labels"] if a.labels else []) + [setting_name(*s, a.still) for s in settings]
    earlier: dict = {}
    if os.path.exists(a.out):
        if not a.resume:
            sys.exit(f"{a.out}: already exists; choose a new directory or pass --resume")
        previous = os.path.join(a.out, "results.json")
        if os.path.exists(previous):
            with open(previous) as f:
                earlier = json.load(f)
    os.makedirs(a.out, exist_ok=True)
    t0 = time.time()
    data = os.path.join(a.out, "demos.hdf5")
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        if not os.path.exists(data):
            if a.demos_from:
                data = os.path.abspath(a.demos_from)
            else:
                print(f"recording {a.demos} demos per skill on {a.task}", flush=True)
                demos = protocol.generate(backend, a.task, a.demos, pool)
                robomimic_file.write(data, demos, backend.env_args(a.task))
        length = protocol.demo_lengths(data)
        eval_seeds = [protocol.EVAL_SEED0 + i for i in range(a.rollouts)]
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=os.path.dirname(__file__)).stdout.strip()
        jobs = {} if a.no_bc else {"BC": gsr.TrainJob(data, filter_key=a.filter_key, steps=a.steps)}
        if a.labels:
            jobs["labels"] = gsr.TrainJob(data, filter_key=a.filter_key, weights="labels", steps=a.steps)
        for b1, b2, al, h, share in settings:
            jobs[setting_name(b1, b2, al, h, share, a.still)] = gsr.TrainJob(
                data, filter_key=a.filter_key, weights="gsr", steps=a.steps,
                gsr={"beta1": b1, "beta2": b2, "alpha": al, "hindsight": h, "auto_share": share,
                     "still": a.still})
        # A resumed study reads the runs recorded under runs/ back.
        ran = protocol.run_methods(backend, a.task, a.out, jobs, pool, eval_seeds, length, a.seeds,
                                   [a.filter_key] + ([ceiling] if ceiling else []),
                                   (ceiling,) if ceiling else ())
    # A resumed study with another grid keeps the settings it held before.
    ran_now = {(r["subset"], r["method"], r["seed"]) for r in ran["runs"]}
    runs = ran["runs"] + [r for r in earlier.get("runs", [])
                          if (r["subset"], r["method"], r["seed"]) not in ran_now]
    alpha_used: dict[str, float] = {}
    for r in runs:
        chosen = chosen_alpha(os.path.join(a.out, r["checkpoint"]))
        if chosen is not None:
            alpha_used.setdefault(r["method"], chosen)
    # The protocol's notes: the weights' ranking of the operators' waste per
    # setting (the benchmark table's last column) and any mixed builds.
    notes = {**ran.get("notes", {}), "commit": commit, "date": str(datetime.date.today()), "task": a.task,
             "lengths": length, "seeds": a.seeds, "rollouts": a.rollouts, "steps": a.steps,
             "workers": a.workers, "demos": data, "settings": [list(s) for s in settings],
             "alpha_used": alpha_used, "ceiling": ceiling,
             "seconds": earlier.get("notes", {}).get("seconds", 0) + round(time.time() - t0)}
    write(a.out, a.task, runs, length, notes, ran.get("provenance"))
    held = [m for m in dict.fromkeys(r["method"] for r in runs if r["subset"] == a.filter_key)
            if m not in methods]
    print(report(a.out, a.filter_key, runs, methods + held, notes))


if __name__ == "__main__":
    main()
