"""Deck-swarm throughput: agent-steps per second, observations included, against RWARE.

Measures, in one run on this machine:

* the batched core (:class:`DeckCore`): ``step`` (which also writes local views, proprioception
  and action masks) plus ``state()`` for the centralised critic, random actions, for
  B in {1, 64, 1024} and N in {2, 4, 8, 16, 64};
* the TorchRL view (``DeckSwarmTorchEnv``, ``step_and_maybe_reset``) at B in {64, 1024}, N = 8;
* the call a TorchRL user makes first, ``DeckSwarmTorchEnv(num_envs=1024, num_agents=8)
  .rollout(50, break_when_any_done=False)`` (no policy: TorchRL's random actions from the masked
  action spec; the output, ~2 GB, included), repeated on one env as in a collection loop;
* the single-deck PettingZoo view (``DeckSwarmParallelEnv``), dict in / dicts out, per N;
* RWARE ``rware-small-8ag-v2`` with random actions, the anchor.

Usage::

    python benchmarks/deck_throughput.py [--seconds 1.5] [--out benchmarks/results/deck_throughput.json]
    python benchmarks/deck_throughput.py --rows torchrl   # RWARE, core B=1024 N=8, TorchRL rows

Prints a table and writes JSON with every figure and the ratios to RWARE per agent-step.
``--rows torchrl`` measures only the anchor, the core row of the 1M target and the TorchRL rows,
and writes ``benchmarks/results/deck_throughput_torchrl.json`` unless ``--out`` is given.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings

import numpy as np
from results_io import write_json

from embodied_envs.deck import DeckCore, DeckSwarmParallelEnv

BATCHES = (1, 64, 1024)
AGENTS = (2, 4, 8, 16, 64)
#: The rollout row: ``DeckSwarmTorchEnv(num_envs=B, num_agents=N).rollout(T, ...)``.
ROLLOUT_B, ROLLOUT_N, ROLLOUT_T = 1024, 8, 50
ROLLOUT_CALL = (
    f"DeckSwarmTorchEnv(num_envs={ROLLOUT_B}, num_agents={ROLLOUT_N})"
    f".rollout({ROLLOUT_T}, break_when_any_done=False)"
)


def layout_for(n: int) -> str:
    """``small`` is the paper's deck (2-8 robots; 16 still fit); 64 robots go on ``large``."""
    return "large" if n > 16 else "small"


def _timed(fn, seconds: float, warmup: int = 3) -> tuple[int, float]:
    for _ in range(warmup):
        fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n, time.perf_counter() - t0


def bench_core(b: int, n: int, seconds: float, frame_stack: int = 1) -> float:
    core = DeckCore(num_envs=b, num_agents=n, layout=layout_for(n), frame_stack=frame_stack)
    core.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 8, (16, b, n))
    k = [0]

    def one() -> None:
        core.step(acts[k[0] % 16])
        core.state()
        k[0] += 1
        if core.truncated[0]:
            core.reset()

    steps, dt = _timed(one, seconds)
    return steps * b * n / dt


def bench_pettingzoo(n: int, seconds: float) -> float:
    env = DeckSwarmParallelEnv(num_agents=n, layout=layout_for(n))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    table = [dict(zip(env.possible_agents, row.tolist())) for row in rng.integers(0, 8, (64, n))]
    k = [0]

    def one() -> None:
        env.step(table[k[0] % 64])
        k[0] += 1
        if not env.agents:
            env.reset()

    steps, dt = _timed(one, seconds)
    return steps * n / dt


def bench_torchrl(b: int, n: int, seconds: float) -> float:
    import torch

    from embodied_envs.deck import DeckSwarmTorchEnv

    env = DeckSwarmTorchEnv(num_envs=b, num_agents=n, seed=0, layout=layout_for(n))
    td = env.reset()
    acts = torch.randint(0, 8, (16, b, n), generator=torch.Generator().manual_seed(0))
    k = [0]

    def one() -> None:
        nonlocal td
        td.set(("agents", "action"), acts[k[0] % 16])
        _, td = env.step_and_maybe_reset(td)
        k[0] += 1

    steps, dt = _timed(one, seconds)
    return steps * b * n / dt


