"""gsr.distributed on local Ray clusters of 1 and 2 worker CPUs, beside the
single-machine run, on the synthetic demos of `gsr bench weights`:

    cd python && python -m gsr_bench.distributed_scale [--gsr ../target/release/gsr]
        [--frames 1000000] [--dim 64] [--cpus 1,2] [--blocks N]

Prints the wall time of each run, the distributed pass 1, the compute
seconds per task and per vertex pair, and checks that every run gives the
single-machine weights. `--cli` also times the command line on each
cluster, `gsr weight FEATURES --ray ADDRESS` beside a plain `gsr weight`
(the features' temporary copy, the Python process and the local rest of
the run included), and checks that both write the same bytes. Starts and stops its own clusters
(`gsr.distributed.local_cluster`); needs `ray` (python/requirements-test.txt).
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import gsr
import gsr.distributed as gd


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--gsr", default="../target/release/gsr", help="the gsr binary [default: ../target/release/gsr]")
    p.add_argument("--frames", type=int, default=1_000_000, help="frames [default: 1000000]")
    p.add_argument("--dim", type=int, default=64, help="feature dimension [default: 64]")
    p.add_argument("--cpus", default="1,2", help="worker CPUs of each cluster [default: 1,2]")
    p.add_argument("--blocks", type=int, help="blocks [default: gsr.distributed's]")
    p.add_argument("--cli", action="store_true", help="also time `gsr weight --ray` [default: off]")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "features.npz"
        subprocess.run(
            [args.gsr, "bench", "weights", "--frames", str(args.frames), "--dim", str(args.dim),
             "--out-of-core", str(path)],
            check=True, capture_output=True,
        )
        data = np.load(path)
        x, ends = data["features"], data["episode_ends"]
        t = time.perf_counter()
        want, report = gsr.compute_weights(x, ends)
        local = time.perf_counter() - t
        v = report["vertices"]
        print(f"{args.frames} frames x {args.dim}, {v} vertices")
        print(f"single machine ({report['threads']} threads): {local:.2f}s "
              f"(k-NN {report['seconds']['knn']:.2f}s, edges {report['seconds']['edges']:.2f}s)")
        print(f"{'worker CPUs':>11} {'blocks':>6} {'tasks':>5} {'wall (s)':>9} {'pass 1 (s)':>10} "
              f"{'task s: min/median/max':>24} {'ns per pair-core':>16} {'edge rescan (s)':>15} {'rows':>7}")
        def gsr_weight(out, *extra):
            t = time.perf_counter()
            subprocess.run([args.gsr, "weight", str(path), "--out", str(out), *extra],
                           check=True, capture_output=True)
            return time.perf_counter() - t

        cli = {}
        if args.cli:
            cli["local"] = gsr_weight(Path(tmp) / "local.npy")
            print(f"gsr weight, single machine: {cli['local']:.2f}s")
        for cpus in [int(c) for c in args.cpus.split(",")]:
            with gd.local_cluster(cpus) as address:
                t = time.perf_counter()
                got, rep = gd.compute_weights(x, ends, address=address, blocks=args.blocks)
                wall = time.perf_counter() - t
                if args.cli:
                    out = Path(tmp) / f"ray{cpus}.npy"
                    blocks = ["--ray-blocks", str(args.blocks)] if args.blocks else []
                    cli[cpus] = gsr_weight(out, "--ray", address, "--ray-python", sys.executable, *blocks)
                    same = out.read_bytes() == (Path(tmp) / "local.npy").read_bytes()
                    assert same, "gsr weight --ray wrote other weights"
            assert np.array_equal(got, want), "distributed weights differ"
            d = rep["distributed"]
            ts = np.array(d["task_seconds"])
            per_pair = 1e9 * ts.sum() / (v * (v + 1) / 2)
            print(f"{cpus:>11} {d['blocks']:>6} {d['tasks']:>5} {wall:>9.2f} {d['pass1_seconds']:>10.2f} "
                  f"{ts.min():>8.2f}/{np.median(ts):.2f}/{ts.max():.2f} {per_pair:>16.3f} "
                  f"{d['edge_rescan_seconds']:>15.2f} {d['edge_rescan_rows']:>7}")
        for cpus, seconds in cli.items():
            if cpus != "local":
                print(f"gsr weight --ray, {cpus} worker CPUs: {seconds:.2f}s "
                      f"({seconds / cli['local']:.2f}x the single machine)")
        print("every distributed run gave the single-machine weights")


if __name__ == "__main__":
    main()
