"""LeRobot's own Diffusion Policy trained on a built-in recording with and
without GSR weights, scored in gsr's environment: the measurement of
docs/ecosystem.md.

    cd python && python -m gsr_bench.lerobot_dp --out ../results/lerobot-dp \\
        [--operators better=10,worse=50] [--demos-seed 0] [--steps 3000] \\
        [--checkpoints 1] [--seeds 3] [--rollouts 50] [--down-dims 64,128,256] [--device cuda] [--policies dp,mlp]

Records the demos twice with one seed (`gsr gen --format lerobot`, which
LeRobot trains on, and the robomimic file, whose operators give NP its
reference times), weighs the LeRobot directory with gsr's defaults, then per
training seed runs `lerobot-train` as it is (BC: LeRobot's own shuffled
loader) and through `python -m gsr.lerobot.train` (GSR: frames drawn by
weight), both with the same Diffusion Policy configuration, budget and seed.
Every saved checkpoint (`--checkpoints` of them, evenly spaced, the last at
`--steps`) is scored with `gsr.envs.evaluate` on `gsr eval`'s seeds; the
final checkpoints are the runs of the table, and the notes hold each run's
learning curve (its training loss every 100 steps, and the scores of its
checkpoints). Needs an environment with lerobot 0.4.x (the ecosystem venv).
Results go to `results.json` (the shared schema: `gsr results table`, `gsr
results docs`), rewritten after every run; with `--policies dp,mlp`, gsr's own MLP
on the same demos goes to `mlp/results.json` first, for reference.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time

import gsr

#: gsr's evaluation seed base (`gsr eval --seed 0`).
EVAL_SEED = 0
#: lerobot-train logs the mean training loss every this many steps.
LOG_FREQ = 100
#: The loss in one of its log lines (`... loss:0.123 grdn:...`).
LOSS = re.compile(r"\bloss:([0-9.eE+-]+)")


def arguments(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m gsr_bench.lerobot_dp", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output directory (created)")
    p.add_argument("--gsr", default=os.environ.get("GSR_BIN", "gsr"), help="the gsr binary [default: $GSR_BIN or gsr]")
    p.add_argument("--operators", default="better=10,worse=50", help="demos per operator [default: better=10,worse=50]")
    p.add_argument("--demos-seed", type=int, default=0, help="`gsr gen --seed` [default: 0]")
    p.add_argument("--steps", type=int, default=3000, help="training steps per run [default: 3000]")
    p.add_argument("--checkpoints", type=int, default=1,
                   help="checkpoints saved and scored per run, evenly spaced, the last at --steps [default: 1]")
    p.add_argument("--seeds", type=int, default=3, help="paired training seeds [default: 3]")
    p.add_argument("--rollouts", type=int, default=50, help="rollouts per checkpoint [default: 50]")
    p.add_argument("--batch-size", type=int, default=64, help="training batch [default: 64]")
    p.add_argument("--down-dims", default="64,128,256",
                   help="the U-Net's widths [default: 64,128,256; LeRobot's own: 512,1024,2048]")
    p.add_argument("--inference-steps", type=int, default=10,
                   help="DDIM denoising steps per action chunk [default: 10]")
    p.add_argument("--device", default="cpu", help="torch device of training and scoring [default: cpu]")
    p.add_argument("--policies", default="dp",
                   help="what to train, comma-separated: `dp` (LeRobot's Diffusion Policy, results.json) and "
                        "`mlp` (gsr's own MLP at its defaults, BC and GSR on the same demos, seeds and "
                        "rollouts, mlp/results.json) [default: dp]")
    return p.parse_args(argv)


def policy_arguments(a: argparse.Namespace) -> list[str]:
    """The Diffusion Policy configuration: LeRobot's defaults (2 observations,
    a horizon of 16, 8 actions executed) but for the U-Net's widths and a
    DDIM scheduler, which make a run cheaper to train and to score."""
    dims = "[" + a.down_dims + "]"
    return ["--policy.type=diffusion", f"--policy.down_dims={dims}", "--policy.noise_scheduler_type=DDIM",
            f"--policy.num_inference_steps={a.inference_steps}", f"--policy.device={a.device}",
            "--policy.push_to_hub=false"]


def record(a: argparse.Namespace) -> tuple[str, str, str]:
    """The LeRobot recording, its robomimic twin and the GSR sidecar."""
    lerobot, robomimic, weights = (os.path.join(a.out, n) for n in ("demos-lerobot", "demos.hdf5", "w.parquet"))
    gen = [a.gsr, "gen", "--task", "pick-place", "--operators", a.operators, "--seed", str(a.demos_seed)]
    if not os.path.isdir(lerobot):
        subprocess.run([*gen, "--format", "lerobot", "--out", lerobot], check=True)
    if not os.path.isfile(robomimic):
        subprocess.run([*gen, "--out", robomimic], check=True)
    if not os.path.isfile(weights):
        subprocess.run([a.gsr, "weight", lerobot, "--out", weights], check=True)
    return lerobot, robomimic, weights


def train(a: argparse.Namespace, method: str, seed: int, lerobot: str, weights: str) -> tuple[str, float, list]:
    """One training run; returns its output directory, wall time and loss
    curve (`[step, loss]` at every `LOG_FREQ` steps, from lerobot-train's
    log, kept beside the run as `train.log`)."""
    out = os.path.join(a.out, "runs", f"{method.lower()}-{seed}")
    every = max(1, a.steps // a.checkpoints)
    common = [*policy_arguments(a), "--dataset.repo_id=gsr/pick-place", f"--dataset.root={lerobot}",
              f"--steps={a.steps}", f"--batch_size={a.batch_size}", f"--seed={seed}", f"--output_dir={out}",
              "--wandb.enable=false", f"--save_freq={every}", "--eval_freq=0", "--num_workers=0",
              f"--log_freq={LOG_FREQ}"]
    launcher = (["-m", "lerobot.scripts.lerobot_train"] if method == "BC"
                else ["-m", "gsr.lerobot.train", "--gsr.weights", weights])
    os.makedirs(os.path.dirname(out), exist_ok=True)
    log = out + ".log"
    t0 = time.time()
    with open(log, "w") as f:
        subprocess.run([sys.executable, *launcher, *common], check=True, stdout=f, stderr=subprocess.STDOUT)
    seconds = time.time() - t0
    with open(log) as f:
        losses = [float(m.group(1)) for line in f if "step:" in line for m in [LOSS.search(line)] if m]
    return out, seconds, [[LOG_FREQ * (i + 1), loss] for i, loss in enumerate(losses)]


def score(a: argparse.Namespace, checkpoint: str, lerobot: str, robomimic: str) -> dict:
    """SR / TTS / NP of one checkpoint on `gsr eval`'s seeds."""
    import gsr.envs
    from gsr.lerobot import LeRobotPolicy

    policy = LeRobotPolicy(checkpoint, lerobot, device=a.device)
    return gsr.envs.evaluate(policy, "pick-place", rollouts=a.rollouts, seed=EVAL_SEED, dataset=robomimic)


