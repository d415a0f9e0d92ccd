import sys, json, numpy as np
sys.argv, specs = sys.argv[:1], sys.argv[1:]
exec(open('contrast.py').read().split("def run(spec):")[0])
def run(spec):
    p, fk, pk = spec.split(":")
    pick = None
    if pk: wv, bv = pk.split("+"); pick = {"worse": int(wv), "better": int(bv)}
    X, ends, succ, ops, lab = load(p, fk or None, pick)
    starts = np.r_[0, ends[:-1]]; ep = np.repeat(np.arange(len(ends)), ends - starts)
    isb = np.array([o == "better" for o in ops])
    better = isb[ep] & succ[ep]
    bad = (lab != 0) | ~succ[ep]
    w, rep = gsr.compute_weights(X, ends, succ)
    w = np.asarray(w, float)
    m = np.bincount(ep, weights=w) / np.bincount(ep)
    s = succ
    # demo-level AUC better vs worse (successful only)
    mb, mw = m[isb & s], m[~isb & s]
    dauc = np.mean([(x > mw).mean() + 0.5*(x == mw).mean() for x in mb])
    out = dict(data=p.split('/')[-2] if 'now' in p else p + ":" + pk, demo_auc=round(float(dauc), 3))
    for tgt in [0.4, 0.25]:
        lo, hi = 0.0, 64.0
        for _ in range(30):
            g = 0.5*(lo+hi)
            wd = np.where(s, (m/m[s].mean())**g, 0)[ep]
            if share(wd) > tgt: lo = g
            else: hi = g
        wd = np.where(s, (m/m[s].mean())**hi, 0)[ep]
        out[f"demo{tgt}"] = dict(gamma=round(hi, 2), mass_b=round(float(wd[better].sum()/wd.sum()), 3), auc=round(float(auc(wd, bad)), 3))
    print(json.dumps(out), flush=True)
for s_ in specs: run(s_)