def bench_torchrl_rollout(b: int, n: int, t: int, seconds: float, calls: int = 3) -> float:
    """Agent-steps/s of repeated ``env.rollout(t, break_when_any_done=False)`` without a policy.

    Exactly the user's call on one default env (no seed, default layout); each result is kept
    until the next call returns, as ``td = env.rollout(...)`` in a loop does. The two warm-up
    calls load the compiled kernels and fault in the output memory the env then recycles. At
    least ``calls`` calls are timed (one takes about a second), more if ``seconds`` allows.
    """
    from embodied_envs.deck import DeckSwarmTorchEnv

    env = DeckSwarmTorchEnv(num_envs=b, num_agents=n)
    held = [env.rollout(t, break_when_any_done=False)]
    held[0] = env.rollout(t, break_when_any_done=False)
    done, t0 = 0, time.perf_counter()
    while done < calls or time.perf_counter() - t0 < seconds:
        held[0] = env.rollout(t, break_when_any_done=False)
        done += 1
    dt = time.perf_counter() - t0
    held[0] = None
    env.close()
    return done * t * b * n / dt


def bench_rware(seconds: float) -> float:
    import gymnasium as gym
    import rware  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("rware-small-8ag-v2", disable_env_checker=True)
        env.reset(seed=0)
        space = env.action_space
        space.seed(0)

        def one() -> None:
            _, _, term, trunc, _ = env.step(space.sample())
            if term or trunc:
                env.reset()

        steps, dt = _timed(one, seconds)
    return steps * 8 / dt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=1.5, help="timing window per cell")
    parser.add_argument(
        "--rows",
        choices=("all", "torchrl"),
        default="all",
        help="all rows (default), or only RWARE, core B=1024 N=8 and the TorchRL rows",
    )
    parser.add_argument("--out", default=None, help="JSON path (default by --rows)")
    args = parser.parse_args()
    full = args.rows == "all"
    out = args.out or (
        "benchmarks/results/deck_throughput.json"
        if full
        else "benchmarks/results/deck_throughput_torchrl.json"
    )

    rware_rate = bench_rware(args.seconds)
    print(f"RWARE rware-small-8ag-v2 (random): {rware_rate:,.0f} agent-steps/s")
    core_rows = []
    print(f"{'view':<16}{'B':>6}{'N':>5}{'layout':>8}{'agent-steps/s':>16}{'x RWARE':>10}")

    def row(rows: list, view: str, b: int, n: int, rate: float, **extra) -> None:
        rows.append({"view": view, "B": b, "N": n, "layout": layout_for(n),
                     "agent_steps_per_s": rate, "ratio_to_rware": rate / rware_rate,
                     **extra})  # fmt: skip
        print(f"{view:<16}{b:>6}{n:>5}{layout_for(n):>8}{rate:>16,.0f}{rate / rware_rate:>10.1f}")

    for b in BATCHES if full else (1024,):
        for n in AGENTS if full else (8,):
            row(core_rows, "core", b, n, bench_core(b, n, args.seconds))
    if full:
        stack_rate = bench_core(1024, 8, args.seconds, frame_stack=4)
        row(core_rows, "core, frame_stack=4", 1024, 8, stack_rate)
    for b in (64, 1024):
        row(core_rows, "torchrl", b, 8, bench_torchrl(b, 8, args.seconds))
    rollout_rate = bench_torchrl_rollout(ROLLOUT_B, ROLLOUT_N, ROLLOUT_T, args.seconds)
    row(core_rows, "torchrl rollout", ROLLOUT_B, ROLLOUT_N, rollout_rate, call=ROLLOUT_CALL)
    print(f"  (torchrl rollout = {ROLLOUT_CALL}, repeated)")
    pz_rows = []
    for n in AGENTS if full else ():
        row(pz_rows, "pettingzoo", 1, n, bench_pettingzoo(n, args.seconds))

    def pick(rows, view, b, n):
        hits = (r for r in rows if r["B"] == b and r["N"] == n and r["view"] == view)
        return next(r["agent_steps_per_s"] for r in hits)

    core_1024_8 = pick(core_rows, "core", 1024, 8)
    targets = {
        "core_B1024_N8_ge_1e6": core_1024_8 >= 1e6,
        "core_B1024_N8_ge_10x_rware": core_1024_8 >= 10 * rware_rate,
        "torchrl_rollout_B1024_N8_ge_4e5": rollout_rate >= 4e5,
    }
    if full:
        targets["pettingzoo_N8_ge_1e5"] = pick(pz_rows, "pettingzoo", 1, 8) >= 1e5
        targets["pettingzoo_N8_ge_10x_rware"] = pick(pz_rows, "pettingzoo", 1, 8) >= 10 * rware_rate
    print("targets:", json.dumps(targets))
    result = {
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "seconds_per_cell": args.seconds,
        "rows": args.rows,
        "rware_small_8ag_agent_steps_per_s": rware_rate,
        "core": core_rows,
        "pettingzoo": pz_rows,
        "targets_met": targets,
    }
    write_json(result, out)


if __name__ == "__main__":
    main()
