import sys, json, numpy as np, h5py, gsr
def diag(path, fk, pick=None, stride=5, K=16):
    d = gsr.load_dataset(path, filter_key=fk)
    f = h5py.File(path)
    names = d["episode_names"]
    ops = np.array([f[f"data/{n}"].attrs.get("operator", "?") for n in names])
    ends = np.asarray(d["episode_ends"]); starts = np.r_[0, ends[:-1]]
    X = np.asarray(d["features"], float)
    keep = list(range(len(ends)))
    if pick:
        keep = []; cnt = {k: 0 for k in pick}
        for i, o in enumerate(ops):
            if o in pick and cnt[o] < pick[o]: cnt[o] += 1; keep.append(i)
    vf, ve = [], []
    for i in keep:
        fr = list(range(starts[i], ends[i], stride))
        if fr[-1] != ends[i]-1: fr.append(ends[i]-1)
        vf += fr; ve += [i]*len(fr)
    V = X[vf]; ve = np.array(ve)
    sq = (V*V).sum(1); D = sq[:, None] + sq[None] - 2 * V @ V.T
    np.fill_diagonal(D, np.inf)
    nn = np.argpartition(D, K, axis=1)[:, :K]
    same = (ve[nn] == ve[:, None]).mean()
    other_op = (ops[ve[nn]] != ops[ve][:, None]).mean()
    distinct = np.mean([len(set(ve[r])) for r in nn])
    isb = ops[ve] == "better"
    # fraction of worse vertices with at least one better neighbour
    wb = (ops[ve[nn]] == "better").any(1)[~isb].mean()
    return dict(d=path.split('/')[-2] + ':' + path.split('/')[-1], V=len(vf), same_ep=round(same, 3), other_op=round(other_op, 3),
                distinct_eps=round(distinct, 2), worse_with_better_nb=round(wb, 3), better_share_v=round(isb.mean(), 3))
specs = [("/var/tmp/can-now/demos.hdf5", "worse50_better10", None), ("/var/tmp/square-now/demos.hdf5", "worse50_better10", None),
         ("/var/tmp/lift-now/demos.hdf5", "worse50_better10", None),
         ("/var/tmp/k-diag/pp-11.hdf5", None, {"worse": 50, "better": 10}), ("/var/tmp/k-diag/pp-14.hdf5", None, {"worse": 50, "better": 10})]
for p, fk, pick in specs:
    print(json.dumps(diag(p, fk, pick)), flush=True)
