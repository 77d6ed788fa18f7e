"""Deck-swarm throughput: agent-steps per second, observations included, against RWARE.

Measures, in one run on this machine:

* the batched core (:class:`DeckCore`): ``step`` (which also writes local views, proprioception
  and action masks) plus ``state()`` for the centralised critic, random actions, for
  B in {1, 64, 1024} and N in {2, 4, 8, 16, 64};
* the TorchRL view (``DeckSwarmTorchEnv``, ``step_and_maybe_reset``) at B in {64, 1024}, N = 8;
* the single-deck PettingZoo view (``DeckSwarmParallelEnv``), dict in / dicts out, per N;
* RWARE ``rware-small-8ag-v2`` with random actions, the anchor.

Usage::

    python benchmarks/deck_throughput.py [--seconds 1.5] [--out benchmarks/results/deck_throughput.json]

Prints a table and writes JSON with every figure and the ratios to RWARE per agent-step.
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
    parser.add_argument("--out", default="benchmarks/results/deck_throughput.json")
    args = parser.parse_args()

    rware_rate = bench_rware(args.seconds)
    print(f"RWARE rware-small-8ag-v2 (random): {rware_rate:,.0f} agent-steps/s")
    core_rows = []
    print(f"{'view':<12}{'B':>6}{'N':>5}{'layout':>8}{'agent-steps/s':>16}{'x RWARE':>10}")
    for b in BATCHES:
        for n in AGENTS:
            rate = bench_core(b, n, args.seconds)
            core_rows.append({"view": "core", "B": b, "N": n, "layout": layout_for(n),
                              "agent_steps_per_s": rate, "ratio_to_rware": rate / rware_rate})  # fmt: skip
            print(f"{'core':<12}{b:>6}{n:>5}{layout_for(n):>8}{rate:>16,.0f}{rate / rware_rate:>10.1f}")
    stack_rate = bench_core(1024, 8, args.seconds, frame_stack=4)
    core_rows.append({"view": "core, frame_stack=4", "B": 1024, "N": 8, "layout": "small",
                      "agent_steps_per_s": stack_rate, "ratio_to_rware": stack_rate / rware_rate})  # fmt: skip
    print(f"{'core K=4':<12}{1024:>6}{8:>5}{'small':>8}{stack_rate:>16,.0f}{stack_rate / rware_rate:>10.1f}")
    for b in (64, 1024):
        rate = bench_torchrl(b, 8, args.seconds)
        core_rows.append({"view": "torchrl", "B": b, "N": 8, "layout": "small",
                          "agent_steps_per_s": rate, "ratio_to_rware": rate / rware_rate})  # fmt: skip
        print(f"{'torchrl':<12}{b:>6}{8:>5}{'small':>8}{rate:>16,.0f}{rate / rware_rate:>10.1f}")
    pz_rows = []
    for n in AGENTS:
        rate = bench_pettingzoo(n, args.seconds)
        pz_rows.append({"view": "pettingzoo", "B": 1, "N": n, "layout": layout_for(n),
                        "agent_steps_per_s": rate, "ratio_to_rware": rate / rware_rate})  # fmt: skip
        print(f"{'pettingzoo':<12}{1:>6}{n:>5}{layout_for(n):>8}{rate:>16,.0f}{rate / rware_rate:>10.1f}")

    def pick(rows, b, n):
        return next(
            r["agent_steps_per_s"] for r in rows if r["B"] == b and r["N"] == n and r["view"] in ("core", "pettingzoo")
        )

    targets = {
        "core_B1024_N8_ge_1e6": pick(core_rows, 1024, 8) >= 1e6,
        "pettingzoo_N8_ge_1e5": pick(pz_rows, 1, 8) >= 1e5,
        "pettingzoo_N8_ge_10x_rware": pick(pz_rows, 1, 8) >= 10 * rware_rate,
        "core_B1024_N8_ge_10x_rware": pick(core_rows, 1024, 8) >= 10 * rware_rate,
    }
    print("targets:", json.dumps(targets))
    result = {
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "seconds_per_cell": args.seconds,
        "rware_small_8ag_agent_steps_per_s": rware_rate,
        "core": core_rows,
        "pettingzoo": pz_rows,
        "targets_met": targets,
    }
    write_json(result, args.out)


if __name__ == "__main__":
    main()
