"""Scripted operators for robosuite Lift, PickPlaceCan and NutAssemblySquare.

Each operator is a small state machine over waypoints of the end effector
(OSC_POSE delta actions): approach above the object, descend, close, lift,
carry, release. Skill levels follow robomimic's multi-human data:

* ``better``: direct and quick.
* ``okay``: slower, with small action noise.
* ``worse``: slow and noisy, pauses now and then, and misses the first grasp
  (it descends beside the object), notices, lifts and retries.

The operators read the simulator state (object poses), as a teleoperator sees
the scene; the recorded observations are robosuite's low-dim keys. Each
operator also records what every action was for (``labels``, the codes of
``gsr gen``'s ``step_labels``: 0 progress, 1 a pause, 2 part of the grasp
attempt that missed, its retreat included), the ground truth of the waste
AUC that ``gsr sweep`` reports.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .protocol import SKILLS

#: Step label codes, as `gsr_env::StepLabel` stores them.
PROGRESS, PAUSE, FAILED_ATTEMPT = 0, 1, 2


@dataclasses.dataclass
class Style:
    """How an operator moves."""

    gain: float  # speed: the scale of the (clipped) proportional position action
    noise: float  # std of the Gaussian noise on position actions
    pause_prob: float  # chance per step of starting a pause
    pause_len: tuple[int, int]  # pause length range (steps)
    misses: int  # failed grasp attempts before a good one
    miss_offset: float  # how far beside the object a failed attempt descends (m)


def _wrap(angle: float, period: float) -> float:
    """`angle` folded into (-period/2, period/2]."""
    return (angle + period / 2) % period - period / 2


def _yaw(quat_xyzw) -> float:
    """Heading of a body's x axis in the world, from robosuite's (x, y, z, w) quaternion."""
    x, y, z, w = quat_xyzw
    return float(np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z)))


STYLES = {
    "better": Style(gain=1.0, noise=0.0, pause_prob=0.0, pause_len=(0, 1), misses=0, miss_offset=0.0),
    "okay": Style(gain=0.55, noise=0.08, pause_prob=0.0, pause_len=(0, 1), misses=0, miss_offset=0.0),
    "worse": Style(gain=0.45, noise=0.2, pause_prob=0.015, pause_len=(5, 20), misses=1, miss_offset=0.035),
}


class Operator:
    """A scripted teleoperator for one task and skill level.

    ``act(env, obs)`` returns the next 7-D action (dx, dy, dz, droll, dpitch,
    dyaw, gripper) and appends its step label to ``labels``; the state
    machine restarts with ``reset(rng)``.
    """

    def __init__(self, task: str, skill: str):
        if skill not in STYLES:
            raise ValueError(f"unknown skill '{skill}' (expected {', '.join(SKILLS)})")
        self.task, self.skill, self.style = task, skill, STYLES[skill]

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.phase = "above"
        self.misses_left = self.style.misses
        self.offset = np.zeros(3)
        self.pause = 0
        self.timer = 0
        self.retries = 0
        self.labels: list[int] = []
        if self.misses_left:
            angle = rng.uniform(0, 2 * np.pi)
            self.offset = self.style.miss_offset * np.array([np.cos(angle), np.sin(angle), 0.0])

    # -- scene --------------------------------------------------------------
    def _object(self, env) -> np.ndarray:
        if self.task == "Lift":
            return np.array(env.sim.data.body_xpos[env.cube_body_id])
        if self.task == "PickPlaceCan":
            return np.array(env.sim.data.body_xpos[env.obj_body_id["Can"]])
        raise ValueError(f"no operator for task {self.task}")

    def _goal(self, env, obj: np.ndarray) -> np.ndarray | None:
        if self.task == "PickPlaceCan":
            return np.array(env.target_bin_placements[env.object_to_id["can"]])
        return None  # Lift: just lift

    # -- control ------------------------------------------------------------
    def _move(self, eef: np.ndarray, target: np.ndarray, grip: float, yaw_error: float = 0.0) -> np.ndarray:
        """Proportional position action (scaled by the style's speed, plus its
        noise) and a yaw rotation that removes `yaw_error` (radians)."""
        delta = self.style.gain * np.clip(20.0 * (target - eef), -1.0, 1.0)
        if self.style.noise:
            delta = delta + self.rng.normal(0.0, self.style.noise, 3)
        rotation = [0.0, 0.0, float(np.clip(-3.0 * yaw_error, -1.0, 1.0))]
        return np.concatenate([np.clip(delta, -1, 1), rotation, [grip]])

    def act(self, env, obs: dict) -> np.ndarray:
        self.labels.append(self._label())
        return self._act(env, obs)

    def _label(self) -> int:
        """What the next action is for: a pause, the attempt aimed beside the
        object (it will miss) or its retreat, or progress."""
        if self.pause > 0:
            return PAUSE
        if self.phase == "retry" or (self.misses_left and self.offset.any()):
            return FAILED_ATTEMPT
        return PROGRESS

    def _act(self, env, obs: dict) -> np.ndarray:
        if self.pause > 0:
            self.pause -= 1
            grip = 1.0 if self.phase in ("lift", "carry", "lower") else -1.0
            return np.concatenate([np.zeros(6), [grip]])
        if self.style.pause_prob and self.rng.random() < self.style.pause_prob:
            self.pause = int(self.rng.integers(*self.style.pause_len))
        eef = np.asarray(obs["robot0_eef_pos"])
        if self.task == "NutAssemblySquare":
            return self._square(env, obs, eef)
        obj = self._object(env)
        near = lambda target, tol=0.01: np.linalg.norm(target - eef) < tol  # noqa: E731
        self.timer += 1
        if self.phase == "above":
            target = obj + self.offset + np.array([0, 0, 0.08])
            if near(target, 0.015):
                self.phase, self.timer = "descend", 0
            return self._move(eef, target, -1.0)
        if self.phase == "descend":
            target = obj + self.offset + np.array([0, 0, 0.0])
            if near(target, 0.01) or self.timer > 60:
                self.phase, self.timer = "close", 0
            return self._move(eef, target, -1.0)
        if self.phase == "close":
            if self.timer > 12:
                self.phase, self.timer = "lift", 0
            return np.concatenate([np.zeros(6), [1.0]])
        if self.phase == "lift":
            lift_to = np.array([eef[0], eef[1], self._lift_height(env)])
            if self.timer > 8 and np.linalg.norm(obj - eef) > 0.05:
                # The object did not come along: a failed grasp. Open, go back up, retry.
                self.misses_left = max(0, self.misses_left - 1)
                self.offset = np.zeros(3) if self.misses_left == 0 else self.offset
                self.phase, self.timer = "retry", 0
                self.retries += 1
                return self._move(eef, eef + np.array([0, 0, 0.05]), -1.0)
            if eef[2] > self._lift_height(env) - 0.02:
                goal = self._goal(env, obj)
                self.phase = "done" if goal is None else "carry"
                self.timer = 0
            return self._move(eef, lift_to, 1.0)
        if self.phase == "retry":
            target = obj + np.array([0, 0, 0.1])
            if self.timer > 10 and near(target, 0.03):
                self.phase, self.timer = "above", 0
            return self._move(eef, target, -1.0)
        if self.phase == "carry":
            goal = self._goal(env, obj)
            target = np.array([goal[0], goal[1], self._lift_height(env)])
            if near(target, 0.02):
                self.phase, self.timer = "lower", 0
            return self._move(eef, target, 1.0)
        if self.phase == "lower":
            goal = self._goal(env, obj)
            target = np.array([goal[0], goal[1], goal[2] + 0.1])
            if near(target, 0.02) or self.timer > 30:
                self.phase, self.timer = "release", 0
            return self._move(eef, target, 1.0)
        if self.phase == "release":
            if self.timer > 8:
                self.phase, self.timer = "retreat", 0
            return np.concatenate([np.zeros(6), [-1.0]])
        if self.phase == "retreat":
            # Success counts only once the gripper has let go and moved away.
            return self._move(eef, eef + np.array([0, 0, 0.1]), -1.0)
        # done (Lift): hold up.
        return self._move(eef, np.array([eef[0], eef[1], self._lift_height(env)]), 1.0)

    def _square(self, env, obs: dict, eef: np.ndarray) -> np.ndarray:
        """NutAssemblySquare: turn the gripper across the nut's handle, grasp
        it, lift, turn the nut square to the peg, carry its centre over the
        peg, lower it down the peg and let go."""
        nut = env.nuts[0]
        handle = env.sim.data.site_xpos[env.sim.model.site_name2id(nut.important_sites["handle"])].copy()
        centre = env.sim.data.body_xpos[env.obj_body_id[nut.name]].copy()
        peg = env.sim.data.body_xpos[env.peg1_body_id].copy()
        nut_yaw = _yaw(obs["SquareNut_quat"])
        # The gripper is symmetric under a half turn, the square nut under a quarter turn.
        across = _wrap(_yaw(obs["robot0_eef_quat"]) - nut_yaw, np.pi)
        square = _wrap(nut_yaw, np.pi / 2)
        grasp = handle + self.offset
        high = 1.05
        self.timer += 1
        if self.phase == "above":
            target = np.r_[grasp[:2], grasp[2] + 0.08]
            if abs(across) < 0.05 and np.linalg.norm(target - eef) < 0.015:
                self.phase, self.timer = "descend", 0
            return self._move(eef, target, -1.0, across)
        if self.phase == "descend":
            if np.linalg.norm(grasp - eef) < 0.008 or self.timer > 60:
                self.phase, self.timer = "close", 0
            return self._move(eef, grasp, -1.0, across)
        if self.phase == "close":
            if self.timer > 12:
                self.phase, self.timer = "lift", 0
            return np.r_[np.zeros(6), 1.0]
        if self.phase == "lift":
            if self.timer > 10 and np.linalg.norm(handle - eef) > 0.04:
                # The handle slipped out (or was never between the fingers): retry.
                self.misses_left = max(0, self.misses_left - 1)
                self.offset = np.zeros(3) if self.misses_left == 0 else self.offset
                self.phase, self.timer = "retry", 0
                self.retries += 1
            elif eef[2] > high - 0.02:
                self.phase, self.timer = "turn", 0
            return self._move(eef, np.r_[eef[:2], high], 1.0)
        if self.phase == "retry":
            if self.timer > 15:
                self.phase, self.timer = "above", 0
            return self._move(eef, np.r_[eef[:2], high], -1.0)
        if self.phase == "turn":
            if abs(square) < 0.03:
                self.phase, self.timer = "carry", 0
            return self._move(eef, np.r_[eef[:2], high], 1.0, square)
        over = peg[:2] + (eef[:2] - centre[:2])
        if self.phase == "carry":
            target = np.r_[over, high]
            if np.linalg.norm(target - eef) < 0.006:
                self.phase, self.timer = "lower", 0
            return self._move(eef, target, 1.0, square)
        if self.phase == "lower":
            if centre[2] < 0.90 or self.timer > 80:
                self.phase, self.timer = "release", 0
            return self._move(eef, np.r_[over, 0.87], 1.0, square)
        if self.phase == "release":
            if self.timer > 10:
                self.phase, self.timer = "retreat", 0
            return np.r_[np.zeros(6), -1.0]
        return self._move(eef, np.r_[eef[:2], high], -1.0)

    def _lift_height(self, env) -> float:
        table = env.model.mujoco_arena.table_offset[2] if hasattr(env.model.mujoco_arena, "table_offset") else 0.8
        return float(table) + (0.15 if self.task == "Lift" else 0.25)
