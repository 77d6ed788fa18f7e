"""The ``embodied`` command.

Subcommands (flags follow rl_zoo3's spelling)::

    embodied rollout --env embodied_envs/DeckSwarm-v0 [--env-kwargs k:v ...] [--episodes K]
                     [--policy random|heuristic] [--seed S] [--video PATH] [--json PATH]

``rollout`` runs a scripted or random policy, prints the episode metrics and writes a GIF/MP4.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from embodied_envs.registration import DECK_ENV_ID

POLICIES = ("random", "heuristic")


def parse_kv_pairs(pairs: Sequence[str] | None, flag: str = "--env-kwargs") -> dict[str, Any]:
    """Parse rl_zoo3-style ``key:value`` pairs; values are Python literals or plain strings."""
    out: dict[str, Any] = {}
    for pair in pairs or ():
        if ":" not in pair:
            raise SystemExit(f"{flag}: expected key:value, got {pair!r}")
        key, raw = pair.split(":", 1)
        try:
            value = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            value = raw
        out[key] = value
    return out


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="embodied", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ro = sub.add_parser("rollout", help="run a random or heuristic policy and report metrics")
    ro.add_argument("--env", default=DECK_ENV_ID, help=f"env id (default {DECK_ENV_ID})")
    ro.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    ro.add_argument("--episodes", "-n", type=int, default=3, help="episodes to run (default 3)")
    ro.add_argument("--policy", choices=POLICIES, default="heuristic")
    ro.add_argument("--seed", type=int, default=0)
    ro.add_argument(
        "--video",
        default="outputs/rollout.gif",
        help="GIF/MP4 of the first episode ('' to skip; default outputs/rollout.gif)",
    )
    ro.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    ro.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    ro.set_defaults(func=cmd_rollout)
    return parser


def cmd_rollout(args: argparse.Namespace) -> int:
    """``embodied rollout``: episodes of a random or heuristic policy on the deck."""
    from embodied_envs.deck.rollout import run_deck_rollout

    if args.env != DECK_ENV_ID:
        raise SystemExit(f"rollout supports --env {DECK_ENV_ID} for now, got {args.env!r}")
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    kwargs = parse_kv_pairs(args.env_kwargs)
    result = run_deck_rollout(
        kwargs,
        episodes=args.episodes,
        policy=args.policy,
        seed=args.seed,
        video=args.video or None,
        progress=not args.no_progress,
    )
    _print_table(result["episodes"], result["summary"])
    if args.video:
        print(f"video: {args.video}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f"metrics: {args.json}")
    return 0


def _print_table(episodes: list[dict], summary: dict) -> None:
    cols = ("success_rate", "cumulative_reward_mean", "collisions_agent", "collisions_obstacle",
            "requests_delivered", "requests_timed_out", "requests_issued")  # fmt: skip
    print("episode  " + "  ".join(f"{c:>22}" for c in cols))
    for k, ep in enumerate(episodes):
        print(f"{k:7d}  " + "  ".join(f"{_fmt(ep[c]):>22}" for c in cols))
    print("mean     " + "  ".join(f"{_fmt(summary[c]):>22}" for c in cols))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if np.isnan(v) else f"{v:.3f}"
    return str(v)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``embodied`` console script."""
    from embodied_envs.deck import DeckConfigError, MapError

    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (DeckConfigError, MapError) as err:
        # configuration mistakes (unknown kwarg, bad value) end with their message, not a trace
        print(f"embodied {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
