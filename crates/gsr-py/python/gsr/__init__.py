"""GSR (Graph Search and Retrieval) weights for behaviour cloning.

GSR weights every frame of a set of imperfect demonstrations so that weighted
behaviour cloning, ``sum(w * loss) / sum(w)``, learns from the parts that reach
the goal quickly and drops hesitations, failed grasps and detours.

* :func:`compute_weights` -- weights from a feature matrix, in one call.
* :func:`load_dataset` -- robomimic HDF5, LeRobot, diffusion_policy zarr or
  ``.npz`` read exactly as the ``gsr`` command line reads them.
* :func:`write_weights` -- ``.npy`` or the ``.parquet`` sidecar, atomically.
* :class:`Policy` -- a checkpoint from ``gsr train`` acting in any simulator.
"""

from ._gsr import Policy, __version__, compute_weights, load_dataset, write_weights

__all__ = ["Policy", "__version__", "compute_weights", "load_dataset", "write_weights"]
