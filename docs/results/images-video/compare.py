"""Compares GSR weights (gsr weight sidecars) computed from the same demos
through different inputs: mean weight of each operator's demos, and the
Spearman correlation of the per-frame weights between every two inputs.

    python compare.py DATASET.hdf5 NAME=weights.parquet [NAME=weights.parquet ...]
"""

import sys

import h5py
import numpy as np
import pyarrow.parquet as pq


def ranks(x):
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    return r


def main():
    f = h5py.File(sys.argv[1], "r")
    operator = {int(k.split("_")[1]): f["data"][k].attrs["operator"] for k in f["data"]}
    runs = {}
    for arg in sys.argv[2:]:
        name, path = arg.split("=", 1)
        t = pq.read_table(path, columns=["episode_index", "frame_index", "weight"])
        key = np.stack([t["episode_index"].to_numpy(), t["frame_index"].to_numpy()], 1)
        order = np.lexsort((key[:, 1], key[:, 0]))
        runs[name] = (key[order], t["weight"].to_numpy()[order])
    print("| input | mean weight, better | mean weight, worse | better / worse |")
    print("|---|---|---|---|")
    for name, (key, w) in runs.items():
        ops = np.array([operator[int(e)] for e in key[:, 0]])
        b, wo = w[ops == "better"].mean(), w[ops == "worse"].mean()
        print(f"| {name} | {b:.3f} | {wo:.3f} | {b / wo:.2f} |")
    names = list(runs)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert (runs[a][0] == runs[b][0]).all(), f"{a} and {b} weight different frames"
            rho = np.corrcoef(ranks(runs[a][1]), ranks(runs[b][1]))[0, 1]
            print(f"Spearman {a} vs {b}: {rho:.3f}")


if __name__ == "__main__":
    main()
