"""Weights-only diagnostics of retrieval settings: `python weights_diag.py
value-scale` (needs prototype.patch applied) or `python weights_diag.py
retrieval`; one JSON line per recording on stdout."""
import sys, json, os, tempfile, numpy as np, h5py, gsr
from scipy.stats import rankdata
def auc(w, bad):
    r = rankdata(w); nb = bad.sum(); ng = len(w) - nb
    return 1 - (r[bad].sum() - nb*(nb+1)/2) / (nb*ng)
def share(w): return w.sum()**2 / (len(w) * (w*w).sum())
def run(path, fk, extra):
    tmp = tempfile.mkdtemp()
    out = os.path.join(tmp, "w.npy")
    job = {"data": {"path": path, **({"filter_key": fk} if fk else {})}, "params": {"failed": "exclude", "hindsight": 0.5, **extra}, "outputs": {"weights": out}}
    r = gsr.weigh(job, progress=False)
    return np.load(out).astype(float), r["report"]
GRIDS = {
    "value-scale": [("hops", {}), ("nbhd", {"value_scale": "neighbourhood"}), ("hops30", {"auto_share": 0.3}),
                    ("nbhd30", {"value_scale": "neighbourhood", "auto_share": 0.3})],
    "retrieval": [("K8", {"neighbors": 8}), ("K16", {}), ("K32", {"neighbors": 32}), ("K64", {"neighbors": 64}),
                  ("b1_1", {"beta1": 1.0}), ("b1_4", {"beta1": 4.0})],
}
grid = GRIDS[sys.argv[1]]
for path, fk in [("/var/tmp/can-now/demos.hdf5", "worse50_better10"), ("/var/tmp/square-now/demos.hdf5", "worse50_better10"),
                 ("/var/tmp/lift-now/demos.hdf5", "worse50_better10"), ("/var/tmp/k-diag/pp-11.hdf5", "m"), ("/var/tmp/k-diag/pp-14.hdf5", "m")]:
    d = gsr.load_dataset(path, filter_key=fk)
    f = h5py.File(path)
    names = d["episode_names"]
    ops = np.array([f[f"data/{n}"].attrs.get("operator", "?") for n in names])
    lab = np.concatenate([np.asarray(f[f"data/{n}/step_labels"]) for n in names])
    ends = np.asarray(d["episode_ends"]); ep = np.repeat(np.arange(len(ends)), np.diff(np.r_[0, ends]))
    succ = np.asarray(d["success"], bool)
    bad = (lab != 0) | ~succ[ep]; better = ops[ep] == "better"
    row = {"d": path.split("/")[-2] + "/" + path.split("/")[-1]}
    for name, extra in grid:
        w, rep = run(path, fk, extra)
        row[name] = dict(b2=round(rep["beta2"], 3), share=round(share(w), 3), better=round(w[better].sum()/w.sum(), 3),
                         auc=round(auc(w, bad), 3), pause=round(w[lab == 1].mean(), 2) if (lab == 1).any() else None)
    print(json.dumps(row), flush=True)
