"""GSR weights in robomimic's own training loop (robomimic 0.3).

robomimic's trainer asks its training ``SequenceDataset`` for a sampler
(``get_dataset_sampler()``, ``None`` by default: uniform shuffling) and builds
its ``DataLoader`` with it. :func:`sample_weights` gives each of the dataset's
sample positions the weight of its current frame (the one whose action it
predicts first), looked up by ``(demo, t)`` in a ``gsr weight`` sidecar;
:func:`weighted_sampler_for` turns that into the sampler, and ``python -m
gsr.robomimic.train`` (:mod:`.train`) puts it into
``robomimic/scripts/train.py`` unchanged. :class:`RobomimicPolicy` is a
robomimic checkpoint as a policy for :func:`gsr.envs.evaluate`.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Union

import numpy as np

from ..torch import FrameWeights, weighted_sampler


def sample_frames(dataset: Any) -> tuple[list[str], np.ndarray]:
    """The demo and current frame ``t`` of each sample position of a
    robomimic ``SequenceDataset``, as its ``__getitem__`` reads them (each
    sequence is ``frame_stack - 1`` frames of history, then frame ``t`` and
    what follows): ``t`` is the position less its demo's first position, plus
    ``frame_stack - 1`` where the dataset does not pad the frame stack."""
    n = len(dataset)
    demo = [dataset._index_to_demo_id[i] for i in range(n)]
    offset = 0 if dataset.pad_frame_stack else dataset.n_frame_stack - 1
    start = np.array([dataset._demo_id_to_start_indices[d] for d in demo], dtype=np.int64)
    return demo, np.arange(n, dtype=np.int64) - start + offset


def sample_weights(weights: FrameWeights, dataset: Any) -> np.ndarray:
    """The weight of each sample position of ``dataset`` (a robomimic
    ``SequenceDataset``): its current frame's, by ``(demo, t)``."""
    demo, t = sample_frames(dataset)
    return weights.by_demo(demo, t).astype(np.float64)


def weighted_sampler_for(weights: FrameWeights, dataset: Any, seed: int):
    """A sampler drawing ``len(dataset)`` sample positions per epoch with
    probability proportional to their weight, with replacement, seeded by
    ``seed`` (:func:`gsr.torch.weighted_sampler`)."""
    import torch

    w = sample_weights(weights, dataset)
    return weighted_sampler(w, len(w), torch.Generator().manual_seed(int(seed)))


class RobomimicPolicy:
    """A robomimic checkpoint (``.../models/model_epoch_N.pth``) as a policy
    for :func:`gsr.envs.evaluate` and ``gsr/PickPlace-v0``: each observation
    dict (the dataset's keys, as the built-in tasks give them) goes through
    robomimic's ``RolloutPolicy`` (its normalisation and frame stacking), and
    ``reset`` starts a new episode (its ``start_episode``)."""

    def __init__(self, checkpoint: Union[str, os.PathLike], *, device: str = "cpu"):
        import torch
        import robomimic.utils.file_utils as FileUtils

        self.policy, _ = FileUtils.policy_from_checkpoint(
            ckpt_path=str(checkpoint), device=torch.device(device), verbose=False)

    def reset(self, seed: Optional[int] = None) -> None:
        self.policy.start_episode()

    def __call__(self, obs: dict) -> np.ndarray:
        return np.asarray(self.policy({k: np.asarray(v, dtype=np.float64) for k, v in obs.items()}))
