"""The better operator's share of the GSR weight at the defaults (40%) and
at a 30% effective share, on the three robosuite recordings of the share30
runs (paths as they were on the machine that ran it; gsr module 81f3543).
Weights only, no training; operator_share.txt is its output."""
import numpy as np, gsr, h5py
for task, path in [("square","/var/tmp/square-now/demos.hdf5"),("can","/var/tmp/can-now/demos.hdf5"),("lift","/var/tmp/lift-now/demos.hdf5")]:
    d = gsr.load_dataset(path, filter_key="worse50_better10")
    ends = np.asarray(d["episode_ends"])
    starts = np.concatenate([[0], ends[:-1]])
    with h5py.File(path) as f:
        names = [n.decode() for n in f["mask/worse50_better10"][()]]
        better = set(n.decode() for n in f["mask/better"][()]) if "mask/better" in f else None
    for share in (0.4, 0.3):
        w, rep = gsr.compute_weights(d["features"], d["episode_ends"], d["success"], alpha=0.5, beta1=2.0, beta2="auto", hindsight=0.5, auto_share=share)
        w = np.asarray(w, float)
        isb = np.zeros(len(w), bool)
        for i,(s,e) in enumerate(zip(starts, ends)):
            if better is not None and names[i] in better: isb[s:e] = True
        print(task, share, "beta2", rep["beta2"], "better frames %.3f of frames, %.3f of weight; mean w better %.2f worse %.2f" % (isb.mean(), w[isb].sum()/w.sum(), w[isb].mean(), w[~isb].mean()))
