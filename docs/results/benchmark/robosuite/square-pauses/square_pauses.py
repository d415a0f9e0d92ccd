"""robosuite Square: BC with only the operators' labelled pauses weighing 0
(every other step, failed attempts included, weighs 1; failed episodes 0),
beside BC, the labels reference (every wasted step 0) and the defaults read
back from the square-labels study's runs (same build); 5 paired seeds x 50
rollouts. Usage: python square_pauses.py OUT (OUT/runs holds the study's runs)."""
import sys, os, multiprocessing, importlib, numpy as np, h5py, gsr
from gsr_bench import protocol
out = sys.argv[1]
data = "/var/tmp/square-now/demos.hdf5"; key = "worse50_better10"
backend = importlib.import_module("gsr_bench.robosuite_suite")
d = gsr.load_dataset(data, filter_key=key)
with h5py.File(data) as f:
    labels = [np.asarray(f[f"data/{n}/step_labels"]) for n in d["episode_names"]]
ends = np.asarray(d["episode_ends"]); ep = np.repeat(np.arange(len(ends)), np.diff(np.r_[0, ends]))
w = np.where((np.concatenate(labels) == 1) | ~np.asarray(d["success"], bool)[ep], 0.0, 1.0).astype(np.float32)
print("pause share", 1 - w.mean(), flush=True)
p = os.path.join(out, "w-pauses.parquet")
if os.path.exists(p): os.remove(p)
gsr.write_weights(p, w, d)
jobs = {"BC": gsr.TrainJob(data, filter_key=key, steps=4000),
        "labels": gsr.TrainJob(data, filter_key=key, weights="labels", steps=4000),
        "GSR b2=auto a=0.5 h=0.5": gsr.TrainJob(data, filter_key=key, weights="gsr", steps=4000,
                                              gsr={"beta1": 2.0, "beta2": "auto", "alpha": 0.5, "hindsight": 0.5, "auto_share": None}),
        "labels-pauses": gsr.TrainJob(data, filter_key=key, weights=p, steps=4000)}
if __name__ == "__main__":
    length = protocol.demo_lengths(data)
    eval_seeds = [protocol.EVAL_SEED0 + i for i in range(50)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        ran = protocol.run_methods(backend, "square", out, jobs, pool, eval_seeds, length, 5, [key])
    gsr.write_results(os.path.join(out, "results.json"), ran)
    print(gsr.results_table(ran, key))
