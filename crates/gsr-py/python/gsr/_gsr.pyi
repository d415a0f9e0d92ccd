"""Type stubs of the compiled module (see ``gsr/__init__.py``)."""

import os
from typing import Any, Callable, Literal, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
RESULTS_SCHEMA: str

PathLike = Union[str, os.PathLike[str]]

def compute_weights(
    features: Union[npt.NDArray[np.float32], npt.NDArray[np.float64]],
    episode_ends: Union[npt.NDArray[np.int64], Sequence[int]],
    success: Optional[Sequence[bool | int]] = None,
    *,
    stride: int = 5,
    tol_neighbors: int = 10,
    neighbors: int = 16,
    alpha: Union[float, Literal["auto"]] = 0.5,
    beta1: float = 2.0,
    beta2: Union[float, Literal["auto"]] = 'auto',
    max_aug_degree: Optional[int] = None,
    knn: Literal["exact", "approx", "auto"] = 'exact',
    failed: Literal["reach", "exclude"] = 'exclude',
    hindsight: float = 0.5,
    auto_share: Optional[float] = None,
    still: Optional[Union[float, Literal["off"]]] = 0.25,
    normalize: str = "none",
    threads: Optional[int] = None,
    save_search: Optional[PathLike] = None,
    update_search: Optional[PathLike] = None,
    edges: Literal["auto", "listed", "layered"] = "auto",
    memory: Optional[float] = None,
) -> Tuple[npt.NDArray[np.float32], dict[str, Any]]:
    """GSR weights of every frame and the run report.

    ``features`` is ``frames x D`` (float32 or float64, C or Fortran order,
    not copied; float16 is widened to a float32 copy); ``episode_ends`` are
    cumulative exclusive ends (as diffusion_policy's ``meta/episode_ends``);
    ``success`` flags each episode (booleans or 0/1).
    ``alpha="auto"`` chooses alpha from the graph (``gsr weight --alpha
    auto``); ``report["alpha"]`` is the alpha used and
    ``report["alpha_choice"]`` the curve it was chosen from. ``beta2="auto"``
    chooses the beta2 whose weights have a 40% effective share (``gsr weight
    --beta2 auto``); ``report["beta2"]`` is the beta2 used and
    ``report["beta2_choice"]`` the curve. ``knn="approx"``
    takes neighbours from an approximate index (``gsr weight --knn approx``;
    ``report["knn"]`` says which search ran). ``failed="exclude"`` (the default)
    gives the transitions of failed episodes no value; ``failed="reach"``
    values them by the graph, as the definition does (``gsr weight
    --failed``).
    ``hindsight`` (0 to 1; default 0.5, the paper's 0) charges a transition
    ``hindsight`` times the waste its own episode's continuation shows beyond
    the graph's shortest path (``gsr weight --hindsight``). ``auto_share``
    (above 0, at most 1; default None, 40%) is the effective share
    ``beta2="auto"`` aims at (``gsr weight --auto-share``); a fixed beta2
    refuses it. ``still`` (above 0, at most 1; default 0.25; None or "off" for none)
    weighs 0 the frames whose step to the next frame is below ``still`` times
    the median step of their vertex's retrieval neighbours' frames (``gsr
    weight --still``; ``report["still"]`` counts them).
    The paper's settings are ``alpha=1.0, beta2=1.0, failed="reach",
    hindsight=0.0, still=None`` (:func:`paper_params`).
    ``normalize="mean1"`` rescales the weights to mean 1. The GIL is released
    while the weights are computed; ``threads`` limits the worker threads.
    ``save_search`` writes the exact neighbour search to an ``.npz``; a later
    call on the same episodes plus new ones after them passes it as
    ``update_search`` and screens only the pairs that touch the new episodes,
    with the weights of a fresh run (``gsr weight --save-search`` /
    ``--update-search``; ``report["reused_vertices"]`` counts the reused ones).
    ``edges`` is ``gsr weight --edges`` (the same weights either way;
    ``report["edge_search"]`` says which ran). ``memory`` is a budget in GB,
    as ``gsr weight --memory`` (default: the memory available): a run that
    would not fit raises ``ValueError`` saying what it needs;
    ``report["memory"]`` gives the budget and the process's peak resident
    memory after each stage.
    Raises ``ValueError`` with the command line's message on bad input.
    """

