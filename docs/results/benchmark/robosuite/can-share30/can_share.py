import sys, os, multiprocessing, importlib, numpy as np, gsr
from gsr_bench import protocol
out, target = sys.argv[1], float(sys.argv[2])
data = "/var/tmp/can-now/demos.hdf5"; key = "worse50_better10"
backend = importlib.import_module("gsr_bench.robosuite_suite")
d = gsr.load_dataset(data, filter_key=key)
def share(x): return x.sum()**2 / (len(x) * (x*x).sum())
lo, hi = 0.0, 8.0
for _ in range(30):
    mid = 0.5*(lo+hi)
    w, _ = gsr.compute_weights(d["features"], d["episode_ends"], d["success"], beta2=mid)
    if share(np.asarray(w, float)) > target: lo = mid
    else: hi = mid
b2 = float(f"{hi:.3g}")
print("beta2", b2, flush=True)
name = f"GSR b2={b2} a=0.5 h=0.5"
jobs = {"BC": gsr.TrainJob(data, filter_key=key, steps=4000),
        "GSR b2=auto a=0.5 h=0.5": gsr.TrainJob(data, filter_key=key, weights="gsr", steps=4000,
                                              gsr={"beta1": 2.0, "beta2": "auto", "alpha": 0.5, "hindsight": 0.5}),
        name: gsr.TrainJob(data, filter_key=key, weights="gsr", steps=4000,
                           gsr={"beta1": 2.0, "beta2": b2, "alpha": 0.5, "hindsight": 0.5})}
if __name__ == "__main__":
    length = protocol.demo_lengths(data)
    eval_seeds = [protocol.EVAL_SEED0 + i for i in range(50)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        ran = protocol.run_methods(backend, "can", out, jobs, pool, eval_seeds, length, 5, [key])
    gsr.write_results(os.path.join(out, "results.json"), ran)
    print(gsr.results_table(ran, key))
