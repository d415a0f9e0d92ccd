import h5py, numpy as np, sys
def add(path, name, worse, better, failed=0):
    f = h5py.File(path, "a")
    names = sorted(f["data"].keys(), key=lambda n: int(n.split("_")[1]))
    op = {n: f[f"data/{n}"].attrs["operator"] for n in names}
    ok = {n: bool(f[f"data/{n}"].attrs["success"]) for n in names}
    w = [n for n in names if op[n] == "worse" and ok[n]][:worse]
    b = [n for n in names if op[n] == "better" and ok[n]][:better]
    fl = [n for n in names if not ok[n]][:failed]
    sel = w + b + fl
    if name in f["mask"]: del f["mask"][name]
    f["mask"].create_dataset(name, data=np.array([s.encode() for s in sel]))
    print(path, name, len(w), len(b), len(fl))
add("pp-11.hdf5", "m", 50, 10)
add("pp-12.hdf5", "m", 20, 20)
add("pp-13.hdf5", "m", 50, 10, 20)