def rank_demos(
    features: Union[npt.NDArray[np.float32], npt.NDArray[np.float64]],
    episode_ends: Union[npt.NDArray[np.int64], Sequence[int]],
    success: Optional[Sequence[bool | int]] = None,
    *,
    stride: int = 5,
    tol_neighbors: int = 10,
    neighbors: int = 16,
    alpha: Union[float, Literal["auto"]] = 0.5,
    beta1: float = 2.0,
    beta2: Union[float, Literal["auto"]] = 'auto',
    max_aug_degree: Optional[int] = None,
    knn: Literal["exact", "approx", "auto"] = 'exact',
    failed: Literal["reach", "exclude"] = 'exclude',
    hindsight: float = 0.5,
    auto_share: Optional[float] = None,
    still: Optional[Union[float, Literal["off"]]] = 0.25,
    threads: Optional[int] = None,
) -> list[dict[str, Any]]:
    """The episodes ranked by their GSR weights, best first (``gsr rank``).

    One dict per episode: ``episode``, ``frames``, ``success``,
    ``mean_weight``, ``rejected_share`` (frames weighted below 0.1),
    ``own_steps``, ``start_distance`` (fewest vertex steps from its start to
    a successful demo's end; None if unreachable), ``lag_share``,
    ``stalled_share`` and ``stalls`` (frame ranges within the episode where
    it made no progress toward the goal while others did).
    """

def load_dataset(
    path: PathLike,
    obs_keys: Optional[Sequence[str]] = None,
    filter_key: Optional[str] = None,
    *,
    feature_norm: Optional[str] = None,
    format: Optional[str] = None,
    keep_quat_sign: bool = False,
    feature_statistics: Optional[Mapping[str, Any]] = None,
) -> dict[str, Any]:
    """Reads a dataset as ``gsr weight`` does.

    Returns ``features``, ``episode_ends``, ``success``, the frame identities
    ``index``, ``episode_index``, ``frame_index``, ``episode_names``, a
    ``description`` of the features and ``feature_statistics`` (the column
    normalisation's ``norm``, ``shift`` and ``scale``; None for features as
    stored). Given ``feature_statistics`` (an earlier load's), the columns
    are normalised with them instead of the dataset's own, so a grown
    dataset keeps its earlier episodes' features and
    ``compute_weights(update_search=...)`` can continue a saved search.
    """

def write_weights(
    path: PathLike,
    weights: Union[npt.NDArray[np.float32], Sequence[float]],
    dataset: Optional[Mapping[str, Any]] = None,
    *,
    episode_ends: Optional[Union[npt.NDArray[np.int64], Sequence[int]]] = None,
    report: Optional[Mapping[str, Any]] = None,
    params: Optional[Mapping[str, Any]] = None,
) -> None:
    """Writes ``.npy`` (float32) or the ``.parquet`` sidecar atomically.

    The sidecar needs frame identities: ``dataset`` (from :func:`load_dataset`)
    or ``episode_ends``. Its footer holds what ``gsr weight`` writes there:
    ``params`` completed with the defaults and checked, ``report`` (as
    :func:`compute_weights` returned it) and the dataset's feature description.
    """

def default_params() -> dict[str, Any]:
    """The GSR parameters' defaults (the single source of the defaults above)."""

def paper_params() -> dict[str, Any]:
    """The paper-exact parameters: alpha 1, beta1 2, beta2 1, failed episodes
    valued by the graph (``reach``), hindsight 0; the rest as the defaults."""

