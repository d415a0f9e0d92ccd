"""The Table I protocol on robosuite (Lift, PickPlaceCan, NutAssemblySquare):

    python -m gsr_bench.robosuite_suite --task can --out results/can [--quick]
"""

from __future__ import annotations

import importlib

import numpy as np

from . import protocol, robosuite_env
from .robosuite_ops import Operator

#: The low-dim keys a policy from pixels sees (`--pixels`).
PROPRIO_KEYS = robosuite_env.PROPRIO_KEYS

TASKS = robosuite_env.TASKS
env_args = robosuite_env.env_args

_ENVS: dict = {}


def _env(task: str, cameras: tuple[str, ...] = (), image_size: int = 84):
    """One environment per worker process, task and camera set."""
    key = (task, cameras, image_size)
    if key not in _ENVS:
        _ENVS[key] = robosuite_env.make(task, cameras, image_size)
    return _ENVS[key]


def record(task: str, skill: str, seed: int, cameras: tuple[str, ...] = (), image_size: int = 84) -> dict | None:
    """One demo of `skill` from `seed`, or None when the operator failed;
    with `cameras`, their frames are recorded too."""
    env = _env(task, cameras, image_size)
    obs = robosuite_env.reset(env, seed)
    op = Operator(TASKS[task][0], skill)
    op.reset(np.random.default_rng(seed))
    frames, actions = [], []
    keys = robosuite_env.OBS_KEYS + tuple(f"{c}_image" for c in cameras)
    for _ in range(TASKS[task][1]):
        frames.append(robosuite_env.observation(obs, cameras))
        action = op.act(env, obs)
        actions.append(action)
        obs, _, _, _ = env.step(action)
        if env._check_success():
            return {
                "obs": {k: np.stack([f[k] for f in frames]) for k in keys},
                "actions": np.stack(actions),
                "rewards": np.r_[np.zeros(len(actions) - 1), 1.0],
                "success": True,
                "operator": skill,
                "seed": seed,
                "retries": op.retries,
                "step_labels": np.asarray(op.labels, dtype=np.uint8),
            }
    return None


def rollout(task: str, ckpt: str, seed: int) -> tuple[bool, int]:
    """Runs the checkpoint `ckpt` from `seed`: (success, steps). An image
    policy's cameras are rendered offscreen at its training frames' size."""
    import gsr

    policy = gsr.Policy.load(ckpt)
    cameras = tuple(k.removesuffix("_image") for k in policy.image_keys)
    size = policy.config["image_keys"][0]["height"] if cameras else 84
    env = _env(task, cameras, size)
    obs = robosuite_env.reset(env, seed)
    policy.reset(seed)
    for t in range(TASKS[task][1]):
        obs, _, _, _ = env.step(policy.act(robosuite_env.observation(obs, cameras)))
        if env._check_success():
            return True, t + 1
    return False, TASKS[task][1]


def main(argv=None) -> None:
    p = protocol.parser(__doc__, TASKS, "can", "worse_better20,worse_okay")
    p.add_argument("--cameras", default="",
                   help="also record these cameras, comma-separated (robomimic's: agentview,robot0_eye_in_hand), "
                        "and train GSR policies with weights from their frames, alone (GSR-img) and with the "
                        "robot's eef pose and gripper appended (GSR-img+robot) (default: none)")
    p.add_argument("--image-size", type=int, default=84, help="camera frames' side in pixels (default: 84)")
    p.add_argument("--image-alpha", type=float, default=None,
                   help="alpha of the GSR weights from camera frames (default: GSR's, 1)")
    p.add_argument("--pixels", action="store_true",
                   help="policies see the --cameras and the robot's own state only (eef pose, gripper), "
                        "and IQL and GSR weigh by the frames (default: policies see every low-dim key)")
    a = p.parse_args(argv)
    # The backend by its package name, so the worker processes can import it.
    backend = importlib.import_module("gsr_bench.robosuite_suite")
    protocol.run(backend, f"robosuite {TASKS[a.task][0]}", a)


if __name__ == "__main__":
    main()
