"""The built-in tasks as Gymnasium environments, and any policy scored on them.

``gsr/PickPlace-v0`` and ``gsr/Maze-v0`` are the tasks ``gsr gen`` records
and ``gsr eval`` scores on: observations are dicts under the dataset's keys
(float32 arrays, and with ``image_size`` the camera frames as uint8
``height x width x 3`` under ``agentview_image`` / ``robot0_eye_in_hand_image``),
actions are ``action_dim`` numbers in [-1, 1], ``info["is_success"]`` says
whether the task is solved (which ends the episode), and an episode is
truncated at the task's step limit. ``render_mode="rgb_array"`` renders the
fixed camera. Gymnasium is optional: without it :class:`GsrEnv` keeps the
same methods and :func:`register` says what is missing.

:func:`evaluate` scores any policy -- a callable from observation to action,
or an object with ``act`` (and ``reset(seed)``, as :class:`gsr.Policy`) --
on the evaluation seeds of ``gsr eval``, with SR, TTS and NP computed by the
same code: a ``gsr`` checkpoint gets the scores ``gsr eval`` gives it.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np

from ._gsr import TaskEnv, eval_seeds, score_rollouts

try:  # optional: the environments work without it, registration needs it
    import gymnasium
    from gymnasium import spaces
except ImportError:  # pragma: no cover - depends on the installation
    gymnasium = None

#: Gymnasium ids of the built-in tasks.
TASKS = {"gsr/PickPlace-v0": "pick-place", "gsr/Maze-v0": "maze"}

_Base = gymnasium.Env if gymnasium is not None else object


class GsrEnv(_Base):
    """One built-in task as a Gymnasium environment (see the module doc)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str = "pick-place",
        *,
        image_size: Optional[int] = None,
        cameras: Optional[Sequence[str]] = None,
        render_mode: Optional[str] = None,
        render_size: int = 84,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not 'rgb_array' or None")
        self._env = TaskEnv(task, image_size=image_size,
                            cameras=list(cameras) if cameras is not None else None)
        self.render_mode = render_mode
        self.render_size = render_size
        self._steps = 0
        self._seed_rng = np.random.default_rng()
        if gymnasium is not None:
            first = self._env.reset(0)
            self.observation_space = spaces.Dict({
                key: spaces.Box(0, 255, value.shape, np.uint8) if value.dtype == np.uint8
                else spaces.Box(-np.inf, np.inf, value.shape, np.float32)
                for key, value in first.items()
            })
            self.action_space = spaces.Box(-1.0, 1.0, (self._env.action_dim,), np.float32)

    @property
    def task(self) -> str:
        return self._env.task

    @property
    def horizon(self) -> int:
        return self._env.horizon

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode from the initial state drawn from ``seed`` (the
        seeds of :func:`gsr.envs.eval_seeds` are those of ``gsr eval``);
        without one, from a seed drawn by the environment's generator."""
        if gymnasium is not None:
            super().reset(seed=seed)
            rng = self.np_random
        else:
            if seed is not None:
                self._seed_rng = np.random.default_rng(seed)
            rng = self._seed_rng
        if seed is None:
            seed = int(rng.integers(0, 2**63))
        self._steps = 0
        return self._env.reset(int(seed)), {"seed": int(seed), "is_success": False}

    def step(self, action):
        obs, success = self._env.step(np.asarray(action, dtype=np.float32))
        self._steps += 1
        truncated = not success and self._steps >= self._env.horizon
        return obs, float(success), bool(success), truncated, {"is_success": bool(success)}

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.render("agentview", self.render_size)
        return None


def register() -> None:
    """Registers ``gsr/PickPlace-v0`` and ``gsr/Maze-v0`` with Gymnasium
    (``gymnasium.make("gsr/PickPlace-v0", image_size=84)``); again is a no-op."""
    if gymnasium is None:
        raise ImportError("gsr.envs.register needs gymnasium (pip install gymnasium)")
    for env_id, task in TASKS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="gsr.envs:GsrEnv", kwargs={"task": task})


def _actor(policy: Any) -> tuple[Callable[[dict], Any], Callable[[int], None]]:
    act = getattr(policy, "act", None)
    if act is None and callable(policy):
        act = policy
    if act is None:
        raise TypeError("policy must be callable (observation -> action) or have .act")
    reset = getattr(policy, "reset", None)
    return act, (reset if callable(reset) else (lambda seed: None))


def evaluate(
    policy: Any,
    task: str = "pick-place",
    *,
    rollouts: int = 50,
    seed: int = 0,
    dataset: Union[str, os.PathLike, None] = None,
    image_size: Optional[int] = None,
    cameras: Optional[Sequence[str]] = None,
) -> dict[str, Any]:
    """Scores ``policy`` on ``task`` over the ``rollouts`` evaluation seeds of
    ``gsr eval --seed seed``: each rollout resets the task from its seed, then
    the policy (``reset(seed)`` when it has one), and acts until success or
    the step limit. ``image_size`` / ``cameras`` render frames into the
    observations for a policy that sees them (a :class:`gsr.Policy` or a
    :class:`gsr.lerobot.LeRobotPolicy` asks for its own when ``image_size`` is
    left out). Returns the dict
    :func:`gsr.evaluate` returns (``success_rate``, ``time_to_success``, and
    ``normalised_proficiency`` against the operators of ``dataset``)."""
    if rollouts < 1:
        raise ValueError("the number of rollouts must be at least 1")
    act, reset = _actor(policy)
    keys = list(getattr(policy, "image_keys", []) or [])
    if image_size is None and keys:
        # The policy's own frame size (a gsr.Policy keeps it in its config).
        own = getattr(policy, "image_size", None)
        image_size = int(own if own is not None else policy.config["image_keys"][0]["height"])
        cameras = keys
    env = TaskEnv(task, image_size=image_size,
                  cameras=list(cameras) if cameras is not None else None)
    success, steps = [], []
    for s in eval_seeds(rollouts, seed):
        obs = env.reset(s)
        reset(s)
        solved, n = False, 0
        while n < env.horizon and not solved:
            obs, solved = env.step(act(obs))
            n += 1
        success.append(solved)
        steps.append(n)
    return score_rollouts(task, success, steps, dataset=dataset)
