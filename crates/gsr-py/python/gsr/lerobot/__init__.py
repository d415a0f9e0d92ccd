"""GSR weights in LeRobot's own training loop.

LeRobot (0.4.x) weighs a batch's per-sample losses through a *sample
weighter*: ``compute_batch_weights(batch) -> (weights, stats)``, keyed on the
batch's global frame ``index``, with the weights normalised to sum to the
batch size, and ``get_stats()``. :class:`GsrWeighter` is one, reading a
``gsr weight --out W.parquet`` sidecar (LeRobot uses it for policies whose
``forward(..., reduction="none")`` returns per-sample losses). For the
policies that return one loss (Diffusion, ACT), sample frames by weight
instead: :func:`gsr.torch.weighted_sampler` over
``FrameWeights.by_index(dataset.hf_dataset["index"])``, which
``python -m gsr.lerobot.train`` (:mod:`gsr.lerobot.train`) puts into
``lerobot-train``'s own loop.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Union

import numpy as np

from ..torch import FrameWeights


def batch_weights(weights: FrameWeights, index: Any) -> np.ndarray:
    """The weights of the frames ``index`` of one batch, rescaled to sum to
    the batch size (LeRobot's convention; all 1 when every weight is 0)."""
    w = weights.by_index(np.asarray(index).reshape(-1)).astype(np.float64)
    total = w.sum()
    if total <= 0:
        return np.ones_like(w, dtype=np.float32)
    return (w * (len(w) / total)).astype(np.float32)


class GsrWeighter:
    """LeRobot's sample-weighter interface (``compute_batch_weights``,
    ``get_stats``; duck-typed, so no LeRobot import) over a GSR sidecar."""

    def __init__(
        self,
        sidecar: Union[str, os.PathLike],
        dataset: Union[str, os.PathLike, None] = None,
        *,
        fallback: Optional[float] = None,
        device: Any = "cpu",
    ):
        self.weights = FrameWeights.load(sidecar, dataset, fallback=fallback)
        self.device = device
        self._batches = 0
        self._zero = 0
        self._samples = 0

    def compute_batch_weights(self, batch: dict) -> tuple[Any, dict]:
        import torch

        index = batch["index"]
        if isinstance(index, torch.Tensor):
            index = index.detach().cpu().numpy()
        w = batch_weights(self.weights, index)
        raw = self.weights.by_index(np.asarray(index).reshape(-1))
        self._batches += 1
        self._samples += len(raw)
        self._zero += int((raw == 0).sum())
        # The keys LeRobot's update_policy logs (its RA-BC weighter's): the
        # raw mean weight, and how many frames weigh 0 and at least 1 (a
        # GSR weight of 1 is the frame's own unit).
        stats = {"raw_mean_weight": float(raw.mean()), "num_zero_weight": int((raw == 0).sum()),
                 "num_full_weight": int((raw >= 1).sum())}
        return torch.as_tensor(w, device=self.device), stats

    def get_stats(self) -> dict:
        return {
            "type": "gsr",
            "num_frames": len(self.weights),
            "batches": self._batches,
            "zero_share": self._zero / self._samples if self._samples else 0.0,
        }


def _key_layout(names: Sequence[str]) -> list[tuple[str, int]]:
    """``[(key, width)]`` from the column names ``gsr gen --format lerobot``
    writes (``<key>_<j>``), in order."""
    layout: list[tuple[str, int]] = []
    for name in names:
        key, _, j = name.rpartition("_")
        if not key or not j.isdigit():
            raise ValueError(f"column {name!r} is not named <key>_<j>, as gsr gen --format lerobot names them")
        if layout and layout[-1][0] == key:
            layout[-1] = (key, layout[-1][1] + 1)
        else:
            layout.append((key, 1))
    return layout


class LeRobotPolicy:
    """A LeRobot checkpoint (``.../checkpoints/<step>/pretrained_model``) as
    a policy for :func:`gsr.envs.evaluate` and ``gsr/PickPlace-v0``: each
    observation dict of a built-in task becomes LeRobot's
    ``observation.state`` and ``observation.environment_state`` in the
    layout of ``dataset`` (the ``gsr gen --format lerobot`` directory it
    was trained on, whose ``info.json`` names each column's key) and, for
    each camera the checkpoint sees (``observation.images.<camera>``), the
    task's ``<camera>_image`` frame as LeRobot gives frames (``3 x H x W``
    on ``[0, 1]``); goes through the checkpoint's own pre-processor,
    ``select_action`` and post-processor, and comes back as the action
    array. ``image_keys`` and ``image_size`` tell :func:`gsr.envs.evaluate`
    which frames to render. ``reset`` clears the policy's action and
    observation queues between rollouts."""

    def __init__(self, checkpoint: Union[str, os.PathLike], dataset: Union[str, os.PathLike], *,
                 device: str = "cpu"):
        import json
        from pathlib import Path

        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        features = json.loads((Path(dataset) / "meta" / "info.json").read_text())["features"]
        self.layout = {
            name: _key_layout(features[name]["names"])
            for name in ("observation.state", "observation.environment_state")
            if name in features
        }
        config = PreTrainedConfig.from_pretrained(checkpoint)
        config.device = device
        self.policy = get_policy_class(config.type).from_pretrained(checkpoint, config=config)
        self.policy.eval()
        # Camera `observation.images.<camera>` is the task's `<camera>_image`
        # (gsr gen --format lerobot names them so).
        self.cameras = {name: name.removeprefix("observation.images.") + "_image"
                        for name in config.image_features}
        self.image_keys = list(self.cameras.values())
        sizes = {tuple(f.shape[1:]) for f in config.image_features.values()}
        if len(sizes) > 1 or any(h != w for h, w in sizes):
            raise ValueError(f"{checkpoint}: the built-in tasks render square frames of one size, "
                             f"the checkpoint's cameras are {sorted(sizes)}")
        self.image_size = next(iter(sizes))[0] if sizes else None
        self.preprocess, self.postprocess = make_pre_post_processors(
            config, pretrained_path=str(checkpoint),
            preprocessor_overrides={"device_processor": {"device": device}})

    def reset(self, seed: Optional[int] = None) -> None:
        self.policy.reset()

    def __call__(self, obs: dict) -> np.ndarray:
        import torch

        batch = {}
        for name, layout in self.layout.items():
            parts = []
            for key, width in layout:
                value = np.asarray(obs[key], dtype=np.float32).reshape(-1)
                if len(value) != width:
                    raise ValueError(f"observation {key!r} has {len(value)} values, the dataset {width}")
                parts.append(value)
            batch[name] = torch.from_numpy(np.concatenate(parts))[None]
        for name, key in self.cameras.items():
            frame = np.asarray(obs[key], dtype=np.uint8)
            batch[name] = torch.from_numpy(frame).permute(2, 0, 1).float().div(255.0)[None]
        with torch.inference_mode():
            action = self.postprocess(self.policy.select_action(self.preprocess(batch)))
        return action[0].detach().cpu().numpy().astype(np.float64)