class TrainJob:
    """A training job, exactly as ``gsr train`` takes it."""

    def __init__(
        self,
        dataset: PathLike,
        *,
        filter_key: Optional[str] = None,
        obs_keys: Optional[Sequence[str]] = None,
        image_keys: Optional[Sequence[str]] = None,
        format: Optional[str] = None,
        weights: str = "none",
        policy: Optional[Union[str, Mapping[str, Any]]] = None,
        seed: int = 0,
        steps: Optional[int] = None,
        batch_size: Optional[int] = None,
        lr: Optional[float] = None,
        gsr: Optional[Mapping[str, Any]] = None,
        iql: Optional[Mapping[str, Any]] = None,
        train: Optional[Mapping[str, Any]] = None,
    ) -> None:
        """``weights``: ``"none"``, ``"gsr"``, ``"iql"``, a ``.parquet``
        sidecar or ``"labels"`` (the scripted operators' step labels: wasted
        steps and failed episodes weigh 0, a reference); ``policy``: ``"mlp"``, ``"diffusion"`` or a dict of policy
        settings (``{"vision": {...}}`` for the image encoders);
        ``image_keys``: the cameras the policy sees; ``gsr``/``iql``/``train``:
        dicts over the defaults."""
    @staticmethod
    def from_dict(job: Mapping[str, Any]) -> "TrainJob": ...
    @staticmethod
    def load(path: PathLike) -> "TrainJob":
        """A job file (``.toml`` or ``.json``) as ``gsr train --print-config`` writes it."""
    def to_dict(self) -> dict[str, Any]: ...
    def to_toml(self) -> str: ...

def train(
    job: Union[TrainJob, Mapping[str, Any], PathLike],
    out: PathLike,
    *,
    progress: bool = True,
    threads: Optional[int] = None,
) -> os.PathLike[str]:
    """Trains ``job`` and writes the checkpoint directory ``out`` (new).
    Ctrl-C stops it within a second (``KeyboardInterrupt``, nothing written)."""

def run_protocol(
    methods: Mapping[str, Union[TrainJob, Mapping[str, Any], PathLike]],
    *,
    subsets: Optional[Sequence[str]] = None,
    baseline_only: Optional[Sequence[str]] = None,
    seeds: Union[int, Sequence[int]] = 3,
    rollouts: int = 50,
    eval_seed: int = 0,
    task: Optional[str] = None,
    evaluate: Optional[Callable[[str], Sequence[tuple[bool, int]]]] = None,
    reference: Union[str, Mapping[str, float], None] = None,
    out: Optional[PathLike] = None,
    progress: bool = True,
    threads: Optional[int] = None,
) -> dict[str, Any]:
    """The Table I protocol (every subset x method x seed trained and scored),
    as ``gsr demo`` runs it; ``evaluate(checkpoint_dir)`` scores in another
    simulator. Returns the results dict (``write_results`` takes it)."""

def frame_ids(
    path: PathLike, filter_key: Optional[str] = None, *, format: Optional[str] = None,
) -> dict[str, np.ndarray]:
    """The frame identities ``load_dataset`` gives (``index``,
    ``episode_index``, ``frame_index``) from the episode layout alone, no
    feature read."""

def read_weights(path: PathLike) -> dict[str, Any]:
    """A ``.parquet`` weights sidecar, checked: ``episode_index``,
    ``frame_index``, ``weight`` and ``index`` (None when absent) as numpy
    arrays, and the footer's ``params``, ``report`` and ``features``."""

class TaskEnv:
    """One built-in task (``"pick-place"`` or ``"maze"``) stepped from Python;
    observations are dicts of float32 arrays under the dataset's keys, with
    the ``cameras`` rendered as uint8 frames when ``image_size`` is given."""
    def __init__(
        self, task: str, *, image_size: Optional[int] = None,
        cameras: Optional[Sequence[str]] = None,
    ) -> None: ...
    def reset(self, seed: int) -> dict[str, np.ndarray]: ...
    def step(self, action: Any) -> tuple[dict[str, np.ndarray], bool]: ...
    def render(self, camera: str = "agentview", size: int = 84) -> np.ndarray: ...
    @property
    def task(self) -> str: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def horizon(self) -> int: ...
    @property
    def image_keys(self) -> list[str]: ...
    @property
    def image_size(self) -> Optional[int]: ...

def eval_seeds(n: int, base: int = 0) -> list[int]:
    """The ``n`` evaluation seeds ``gsr eval --seed base`` rolls out on."""

def score_rollouts(
    task: str, success: Sequence[bool], steps: Sequence[int], *,
    dataset: Optional[PathLike] = None,
) -> dict[str, Any]:
    """SR, TTS and NP of rollouts run in Python, as ``gsr eval`` scores its own."""

