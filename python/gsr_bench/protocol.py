"""The paper's Table I protocol, shared by the simulator suites: record
scripted demos of three skill levels, train BC, IQL-weighted and
GSR-weighted policies with `gsr train` (same policy and budget), evaluate each
with `gsr.Policy` on fixed evaluation seeds, and write a markdown table of SR
and NP (mean ± std over training seeds).

A backend module provides `TASKS` (name -> (simulator name, horizon)),
`record(task, skill, seed)` (a demo dict or None when the operator failed),
`rollout(task, checkpoint, seed)` ((success, steps)) and `env_args(task)`.
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from . import robomimic_file

SKILLS = ("better", "okay", "worse")
#: Evaluation seeds are far from the demo seeds.
EVAL_SEED0 = 1_000_000


def gsr_bin() -> str:
    found = os.environ.get("GSR_BIN") or shutil.which("gsr") or "/var/tmp/gsr-target/release/gsr"
    if not os.path.exists(found):
        sys.exit(f"gsr binary not found ({found}); build it (cargo build --release) or set GSR_BIN")
    return found


def generate(backend, task: str, per_skill: int, pool) -> list[dict]:
    """`per_skill` successful demos for each skill (failed attempts are
    dropped, as `gsr gen` does), recorded in batches across the workers."""
    demos = []
    for k, skill in enumerate(SKILLS):
        kept, tried = [], 0
        while len(kept) < per_skill:
            if tried >= 3 * per_skill:
                sys.exit(f"{skill} operator succeeded only {len(kept)} times in {tried} tries")
            batch = [(task, skill, 100_000 * k + tried + i) for i in range(per_skill - len(kept) + 1)]
            tried += len(batch)
            kept += [d for d in pool.starmap(backend.record, batch) if d]
        kept = kept[:per_skill]
        demos += kept
        lengths = [len(d["actions"]) for d in kept]
        retries = sum(d.get("retries", 0) > 0 for d in kept)
        print(f"  {skill}: {per_skill} demos in {tried} tries, mean length {np.mean(lengths):.0f} steps, "
              f"{retries} with a failed attempt and a retry", flush=True)
    return demos


def mean_std(xs) -> tuple[float, float]:
    return float(np.mean(xs)), float(np.std(xs))


def parser(doc: str, tasks, default_task: str, default_keys: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=sorted(tasks), default=default_task, help=f"task (default: {default_task})")
    p.add_argument("--out", required=True, help="new output directory")
    p.add_argument("--demos", type=int, default=50, help="successful demos per skill level (default: 50)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per method (default: 3)")
    p.add_argument("--rollouts", type=int, default=50, help="evaluation rollouts per policy (default: 50)")
    p.add_argument("--steps", type=int, default=4000, help="training steps per policy (default: 4000)")
    p.add_argument("--filter-keys", default=default_keys, help=f"training subsets (default: {default_keys})")
    p.add_argument("--workers", type=int, default=2, help="simulator processes (default: 2)")
    p.add_argument("--quick", action="store_true", help="smoke run: 6 demos per skill, 2 seeds, 6 rollouts, 300 steps")
    return p


def run(backend, title: str, a: argparse.Namespace) -> None:
    """Runs the protocol with the parsed flags `a` and writes `results.md` and `results.json`."""
    if a.quick:
        a.demos, a.seeds, a.rollouts, a.steps = 6, 2, 6, 300
    if os.path.exists(a.out):
        sys.exit(f"{a.out}: already exists; choose a new directory")
    os.makedirs(os.path.join(a.out, "checkpoints"))
    gsr = gsr_bin()
    t0 = time.time()
    keys = a.filter_keys.split(",")
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        print(f"recording {a.demos} demos per skill on {a.task}", flush=True)
        demos = generate(backend, a.task, a.demos, pool)
        data = os.path.join(a.out, "demos.hdf5")
        robomimic_file.write(data, demos, backend.env_args(a.task))
        length = {s: float(np.mean([len(d["actions"]) for d in demos if d["operator"] == s])) for s in SKILLS}
        record_s = time.time() - t0
        runs = []
        eval_seeds = [EVAL_SEED0 + i for i in range(a.rollouts)]
        for key in keys:
            for method, weights in (("BC", "none"), ("IQL", "iql"), ("GSR", "gsr")):
                for seed in range(a.seeds):
                    ckpt = os.path.join(a.out, "checkpoints", f"{key}-{method.lower()}-{seed}")
                    t = time.time()
                    subprocess.run([gsr, "train", "--dataset", data, "--filter-key", key, "--weights", weights,
                                    "--steps", str(a.steps), "--seed", str(seed), "--out", ckpt],
                                   check=True, stdout=subprocess.DEVNULL)
                    train_s = time.time() - t
                    results = pool.starmap(backend.rollout, [(a.task, ckpt, s) for s in eval_seeds])
                    ok = [steps for success, steps in results if success]
                    sr = len(ok) / len(results)
                    tts = float(np.mean(ok)) if ok else None
                    # A seed without any success counts as NP 0, as in `gsr demo`.
                    np_ = (length["worse"] - tts) / (length["worse"] - length["better"]) if tts else 0.0
                    runs.append({"filter_key": key, "method": method, "seed": seed, "success_rate": sr,
                                 "time_to_success": tts, "normalised_proficiency": np_,
                                 "train_seconds": train_s})
                    print(f"  {key} {method} seed {seed}: SR {sr:.2f}, TTS {tts if tts else '-'}, NP {np_:.2f}",
                          flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(__file__)).stdout.strip()
    lines = [f"# {title}: BC vs IQL- vs GSR-weighted BC", "",
             f"Commit {commit or '?'}, {datetime.date.today()}; {a.demos} demos per skill, {a.seeds} seeds x "
             f"{a.rollouts} rollouts, `gsr train` MLP policy, {a.steps} steps; {time.time() - t0:.0f} s in all "
             f"(recording {record_s:.0f} s) with {a.workers} workers. Mean demo length: "
             + ", ".join(f"{s} {length[s]:.0f}" for s in SKILLS) + " steps.", ""]
    for key in keys:
        lines += [f"## {key}", "", "| method | SR | NP |", "|---|---|---|"]
        for method in ("BC", "IQL", "GSR"):
            mine = [r for r in runs if r["filter_key"] == key and r["method"] == method]
            (sm, ss) = mean_std([r["success_rate"] for r in mine])
            (nm, ns) = mean_std([r["normalised_proficiency"] for r in mine])
            lines.append(f"| {method} | {sm:.2f} ± {ss:.2f} | {nm:.2f} ± {ns:.2f} |")
        lines.append("")
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump({"task": a.task, "lengths": length, "runs": runs, "commit": commit}, f, indent=1)
    # SR and NP per method with error bars, one figure per training subset.
    subprocess.run([gsr, "plot-results", os.path.join(a.out, "results.json")], check=True,
                   stdout=subprocess.DEVNULL)
    lines += [f"![{key}](results-{key}.png)" for key in keys]
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
