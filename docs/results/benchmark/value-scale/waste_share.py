"""The share of each operator's frames its step labels call waste (1: pause,
2: failed attempt; 3: detour), per recording; no weights, no training."""
import numpy as np, h5py, json
for path, fk in [("/var/tmp/can-now/demos.hdf5", "worse50_better10"), ("/var/tmp/square-now/demos.hdf5", "worse50_better10"),
                 ("/var/tmp/lift-now/demos.hdf5", "worse50_better10"), ("/var/tmp/k-diag/pp-11.hdf5", "m"), ("/var/tmp/k-diag/pp-14.hdf5", "m")]:
    f = h5py.File(path)
    names = [n.decode() for n in f[f"mask/{fk}"][()]]
    out = {}
    for op in ("worse", "better"):
        labs = [np.asarray(f[f"data/{n}/step_labels"]) for n in names if f[f"data/{n}"].attrs.get("operator") == op]
        if not labs: continue
        allv = np.concatenate(labs)
        out[op] = dict(frames=int(np.mean([len(l) for l in labs])), waste=round(float((allv != 0).mean()), 3),
                       by_kind={int(k): round(float((allv == k).mean()), 3) for k in np.unique(allv) if k != 0})
    print('/'.join(path.split('/')[-2:]), json.dumps(out))
