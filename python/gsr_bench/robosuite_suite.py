"""The paper's Table I protocol on robosuite: scripted demos of three skill
levels, GSR / IQL / no weights, the same `gsr train` policy and budget for
each, 3 training seeds, 50 evaluation rollouts each, mean ± std of SR and NP.

    python -m gsr_bench.robosuite_suite --task can --out results/can [--quick]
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

from . import robomimic_file, robosuite_env
from .robosuite_ops import SKILLS, Operator

#: Evaluation seeds are far from the demo seeds.
EVAL_SEED0 = 1_000_000


def gsr_bin() -> str:
    found = os.environ.get("GSR_BIN") or shutil.which("gsr") or "/var/tmp/gsr-target/release/gsr"
    if not os.path.exists(found):
        sys.exit(f"gsr binary not found ({found}); build it (cargo build --release) or set GSR_BIN")
    return found


def record(args: tuple[str, str, int]) -> dict | None:
    """One demo of `skill` from `seed`, or None when the operator failed."""
    task, skill, seed = args
    env = _env(task)
    obs = robosuite_env.reset(env, seed)
    op = Operator(robosuite_env.TASKS[task][0], skill)
    op.reset(np.random.default_rng(seed))
    frames, actions = [], []
    for _ in range(robosuite_env.TASKS[task][1]):
        frames.append(robosuite_env.observation(obs))
        action = op.act(env, obs)
        actions.append(action)
        obs, _, _, _ = env.step(action)
        if env._check_success():
            return {
                "obs": {k: np.stack([f[k] for f in frames]) for k in robosuite_env.OBS_KEYS},
                "actions": np.stack(actions),
                "rewards": np.r_[np.zeros(len(actions) - 1), 1.0],
                "success": True,
                "operator": skill,
                "seed": seed,
                "retries": op.retries,
            }
    return None


_ENVS: dict = {}


def _env(task: str):
    """One environment per worker process and task."""
    if task not in _ENVS:
        _ENVS[task] = robosuite_env.make(task)
    return _ENVS[task]


def rollout(args: tuple[str, str, int]) -> tuple[bool, int]:
    """Runs the checkpoint `ckpt` from `seed`: (success, steps)."""
    import gsr

    task, ckpt, seed = args
    env = _env(task)
    policy = gsr.Policy.load(ckpt)
    obs = robosuite_env.reset(env, seed)
    policy.reset(seed)
    for t in range(robosuite_env.TASKS[task][1]):
        obs, _, _, _ = env.step(policy.act(robosuite_env.observation(obs)))
        if env._check_success():
            return True, t + 1
    return False, robosuite_env.TASKS[task][1]


def generate(task: str, per_skill: int, seed: int, pool) -> list[dict]:
    """`per_skill` successful demos for each skill (failed attempts are
    dropped, as `gsr gen` does), recorded in batches across the workers."""
    demos = []
    for k, skill in enumerate(SKILLS):
        kept, tried = [], 0
        while len(kept) < per_skill:
            if tried >= 3 * per_skill:
                sys.exit(f"{skill} operator succeeded only {len(kept)} times in {tried} tries")
            batch = [(task, skill, seed + 100_000 * k + tried + i) for i in range(per_skill - len(kept) + 1)]
            tried += len(batch)
            kept += [d for d in pool.map(record, batch) if d]
        kept = kept[:per_skill]
        demos += kept
        lengths = [len(d["actions"]) for d in kept]
        retries = sum(d["retries"] > 0 for d in kept)
        print(f"  {skill}: {per_skill} demos in {tried} tries, mean length {np.mean(lengths):.0f} steps, "
              f"{retries} with a failed grasp and a retry", flush=True)
    return demos


def mean_std(xs) -> tuple[float, float]:
    return float(np.mean(xs)), float(np.std(xs))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=sorted(robosuite_env.TASKS), default="can", help="task (default: can)")
    p.add_argument("--out", required=True, help="new output directory")
    p.add_argument("--demos", type=int, default=50, help="successful demos per skill level (default: 50)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per method (default: 3)")
    p.add_argument("--rollouts", type=int, default=50, help="evaluation rollouts per policy (default: 50)")
    p.add_argument("--steps", type=int, default=4000, help="training steps per policy (default: 4000)")
    p.add_argument("--filter-keys", default="worse_better20,worse_okay", help="training subsets (default: worse_better20,worse_okay)")
    p.add_argument("--workers", type=int, default=2, help="simulator processes (default: 2)")
    p.add_argument("--quick", action="store_true", help="smoke run: 6 demos per skill, 2 seeds, 6 rollouts, 300 steps")
    a = p.parse_args(argv)
    if a.quick:
        a.demos, a.seeds, a.rollouts, a.steps = 6, 2, 6, 300
    if os.path.exists(a.out):
        sys.exit(f"{a.out}: already exists; choose a new directory")
    os.makedirs(a.out)
    gsr = gsr_bin()
    t0 = time.time()
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(a.workers) as pool:
        print(f"recording {a.demos} demos per skill on {a.task}", flush=True)
        demos = generate(a.task, a.demos, 0, pool)
        data = os.path.join(a.out, "demos.hdf5")
        robomimic_file.write(data, demos, robosuite_env.env_args(a.task))
        length = {s: float(np.mean([len(d["actions"]) for d in demos if d["operator"] == s])) for s in SKILLS}
        gen_s = time.time() - t0
        runs = []
        os.makedirs(os.path.join(a.out, "checkpoints"))
        eval_seeds = [EVAL_SEED0 + i for i in range(a.rollouts)]
        for key in a.filter_keys.split(","):
            for method, weights in (("BC", "none"), ("IQL", "iql"), ("GSR", "gsr")):
                for seed in range(a.seeds):
                    ckpt = os.path.join(a.out, "checkpoints", f"{key}-{method.lower()}-{seed}")
                    t = time.time()
                    subprocess.run([gsr, "train", "--dataset", data, "--filter-key", key, "--weights", weights,
                                    "--steps", str(a.steps), "--seed", str(seed), "--out", ckpt],
                                   check=True, stdout=subprocess.DEVNULL)
                    train_s = time.time() - t
                    results = pool.map(rollout, [(a.task, ckpt, s) for s in eval_seeds])
                    ok = [steps for success, steps in results if success]
                    sr = len(ok) / len(results)
                    tts = float(np.mean(ok)) if ok else None
                    np_ = (length["worse"] - tts) / (length["worse"] - length["better"]) if tts else 0.0
                    runs.append({"filter_key": key, "method": method, "seed": seed, "success_rate": sr,
                                 "time_to_success": tts, "normalised_proficiency": np_, "train_seconds": train_s})
                    print(f"  {key} {method} seed {seed}: SR {sr:.2f}, TTS {tts if tts else '-'}, NP {np_:.2f}", flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    lines = [f"# robosuite {robosuite_env.TASKS[a.task][0]}: BC vs IQL- vs GSR-weighted BC", "",
             f"commit {commit or '?'}, {datetime.date.today()}, {a.demos} demos per skill, "
             f"{a.seeds} seeds x {a.rollouts} rollouts, MLP policy, {a.steps} steps; total {time.time() - t0:.0f} s "
             f"(recording {gen_s:.0f} s). Mean demo length: "
             + ", ".join(f"{s} {length[s]:.0f}" for s in SKILLS) + " steps.", ""]
    for key in a.filter_keys.split(","):
        lines += [f"## {key}", "", "| method | SR | NP |", "|---|---|---|"]
        for method in ("BC", "IQL", "GSR"):
            mine = [r for r in runs if r["filter_key"] == key and r["method"] == method]
            (sm, ss), (nm, ns) = mean_std([r["success_rate"] for r in mine]), mean_std([r["normalised_proficiency"] for r in mine])
            lines.append(f"| {method} | {sm:.2f} ± {ss:.2f} | {nm:.2f} ± {ns:.2f} |")
        lines.append("")
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write("\n".join(lines))
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump({"task": a.task, "lengths": length, "runs": runs, "commit": commit}, f, indent=1)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
