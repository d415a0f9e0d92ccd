"""The paper's Table I protocol, shared by the simulator suites: record
scripted demos of three skill levels, then train BC, IQL-weighted and
GSR-weighted policies and score them through :func:`gsr.run_protocol`, the
protocol ``gsr demo`` runs (same policy and budget; each subset's weights
computed once, the GSR methods sharing one neighbour search; every finished
run recorded under ``runs/``), with the suite's simulator as its evaluator:
each saved checkpoint acts through :class:`gsr.Policy` on fixed evaluation
seeds in the suite's processes. Writes ``results.json`` in the schema
``gsr demo`` writes (checked by :func:`gsr.write_results`), a markdown table
and the SR / NP figures.

A backend module provides `TASKS` (name -> (simulator name, horizon)),
`record(task, skill, seed)` (a demo dict or None when the operator failed),
`rollout(task, checkpoint, seed)` ((success, steps)) and `env_args(task)`.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import multiprocessing
import os
import subprocess
import sys
import time

import gsr
import h5py
import numpy as np

from . import robomimic_file

SKILLS = ("better", "okay", "worse")
#: Evaluation seeds are far from the demo seeds.
EVAL_SEED0 = 1_000_000


def skills_for(keys: list[str]) -> tuple[str, ...]:
    """The skills to record for training subsets `keys`: better and worse
    (the references of NP), and okay when a subset uses it."""
    return tuple(s for s in SKILLS if s != "okay" or any("okay" in k for k in keys))


def generate(backend, task: str, per_skill: int, pool, extra: tuple = (),
             skills: tuple[str, ...] = SKILLS) -> list[dict]:
    """`per_skill` successful demos for each of `skills` (failed attempts are
    dropped, as `gsr gen` does), recorded in batches across the workers;
    `extra` are more arguments of `backend.record` (the cameras). A skill's
    demo seeds do not depend on which other skills are recorded."""
    demos = []
    for skill in skills:
        k = SKILLS.index(skill)
        kept, tried = [], 0
        while len(kept) < per_skill:
            if tried >= 3 * per_skill:
                sys.exit(f"{skill} operator succeeded only {len(kept)} times in {tried} tries")
            batch = [(task, skill, 100_000 * k + tried + i, *extra) for i in range(per_skill - len(kept) + 1)]
            tried += len(batch)
            kept += [d for d in pool.starmap(backend.record, batch) if d]
        kept = kept[:per_skill]
        demos += kept
        lengths = [len(d["actions"]) for d in kept]
        retries = sum(d.get("retries", 0) > 0 for d in kept)
        print(f"  {skill}: {per_skill} demos in {tried} tries, mean length {np.mean(lengths):.0f} steps, "
              f"{retries} with a failed attempt and a retry", flush=True)
    return demos


def parser(doc: str, tasks, default_task: str, default_keys: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=sorted(tasks), default=default_task, help=f"task (default: {default_task})")
    p.add_argument("--out", required=True, help="new output directory")
    p.add_argument("--demos", type=int, default=50, help="successful demos per skill level (default: 50)")
    p.add_argument("--demos-from",
                   help="train on this demos.hdf5 of an earlier run of the suite instead of recording "
                        "(its cameras must include --cameras; default: record new demos)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per method (default: 3)")
    p.add_argument("--rollouts", type=int, default=50, help="evaluation rollouts per policy (default: 50)")
    p.add_argument("--steps", type=int, default=4000, help="training steps per policy (default: 4000)")
    p.add_argument("--filter-keys", default=default_keys, help=f"training subsets (default: {default_keys})")
    p.add_argument("--workers", type=int, default=2, help="simulator processes (default: 2)")
    p.add_argument("--quick", action="store_true", help="smoke run: 6 demos per skill, 2 seeds, 6 rollouts, 300 steps")
    p.add_argument("--policy", choices=("mlp", "diffusion"), default="mlp",
                   help="the policy every method trains (default: mlp)")
    p.add_argument("--backbone", choices=("patches", "resnet18"), default="patches",
                   help="with --pixels: each camera's encoder before the spatial softmax, the small patch "
                        "stack sized for CPUs or the paper's ResNet-18 with group norm (default: patches)")
    p.add_argument("--policy-encoder", default=None, metavar="ENCODER",
                   help="with --pixels: see each camera through this frozen encoder instead of one trained "
                        "with the policy, as `gsr train --policy-encoder` (tcn, resnet18=PATH, dinov2=PATH); "
                        "the minibatch is then the policy's own (default: none)")
    p.add_argument("--paper-size", action="store_true",
                   help="the paper's policy: the Diffusion Policy with the 256-wide, 8-layer, 4-head "
                        "denoiser and, with --pixels, ResNet-18 per camera (implies --policy diffusion "
                        "--backbone resnet18; meant for a GPU build, docs/learning.md) (default: off)")
    p.add_argument("--batch-size", type=int, default=None,
                   help="minibatch of every training (default: the policy's, 64 from pixels)")
    p.add_argument("--methods", default="",
                   help="only these methods, comma-separated (BC, IQL, GSR; with cameras also "
                        f"{IMAGE_METHOD}, {IMAGE_ROBOT_METHOD}) (default: all of them)")
    return p


def demo_lengths(path: str) -> dict[str, float]:
    """Mean length of each operator's demos in a robomimic file."""
    by_op: dict[str, list[int]] = {}
    with h5py.File(path, "r") as f:
        for name in f["data"]:
            demo = f["data"][name]
            op = demo.attrs.get("operator", b"")
            op = op.decode() if isinstance(op, bytes) else str(op)
            by_op.setdefault(op, []).append(demo["actions"].shape[0])
    missing = [s for s in ("better", "worse") if s not in by_op]
    if missing:
        sys.exit(f"{path}: no demos by operator(s) {', '.join(missing)} (needed for NP)")
    return {op: float(np.mean(v)) for op, v in by_op.items()}


