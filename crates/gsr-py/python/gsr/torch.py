"""GSR weights in a PyTorch training loop (the ``gsr[torch]`` extra).

:class:`FrameWeights` looks a frame's weight up by its identity -- a LeRobot
``index``, an ``(episode_index, frame_index)`` pair, or a robomimic
``(demo, t)`` -- never by position, and refuses a sidecar that does not
belong to the dataset. It needs numpy only. :func:`weighted_sampler` and
:func:`weighted_loss` are the two ways ``gsr train --weighting`` uses
weights, for a trainer of your own:

* ``sampling``: draw frames with probability proportional to their weight
  (with replacement) and keep the plain mean loss;
* ``loss``: draw frames uniformly and minimise ``sum(w * loss) / sum(w)``
  over the batch (paper Eq. 1).

Frames of weight 0 never contribute either way.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Union

import numpy as np

from ._gsr import frame_ids, read_weights

PathLike = Union[str, os.PathLike]


class FrameWeights:
    """The weights of one sidecar, looked up by frame identity."""

    def __init__(self, table: dict, *, fallback: Optional[float] = None, source: str = "weights"):
        self.source = source
        self.fallback = fallback
        self.params = table.get("params")
        self.report = table.get("report")
        self.features = table.get("features")
        self.weight = np.asarray(table["weight"], dtype=np.float32)
        episode = np.asarray(table["episode_index"], dtype=np.int64)
        frame = np.asarray(table["frame_index"], dtype=np.int64)
        self._span = int(frame.max()) + 1 if len(frame) else 1
        order = np.argsort(self._key(episode, frame), kind="stable")
        self._frame_keys = self._key(episode, frame)[order]
        self._frame_order = order
        index = table.get("index")
        if index is not None:
            index = np.asarray(index, dtype=np.int64)
            self._index_order = np.argsort(index, kind="stable")
            self._index_keys = index[self._index_order]
        else:
            self._index_order = self._index_keys = None
        # Frames per episode, to tell a sidecar of another recording.
        episodes, counts = np.unique(episode, return_counts=True)
        self._lengths = dict(zip(episodes.tolist(), counts.tolist()))

    @classmethod
    def load(
        cls,
        sidecar: PathLike,
        dataset: Optional[PathLike] = None,
        *,
        filter_key: Optional[str] = None,
        fallback: Optional[float] = None,
    ) -> "FrameWeights":
        """Reads ``sidecar`` (``gsr weight --out W.parquet``). With
        ``dataset`` (and the ``filter_key`` the trainer uses), checks that the
        weights belong to it: every episode the sidecar weighs has the
        dataset's frame count, and every frame of the dataset has a weight
        (else an error naming the first frames without one, unless
        ``fallback`` gives their weight)."""
        weights = cls(read_weights(sidecar), fallback=fallback, source=os.fspath(sidecar))
        if dataset is not None:
            weights.check(dataset, filter_key=filter_key)
        return weights

    def __len__(self) -> int:
        return len(self.weight)

    def _key(self, episode, frame):
        return np.asarray(episode, dtype=np.int64) * self._span + np.asarray(frame, dtype=np.int64)

    def check(self, dataset: PathLike, *, filter_key: Optional[str] = None) -> None:
        """Refuses the weights for ``dataset`` (see :meth:`load`)."""
        data = frame_ids(dataset, filter_key)
        episode = np.asarray(data["episode_index"], dtype=np.int64)
        episodes, counts = np.unique(episode, return_counts=True)
        for e, n in zip(episodes.tolist(), counts.tolist()):
            theirs = self._lengths.get(e)
            if theirs is not None and theirs != n:
                raise ValueError(
                    f"{self.source}: episode {e} has {theirs} weighted frames, but {n} frames in "
                    f"{os.fspath(dataset)}; the weights were made from another recording")
        self.by_frame(episode, data["frame_index"])

    def _lookup(self, keys_sorted, order, wanted, describe) -> np.ndarray:
        wanted = np.asarray(wanted, dtype=np.int64)
        out = np.empty(wanted.shape, dtype=np.float32)
        found = np.zeros(wanted.shape, dtype=bool)
        if len(keys_sorted):
            pos = np.minimum(np.searchsorted(keys_sorted, wanted), len(keys_sorted) - 1)
            found = keys_sorted[pos] == wanted
            out[found] = self.weight[order[pos[found]]]
        if not found.all():
            if self.fallback is None:
                missing = np.flatnonzero(~found.ravel())
                names = ", ".join(describe(i) for i in missing[:3])
                more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
                raise KeyError(f"{self.source}: no weight for {names}{more}; "
                               "pass fallback= to weigh frames without one")
            out[~found] = self.fallback
        return out

    def by_index(self, index) -> np.ndarray:
        """The weights of LeRobot global frame indices (a batch's ``index``)."""
        if self._index_keys is None:
            raise ValueError(f"{self.source}: the table has no 'index' column; look up by_frame")
        index = np.asarray(index, dtype=np.int64)
        flat = index.ravel()
        return self._lookup(self._index_keys, self._index_order, index,
                            lambda i: f"index {flat[i]}")

    def by_frame(self, episode_index, frame_index) -> np.ndarray:
        """The weights of ``(episode_index, frame_index)`` pairs (LeRobot's
        columns; robomimic: N of ``demo_N`` and t)."""
        episode = np.asarray(episode_index, dtype=np.int64)
        frame = np.asarray(frame_index, dtype=np.int64)
        episode, frame = np.broadcast_arrays(episode, frame)
        flat_e, flat_f = episode.ravel(), frame.ravel()
        inside = (frame >= 0) & (frame < self._span)
        keys = np.where(inside, self._key(episode, frame), -1)
        return self._lookup(self._frame_keys, self._frame_order, keys,
                            lambda i: f"episode {flat_e[i]} frame {flat_f[i]}")

    def by_demo(self, demo: Union[str, int, Sequence[Union[str, int]]], t) -> np.ndarray:
        """The weights of robomimic frames: ``demo`` names (``"demo_7"``) or
        numbers, and the time step ``t`` within each."""
        numbers = np.vectorize(_demo_number, otypes=[np.int64])(np.asarray(demo, dtype=object))
        return self.by_frame(numbers, t)


def _demo_number(demo: Union[str, bytes, int]) -> int:
    """N of a robomimic demo named ``demo_N`` (or N itself)."""
    if isinstance(demo, (int, np.integer)):
        return int(demo)
    name = demo.decode() if isinstance(demo, bytes) else str(demo)
    if not name.startswith("demo_") or not name[5:].isdigit():
        raise ValueError(f"{name!r} is not a robomimic demo name (demo_N)")
    return int(name[5:])


def weighted_sampler(weights: Any, num_samples: Optional[int] = None, generator: Any = None):
    """A ``torch.utils.data.WeightedRandomSampler`` over a dataset's own
    sample indices: sample ``i`` is drawn with probability ``weights[i] /
    sum(weights)``, with replacement, ``num_samples`` times per epoch
    (default: one epoch's worth, ``len(weights)``); deterministic for a
    seeded ``generator`` (``torch.Generator().manual_seed(s)``)."""
    import torch

    w = np.asarray(weights, dtype=np.float64).ravel()
    if len(w) == 0 or not np.all(np.isfinite(w)) or (w < 0).any() or w.sum() <= 0:
        raise ValueError("weights must be finite, not negative, and not all 0")
    return torch.utils.data.WeightedRandomSampler(
        torch.from_numpy(w), num_samples if num_samples is not None else len(w),
        replacement=True, generator=generator)


def weighted_loss(per_sample, weights):
    """``sum(w * loss) / sum(w)`` over a batch (paper Eq. 1), with the
    weights on the loss's device; 0 when every weight is 0."""
    import torch

    w = torch.as_tensor(weights, dtype=per_sample.dtype, device=per_sample.device)
    return (w * per_sample).sum() / w.sum().clamp_min(torch.finfo(per_sample.dtype).tiny)
