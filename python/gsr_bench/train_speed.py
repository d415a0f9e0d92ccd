"""gsr's policy training steps beside PyTorch's, in one run on the same
machine: the same networks (the MLP policy and the Diffusion Policy's
transformer denoiser, at gsr's default size and the paper's 256 / 8 / 4),
batch sizes, horizons, optimiser (AdamW) and, for the denoiser, EMA, on
random inputs of pick-place's widths.

    cd python && python -m gsr_bench.train_speed [--gsr ../target/release/gsr]
        [--threads 1,2] [--steps 50]

Needs torch (not needed by the tests or CI). gsr's side is `gsr bench train
--paper-size --report`, run first; burn's CPU backend as gsr builds it runs a
step on one thread, so gsr's numbers do not change with --threads.
"""

import argparse
import json
import math
import os
import subprocess
import tempfile
import time

import torch
from torch import nn


class Mlp(nn.Module):
    """gsr's `mlp` policy: ReLU layers on the flattened history, MSE of the chunk."""

    def __init__(self, obs, act, hidden, layers):
        super().__init__()
        widths = [obs] + [hidden] * layers + [act]
        mods = []
        for i, (a, b) in enumerate(zip(widths, widths[1:])):
            mods.append(nn.Linear(a, b))
            if i + 2 < len(widths):
                mods.append(nn.ReLU())
        self.net = nn.Sequential(*mods)

    def loss(self, obs, act):
        return ((self.net(obs) - act) ** 2).mean()


def timestep_embedding(t, dim):
    half = dim // 2
    scale = math.log(10_000) / (max(half, 2) - 1)
    freqs = torch.exp(-scale * torch.arange(half, dtype=torch.float32))
    args = t.float()[:, None] * freqs[None]
    return torch.cat([args.sin(), args.cos()], 1)


class Denoiser(nn.Module):
    """gsr's `diffusion` denoiser (crates/gsr-learn/src/policies/diffusion):
    timestep and observation tokens mixed by a Mish MLP into the memory, a
    pre-norm transformer decoder with causal self-attention over the noisy
    action tokens, a layer norm and a linear head predicting the noise."""

    def __init__(self, obs_dim, act_dim, obs_h, pred_h, d, layers, heads, steps=100):
        super().__init__()
        self.obs_h, self.obs_dim, self.pred_h, self.act_dim, self.d = obs_h, obs_dim, pred_h, act_dim, d
        self.action_in = nn.Linear(act_dim, d)
        self.obs_in = nn.Linear(obs_dim, d)
        self.action_pos = nn.Parameter(0.02 * torch.randn(1, pred_h, d))
        self.cond_pos = nn.Parameter(0.02 * torch.randn(1, 1 + obs_h, d))
        self.cond = nn.Sequential(nn.Linear(d, 4 * d), nn.Mish(), nn.Linear(4 * d, d))
        layer = nn.TransformerDecoderLayer(d, heads, 4 * d, dropout=0.0, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, act_dim)
        s = torch.arange(steps + 1, dtype=torch.float64) / steps
        f = torch.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2
        self.alpha_bar = (f[1:] / f[0]).clamp(max=0.9999).float()
        self.mask = nn.Transformer.generate_square_subsequent_mask(pred_h)

    def loss(self, obs, act):
        b = obs.shape[0]
        t = torch.randint(0, len(self.alpha_bar), (b,))
        ab = self.alpha_bar[t][:, None]
        eps = torch.randn_like(act)
        noisy = (ab.sqrt() * act + (1 - ab).sqrt() * eps).view(b, self.pred_h, self.act_dim)
        x = self.action_in(noisy) + self.action_pos
        time_token = timestep_embedding(t, self.d)[:, None]
        hist = self.obs_in(obs.view(b, self.obs_h, self.obs_dim))
        memory = self.cond(torch.cat([time_token, hist], 1) + self.cond_pos)
        y = self.decoder(x, memory, tgt_mask=self.mask)
        pred = self.head(self.norm(y)).view(b, -1)
        return ((pred - eps) ** 2).mean()


def torch_ms_per_step(timing, threads, steps):
    """Milliseconds per training step of the PyTorch twin of one gsr timing."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    p = timing["policy"]
    h, net = p["horizons"], p["net"]
    obs_dim, act_dim, b = timing["obs_dim"], timing["action_dim"], timing["batch_size"]
    if net["kind"] == "mlp":
        model, lr, wd, ema = Mlp(h["obs"] * obs_dim, h["pred"] * act_dim, net["hidden"], net["layers"]), 1e-3, 1e-4, False
    else:
        model = Denoiser(obs_dim, act_dim, h["obs"], h["pred"], net["embed"], net["layers"], net["heads"])
        lr, wd, ema = 1e-4, 1e-3, True
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=wd)
    average = [q.detach().clone() for q in model.parameters()] if ema else None
    obs = torch.rand(b, h["obs"] * obs_dim) * 2 - 1
    act = torch.rand(b, h["pred"] * act_dim) * 2 - 1

    def step():
        loss = model.loss(obs, act)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if average is not None:
            with torch.no_grad():
                params = [q.detach() for q in model.parameters()]
                torch._foreach_mul_(average, 0.999)
                torch._foreach_add_(average, params, alpha=0.001)

    for _ in range(5):
        step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return 1e3 * (time.perf_counter() - t) / steps


def describe(p):
    n = p["net"]
    if n["kind"] == "mlp":
        return f"mlp {n['layers']} x {n['hidden']}"
    return f"diffusion {n['embed']} wide, {n['layers']} layers, {n['heads']} heads"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gsr", default=os.environ.get("GSR_BIN", "../target/release/gsr"))
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=50)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "bench.json")
        subprocess.run([args.gsr, "bench", "train", "--paper-size", "--steps", str(args.steps),
                        "--calls", "20", "--report", report], check=True, capture_output=True)
        with open(report) as f:
            ours = json.load(f)["results"]  # beside its "provenance"
    threads = [int(t) for t in args.threads.split(",")]
    print(f"torch {torch.__version__}; ms per training step (batch as shown), {args.steps} steps timed")
    print("| model | batch | gsr | " + " | ".join(f"PyTorch, {t} thread{'s' * (t > 1)}" for t in threads)
          + " | " + " | ".join(f"gsr's speed vs PyTorch ({t})" for t in threads) + " |")
    print("|---|---|---|" + "---|" * (2 * len(threads)))
    for timing in ours:
        theirs = [torch_ms_per_step(timing, t, args.steps) for t in threads]
        g = timing["ms_per_step"]
        print(f"| {describe(timing['policy'])} | {timing['batch_size']} | {g:.1f} | "
              + " | ".join(f"{x:.1f}" for x in theirs) + " | "
              + " | ".join(f"{x / g:.2f}x" for x in theirs) + " |")


if __name__ == "__main__":
    main()