def mlp_reference(a: argparse.Namespace, robomimic: str) -> None:
    """gsr's own trainer on the robomimic twin of the recording: BC and GSR
    (the same default weights), the same seeds and rollouts."""
    out = os.path.join(a.out, "mlp")
    os.makedirs(out, exist_ok=True)
    runs = []
    for seed in range(a.seeds):
        for method, weights in (("BC", "none"), ("GSR", "gsr")):
            t0 = time.time()
            checkpoint = gsr.train(gsr.TrainJob(robomimic, weights=weights, seed=seed),
                                   os.path.join(out, f"{method.lower()}-{seed}"))
            seconds = time.time() - t0
            scores = gsr.evaluate(checkpoint, rollouts=a.rollouts, dataset=robomimic)
            runs.append({"subset": "all", "method": method, "seed": seed, "success_rate": scores["success_rate"],
                         "time_to_success": scores["time_to_success"],
                         "normalised_proficiency": scores["normalised_proficiency"], "rollouts": a.rollouts,
                         "train_seconds": seconds, "final_loss": None,
                         "checkpoint": os.path.relpath(os.fspath(checkpoint), a.out)})
            results = {"schema": gsr.RESULTS_SCHEMA, "task": "pick-place", "policy": "mlp",
                       "reference_tts": scores["reference_tts"], "runs": runs,
                       "notes": {"operators": a.operators, "demos_seed": a.demos_seed, "seeds": a.seeds,
                                 "rollouts": a.rollouts}}
            gsr.write_results(os.path.join(out, "results.json"), results, datasets=[robomimic])
    subprocess.run([a.gsr, "results", "table", os.path.join(out, "results.json")], check=True)


def main(argv=None) -> None:
    a = arguments(argv)
    os.makedirs(a.out, exist_ok=True)
    t0 = time.time()
    lerobot, robomimic, weights = record(a)
    policies = set(a.policies.split(","))
    if policies - {"dp", "mlp"}:
        sys.exit(f"--policies {a.policies}: choose from dp, mlp")
    if "mlp" in policies:
        mlp_reference(a, robomimic)
    if "dp" not in policies:
        return
    subset = "all"
    runs, curves = [], []
    base = {"schema": gsr.RESULTS_SCHEMA, "task": "pick-place",
            "policy": f"lerobot-diffusion (down_dims {a.down_dims}, DDIM {a.inference_steps}, batch {a.batch_size})"}
    for seed in range(a.seeds):
        for method in ("BC", "GSR"):
            out, seconds, losses = train(a, method, seed, lerobot, weights)
            scored = []
            for step in sorted((c for c in os.listdir(os.path.join(out, "checkpoints")) if c.isdigit()), key=int):
                scores = score(a, os.path.join(out, "checkpoints", step, "pretrained_model"), lerobot, robomimic)
                scored.append([int(step), scores["success_rate"], scores["normalised_proficiency"]])
                print(json.dumps({"method": method, "seed": seed, "step": int(step), **scores}), flush=True)
            curves.append({"method": method, "seed": seed, "loss": losses, "scored": scored})
            runs.append({"subset": subset, "method": method, "seed": seed,
                         "success_rate": scores["success_rate"], "time_to_success": scores["time_to_success"],
                         "normalised_proficiency": scores["normalised_proficiency"], "rollouts": a.rollouts,
                         "train_seconds": seconds, "final_loss": losses[-1][1] if losses else None,
                         "checkpoint": os.path.relpath(os.path.join(out, "checkpoints", step), a.out)})
            notes = {"operators": a.operators, "demos_seed": a.demos_seed, "steps": a.steps, "seeds": a.seeds,
                     "rollouts": a.rollouts, "policy_arguments": policy_arguments(a),
                     "curves": curves, "seconds": round(time.time() - t0)}
            # NP's reference: the operators' mean demo lengths in the recording.
            results = {**base, "reference_tts": scores["reference_tts"], "runs": runs, "notes": notes}
            gsr.write_results(os.path.join(a.out, "results.json"), results, datasets=[lerobot])
    subprocess.run([a.gsr, "results", "table", os.path.join(a.out, "results.json")], check=True)


if __name__ == "__main__":
    main()
