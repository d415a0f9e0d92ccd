import sys, json, numpy as np, gsr, os
path, key, out, task = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
seeds = int(os.environ.get("SEEDS", 5)); rollouts = int(os.environ.get("ROLLOUTS", 100))
variants = os.environ.get("VARIANTS", "demo40").split(",")
os.makedirs(out, exist_ok=True)
d = gsr.load_dataset(path, filter_key=key)
ends = np.asarray(d["episode_ends"]); starts = np.r_[0, ends[:-1]]
succ = np.asarray(d["success"], bool)
ep = np.repeat(np.arange(len(ends)), ends - starts)
w, rep = gsr.compute_weights(d["features"], ends, succ)
w = np.asarray(w, float)
def share(x): return x.sum()**2 / (len(x) * (x*x).sum())
m = np.bincount(ep, weights=w) / np.bincount(ep)
def demo_factor(tgt):
    lo, hi = 0.0, 64.0
    for _ in range(40):
        g = 0.5*(lo+hi)
        if share(np.where(succ, (m/m[succ].mean())**g, 0)[ep]) > tgt: lo = g
        else: hi = g
    return np.where(succ, (m/m[succ].mean())**hi, 0)[ep], hi
job = dict(filter_key=key)
methods = {"BC": gsr.TrainJob(path, **job), "GSR": gsr.TrainJob(path, weights="gsr", **job)}
info = {}
for v in variants:
    if v.startswith("demo"):
        wd, g = demo_factor(int(v[4:]) / 100)
    elif v.startswith("hyb"):  # frame weights times the demo factor of demoNN
        f_, g = demo_factor(int(v[3:]) / 100); wd = w * f_
    wd = wd / wd.mean()
    info[v] = dict(gamma=g, share=share(wd))
    p = os.path.join(out, f"w-{v}.parquet")
    if os.path.exists(p): os.remove(p)
    gsr.write_weights(p, wd.astype(np.float32), d)
    methods[v] = gsr.TrainJob(path, weights=p, **job)
print(json.dumps(info), flush=True)
res = gsr.run_protocol(methods, subsets=[key], seeds=seeds, rollouts=rollouts, task=task,
                       reference="dataset", out=out, progress=False)
gsr.write_results(os.path.join(out, "results.json"), res)
print(gsr.results_table(res, key))
