"""A simulator-free backend for the protocol's tests: every even seed
succeeds in 10 steps, every odd one fails after 50."""

PROPRIO_KEYS = ("robot0_eef_pos",)


def env_args(task: str) -> dict:
    return {"type": "test", "env_name": task}


def rollout(task: str, ckpt: str, seed: int) -> tuple[bool, int]:
    return (True, 10) if seed % 2 == 0 else (False, 50)
