import sys, os, json, multiprocessing, importlib, numpy as np, gsr
from gsr_bench import protocol
out, variant = sys.argv[1], sys.argv[2]
data = "/var/tmp/can-now/demos.hdf5"; key = "worse50_better10"
backend = importlib.import_module("gsr_bench.robosuite_suite")
d = gsr.load_dataset(data, filter_key=key)
ends = np.asarray(d["episode_ends"]); starts = np.r_[0, ends[:-1]]
succ = np.asarray(d["success"], bool); ep = np.repeat(np.arange(len(ends)), ends - starts)
w, rep = gsr.compute_weights(d["features"], ends, succ); w = np.asarray(w, float)
def share(x): return x.sum()**2 / (len(x) * (x*x).sum())
m = np.bincount(ep, weights=w) / np.bincount(ep)
tgt = int(variant[4:]) / 100
lo, hi = 0.0, 64.0
for _ in range(40):
    g = 0.5*(lo+hi)
    if share(np.where(succ, (m/m[succ].mean())**g, 0)[ep]) > tgt: lo = g
    else: hi = g
wd = np.where(succ, (m/m[succ].mean())**hi, 0)[ep]; wd = wd / wd.mean()
print("gamma", hi, "share", share(wd), flush=True)
p = os.path.join(out, f"w-{variant}.parquet")
if os.path.exists(p): os.remove(p)
gsr.write_weights(p, wd.astype(np.float32), d)
jobs = {"BC": gsr.TrainJob(data, filter_key=key, steps=4000),
        "GSR b2=auto a=0.5 h=0.5": gsr.TrainJob(data, filter_key=key, weights="gsr", steps=4000,
                                              gsr={"beta1": 2.0, "beta2": "auto", "alpha": 0.5, "hindsight": 0.5}),
        variant: gsr.TrainJob(data, filter_key=key, weights=p, steps=4000)}
if __name__ == "__main__":
    length = protocol.demo_lengths(data)
    eval_seeds = [protocol.EVAL_SEED0 + i for i in range(50)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        ran = protocol.run_methods(backend, "can", out, jobs, pool, eval_seeds, length, 5, [key])
    gsr.write_results(os.path.join(out, "results.json"), ran)
    print(gsr.results_table(ran, key))
