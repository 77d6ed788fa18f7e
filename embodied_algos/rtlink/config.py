"""What the robot server simulates and what the control PC decides, and the digest that ties them.

The run's env kwargs split in two: the simulator's (every :class:`InsertionEnv` keyword and
``horizon``), which the server is started with (``embodied robot-server --env-kwargs``), and the
observation's (``frame_stack``, ``state_pose``, ...), which only the client uses. The two sides
compare :func:`config_digest` of the task and the simulator's kwargs at the handshake, so a policy
never runs against a robot configured differently from the env it was trained on.
"""

from __future__ import annotations

import json
import math
import zlib
from typing import Any

from embodied_algos.errors import UsageError

#: InsertionGymEnv keywords the client alone uses (the observation it builds)
CLIENT_KWARGS = ("obs_mode", "render_mode", "frame_stack", "image_size", "success_detector",
                 "vision_consecutive", "state_pose")
TASKS = ("rj45", "sfp")


def task_name(text: str) -> str:
    """``RJ45`` / ``rj45`` / ``SFP`` ... -> the env's task name; anything else is a UsageError."""
    name = str(text).strip().lower()
    if name not in TASKS:
        raise UsageError(f"unknown task {text!r}; allowed: RJ45, SFP")
    return name


def sim_kwarg_names() -> tuple[str, ...]:
    """The keywords the server's simulator takes (InsertionEnv's and ``horizon``)."""
    from embodied_envs.insertion.gym_env import _SIM_KWARGS

    return (*_SIM_KWARGS, "horizon")


def split_env_kwargs(env_kwargs: dict[str, Any] | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(simulator kwargs, client kwargs)``; an unknown name is a UsageError."""
    sim, client = {}, {}
    names = set(sim_kwarg_names())
    for key, value in (env_kwargs or {}).items():
        if key in CLIENT_KWARGS:
            client[key] = value
        elif key in names:
            sim[key] = value
        elif key == "task":
            continue
        else:
            raise UsageError(f"unknown env kwarg {key!r}; the simulator's: {', '.join(sorted(names))}; "
                             f"the client's: {', '.join(CLIENT_KWARGS)}")
    return sim, client


def _canonical(value: Any) -> Any:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    try:
        x = float(value)
    except (TypeError, ValueError):
        return repr(value)
    return x if math.isfinite(x) else repr(x)


def effective_sim_kwargs(sim_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Every simulator keyword with its value: the defaults of InsertionEnv (and the gym env's
    ``horizon``) updated by ``sim_kwargs``, so that giving a default explicitly changes nothing."""
    import inspect

    from embodied_envs.insertion.env import InsertionEnv
    from embodied_envs.insertion.gym_env import InsertionGymEnv

    out: dict[str, Any] = {}
    for fn in (InsertionEnv.__init__, InsertionGymEnv.__init__):
        for name, p in inspect.signature(fn).parameters.items():
            if name in sim_kwarg_names() and p.default is not inspect.Parameter.empty:
                out.setdefault(name, p.default)
    out.update(sim_kwargs)
    return out


def config_text(task: str, sim_kwargs: dict[str, Any]) -> str:
    """The canonical JSON the digest is taken of: the effective configuration (numbers as
    floats, keys sorted)."""
    return json.dumps({"task": task, "sim_kwargs": _canonical(effective_sim_kwargs(sim_kwargs))}, sort_keys=True)


def config_digest(task: str, sim_kwargs: dict[str, Any]) -> int:
    """CRC-32 of :func:`config_text`."""
    return zlib.crc32(config_text(task, sim_kwargs).encode())


def kv_text(sim_kwargs: dict[str, Any]) -> str:
    """``k:v`` pairs as ``--env-kwargs`` takes them (for messages)."""
    return " ".join(f"{k}:{json.dumps(v, default=str).replace(' ', '')}" for k, v in sorted(sim_kwargs.items()))
