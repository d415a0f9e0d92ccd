"""robosuite tasks as gsr uses them: low-dim observations under robomimic's
key names, OSC_POSE delta actions, success from `env._check_success()`, and
initial states drawn from a per-episode seed."""

from __future__ import annotations

import logging
import os
from xml.etree import ElementTree

import numpy as np

#: name -> (robosuite environment, steps before an episode counts as failed)
TASKS = {"lift": ("Lift", 400), "can": ("PickPlaceCan", 800), "square": ("NutAssemblySquare", 800)}

#: robomimic's low-dim keys: robosuite's `object-state` is robomimic's `object`.
OBS_KEYS = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
#: What the robot knows of itself: the low-dim keys of a policy from pixels.
PROPRIO_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")


#: robomimic's image datasets: these two cameras at 84 x 84.
CAMERAS = ("agentview", "robot0_eye_in_hand")


def make(task: str, cameras: tuple[str, ...] = (), image_size: int = 84):
    """One environment for `task` (reused across episodes; see `reset`);
    with `cameras`, each step also renders them offscreen at `image_size`
    pixels (MuJoCo's renderer on the CPU: `MUJOCO_GL=egl` with Mesa, or
    `osmesa`), observation keys `<camera>_image`."""
    logging.getLogger("robosuite").setLevel(logging.ERROR)
    if cameras:
        os.environ.setdefault("MUJOCO_GL", "egl")
    import robosuite as suite
    from robosuite import load_composite_controller_config

    name, horizon = TASKS[task]
    pictures = (
        dict(camera_names=list(cameras), camera_heights=image_size, camera_widths=image_size)
        if cameras
        else {}
    )
    env = suite.make(
        name,
        robots="Panda",
        controller_configs=load_composite_controller_config(controller="BASIC", robot="Panda"),
        has_renderer=False,
        has_offscreen_renderer=bool(cameras),
        use_camera_obs=bool(cameras),
        control_freq=20,
        horizon=horizon,
        ignore_done=True,
        seed=0,
        **pictures,
    )
    if cameras:
        # Applied from the first reset on (each reset rebuilds the model).
        env.set_xml_processor(without_multisampling)
    return env


def without_multisampling(xml: str) -> str:
    """The model with MuJoCo's offscreen multisample anti-aliasing off
    (`visual/quality offsamples="0"`; robosuite's default is 4). On Mesa's
    CPU renderer 4x multisampling costs about 2.5x the frame time at 84 px;
    without it, edges are aliased (one pixel steps)."""
    root = ElementTree.fromstring(xml)
    visual = root.find("visual")
    if visual is None:
        visual = ElementTree.SubElement(root, "visual")
    quality = visual.find("quality")
    if quality is None:
        quality = ElementTree.SubElement(visual, "quality")
    quality.set("offsamples", "0")
    return ElementTree.tostring(root, encoding="unicode")


def reset(env, seed: int) -> dict:
    """Resets `env` to the initial state of `seed` (the object placement is
    drawn from the environment's generator, reseeded in place)."""
    env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
    return env.reset()


def observation(obs: dict, cameras: tuple[str, ...] = ()) -> dict:
    """The recorded keys of a robosuite observation: the low-dim keys, and
    each camera's frame (uint8 H x W x 3, as robosuite renders it: rows
    bottom-up, OpenGL's convention, which robomimic's image datasets keep)."""
    out = {
        "object": np.asarray(obs["object-state"], dtype=np.float32),
        "robot0_eef_pos": np.asarray(obs["robot0_eef_pos"], dtype=np.float32),
        "robot0_eef_quat": np.asarray(obs["robot0_eef_quat"], dtype=np.float32),
        "robot0_gripper_qpos": np.asarray(obs["robot0_gripper_qpos"], dtype=np.float32),
    }
    for camera in cameras:
        # A copy: robosuite's frames are views of buffers it renders into again.
        out[f"{camera}_image"] = np.array(obs[f"{camera}_image"], dtype=np.uint8, copy=True)
    return out


def env_args(task: str) -> dict:
    """The `env_args` attribute of the recorded file."""
    name, horizon = TASKS[task]
    return {"type": "robosuite", "env_name": name, "env_kwargs": {"robots": "Panda", "controller": "BASIC (OSC_POSE)", "control_freq": 20, "horizon": horizon}}
