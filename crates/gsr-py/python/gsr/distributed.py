"""GSR weights with the exact neighbour search spread over a Ray cluster.

The expensive parts of an exact GSR run are pass 1 of the neighbour search,
the screening GEMM over every pair of vertices, and on dense data the
rescan of the vertices whose edge ball overflows their candidate lists.
Here the vertices are cut into ``B`` blocks and each of the ``B (B + 1) / 2``
block pairs becomes a Ray task; the workers run gsr's Rust kernel
(:func:`gsr._gsr.tile_lists`) on two blocks of screening rows taken from the
object store and return each vertex's 64 smallest screening values. The
driver merges them, runs the exact resolution and the tolerances, and hands
the overflowing vertices to a second round of block-pair tasks
(:func:`gsr._gsr.overflow_pairs`), which return the candidate pairs the
driver then decides with exact distances; graph search and retrieval run on
the driver. The weights are bit-identical to :func:`gsr.compute_weights` on
one machine. A worker that dies mid-task is retried by Ray
(``max_retries``) and the result does not change.

Every node needs this ``gsr`` module installed in the Python that runs its
Ray workers. From the command line::

    ray get-auth-token --generate         # Ray 2.61: copy ~/.ray/auth_token to every node
    ray start --head                      # on the head node
    ray start --address HEAD:6379         # on every other node
    python -m gsr.distributed DATASET --out weights.parquet --address HEAD:6379
    gsr weight DATASET --out weights.parquet --ray HEAD:6379   # the same, from gsr itself

``gsr weight --ray`` builds the features as ``gsr weight`` does (keys,
encoders, normalisation), hands them to ``python -m gsr.distributed
--search-only`` for pass 1 and computes the rest on its own machine, the edge
rescan included; :func:`compute_weights` sends that rescan to the cluster as
well.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import secrets
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterator, Optional, Sequence, Tuple

import numpy as np

from . import _gsr

#: Environment variable naming a file: the first task to start while the
#: file does not exist creates it and kills its own worker process, so tests
#: can check that Ray's retry gives the same weights.
CRASH_ONCE_ENV = "GSR_DISTRIBUTED_CRASH_ONCE"


def _crash_once() -> None:
    marker = os.environ.get(CRASH_ONCE_ENV)
    if not marker:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.close(fd)
    os._exit(1)


def _tile(a, b, cap: int, threads: int):
    """A task: the lists of block pair ``(a, b)`` and the seconds they took."""
    _crash_once()
    t = time.perf_counter()
    lists = _gsr.tile_lists(a, b, cap, threads)
    return lists, time.perf_counter() - t


def _edge_tile(a, b, threads: int):
    """An edge task: the candidate pairs of block pair ``(a, b)`` and its seconds."""
    _crash_once()
    t = time.perf_counter()
    pairs = _gsr.overflow_pairs(a, b, threads)
    return pairs, time.perf_counter() - t


def _run_pairs(task, blocks, extra, seconds, stage=None):
    """Runs ``task`` on every block pair ``i <= j`` of ``blocks`` (object refs),
    yields each result as it arrives and records its seconds; with a
    ``stage`` name, prints a progress line to stderr as tasks finish."""
    import ray

    pending = {
        task.remote(blocks[i], blocks[j] if i != j else None, *extra): (i, j)
        for i in range(len(blocks))
        for j in range(i, len(blocks))
    }
    total, t0 = len(pending), time.perf_counter()
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            result, secs = ray.get(ref)
            seconds.append(secs)
            if stage:
                finished = total - len(pending) + 1
                print(f"\r{stage}: {finished}/{total} tasks, {time.perf_counter() - t0:.1f}s",
                      end="\n" if finished == total else "", file=sys.stderr, flush=True)
            yield pending.pop(ref), result


# Parameters unset (``None``) by default, which :func:`gsr.default_params`
# leaves out.
_UNSET_BY_DEFAULT = ("auto_share",)


def _settings(params: dict) -> dict:
    settings = _gsr.default_params()
    unknown = sorted(set(params) - set(settings) - set(_UNSET_BY_DEFAULT))
    if unknown:
        raise TypeError(
            f"unknown GSR parameter(s) {', '.join(unknown)} (known: {', '.join(settings)})"
        )
    settings.update(params)
    return settings


@contextlib.contextmanager
def local_cluster(num_cpus: int, env: Optional[Dict[str, str]] = None) -> Iterator[str]:
    """A throwaway Ray cluster on this machine, for trying
    :func:`compute_weights` and for tests: ``ray start --head`` (the ``ray``
    beside this Python) on a free localhost port with ``num_cpus`` worker
    CPUs and ``env`` added to its environment; yields the address and runs
    ``ray stop --force`` on exit (which stops every Ray process of this
    user on the machine).

    Ray 2.61 (the version tested) refuses to start a cluster without an
    authentication token unless ``RAY_AUTH_MODE=disabled``. The cluster gets this process's
    ``RAY_AUTH_TOKEN``, and when none is set a random one is made and set
    here, so that this process (and the processes it starts) can join.
    """
    os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = Path(sys.executable).with_name("ray")
    cluster_env = {**os.environ, **(env or {}), "RAY_USAGE_STATS_ENABLED": "0"}
    start = [str(ray), "start", "--head", f"--port={port}", f"--num-cpus={num_cpus}",
             "--include-dashboard=false", "--disable-usage-stats"]
    res = subprocess.run(start, env=cluster_env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"ray start failed ({res.returncode}): {res.stderr.strip()}")
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([str(ray), "stop", "--force"], capture_output=True)


@contextlib.contextmanager
def _connected(address: Optional[str]) -> Iterator[float]:
    """Joins the cluster at ``address`` (default: the one this process is
    connected to, else a local Ray started here and stopped on exit) and
    yields its CPUs."""
    import ray

    started = not ray.is_initialized()
    if started:
        if address is None:
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        yield ray.cluster_resources().get("CPU", 1.0)
    finally:
        if started:
            ray.shutdown()


def _split(features, episode_ends, settings: dict, blocks: Optional[int], cpus: float, task_cpus: int):
    """The driver's split search, with ``blocks`` defaulting to
    ``ceil(sqrt(8 x task slots))`` (about four tasks per slot)."""
    if settings.get("knn") == "approx":
        raise ValueError("gsr.distributed runs the exact neighbour search, not knn='approx'")
    slots = max(1, int(cpus // max(task_cpus, 1)))
    if blocks is None:
        blocks = max(1, math.ceil(math.sqrt(8 * slots)))
    return _gsr.SplitSearch(features, episode_ends, json.dumps(settings), blocks)


def _search_pass(split, task_cpus: int, max_retries: int, stage: Optional[str]) -> dict:
    """Pass 1 on the cluster: every block pair a task, merged into ``split``
    as results arrive; returns the pass's statistics."""
    import ray

    t0 = time.perf_counter()
    refs = [ray.put(split.block(b)) for b in range(len(split.blocks))]
    task = ray.remote(num_cpus=task_cpus, max_retries=max_retries)(_tile)
    seconds = []
    for pair, lists in _run_pairs(task, refs, (split.cap, task_cpus), seconds, stage):
        split.add(pair, lists)
    return {
        "blocks": len(split.blocks),
        "tasks": len(split.tasks),
        "task_cpus": task_cpus,
        "pass1_seconds": time.perf_counter() - t0,
        "task_seconds": seconds,
    }


