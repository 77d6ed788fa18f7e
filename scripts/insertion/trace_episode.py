"""Trace one episode of a trained insertion policy: reward case, reward and the tip's pose each step.

    python scripts/insertion/trace_episode.py --env embodied_envs/SFPInsertionState-v0 \\
        --algo sac --run RUN_DIR [--seed 10000] [--every 20] [--json trace.json]

``RUN_DIR`` is an rl_zoo3 run folder (``best_model.zip`` if present, else the final model). Prints
a line every ``--every`` steps (and the last), then the return; ``--json`` writes every step.
This is how a policy that exploits the reward shows itself: a large return without success, with
the tip somewhere the reward's cases did not foresee (docs/insertion.md, the reward table).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym

import embodied_envs  # noqa: F401  (registers the env ids; sets MUJOCO_GL and OMP_WAIT_POLICY)
from embodied_algos.residual_sac.runs import load_zoo_run

POSE_KEYS = ("l_x", "l_y", "l_z")


def trace(env_id: str, algo: str, run: Path, seed: int) -> list[dict]:
    """Every step of one deterministic episode: step, reward, case, tip pose (mm), tilt, inside, force."""
    model, env_kwargs = load_zoo_run(run, algo)
    env = gym.make(env_id, **env_kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        steps, done = [], False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            row = {"step": len(steps), "reward": float(reward), "case": info.get("reward_case"),
                   "success": bool(info["success"]), "stop_reason": info.get("stop_reason")}
            row.update({f"{k}_mm": 1e3 * float(info[k]) for k in POSE_KEYS if k in info})
            row.update({k: float(info[k]) for k in ("tilt", "inside", "force") if k in info})
            steps.append(row)
    finally:
        env.close()
    return steps


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True, help="insertion env id")
    p.add_argument("--algo", required=True, help="the run's algorithm (sac, residual_sac, ...)")
    p.add_argument("--run", required=True, type=Path, help="rl_zoo3 run folder")
    p.add_argument("--seed", type=int, default=10_000, help="reset seed of the episode")
    p.add_argument("--every", type=int, default=20, help="print every K-th step")
    p.add_argument("--json", type=Path, default=None, help="write all steps here")
    args = p.parse_args(argv)
    if args.every < 1:
        p.error(f"--every must be >= 1, got {args.every}")
    steps = trace(args.env, args.algo, args.run, args.seed)
    for row in steps:
        if row["step"] % args.every == 0 or row is steps[-1]:
            pose = " ".join(f"{k}={row[k]:.1f}" for k in ("l_x_mm", "l_y_mm", "l_z_mm") if k in row)
            print(f"step {row['step']:3d}  reward {row['reward']:8.3f}  {row['case']:<9} {pose}  "
                  f"tilt={row.get('tilt', float('nan')):.2f}  inside={bool(row.get('inside'))}  "
                  f"F={row.get('force', float('nan')):.1f}  success={row['success']}")
    total = sum(r["reward"] for r in steps)
    stop = steps[-1].get("stop_reason")
    print(f"return {total:.2f} over {len(steps)} steps, success {steps[-1]['success']}"
          + (f", stopped: {stop}" if stop else ""))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"env": args.env, "algo": args.algo, "run": str(args.run),
                                         "seed": args.seed, "return": total, "steps": steps}, indent=1))


if __name__ == "__main__":
    main()