#: The methods of Table I and the weights each trains with.
METHODS = (("BC", "none"), ("IQL", "iql"), ("GSR", "gsr"))
#: With cameras: GSR with weights from the camera frames (the self-trained
#: `tcn` encoder, one embedding per camera, concatenated); the policy still
#: sees the low-dim keys.
IMAGE_METHOD = "GSR-img"
#: With cameras: as `IMAGE_METHOD`, with the robot's own state (the
#: backend's `PROPRIO_KEYS`) appended to the embeddings, as a real robot has
#: it beside its cameras.
IMAGE_ROBOT_METHOD = "GSR-img+robot"


#: The paper's denoiser (appendix): 256 wide, 8 layers, 4 heads.
PAPER_DENOISER = {"embed": 256, "layers": 8, "heads": 4}


@dataclasses.dataclass(frozen=True)
class PolicyChoice:
    """The policy every method of a run trains: `kind` (mlp or diffusion),
    the cameras' `backbone` (with pixels), the paper's denoiser size
    (`paper_size`), the minibatch (`batch_size`; None: the policy's, 64
    from pixels through trained encoders) and a frozen `encoder` of the
    cameras in place of the trained ones (`gsr train --policy-encoder`)."""

    kind: str = "mlp"
    backbone: str = "patches"
    paper_size: bool = False
    batch_size: int | None = None
    encoder: str | None = None

    @staticmethod
    def of(a: argparse.Namespace, pixels: bool) -> "PolicyChoice":
        """The choice of the flags of `parser` in `a`, for a run from pixels or not."""
        for flag, given in (("--backbone", a.backbone != "patches"), ("--policy-encoder", a.policy_encoder)):
            if given and not pixels:
                sys.exit(f"{flag} is for --pixels (the policies see no camera otherwise)")
        if a.policy_encoder and a.backbone != "patches":
            sys.exit("--policy-encoder replaces the trained encoders of --backbone: give one of them")
        return PolicyChoice(kind="diffusion" if a.paper_size else a.policy,
                            backbone="resnet18" if a.paper_size and pixels and not a.policy_encoder
                            else a.backbone,
                            paper_size=a.paper_size, batch_size=a.batch_size, encoder=a.policy_encoder)

    def describe(self, pixels: bool) -> str:
        """How results name the policy, e.g. `mlp from pixels (patches)` or
        `mlp from pixels (frozen tcn)`."""
        size = " (the paper's size)" if self.paper_size else ""
        seen = f"frozen {self.encoder.split('=')[0]}" if self.encoder else self.backbone
        return f"{self.kind}{size} from pixels ({seen})" if pixels else f"{self.kind}{size}"