def search_to_file(
    features: np.ndarray,
    episode_ends: Sequence[int],
    path: str | os.PathLike,
    *,
    address: Optional[str] = None,
    blocks: Optional[int] = None,
    task_cpus: int = 1,
    max_retries: int = 3,
    progress: bool = False,
    **params: Any,
) -> dict:
    """Pass 1 of the exact neighbour search on Ray, written to ``path`` as a
    saved search (the ``.npz`` of ``gsr weight --save-search``, without
    column statistics) for a run elsewhere to finish: ``gsr weight --ray``
    calls this through ``python -m gsr.distributed --search-only`` and
    computes the rest itself. Takes :func:`compute_weights`'s arguments
    (only ``stride``, ``tol_neighbors`` and ``neighbors`` of the GSR
    keywords matter here) and returns the statistics of
    ``report["distributed"]`` for pass 1.
    """
    settings = _settings(params)
    with _connected(address) as cpus:
        split = _split(features, episode_ends, settings, blocks, cpus, task_cpus)
        stats = _search_pass(split, task_cpus, max_retries, "neighbour search" if progress else None)
        split.save(path)
    return {"cluster_cpus": cpus, **stats}


def compute_weights(
    features: np.ndarray,
    episode_ends: Sequence[int],
    success: Optional[Sequence[bool]] = None,
    *,
    address: Optional[str] = None,
    blocks: Optional[int] = None,
    task_cpus: int = 1,
    max_retries: int = 3,
    normalize: str = "none",
    threads: Optional[int] = None,
    save_search: Optional[str | os.PathLike] = None,
    progress: bool = False,
    **params: Any,
) -> Tuple[np.ndarray, dict]:
    """GSR weights of every frame, pass 1 of the exact search on Ray.

    Takes what :func:`gsr.compute_weights` takes (``features`` frames x D,
    ``episode_ends``, ``success``, the GSR keywords ``stride``,
    ``tol_neighbors``, ``neighbors``, ``alpha``, ``beta1``, ``beta2``,
    ``max_aug_degree``, ``failed``, ``hindsight``, ``auto_share``, ``still``; the search is exact) and returns the same
    ``(weights, report)``, with the same weights. ``address``: the cluster to
    join (default: the one this process is connected to, else a local Ray
    started for the call and stopped after it). ``blocks``: blocks of
    vertices (default ``ceil(sqrt(8 x task slots))``, so about four tasks
    per slot); each task uses ``task_cpus`` Ray CPUs and as many threads;
    ``max_retries``: how often Ray reruns a task whose worker died. The
    edge rescan uses as many blocks of the overflowing vertices.
    ``threads`` limits the driver's threads; ``progress`` prints the tasks
    finished of each round to stderr. ``save_search`` writes the
    search as :func:`gsr.compute_weights` does, so a later run on the grown
    dataset can ``update_search`` from it. ``report["distributed"]`` holds
    the blocks, tasks, cluster CPUs, the wall time of the distributed pass
    and each task's compute seconds, and the same of the edge rescan (the
    overflowing rows, its wall seconds, each edge task's seconds).
    """
    import ray

    settings = _settings(params)
    rounds = ("neighbour search", "edge rescan") if progress else (None, None)
    with _connected(address) as cpus:
        split = _split(features, episode_ends, settings, blocks, cpus, task_cpus)
        stats = _search_pass(split, task_cpus, max_retries, rounds[0])
        edge_task = ray.remote(num_cpus=task_cpus, max_retries=max_retries)(_edge_tile)
        edge = {"seconds": [], "wall": 0.0, "rows": 0}

        def scan(ids, rows, sq, limits):
            t = time.perf_counter()
            n = len(ids)
            size = -(-n // min(stats["blocks"], n))
            parts = [
                ray.put((ids[s : s + size], rows[s : s + size], sq[s : s + size], limits[s : s + size]))
                for s in range(0, n, size)
            ]
            found = [r for _, r in _run_pairs(edge_task, parts, (task_cpus,), edge["seconds"], rounds[1])]
            edge["wall"] += time.perf_counter() - t
            edge["rows"] = n
            return tuple(
                np.concatenate([f[k] for f in found]) for k in range(3)
            )

        weights, report = split.weights(
            features,
            episode_ends,
            success,
            normalize=normalize,
            threads=threads,
            save_search=save_search,
            scan=scan,
        )
    report["distributed"] = {
        **stats,
        "cluster_cpus": cpus,
        "edge_rescan_rows": edge["rows"],
        "edge_rescan_seconds": edge["wall"],
        "edge_task_seconds": edge["seconds"],
    }
    return weights, report


def _parser() -> argparse.ArgumentParser:
    d = _gsr.default_params()
    p = argparse.ArgumentParser(
        prog="python -m gsr.distributed",
        description="GSR weights of a dataset (as `gsr weight` reads it) with pass 1 of the "
        "exact neighbour search on a Ray cluster; the weights equal `gsr weight`'s.",
    )
    p.add_argument("dataset", help="robomimic .hdf5, LeRobot directory, zarr, .npz or RLDS")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", help="weights: .parquet sidecar or .npy")
    out.add_argument("--search-only", metavar="FILE.npz",
                     help="run pass 1 only and write the search there (as gsr weight --ray does); "
                     "of the GSR settings only --stride, --tol-neighbors and --neighbors apply")
    p.add_argument("--address", help="Ray cluster address [default: a local Ray for this run]")
    p.add_argument("--blocks", type=int, help="blocks of vertices [default: ceil(sqrt(8 x task slots))]")
    p.add_argument("--task-cpus", type=int, default=1, help="Ray CPUs (and threads) per task [default: 1]")
    p.add_argument("--obs-keys", help="comma-separated observation keys [default: the format's]")
    p.add_argument("--filter-key", help="robomimic mask of the demos to read [default: all]")
    p.add_argument("--feature-norm", choices=["zscore", "minmax", "none"], help="[default: the format's]")
    p.add_argument("--stride", type=int, default=d["stride"], help=f"vertex stride [default: {d['stride']}]")
    p.add_argument("--tol-neighbors", type=int, default=d["tol_neighbors"], help=f"M [default: {d['tol_neighbors']}]")
    p.add_argument("--neighbors", type=int, default=d["neighbors"], help=f"K [default: {d['neighbors']}]")
    p.add_argument("--alpha", default=d["alpha"], help=f"a number or auto [default: {d['alpha']}]")
    p.add_argument("--beta1", type=float, default=d["beta1"], help=f"[default: {d['beta1']}]")
    p.add_argument("--beta2", default=d["beta2"], help=f"a number or auto [default: {d['beta2']}]")
    p.add_argument("--max-aug-degree", type=int, help="cap on augmented edges per vertex [default: none]")
    p.add_argument("--failed", choices=["reach", "exclude"], default=d["failed"],
                   help=f"what failed episodes' transitions are worth [default: {d['failed']}]")
    p.add_argument("--hindsight", type=float, default=d["hindsight"],
                   help=f"share of the own continuation's waste charged to a value, 0 to 1 [default: {d['hindsight']}]")
    p.add_argument("--auto-share", type=float,
                   help="the effective share --beta2 auto aims at, above 0 and at most 1 [default: 0.4]")
    p.add_argument("--still", type=_still, default=d["still"],
                   help="still frames (step to the next below this multiple of the neighbours' "
                        f"median step, above 0 and at most 1) weigh 0, or off [default: {d['still']}]")
    p.add_argument("--normalize", choices=["none", "mean1"], default="none", help="[default: none]")
    return p


def _still(text: str) -> Optional[float]:
    """``--still``: a threshold, or ``off`` for none."""
    return None if text.strip().lower() == "off" else float(text)


def main(argv: Optional[Sequence[str]] = None) -> None:
    """``python -m gsr.distributed``: weights a dataset and writes them."""
    args = _parser().parse_args(argv)
    data = _gsr.load_dataset(
        args.dataset,
        args.obs_keys.split(",") if args.obs_keys else None,
        args.filter_key,
        feature_norm=args.feature_norm,
    )
    if args.search_only:
        stats = search_to_file(
            data["features"],
            data["episode_ends"],
            args.search_only,
            address=args.address,
            blocks=args.blocks,
            task_cpus=args.task_cpus,
            progress=True,
            stride=args.stride,
            tol_neighbors=args.tol_neighbors,
            neighbors=args.neighbors,
        )
        print(
            f"pass 1 in {stats['tasks']} tasks over {stats['cluster_cpus']:.0f} CPUs: "
            f"{stats['pass1_seconds']:.2f}s; wrote {args.search_only}",
            file=sys.stderr,
        )
        return
    alpha, beta2 = (v if v == "auto" else float(v) for v in (args.alpha, args.beta2))
    params = dict(
        stride=args.stride,
        tol_neighbors=args.tol_neighbors,
        neighbors=args.neighbors,
        alpha=alpha,
        beta1=args.beta1,
        beta2=beta2,
        max_aug_degree=args.max_aug_degree,
        failed=args.failed,
        hindsight=args.hindsight,
        auto_share=args.auto_share,
        still=args.still,
    )
    w, report = compute_weights(
        data["features"],
        data["episode_ends"],
        data["success"],
        address=args.address,
        blocks=args.blocks,
        task_cpus=args.task_cpus,
        normalize=args.normalize,
        progress=True,
        **params,
    )
    _gsr.write_weights(args.out, w, data, report=report, params=_settings(params))
    dist = report["distributed"]
    print(
        f"{report['frames']} frames, {report['vertices']} vertices; pass 1 in "
        f"{dist['tasks']} tasks over {dist['cluster_cpus']:.0f} CPUs: {dist['pass1_seconds']:.2f}s; "
        f"total {report['seconds']['total']:.2f}s on the driver; wrote {args.out}"
    )


if __name__ == "__main__":
    main()
