"""Writes a robomimic image file (one filter key) as a LeRobot v3.0 dataset
whose camera is a video feature, as LeRobot records one: the data in one
parquet file, every episode's frames concatenated into one mp4 encoded by
the ffmpeg command with LeRobot's default AV1 settings (libsvtav1, yuv420p,
g=2, crf=30), and the episodes metadata placing each episode in it.

episode_index is the N of demo_N, so the weights of the LeRobot copy pair
with the robomimic file's frames (gsr train FILE --weights w.parquet).

    python to_lerobot_video.py FILE.hdf5 FILTER_KEY OUT_DIR [--codec libsvtav1]
"""

import argparse
import json
import os
import subprocess

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

FPS = 10
CAMERA = "agentview_image"
KEY = "observation.images.agentview"
STATE = ["gripper", "object", "target"]
CODECS = {
    "libsvtav1": ["-c:v", "libsvtav1", "-g", "2", "-crf", "30"],
    "libx264": ["-c:v", "libx264", "-g", "2", "-crf", "23"],
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("filter_key")
    ap.add_argument("out")
    ap.add_argument("--codec", default="libsvtav1", choices=sorted(CODECS))
    args = ap.parse_args()
    f = h5py.File(args.file, "r")
    demos = [d.decode() for d in f["mask"][args.filter_key][:]]
    demos.sort(key=lambda d: int(d.split("_")[1]))
    h, w = f["data"][demos[0]]["obs"][CAMERA].shape[1:3]
    os.makedirs(os.path.join(args.out, "meta/episodes/chunk-000"), exist_ok=True)
    os.makedirs(os.path.join(args.out, "data/chunk-000"), exist_ok=True)
    video_dir = os.path.join(args.out, f"videos/{KEY}/chunk-000")
    os.makedirs(video_dir, exist_ok=True)
    encoder = subprocess.Popen(
        ["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
         "-s", f"{w}x{h}", "-r", str(FPS), "-i", "-", *CODECS[args.codec],
         "-pix_fmt", "yuv420p", os.path.join(video_dir, "file-000.mp4")],
        stdin=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )
    tables, episodes = [], []
    index = 0
    for demo in demos:
        g = f["data"][demo]
        n = g["actions"].shape[0]
        encoder.stdin.write(np.ascontiguousarray(g["obs"][CAMERA][:]).tobytes())
        state = np.concatenate([g["obs"][k][:] for k in STATE], axis=1).astype(np.float32)
        e = int(demo.split("_")[1])
        success = np.zeros(n, dtype=bool)
        success[-1] = bool(g.attrs.get("success", True))
        tables.append(pa.table({
            "observation.state": pa.array(list(state), type=pa.list_(pa.float32())),
            "action": pa.array(list(g["actions"][:].astype(np.float32)), type=pa.list_(pa.float32())),
            "timestamp": pa.array(np.arange(n, dtype=np.float32) / FPS),
            "frame_index": pa.array(np.arange(n, dtype=np.int64)),
            "episode_index": pa.array(np.full(n, e, dtype=np.int64)),
            "index": pa.array(np.arange(index, index + n, dtype=np.int64)),
            "task_index": pa.array(np.zeros(n, dtype=np.int64)),
            "next.success": pa.array(success),
        }))
        start = index / FPS
        episodes.append({
            "episode_index": e, "length": n,
            f"videos/{KEY}/chunk_index": 0, f"videos/{KEY}/file_index": 0,
            f"videos/{KEY}/from_timestamp": start, f"videos/{KEY}/to_timestamp": start + n / FPS,
        })
        index += n
    encoder.stdin.close()
    if encoder.wait() != 0:
        raise SystemExit(f"ffmpeg {args.codec} failed")
    pq.write_table(pa.concat_tables(tables), os.path.join(args.out, "data/chunk-000/file-000.parquet"))
    pq.write_table(pa.Table.from_pylist(episodes), os.path.join(args.out, "meta/episodes/chunk-000/file-000.parquet"))
    dim = sum(f["data"][demos[0]]["obs"][k].shape[1] for k in STATE)
    info = {
        "codebase_version": "v3.0", "robot_type": "gsr-pick-place", "fps": FPS,
        "total_episodes": len(demos), "total_frames": index, "chunks_size": 1000,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": {
            "observation.state": {"dtype": "float32", "shape": [dim], "names": None},
            KEY: {"dtype": "video", "shape": [int(h), int(w), 3], "names": ["height", "width", "channel"],
                  "info": {"video.codec": args.codec, "video.pix_fmt": "yuv420p", "video.fps": FPS}},
            "action": {"dtype": "float32", "shape": [int(g["actions"].shape[1])], "names": None},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
            "next.success": {"dtype": "bool", "shape": [1], "names": None},
        },
    }
    with open(os.path.join(args.out, "meta/info.json"), "w") as out:
        json.dump(info, out, indent=2)
    print(f"wrote {args.out}: {len(demos)} episodes, {index} frames, {args.codec}")


if __name__ == "__main__":
    main()