def train_job(data: str, key: str, method: str, weights: str, steps: int, seed: int,
              image_keys: list[str], proprio: list[str] | None = None,
              robot_keys: tuple[str, ...] = (), image_alpha: float | None = None,
              policy: PolicyChoice = PolicyChoice()) -> "gsr.TrainJob":
    """The training job of `method` on subset `key`, training `policy`. With
    `proprio` (a run from pixels) the policy sees only those low-dim keys
    and the cameras of `image_keys` (minibatch 64 unless `policy` sets
    one or sees them through a frozen encoder), and IQL and GSR weigh by
    the frames too. `IMAGE_ROBOT_METHOD`
    appends `robot_keys` to the embeddings; GSR weights from frames use
    `image_alpha` where given."""
    pixels = proprio is not None
    image_method = method in (IMAGE_METHOD, IMAGE_ROBOT_METHOD)
    policy_inputs = {"obs_keys": proprio, "image_keys": image_keys} if pixels else {}
    if pixels and policy.encoder:
        policy_inputs["policy_encoder"] = policy.encoder
    elif pixels:
        policy_inputs["batch_size"] = 64
    if policy.batch_size is not None:
        policy_inputs["batch_size"] = policy.batch_size
    job = gsr.TrainJob(data, filter_key=key, weights="gsr" if image_method else weights,
                       steps=steps, seed=seed, policy=policy.kind, **policy_inputs).to_dict()
    if policy.paper_size:
        job["policy"]["net"].update(PAPER_DENOISER)
    if pixels and not policy.encoder and policy.backbone == "resnet18":
        job["policy"]["vision"]["backbone"] = {"kind": "resnet18", "width": 64}
    if not (image_method or (pixels and weights in ("gsr", "iql"))):
        return gsr.TrainJob.from_dict(job)
    job["weights"]["features"]["encoder"] = {"kind": "tcn"}
    job["weights"]["features"]["image_keys"] = image_keys
    if method == IMAGE_ROBOT_METHOD:
        job["weights"]["features"]["obs_keys"] = list(robot_keys)
    if image_alpha is not None and job["weights"]["kind"] == "gsr":
        job["weights"]["params"]["alpha"] = image_alpha
    return gsr.TrainJob.from_dict(job)


def evaluator(backend, task: str, pool, eval_seeds: list[int]):
    """The evaluator :func:`gsr.run_protocol` calls with each saved
    checkpoint: its rollouts on `eval_seeds` in the simulator processes of
    `pool`, one `(success, steps)` pair each."""
    def evaluate(checkpoint: str) -> list[tuple[bool, int]]:
        return pool.starmap(backend.rollout, [(task, checkpoint, seed) for seed in eval_seeds])
    return evaluate


def run_methods(backend, task: str, out: str, jobs: dict, pool, eval_seeds: list[int], length: dict,
                seeds: int, subsets: list[str], baseline_only: tuple[str, ...] = ()) -> dict:
    """Trains and scores every subset x method x seed of `jobs` (method name
    -> `gsr.TrainJob`) with :func:`gsr.run_protocol` into `out` (checkpoints
    and run records; a run recorded there before is read back), NP against
    the demo `length`s; returns the results dict."""
    return gsr.run_protocol(jobs, subsets=subsets, baseline_only=list(baseline_only), seeds=seeds,
                            rollouts=len(eval_seeds), task=task,
                            evaluate=evaluator(backend, task, pool, eval_seeds),
                            reference={"worse": length["worse"], "better": length["better"]}, out=out)


