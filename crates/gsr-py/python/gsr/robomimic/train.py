"""``python -m gsr.robomimic.train``: robomimic's own ``scripts/train.py``
with GSR weights, its loop unchanged.

    python -m gsr.robomimic.train --gsr.weights W.parquet [--gsr.fallback X]
        --config CONFIG.json [<other robomimic train.py arguments>]

``W.parquet`` is ``gsr weight DATA.hdf5 --out W.parquet`` (optionally with
``--filter-key``) on the file the config's ``train.data`` names; it is checked
against that file (and its ``train.hdf5_filter_key``) first. The training
dataset (the ``SequenceDataset`` of ``train.data`` with
``train.hdf5_filter_key``) then gives robomimic's loader a sampler that draws
sample positions with probability proportional to their current frame's weight,
with replacement, one epoch's worth (``len(dataset)``) per epoch, seeded by
``train.seed``; the validation set keeps robomimic's uniform loader. gsr's
``--weighting sampling``. Everything else is robomimic's: its arguments,
logs, checkpoints, and its habit of printing a failed run's error rather
than exiting with it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import runpy
import sys
from typing import Iterator, Optional, Sequence

from ..torch import FrameWeights
from . import weighted_sampler_for


def split_arguments(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    """The ``--gsr.*`` options, and the arguments left for robomimic."""
    p = argparse.ArgumentParser(prog="python -m gsr.robomimic.train", add_help=False)
    p.add_argument("--gsr.weights", dest="weights", required=True)
    p.add_argument("--gsr.fallback", dest="fallback", type=float, default=None)
    return p.parse_known_args(list(argv))


def _training_set(rest: Sequence[str]) -> tuple[str, Optional[str], int]:
    """The training file, filter key and seed robomimic will use: the
    config's ``train.data``, ``train.hdf5_filter_key`` and ``train.seed``
    (default 1, robomimic's), ``--dataset`` overriding the file."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--config", required=True)
    p.add_argument("--dataset", default=None)
    known, _ = p.parse_known_args(list(rest))
    with open(known.config) as f:
        train = json.load(f).get("train", {})
    data = known.dataset or train.get("data")
    if not data:
        raise SystemExit(f"{known.config}: no train.data (and no --dataset) names the training file")
    return os.path.expanduser(data), train.get("hdf5_filter_key"), int(train.get("seed", 1))


@contextlib.contextmanager
def weighted_training_set(weights: FrameWeights, data: str, filter_key: Optional[str],
                          seed: int) -> Iterator[list]:
    """While open, the robomimic ``SequenceDataset`` of ``data`` with
    ``filter_key`` gives its trainer a weighted sampler; yields the samplers
    made, for inspection."""
    from robomimic.utils.dataset import SequenceDataset

    original = SequenceDataset.get_dataset_sampler
    made: list = []
    target = os.path.realpath(data)

    def get_dataset_sampler(self):
        if (os.path.realpath(os.path.expanduser(self.hdf5_path)) == target
                and self.filter_by_attribute == filter_key):
            made.append(weighted_sampler_for(weights, self, seed))
            return made[-1]
        return original(self)

    SequenceDataset.get_dataset_sampler = get_dataset_sampler
    try:
        yield made
    finally:
        SequenceDataset.get_dataset_sampler = original


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Runs robomimic's train.py with the GSR weights (module docs)."""
    opts, rest = split_arguments(sys.argv[1:] if argv is None else argv)
    data, filter_key, seed = _training_set(rest)
    weights = FrameWeights.load(opts.weights, data, filter_key=filter_key, fallback=opts.fallback)
    sys.argv = ["robomimic/scripts/train.py", *rest]
    with weighted_training_set(weights, data, filter_key, seed):
        runpy.run_module("robomimic.scripts.train", run_name="__main__")


if __name__ == "__main__":
    main()
