"""How well stillness, read without labels, finds the frames the operators
labelled as pauses: the AUC of low motion in the features gsr weighs (the
step to the next frame) and of a small action, per recording (labels only
to score it; no weights, no training)."""
import numpy as np, h5py, gsr, json
from scipy.stats import rankdata
def auc(score, pos):
    r = rankdata(score); n1 = pos.sum(); n0 = len(score) - n1
    return (r[pos].sum() - n1*(n1+1)/2) / (n1*n0)
for path, fk in [("/var/tmp/can-now/demos.hdf5", "worse50_better10"), ("/var/tmp/square-now/demos.hdf5", "worse50_better10"),
                 ("/var/tmp/lift-now/demos.hdf5", "worse50_better10"), ("/var/tmp/k-diag/pp-11.hdf5", "m")]:
    d = gsr.load_dataset(path, filter_key=fk)
    with h5py.File(path) as f:
        lab = np.concatenate([np.asarray(f[f"data/{n}/step_labels"]) for n in d["episode_names"]])
        act = np.concatenate([np.asarray(f[f"data/{n}/actions"]) for n in d["episode_names"]])
    X = np.asarray(d["features"], float); ends = np.asarray(d["episode_ends"])
    motion = np.r_[np.linalg.norm(np.diff(X, axis=0), axis=1), 0]
    motion[ends - 1] = np.inf
    pause = lab == 1
    amag = np.linalg.norm(act[:, :-1] if act.shape[1] > 3 else act, axis=1)
    thr = np.quantile(motion[np.isfinite(motion)], 0.1)
    print('/'.join(path.split('/')[-2:]), json.dumps(dict(pause_share=round(pause.mean(), 3), auc_stillness=round(auc(-motion, pause), 3),
        auc_action=round(auc(-amag, pause), 3), pause_motion_med=round(float(np.median(motion[pause])), 4),
        other_motion_med=round(float(np.median(motion[~pause & np.isfinite(motion)])), 4))))
