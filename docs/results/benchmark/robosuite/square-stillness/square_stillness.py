"""robosuite Square: BC with the frames where the demo stands still weighing
0, found without labels: a frame is still when the step to the next frame in
the features gsr weighs (the default keys, z-scored) is below a quarter of
the median step over the dataset (threshold fixed before the run); every
other frame weighs 1. Beside BC, the labels, the pauses and the defaults
read back from the square-pauses runs (same build); 5 paired seeds x 50
rollouts. Usage: python square_stillness.py OUT (OUT/runs holds those runs)."""
import sys, os, multiprocessing, importlib, numpy as np, h5py, gsr
from gsr_bench import protocol
out = sys.argv[1]
data = "/var/tmp/square-now/demos.hdf5"; key = "worse50_better10"
backend = importlib.import_module("gsr_bench.robosuite_suite")
d = gsr.load_dataset(data, filter_key=key)
X = np.asarray(d["features"], float); ends = np.asarray(d["episode_ends"])
step = np.r_[np.linalg.norm(np.diff(X, axis=0), axis=1), np.inf]
step[ends - 1] = np.inf  # an episode's last frame has no next frame: never still
still = step < 0.25 * np.median(step[np.isfinite(step)])
w = np.where(still, 0.0, 1.0).astype(np.float32)
with h5py.File(data) as f:
    pause = np.concatenate([np.asarray(f[f"data/{n}/step_labels"]) for n in d["episode_names"]]) == 1
print(f"still share {still.mean():.3f}; of them labelled pauses {pause[still].mean():.3f}; "
      f"of the pauses found {still[pause].mean():.3f}", flush=True)
p = os.path.join(out, "w-stillness.parquet")
if os.path.exists(p): os.remove(p)
gsr.write_weights(p, w, d)
jobs = {"BC": gsr.TrainJob(data, filter_key=key, steps=4000),
        "labels": gsr.TrainJob(data, filter_key=key, weights="labels", steps=4000),
        "GSR b2=auto a=0.5 h=0.5": gsr.TrainJob(data, filter_key=key, weights="gsr", steps=4000,
                                              gsr={"beta1": 2.0, "beta2": "auto", "alpha": 0.5, "hindsight": 0.5, "auto_share": None}),
        "labels-pauses": gsr.TrainJob(data, filter_key=key, weights="/var/tmp/sq-pauses/out/w-pauses.parquet", steps=4000),
        "stillness": gsr.TrainJob(data, filter_key=key, weights=p, steps=4000)}
if __name__ == "__main__":
    length = protocol.demo_lengths(data)
    eval_seeds = [protocol.EVAL_SEED0 + i for i in range(50)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        ran = protocol.run_methods(backend, "square", out, jobs, pool, eval_seeds, length, 5, [key])
    gsr.write_results(os.path.join(out, "results.json"), ran)
    print(gsr.results_table(ran, key))
