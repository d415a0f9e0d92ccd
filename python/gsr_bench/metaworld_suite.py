"""The Table I protocol on Meta-World (pick-place-v3, assembly-v3):

    python -m gsr_bench.metaworld_suite --task assembly --out results/assembly [--quick]

Layouts come from `MT1(name).train_tasks` (one per seed, cycling), not the
goal-observable constructor, which resets to one layout. Operators are the
shipped scripted policies at three skill levels: `better` as shipped;
`okay` slower (position actions scaled by 0.8) with small noise; `worse`
noisier, pausing now and then, and first heading for a point beside the
object before recovering. Success is `info["success"]`; failed attempts are
dropped.
"""

from __future__ import annotations

import importlib

import numpy as np

from . import protocol

#: name -> (Meta-World environment, steps before an episode counts as failed)
TASKS = {"pick-place": ("pick-place-v3", 500), "assembly": ("assembly-v3", 500)}
OBS_KEY = "state"

#: skill -> (action scale, noise std, pause probability, detour steps)
#: (below about 0.8 the shipped assembly policy cannot hold the nut up)
STYLES = {"better": (1.0, 0.0, 0.0, 0), "okay": (0.8, 0.05, 0.0, 0), "worse": (0.85, 0.15, 0.03, 25)}

_CACHE: dict = {}


def _env(task: str):
    """One environment, benchmark and scripted policy per worker process and task."""
    if task not in _CACHE:
        import metaworld
        from metaworld import policies

        name = TASKS[task][0]
        mt1 = metaworld.MT1(name, seed=0)
        env = mt1.train_classes[name]()
        policy = {"pick-place": policies.SawyerPickPlaceV3Policy,
                  "assembly": policies.SawyerAssemblyV3Policy}[task]()
        _CACHE[task] = (env, mt1.train_tasks, policy)
    return _CACHE[task]


def _reset(task: str, seed: int):
    env, layouts, policy = _env(task)
    env.set_task(layouts[seed % len(layouts)])
    obs, _ = env.reset(seed=seed)
    return env, policy, obs


def env_args(task: str) -> dict:
    name, horizon = TASKS[task]
    return {"type": "metaworld", "env_name": name, "env_kwargs": {"layouts": "MT1 train_tasks", "horizon": horizon}}


def record(task: str, skill: str, seed: int) -> dict | None:
    """One demo of `skill` from `seed`, or None when the operator failed."""
    env, expert, obs = _reset(task, seed)
    scale, noise, pause_prob, detour = STYLES[skill]
    rng = np.random.default_rng(seed)
    aside = obs[:3] + rng.uniform(-0.1, 0.1, 3) * [1, 1, 0] + [0, 0, 0.05]
    frames, actions, pause = [], [], 0
    for t in range(TASKS[task][1]):
        frames.append(np.asarray(obs, dtype=np.float32))
        a = np.asarray(expert.get_action(obs), dtype=np.float64)
        if t < detour:
            # Heads somewhere beside the task first (a wrong start), then recovers.
            a[:3] = np.clip(10.0 * (aside - obs[:3]), -1, 1)
        if pause > 0:
            pause, a[:3] = pause - 1, 0.0
        elif pause_prob and rng.random() < pause_prob:
            pause = int(rng.integers(5, 20))
        a[:3] = np.clip(scale * a[:3] + noise * rng.normal(size=3), -1, 1)
        actions.append(a.astype(np.float32))
        obs, _, _, truncated, info = env.step(a)
        if info["success"]:
            return {"obs": {OBS_KEY: np.stack(frames)}, "actions": np.stack(actions),
                    "rewards": np.r_[np.zeros(len(actions) - 1), 1.0], "success": True,
                    "operator": skill, "seed": seed, "retries": int(detour > 0)}
        if truncated:
            return None
    return None


def rollout(task: str, ckpt: str, seed: int) -> tuple[bool, int]:
    """Runs the checkpoint `ckpt` from `seed`: (success, steps)."""
    import gsr

    env, _, obs = _reset(task, seed)
    policy = gsr.Policy.load(ckpt)
    policy.reset(seed)
    for t in range(TASKS[task][1]):
        obs, _, _, truncated, info = env.step(policy.act({OBS_KEY: obs}))
        if info["success"]:
            return True, t + 1
        if truncated:
            break
    return False, TASKS[task][1]


def main(argv=None) -> None:
    a = protocol.parser(__doc__, TASKS, "assembly", "worse_better20,worse_okay").parse_args(argv)
    backend = importlib.import_module("gsr_bench.metaworld_suite")
    protocol.run(backend, f"Meta-World {TASKS[a.task][0]}", a)


if __name__ == "__main__":
    main()
