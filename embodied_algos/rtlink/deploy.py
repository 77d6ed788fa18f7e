"""``embodied deploy``: evaluate a policy through the robot link, as ``embodied eval`` does in-process.

:func:`deploy` connects to a robot server, checks that the policy fits the robot (its task, the
simulator's configuration, an observation the link can carry), and runs the project's own
evaluation loop (:func:`~embodied_algos.residual_sac.evaluation.evaluate_insertion`) on
:class:`~embodied_algos.rtlink.client.LinkGymEnv`. The JSON is ``embodied eval``'s (same seeds:
episode ``k`` is reset with ``seed + k``) plus a ``link`` block with the timing figures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from embodied_algos.errors import UsageError
from embodied_algos.rtlink import protocol as P
from embodied_algos.rtlink.config import config_digest, kv_text, split_env_kwargs

ALGOS = ("residual_sac", "sac", "planner")
#: the Gymnasium id :func:`deploy` registers for the link env
LINK_ENV_ID = "embodied_envs/RobotLink-v0"
STATE_IDS = {"rj45": "embodied_envs/RJ45InsertionState-v0", "sfp": "embodied_envs/SFPInsertionState-v0"}


def _register() -> None:
    import gymnasium as gym

    if LINK_ENV_ID not in gym.registry:
        gym.register(id=LINK_ENV_ID, entry_point="embodied_algos.rtlink.client:LinkGymEnv",
                     max_episode_steps=None, disable_env_checker=True)


def check_port(port: Any) -> int:
    """A UDP port number 1..65535 (the client's; the server also takes 0)."""
    try:
        value = int(port)
    except (TypeError, ValueError):
        raise UsageError(f"--port must be an integer in 1..65535, got {port!r}") from None
    if not 1 <= value <= 65535 or str(port).strip() != str(value):
        raise UsageError(f"--port must be an integer in 1..65535, got {port!r}")
    return value


def resolve_policy(algo: str, folder: str | Path | None, env_kwargs: dict[str, Any] | None
                   ) -> tuple[str | None, dict[str, Any]]:
    """The env id (None for the planner: the server's task decides) and env kwargs the policy
    expects, checked against what the link can carry.

    Raises:
        UsageError: an unknown algo, a missing or foreign run folder, or a policy the link cannot
            run (camera observations, the vision success detector).
    """
    from embodied_algos import api

    if algo not in ALGOS:
        raise UsageError(f"--algo {algo!r}; allowed: {', '.join(ALGOS)}")
    if algo == "planner":
        if folder is not None:
            raise UsageError("--algo planner is not trained: give no --folder")
        env_id, kwargs = None, dict(env_kwargs or {})
    else:
        if folder is None:
            raise UsageError(f"--folder is required for --algo {algo} (the run folder 'embodied train' wrote)")
        if not Path(folder).is_dir():
            raise UsageError(f"--folder {folder} does not exist")
        info = api.run_info(folder, algo)
        if info.algo != algo:
            raise UsageError(f"{info.run_dir} is a run of {info.algo!r}, not {algo!r}")
        env_id = info.env_id
        kwargs = {**info.env_kwargs, **(env_kwargs or {})}
        from embodied_envs.registration import INSERTION_ENV_IDS, INSERTION_STATE_ENV_IDS

        if env_id in INSERTION_ENV_IDS:
            raise UsageError(f"incompatible policy: {info.run_dir} observes the wrist cameras ({env_id}); the "
                             f"link carries no images: deploy a run of a *State-v0 env")
        if env_id not in INSERTION_STATE_ENV_IDS:
            raise UsageError(f"incompatible policy: {info.run_dir} was trained on {env_id!r}, not an insertion task")
    if kwargs.get("obs_mode", "state") != "state":
        raise UsageError("incompatible policy: obs_mode 'pixels' needs the wrist cameras; the link carries no images")
    if kwargs.get("success_detector", "geometric") != "geometric":
        raise UsageError("incompatible policy: the vision success detector needs the wrist cameras; "
                         "the link reports the simulator's geometric success")
    kwargs.pop("obs_mode", None)
    split_env_kwargs(kwargs)  # an unknown kwarg is a UsageError here
    return env_id, kwargs


def check_task(env_id: str | None, task: str, where: str) -> str:
    """The env id for the server's ``task``; a run of the other task is incompatible."""
    from embodied_envs.registration import INSERTION_STATE_ENV_IDS

    if env_id is None:
        return STATE_IDS[task]
    run_task = INSERTION_STATE_ENV_IDS[env_id]
    if run_task != task:
        raise UsageError(f"incompatible policy: it was trained on {run_task.upper()}, the robot server at "
                         f"{where} simulates {task.upper()}")
    return env_id


def default_json(folder: str | Path | None, env_id: str) -> Path:
    """``<run>/deploy.json``; for the planner ``logs/planner/<EnvName>_deploy.json``."""
    if folder is not None:
        return Path(folder) / "deploy.json"
    return Path("logs") / "planner" / f"{env_id.split('/')[-1]}_deploy.json"


def deploy(algo: str, host: str, port: int, *, folder: str | Path | None = None, episodes: int = 10,
           seed: int = 10_000, stochastic: bool = False, model: str = "best",
           env_kwargs: dict[str, Any] | None = None, out: str | Path | bool = True,
           rt_priority: int | None = 80, progress: bool = True) -> dict[str, Any]:
    """Evaluate ``algo`` (a run folder's policy, or the planner) on the robot at ``host:port``.

    Returns (and writes to ``out``: True for :func:`default_json`, a path, or False) ``embodied
    eval``'s result with ``link``: the server's welcome (cycle, deadline, miss limit), the
    control PC's figures (:meth:`LinkClient.figures`) and the safety stops met.

    Raises:
        UsageError: a bad input (see :func:`resolve_policy`), a port out of range, no server at
            ``host:port``, or a server configured differently from the policy's env.
        LinkError: the link failed during the episodes.
    """
    if rt_priority is not None and not 0 <= int(rt_priority) <= 99:
        raise UsageError(f"--rt-priority must be in 0..99 (0: normal priority), got {rt_priority}")
    port = check_port(port)
    if not (isinstance(episodes, int) and episodes >= 1):
        raise UsageError(f"--episodes must be a positive integer, got {episodes!r}")
    if algo not in ALGOS:
        raise UsageError(f"--algo {algo!r}; allowed: {', '.join(ALGOS)}")
    env_id, kwargs = resolve_policy(algo, folder, env_kwargs)  # before any network
    from embodied_algos.rtlink.client import LinkClient
    from embodied_algos.rtlink.protocol import LinkError

    try:
        link = LinkClient(host, port)
    except OSError as err:
        raise UsageError(f"--host {host!r} --port {port}: {err.strerror or err}") from err
    try:  # a probe: what the server simulates, checked before a policy is loaded
        welcome = link.hello()
    except LinkError as err:
        raise UsageError(str(err)) from err
    finally:
        link.bye()  # the env's control process opens the session that runs the episodes
        link.close()
    task = P.TASK_NAMES.get(int(welcome["task"]))
    if task is None:
        raise UsageError(f"the robot server at {host}:{port} simulates an unknown task {int(welcome['task'])}")
    env_id = check_task(env_id, task, f"{host}:{port}")
    sim_kwargs, _ = split_env_kwargs(kwargs)
    if config_digest(task, sim_kwargs) != int(welcome["digest"]):
        raise UsageError(f"the robot server at {host}:{port} simulates another configuration than the "
                         f"policy's env: start it as 'embodied robot-server --task {task.upper()} --port {port}"
                         + (f" --env-kwargs {kv_text(sim_kwargs)}'" if sim_kwargs else "' (no --env-kwargs)"))
    policy: Any = "planner"
    if algo != "planner":
        from embodied_algos import api

        policy = api.load_policy(folder, model=model)
    from embodied_algos.residual_sac.evaluation import evaluate_insertion

    _register()
    figures: dict[str, Any] = {}
    result = evaluate_insertion(policy, LINK_ENV_ID,
                                {"host": host, "port": port, "task": task, "rt_priority": rt_priority,
                                 "figures_out": figures, **kwargs},
                                n_episodes=episodes, seed=seed, algo=algo, deterministic=not stochastic,
                                out=None, progress=progress)
    result["env_id"] = env_id
    result["env_kwargs"] = kwargs
    rtt = figures["rtt_as_measured_by_server"]
    cycles = figures["server"].get("answered_total", 0) + figures["server"].get("missed_total", 0)
    result["link"] = {
        "host": host, "port": port, "policy_rate_hz": 1.0 / (int(welcome["n_substeps"]) * welcome["cycle_ns"] / 1e9),
        "cycle_us": int(welcome["cycle_ns"]) / 1e3, "deadline_us": int(welcome["deadline_ns"]) / 1e3,
        "miss_limit": int(welcome["miss_limit"]), "rt_priority": rt_priority,
        "cycles": cycles, "answered_share": (figures["server"].get("answered_total", 0) / cycles
                                             if cycles else math.nan),
        "rtt_p99_us": rtt.get("p99", math.nan), **figures,
    }
    path = default_json(folder, env_id) if out is True else (Path(out) if out else None)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2, default=float))
        result["path"] = str(path)
    return result