def weigh(
    job: Union[Mapping[str, Any], PathLike],
    *,
    cache: bool = True,
    cache_dir: Optional[PathLike] = None,
    progress: bool = True,
    threads: Optional[int] = None,
) -> dict[str, Any]:
    """Runs a weighting job (a dict with ``data``, ``features``, ``params``,
    ``search`` and ``outputs`` as ``gsr weight --print-config`` prints it, or
    a job file) and writes every output or none; the same job gives the same
    bytes as ``gsr weight --config``. A ``params`` table takes gsr's default
    for each key it leaves out but must name ``failed`` and ``hindsight``.
    Returns ``report``, ``params`` (as run)
    and ``features``. Ctrl-C stops it within a second (nothing written)."""

def embed(
    dataset: PathLike,
    encoder: str = "tcn",
    *,
    image_keys: Optional[Sequence[str]] = None,
    obs_keys: Optional[Sequence[str]] = None,
    feature_norm: str = "zscore",
    filter_key: Optional[str] = None,
    adapter: bool = False,
    adapter_steps: int = 2000,
    tcn_steps: int = 1000,
    seed: int = 0,
    batch_size: int = 16,
    out: Optional[PathLike] = None,
    cache: bool = True,
    cache_dir: Optional[PathLike] = None,
    progress: bool = True,
    threads: Optional[int] = None,
) -> dict[str, Any]:
    """Embeds the camera frames of ``dataset`` as ``gsr embed``: ``encoder``
    is ``"tcn"`` (trained here), ``"resnet18=PATH"`` (``resnet34``,
    ``resnet50``, ``resnet``; torchvision or R3M checkpoints) or
    ``"dinov2=PATH"`` (a DINOv2 ViT checkpoint). ``obs_keys`` are appended
    after the embeddings, normalised by ``feature_norm`` and scaled to the
    embeddings' mean column standard deviation (``"none"``: as stored). Returns
    ``features``, ``episode_ends``, ``success``, ``episode_index`` (numpy)
    and ``provenance`` (dict); ``out`` also writes the ``.npz``. Embeddings
    are kept in the cache ``gsr weight --encoder`` reads (``cache_dir``, else
    ``$GSR_CACHE_DIR/embeddings``, ``$XDG_CACHE_HOME/gsr/embeddings`` or
    ``~/.cache/gsr/embeddings``); ``cache=False`` embeds again and keeps
    nothing."""

def evaluate(
    checkpoint: Optional[PathLike] = None,
    *,
    operator: Optional[str] = None,
    task: Optional[str] = None,
    rollouts: int = 50,
    seed: int = 0,
    dataset: Optional[PathLike] = None,
    threads: Optional[int] = None,
) -> dict[str, Any]:
    """SR, TTS and (with ``dataset``) NP on a built-in task, as ``gsr eval``."""

def normalised_proficiency(tts: Optional[float], worse: float, better: float) -> Optional[float]:
    """NP = (worse - tts) / (worse - better), as ``gsr eval`` scores it; ``None`` without
    successes or when the two operators are equally quick."""

def waste_auc(weights: Sequence[float], waste: Sequence[bool]) -> Optional[float]:
    """The chance that a wasted frame weighs less than a useful one (ties half), as
    ``gsr sweep`` reports it; ``None`` without frames of both kinds."""

def subsets(
    operators: Sequence[str], success: Optional[Sequence[bool | int]] = None
) -> list[Tuple[str, list[int]]]:
    """The training subsets (filter keys) of episodes by operator, as ``gsr gen``."""

def count_subset(
    operators: Sequence[str],
    worse: int,
    better: int,
    failed: int = 0,
    success: Optional[Sequence[bool | int]] = None,
) -> Tuple[str, list[int]]:
    """The demo-count subset ``worse<W>_better<B>[_failed<F>]`` (``worse0_better<B>``:
    the better-only ceiling), as ``gsr study --subsets``; ``ValueError`` when short."""

def write_results(
    path: PathLike,
    results: Mapping[str, Any],
    datasets: Optional[Sequence[PathLike | Tuple[PathLike, str]]] = None,
) -> None:
    """Checks a results dict against the shared schema and writes it
    atomically; one without ``provenance`` gets this build's, with the
    fingerprint of each of ``datasets`` (paths or ``(path, filter_key)``)."""

