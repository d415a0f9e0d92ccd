import sys, json, numpy as np, h5py, gsr
from scipy.spatial import cKDTree

def analyse(path, fk, pick=None):
    d = gsr.load_dataset(path, filter_key=fk)
    f = h5py.File(path)
    names = d["episode_names"]
    ops = [f[f"data/{n}"].attrs["operator"] for n in names]
    ends = np.asarray(d["episode_ends"]); starts = np.r_[0, ends[:-1]]
    X = np.asarray(d["features"]); succ = np.asarray(d["success"], bool)
    if pick:  # (worse, better) counts
        keep = []
        cnt = {"worse": 0, "better": 0}
        for i, o in enumerate(ops):
            if o in pick and cnt[o] < pick[o]:
                cnt[o] += 1; keep.append(i)
            elif o not in pick and not succ[i]:
                keep.append(i)
        idx = np.concatenate([np.arange(starts[i], ends[i]) for i in keep])
        lens = np.array([ends[i]-starts[i] for i in keep])
        X = X[idx]; ends = np.cumsum(lens); starts = np.r_[0, ends[:-1]]
        ops = [ops[i] for i in keep]; succ = succ[keep]
    w, rep = gsr.compute_weights(X, ends, succ)
    ep = np.repeat(np.arange(len(ends)), ends - starts)
    opf = np.array([ops[e] for e in ep]); sf = succ[ep]
    better = (opf == "better") & sf; worse = (opf != "better") & sf
    mass_b = w[better].sum() / w.sum()
    # coverage: each worse frame's nearest better frame vs nearest frame of another worse demo
    tb = cKDTree(X[better])
    db, _ = tb.query(X[worse])
    tw = cKDTree(X[worse]); dd, ii = tw.query(X[worse], k=60)
    epw = ep[worse]
    other = epw[ii] != epw[:, None]
    dw = np.where(other, dd, np.inf).min(1)
    # typical step length within episodes
    step = np.median(np.linalg.norm(np.diff(X, axis=0), axis=1))
    r = dict(path=path.split('/')[-2] if 'now' in path else path, frames=len(X), beta2=rep["beta2"],
             share=rep.get("effective_share"), mass_better=round(float(mass_b), 3),
             frac_better_frames=round(float(better.mean()), 3),
             mean_w_better=round(float(w[better].mean()), 2), mean_w_worse=round(float(w[worse].mean()), 2),
             cover_ratio_med=round(float(np.median(db / np.maximum(dw, 1e-12))), 2),
             cover_db_steps_med=round(float(np.median(db) / step), 2),
             cover_dw_steps_med=round(float(np.median(dw) / step), 2),
             uncovered_5steps=round(float((db > 5 * step).mean()), 3))
    print(json.dumps(r), flush=True)

for spec in sys.argv[1:]:
    p, fk, pk = spec.split(":")
    pick = None
    if pk:
        wv, bv = pk.split("+"); pick = {"worse": int(wv), "better": int(bv)}
    analyse(p, fk or None, pick)
