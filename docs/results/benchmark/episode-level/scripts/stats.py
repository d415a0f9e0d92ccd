import sys, numpy as np, gsr, json
for spec in sys.argv[1:]:
    p, fk = spec.split(":")
    d = gsr.load_dataset(p, filter_key=fk or None)
    w, r = gsr.compute_weights(d["features"], d["episode_ends"], d["success"])
    ends = np.asarray(d["episode_ends"]); lens = np.diff(np.r_[0, ends])
    print(json.dumps(dict(d=p.split('/')[-2] if 'now' in p else p, b2=r["beta2"], dist=r["distance_to_goal"]["median"],
        vpe=float(np.median(lens))/5, aug_per_v=round(r["augmented_edges"]/r["vertices"], 2),
        cross=round(r["augmented_edges_cross_episode"]/r["vertices"], 2))))
