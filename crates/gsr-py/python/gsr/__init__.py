"""GSR (Graph Search and Retrieval) weights for behaviour cloning.

GSR weights every frame of a set of imperfect demonstrations so that weighted
behaviour cloning, ``sum(w * loss) / sum(w)``, learns from the parts that reach
the goal quickly and drops hesitations, failed grasps and detours.

* :func:`compute_weights` -- weights from a feature matrix, in one call
  (:mod:`gsr.distributed`: the same weights with the neighbour search on Ray).
* :func:`weigh` -- a weighting job (dataset, features, parameters, search,
  outputs) run as ``gsr weight`` runs it, with the same output bytes.
* :func:`rank_demos` -- the episodes ranked by their weights (``gsr rank``).
* :func:`load_dataset` -- robomimic HDF5, LeRobot, diffusion_policy zarr or
  ``.npz`` read exactly as the ``gsr`` command line reads them;
  :func:`frame_ids` gives their frame identities without reading features.
* :func:`write_weights` -- ``.npy`` or the ``.parquet`` sidecar, atomically;
  :func:`read_weights` reads a sidecar back, and :mod:`gsr.torch` looks its
  weights up by frame identity for a PyTorch trainer (sampler, loss).
* :func:`embed` -- features from camera frames (self-trained encoder, or a
  ResNet / R3M checkpoint), as ``gsr embed``.
* :class:`TrainJob`, :func:`train` -- weighted behaviour cloning in process,
  the same code path (and the same checkpoint bytes) as ``gsr train``;
  :func:`run_protocol` -- the Table I protocol of ``gsr demo`` (every subset x
  method x seed), scored on a built-in task or by a callable rolling each
  checkpoint out in another simulator.
* :class:`Policy` -- a checkpoint acting in any simulator;
  :func:`evaluate` -- its scores on a built-in task, as ``gsr eval``.
* :class:`TaskEnv`, :func:`eval_seeds`, :func:`score_rollouts` -- the
  built-in tasks stepped from Python; :mod:`gsr.envs` makes them Gymnasium
  environments (``gsr/PickPlace-v0``, ``gsr/Maze-v0``) and scores any
  policy on them as ``gsr eval`` does.
* :func:`subsets`, :func:`count_subset`, :func:`write_results`,
  :func:`results_table`, :func:`plot_results`, :func:`plot_study` -- the
  training subsets and the ``results.json`` schema shared with ``gsr demo``;
  :func:`waste_auc` -- the weights' ranking of the operators' waste.
"""

from ._gsr import (
    RESULTS_SCHEMA,
    Policy,
    TaskEnv,
    TrainJob,
    __version__,
    compute_weights,
    count_subset,
    default_params,
    embed,
    eval_seeds,
    evaluate,
    frame_ids,
    load_dataset,
    normalised_proficiency,
    paper_params,
    plot_results,
    plot_study,
    rank_demos,
    read_weights,
    results_table,
    run_protocol,
    score_rollouts,
    subsets,
    train,
    waste_auc,
    weigh,
    write_results,
    write_weights,
)

__all__ = [
    "RESULTS_SCHEMA",
    "Policy",
    "TaskEnv",
    "TrainJob",
    "__version__",
    "compute_weights",
    "count_subset",
    "default_params",
    "embed",
    "eval_seeds",
    "evaluate",
    "frame_ids",
    "load_dataset",
    "normalised_proficiency",
    "paper_params",
    "plot_results",
    "plot_study",
    "rank_demos",
    "read_weights",
    "results_table",
    "run_protocol",
    "score_rollouts",
    "subsets",
    "train",
    "waste_auc",
    "weigh",
    "write_results",
    "write_weights",
]
