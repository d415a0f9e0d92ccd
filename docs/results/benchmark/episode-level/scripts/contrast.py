import sys, json, numpy as np, h5py, gsr

def share(w):
    return w.sum()**2 / (len(w) * (w*w).sum())

def load(path, fk, pick):
    d = gsr.load_dataset(path, filter_key=fk)
    f = h5py.File(path)
    names = d["episode_names"]
    ops = [f[f"data/{n}"].attrs["operator"] for n in names]
    labels = [np.asarray(f[f"data/{n}/step_labels"]) for n in names]
    ends = np.asarray(d["episode_ends"]); starts = np.r_[0, ends[:-1]]
    X = np.asarray(d["features"]); succ = np.asarray(d["success"], bool)
    keep = list(range(len(ends)))
    if pick:
        keep = []; cnt = {"worse": 0, "better": 0}
        for i, o in enumerate(ops):
            if not succ[i]: keep.append(i)
            elif o in pick and cnt[o] < pick[o]: cnt[o] += 1; keep.append(i)
    idx = np.concatenate([np.arange(starts[i], ends[i]) for i in keep])
    lens = np.array([ends[i]-starts[i] for i in keep])
    lab = np.concatenate([labels[i] for i in keep])
    return X[idx], np.cumsum(lens), succ[keep], [ops[i] for i in keep], lab

def auc(w, bad):
    from scipy.stats import rankdata
    r = rankdata(w); nb = bad.sum(); ng = len(w) - nb
    return 1 - (r[bad].sum() - nb*(nb+1)/2) / (nb*ng)

def transform(w, ep, succ, g):
    if g == 0: return w
    m = np.bincount(ep, weights=w) / np.bincount(ep)
    mm = m[succ].mean()
    fac = np.where(succ, (m / mm) ** g, 0.0) if np.isfinite(g) else None
    return w * fac[ep]

def run(spec):
    p, fk, pk = spec.split(":")
    pick = None
    if pk: wv, bv = pk.split("+"); pick = {"worse": int(wv), "better": int(bv)}
    X, ends, succ, ops, lab = load(p, fk or None, pick)
    starts = np.r_[0, ends[:-1]]; ep = np.repeat(np.arange(len(ends)), ends - starts)
    better = np.array([o == "better" for o in ops])[ep] & succ[ep]
    bad = (lab != 0) | ~succ[ep]
    cache = {}
    def W(b2):
        if b2 not in cache:
            cache[b2] = compute(b2)
        return cache[b2]
    def compute(b2):
        w, rep = gsr.compute_weights(X, ends, succ, beta2=b2)
        return np.asarray(w, float)
    out = {"data": p.split('/')[-2] if 'now' in p else p + ":" + pk}
    for g in [0, 1, 2]:
        lo, hi = 0.0, 8.0
        for _ in range(14):
            mid = 0.5*(lo+hi)
            if share(transform(W(mid), ep, succ, g)) > 0.4: lo = mid
            else: hi = mid
        w = transform(W(hi), ep, succ, g)
        out[f"g{g}"] = dict(b2=round(hi, 3), mass_b=round(float(w[better].sum()/w.sum()), 3),
                           auc=round(float(auc(w, bad)), 3), share=round(float(share(w)), 3),
                           wmax=round(float(w.max()/w.mean()), 1))
    print(json.dumps(out), flush=True)

for s in sys.argv[1:]: run(s)