def run(backend, title: str, a: argparse.Namespace) -> None:
    """Runs the protocol with the parsed flags `a` and writes `results.md`,
    `results.json` and `results-<subset>.png`."""
    if a.quick:
        a.demos, a.seeds, a.rollouts, a.steps = 6, 2, 6, 300
    if os.path.exists(a.out):
        sys.exit(f"{a.out}: already exists; choose a new directory")
    os.makedirs(a.out)
    t0 = time.time()
    keys = a.filter_keys.split(",")
    cameras = tuple(c for c in getattr(a, "cameras", "").split(",") if c)
    image_keys = [f"{c}_image" for c in cameras]
    pixels = getattr(a, "pixels", False)
    if pixels and not cameras:
        sys.exit("--pixels needs --cameras")
    proprio = list(backend.PROPRIO_KEYS) if pixels else None
    # From pixels every method weighs by the frames: GSR-img would repeat GSR.
    image_methods = ((IMAGE_METHOD, "gsr"), (IMAGE_ROBOT_METHOD, "gsr"))
    methods = METHODS + (image_methods if cameras and not pixels else ())
    if a.methods:
        asked = a.methods.split(",")
        unknown = [m for m in asked if m not in dict(methods)]
        if unknown:
            sys.exit(f"--methods {','.join(unknown)}: this run has {', '.join(dict(methods))}")
        methods = tuple(m for m in methods if m[0] in asked)
    image_alpha = getattr(a, "image_alpha", None)
    policy = PolicyChoice.of(a, pixels)
    robot_keys = tuple(getattr(backend, "PROPRIO_KEYS", ()))
    with multiprocessing.get_context("spawn").Pool(a.workers) as pool:
        if a.demos_from:
            data = os.path.abspath(a.demos_from)
            print(f"training on the demos of {data}", flush=True)
        else:
            print(f"recording {a.demos} demos per skill on {a.task}"
                  + (f" with cameras {', '.join(cameras)} at {a.image_size} px" if cameras else ""), flush=True)
            extra = (cameras, a.image_size) if cameras else ()
            demos = generate(backend, a.task, a.demos, pool, extra, skills_for(keys))
            data = os.path.join(a.out, "demos.hdf5")
            robomimic_file.write(data, demos, backend.env_args(a.task))
        length = demo_lengths(data)
        record_s = time.time() - t0
        eval_seeds = [EVAL_SEED0 + i for i in range(a.rollouts)]
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=os.path.dirname(__file__)).stdout.strip()
        notes = {"commit": commit, "date": str(datetime.date.today()), "lengths": length,
                 "record_seconds": round(record_s), "workers": a.workers,
                 "demos_from": data if a.demos_from else None,
                 "cameras": list(cameras), "image_size": a.image_size if cameras else None,
                 "image_alpha": image_alpha, "robot_keys": list(robot_keys) if cameras else None,
                 "policy_sees": (proprio + image_keys) if pixels else "low-dim keys"}
        source = f"the demos of {data}" if a.demos_from else f"{a.demos} demos per skill"
        jobs = {method: train_job(data, keys[0], method, weights, a.steps, 0, image_keys, proprio,
                                  robot_keys, image_alpha, policy)
                for method, weights in methods}
        results = run_methods(backend, a.task, a.out, jobs, pool, eval_seeds, length, a.seeds, keys)
        results["policy"] = policy.describe(pixels)
        results["notes"] = {**results.get("notes", {}), **notes}
        lines = publish(a, title, results, source, t0)
    print("\n".join(lines))


def publish(a: argparse.Namespace, title: str, results: dict, source: str, t0: float) -> list[str]:
    """Writes the protocol's `results` (their `notes` with the time; their
    provenance, the fingerprint of each subset among it, as the protocol
    recorded it) as `results.json`, `results.md` and `results-<subset>.png`
    in `a.out`; returns the lines of `results.md`."""
    notes = results["notes"] = {**results["notes"], "seconds": round(time.time() - t0)}
    runs = results["runs"]
    keys = [k for k in a.filter_keys.split(",") if any(r["subset"] == k for r in runs)]
    path = os.path.join(a.out, "results.json")
    gsr.write_results(path, results)
    gsr.plot_results(path)
    lines = [f"# {title}: BC vs IQL- vs GSR-weighted BC", "",
             f"Commit {notes['commit'] or '?'}, {notes['date']}; {source}, {len(runs)} runs of {a.seeds} "
             f"seeds x {a.rollouts} rollouts, policy: {results['policy']}, {a.steps} steps; "
             f"{notes['seconds']} s in all (recording {notes['record_seconds']} s) with {a.workers} workers. "
             "Mean demo length: " + ", ".join(f"{s} {v:.0f}" for s, v in notes["lengths"].items()) + " steps.", ""]
    for key in keys:
        lines += [f"## {key}", "", gsr.results_table(results, key).rstrip(), ""]
    lines += [f"![{key}](results-{key}.png)" for key in keys]
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return lines
