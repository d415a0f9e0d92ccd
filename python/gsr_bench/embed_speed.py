"""gsr's pretrained-encoder networks beside PyTorch's, in one run on the
same machine: frames per second of ResNet-18 (torchvision) and DINOv2
ViT-S/14 (timm's `vit_small_patch14_dinov2`, when timm is installed) at the
same input sizes, batch and thread counts, with random weights and inputs.

    cd python && python -m gsr_bench.embed_speed [--gsr ../target/release/gsr] [--sizes 84,224]
        [--threads 1,2] [--batch 16] [--batches 4]

Needs torch and torchvision (not needed by the tests or CI); gsr's side is
`gsr bench embed`, run first with the same settings.
"""

import argparse
import json
import os
import subprocess
import tempfile
import time

import torch
import torchvision


def torch_networks():
    nets = {"resnet18": lambda size: torchvision.models.resnet18(weights=None)}
    try:
        import timm

        nets["vit-s14"] = lambda size: timm.create_model(
            "vit_small_patch14_dinov2", pretrained=False, num_classes=0, img_size=size
        )
    except ImportError:
        print("timm is not installed: vit-s14 is timed in gsr only")
    return nets


def torch_fps(make, size, threads, batch, batches):
    torch.set_num_threads(threads)
    net = make(size).eval()
    x = torch.randn(batch, 3, size, size)
    with torch.inference_mode():
        net(x)
        t = time.perf_counter()
        for _ in range(batches):
            net(x)
        return batch * batches / (time.perf_counter() - t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gsr", default=os.environ.get("GSR_BIN", "target/release/gsr"))
    ap.add_argument("--sizes", default="84,224")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--batches", type=int, default=4)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "bench.json")
        subprocess.run([args.gsr, "bench", "embed", "--sizes", args.sizes, "--threads", args.threads,
                        "--batch", str(args.batch), "--batches", str(args.batches), "--report", report],
                       check=True)
        with open(report) as f:
            ours = json.load(f)["results"]  # beside its "provenance"
    nets = torch_networks()
    print(f"\n| network | input | threads | gsr frames/s | PyTorch {torch.__version__} frames/s | gsr / PyTorch |")
    print("|---|---|---|---|---|---|")
    for row in ours:
        make = nets.get(row["model"])
        theirs = torch_fps(make, row["size"], row["threads"], args.batch, args.batches) if make else float("nan")
        print(f"| {row['model']} | {row['size']} px | {row['threads']} | {row['frames_per_s']:.1f} "
              f"| {theirs:.1f} | {row['frames_per_s'] / theirs:.2f}x |")


if __name__ == "__main__":
    main()