def results_table(results: Mapping[str, Any], subset: Optional[str] = None) -> str:
    """The markdown SR / NP table of a results dict."""

def plot_results(path: PathLike, out: Optional[PathLike] = None) -> list[os.PathLike[str]]:
    """The SR / NP figure per training subset of a results file, as ``gsr plot-results``."""

def plot_study(
    path: PathLike,
    settings: Mapping[str, Mapping[str, Any]],
    out: Optional[PathLike] = None,
    base: Optional[Mapping[str, Any]] = None,
) -> list[os.PathLike[str]]:
    """A study's figures per training subset (SR and NP against beta1 per beta2, and
    against alpha), as ``gsr study`` draws them; ``settings``: method -> GSR parameters;
    ``base``: the setting the axes run through (default: ``default_params()``)."""

class Policy:
    """A ``gsr train`` checkpoint acting as ``gsr eval`` runs it."""

    @staticmethod
    def load(path: PathLike) -> "Policy":
        """Loads a checkpoint directory."""
    def reset(self, seed: int = 0) -> None:
        """Starts an episode (clears history and queued actions, reseeds noise)."""
    def act(
        self, obs: Union[Mapping[str, npt.ArrayLike], npt.ArrayLike]
    ) -> npt.NDArray[np.float32]:
        """The next action for a dict of the policy's ``obs_keys`` and
        ``image_keys`` (uint8 frames, height x width x channels), or a flat
        array for a policy without cameras; clipped to the range of the
        training actions."""
    @property
    def obs_keys(self) -> list[str]: ...
    @property
    def image_keys(self) -> list[str]: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def config(self) -> dict[str, Any]: ...

# The Rust side of gsr.distributed (see gsr/distributed.py).
_Block = Tuple[int, npt.NDArray[np.float32], npt.NDArray[np.float32]]
_Lists = Tuple[int, npt.NDArray[np.uint32], npt.NDArray[np.float32], npt.NDArray[np.uint32]]

def tile_lists(
    a: _Block, b: Optional[_Block], cap: int, threads: int = 1
) -> Tuple[_Lists, Optional[_Lists]]:
    """A worker's task: each vertex's ``cap`` smallest screening values of
    block ``a`` against block ``b`` and back (``b=None``: within ``a``)."""

_Overflow = Tuple[
    npt.NDArray[np.uint32], npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32]
]
_Pairs = Tuple[npt.NDArray[np.uint32], npt.NDArray[np.uint32], npt.NDArray[np.float32]]

def overflow_pairs(a: _Overflow, b: Optional[_Overflow], threads: int = 1) -> _Pairs:
    """An edge task: the candidate pairs ``(u, v, key)`` among the
    overflowing rows ``(ids, rows, sq_norms, limits)`` of block ``a`` or
    between blocks ``a`` and ``b``."""

class SplitSearch:
    """The driver's side of a distributed exact search: blocks, tasks, the
    merged lists and, once every task is in, the weights."""

    def __init__(
        self,
        features: Union[npt.NDArray[np.float32], npt.NDArray[np.float64]],
        episode_ends: Union[npt.NDArray[np.int64], Sequence[int]],
        params: str,
        blocks: int,
    ) -> None: ...
    @property
    def cap(self) -> int: ...
    @property
    def vertices(self) -> int: ...
    @property
    def blocks(self) -> list[Tuple[int, int]]: ...
    @property
    def tasks(self) -> list[Tuple[int, int]]: ...
    def block(self, b: int) -> _Block: ...
    def add(self, task: Tuple[int, int], result: Tuple[_Lists, Optional[_Lists]]) -> None: ...
    def save(self, path: PathLike) -> None: ...
    def weights(
        self,
        features: Union[npt.NDArray[np.float32], npt.NDArray[np.float64]],
        episode_ends: Union[npt.NDArray[np.int64], Sequence[int]],
        success: Optional[Sequence[bool | int]] = None,
        *,
        normalize: str = "none",
        threads: Optional[int] = None,
        save_search: Optional[PathLike] = None,
        scan: Optional[Callable[..., _Pairs]] = None,
    ) -> Tuple[npt.NDArray[np.float32], dict[str, Any]]: ...
