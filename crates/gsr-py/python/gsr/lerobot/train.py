"""``python -m gsr.lerobot.train``: LeRobot's own ``lerobot-train`` with GSR
weights, its loop unchanged.

    python -m gsr.lerobot.train --gsr.weights W.parquet [--gsr.mode sampling|loss]
        [--gsr.fallback X] <lerobot-train arguments>

``W.parquet`` is ``gsr weight DATASET --out W.parquet`` on the dataset that
``--dataset.root`` names (or any sidecar with its ``index`` column); its
weights are looked up by each frame's LeRobot ``index`` and checked against
the ``--dataset.root`` directory (``--gsr.fallback`` weighs frames the
sidecar lacks, which are otherwise refused).

* ``sampling`` (the default; every policy): the training DataLoader draws
  frames with probability proportional to their weight, with replacement,
  one epoch's worth per epoch, seeded by lerobot-train's ``--seed`` (its
  default 1000); where
  LeRobot would skip the last frames of each episode (policies with
  ``drop_n_last_frames``, Diffusion among them), those stay out. gsr's
  ``--weighting sampling``.
* ``loss``: LeRobot's per-sample loss weighting (the sample-weighter hook of
  ``update_policy``), weights rescaled to sum to the batch size; only for
  policies whose ``forward(batch, reduction="none")`` returns per-sample
  losses (pi0, pi0.5; not Diffusion or ACT). gsr's ``--weighting loss``.

Everything else is lerobot-train's: its arguments, outputs and checkpoints.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Iterator, Optional, Sequence

import numpy as np

from ..torch import FrameWeights, weighted_sampler
from . import GsrWeighter


def split_arguments(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    """The ``--gsr.*`` options, and the arguments left for lerobot-train."""
    p = argparse.ArgumentParser(prog="python -m gsr.lerobot.train", add_help=False)
    p.add_argument("--gsr.weights", dest="weights", required=True)
    p.add_argument("--gsr.mode", dest="mode", choices=["sampling", "loss"], default="sampling")
    p.add_argument("--gsr.fallback", dest="fallback", type=float, default=None)
    return p.parse_known_args(list(argv))


def _value(argv: Sequence[str], name: str) -> Optional[str]:
    """The value of lerobot-train's ``--name=value`` (or ``--name value``)."""
    for i, a in enumerate(argv):
        if a.startswith(f"--{name}="):
            return a.split("=", 1)[1]
        if a == f"--{name}" and i + 1 < len(argv):
            return argv[i + 1]
    return None


def position_weights(weights: FrameWeights, dataset, allowed: Optional[Sequence[int]] = None) -> np.ndarray:
    """The weight of each of ``dataset``'s sample positions (its
    ``hf_dataset`` rows, looked up by their ``index``); with ``allowed`` (the
    global indices LeRobot's episode-aware sampler would draw), 0 elsewhere."""
    index = np.asarray(dataset.hf_dataset["index"]).reshape(-1)
    w = weights.by_index(index).astype(np.float64)
    if allowed is not None:
        w[~np.isin(index, np.asarray(list(allowed)))] = 0.0
    return w


@contextlib.contextmanager
def weighted_training_loader(weights: FrameWeights, seed: int) -> Iterator[list]:
    """While open, a ``torch.utils.data.DataLoader`` built over a
    ``LeRobotDataset`` draws by weight (module docs); yields the samplers
    made, for inspection."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    original = torch.utils.data.DataLoader
    made: list = []

    class WeightedLoader(original):
        def __init__(self, dataset, *args, sampler=None, shuffle=None, **kwargs):
            if isinstance(dataset, LeRobotDataset):
                allowed = getattr(sampler, "indices", None)
                w = position_weights(weights, dataset, allowed)
                generator = torch.Generator().manual_seed(seed)
                sampler, shuffle = weighted_sampler(w, len(w), generator), False
                made.append(sampler)
            super().__init__(dataset, *args, sampler=sampler, shuffle=shuffle, **kwargs)

    torch.utils.data.DataLoader = WeightedLoader
    try:
        yield made
    finally:
        torch.utils.data.DataLoader = original


@contextlib.contextmanager
def weighted_updates(weighter: GsrWeighter) -> Iterator[None]:
    """While open, lerobot-train's ``update_policy`` weighs each batch's
    per-sample losses with ``weighter``."""
    from lerobot.scripts import lerobot_train

    original = lerobot_train.update_policy

    def update(*args, **kwargs):
        kwargs["rabc_weights_provider"] = weighter
        return original(*args, **kwargs)

    lerobot_train.update_policy = update
    try:
        yield
    finally:
        lerobot_train.update_policy = original


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Runs lerobot-train with the GSR weights (module docs)."""
    opts, rest = split_arguments(sys.argv[1:] if argv is None else argv)
    from lerobot.scripts import lerobot_train

    # The weights must belong to the dataset trained on, where it is local.
    root = _value(rest, "dataset.root")
    weights = FrameWeights.load(opts.weights, root, fallback=opts.fallback)
    if opts.mode == "sampling":
        seed = _value(rest, "seed")
        context = weighted_training_loader(weights, int(seed) if seed is not None else 1000)
    else:
        context = weighted_updates(GsrWeighter(opts.weights, fallback=opts.fallback))
    sys.argv = [sys.argv[0], *rest]
    with context:
        lerobot_train.main()


if __name__ == "__main__":
    main()
