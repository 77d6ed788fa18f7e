"""False positives and negatives of the vision success detector against the geometric test.

    python scripts/insertion/vision_detector_errors.py [--episodes 10] [--first-seed 300000]

The shipped CNN (``embodied_envs/insertion/weights/success_cnn.pt``) was trained and checked on
planner episodes only. This runs it, frame by frame, beside the geometric test on episodes of
several policies (the episode itself ends on the geometric test, so every frame is scored):

* ``planner_exact`` / ``planner_noise``: the planner with the exact / the default pose estimate;
* ``random``: uniform random actions in [-1, 1];
* ``hover``: adversarial, the planner with the exact pose stopped 2.5-5 mm above the seat, inside
  the receptacle, before the latch (the look of "nearly in");
* ``rim``: adversarial, the planner aiming 1.5-2.5 mm beside the mouth (the part pressed on the
  rim / lead-in);
* ``beside``: adversarial, the part pressed onto the table 10-20 mm beside the receptacle;
* ``tilted``: adversarial, the planner to above the mouth, then the part held with its tip 2-6 mm
  above the mouth, tilted 10-30 degrees about a lateral axis;
* ``far_tilted``: adversarial, the part held 5-15 cm from the mouth (above and beside it), tilted
  25-60 degrees (where the issue saw random-action episodes fire).

Counts per task and policy: frames, geometric positives, CNN positives, false positives (CNN says
inserted, geometry says not) and false negatives, their rates, and per episode whether the
detector as the env uses it (``vision_consecutive`` positive frames in a row) would have ended the
episode with a false success, plus where (``l_x``, lateral offset, tilt) the false positives
were; an episode the geometric test ends with a success is simulated up to five more periods (the
part held seated) to see whether the detector fires there ("missed" if not). Writes
``benchmarks/results/insertion_vision_detector_errors.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from embodied_envs.insertion.gym_env import InsertionGymEnv  # noqa: E402
from embodied_envs.insertion.planner import _rotvec  # noqa: E402
from embodied_envs.insertion.success import VisionSuccessDetector  # noqa: E402

EXACT = dict(pose_noise=(0.0, 0.0), grasp_noise=0.0)
POLICIES = (
    "planner_exact",
    "planner_noise",
    "random",
    "hover",
    "rim",
    "beside",
    "tilted",
    "far_tilted",
)


def _servo(sim, goal_tip: np.ndarray, goal_R: np.ndarray | None = None) -> np.ndarray:
    """An action moving the tip toward ``goal_tip`` (and its orientation toward ``goal_R``)."""
    d = sim._d
    a = np.zeros(6, np.float32)
    a[:3] = np.clip(0.5 * (goal_tip - d.site_xpos[sim._tip_site]) / sim.action_scale[0], -1, 1)
    if goal_R is not None:
        w = _rotvec(goal_R, d.site_xmat[sim._tcp_site].reshape(3, 3))
        a[3:] = np.clip(0.5 * w / sim.action_scale[1], -1, 1)
    return a


def run_episode(
    env: InsertionGymEnv,
    det: VisionSuccessDetector,
    policy: str,
    seed: int,
    rng: np.random.Generator,
    consecutive: int,
) -> dict:
    """Score every frame of one episode; returns the per-episode counts."""
    obs, _ = env.reset(seed=seed)
    sim = env.sim
    g = sim.geometry
    seat = sim.receptacle_pos.copy()
    hover = rng.uniform(0.0025, 0.005)  # before the latch crest (2 mm): the part stays out
    side = (
        rng.choice([-1.0, 1.0]) * np.array([1.0, 0.0, 0.0])
        if rng.random() < 0.5
        else rng.choice([-1.0, 1.0]) * np.array([0.0, 1.0, 0.0])
    )
    rim_off = g.cavity_width / 2 if side[0] else g.cavity_height / 2
    if policy == "rim":
        sim.receptacle_pos_estimate = seat + side * (rim_off + rng.uniform(0.0015, 0.0025))
        env.planner.reset()
    beside = seat + side * (rim_off + g.wall + rng.uniform(0.010, 0.020))
    tilt_axis = np.cross(np.array([0.0, 0.0, 1.0]), side)
    tilt = math.radians(rng.uniform(10.0, 30.0))
    tilt_h = rng.uniform(0.002, 0.006)
    far_tilt = math.radians(rng.uniform(25.0, 60.0))
    direction = rng.normal(size=3) * np.array([1.0, 1.0, 0.0]) + np.array([0.0, 0.0, 1.5])
    far = (
        seat
        + np.array([0.0, 0.0, g.depth])
        + rng.uniform(0.05, 0.15) * direction / np.linalg.norm(direction)
    )
    frames = pos = fp = fn = 0
    held = False
    tilt_from = hold = None
    streak, false_success, fired = 0, False, False
    where = []
    t = 0
    while True:
        st = sim.insertion_state()
        if policy in ("planner_exact", "planner_noise", "rim"):
            a = obs["plan_action"]
        elif policy == "random":
            a = rng.uniform(-1, 1, 6).astype(np.float32)
        elif policy == "hover":  # the planner until 3 mm above `hover`, then servo the tip there
            if held or (st.inside and st.l_x <= hover + 0.003):
                held = True
                a = _servo(
                    sim, sim._d.site_xpos[sim._tip_site] + np.array([0.0, 0.0, hover - st.l_x])
                )
            else:
                a = obs["plan_action"]
        elif policy == "beside":
            goal = beside + np.array([0.0, 0.0, g.depth + 0.02 if t < 40 else -0.01])
            a = _servo(sim, goal)
        elif policy == "far_tilted":
            if tilt_from is None:
                tilt_from = sim._d.site_xmat[sim._tcp_site].reshape(3, 3).copy()
            q = np.zeros(4)
            mujoco.mju_axisAngle2Quat(q, tilt_axis, far_tilt * min(1.0, t / 30))
            Rq = np.zeros(9)
            mujoco.mju_quat2Mat(Rq, q)
            a = _servo(sim, far, Rq.reshape(3, 3) @ tilt_from)
        else:  # tilted: the planner to above the mouth, then tilt about a lateral axis there
            if t < 45 or env.planner.phase == "approach":
                a = obs["plan_action"]
                tilt_from = None
            else:
                if tilt_from is None:
                    tilt_from = sim._d.site_xmat[sim._tcp_site].reshape(3, 3).copy()
                    hold = seat + np.array([0.0, 0.0, g.depth + tilt_h])
                q = np.zeros(4)
                mujoco.mju_axisAngle2Quat(q, tilt_axis, tilt)
                Rq = np.zeros(9)
                mujoco.mju_quat2Mat(Rq, q)
                a = _servo(sim, hold, Rq.reshape(3, 3) @ tilt_from)
        obs, r, term, trunc, info = env.step(a)
        t += 1
        st = sim.insertion_state()
        p = det.predict(obs["stereo"][:, -1])
        truth = bool(st.success)
        frames += 1
        pos += truth
        if p and not truth:
            fp += 1
            where.append(
                (
                    round(1e3 * st.l_x, 1),
                    round(1e3 * math.hypot(st.l_y, st.l_z), 1),
                    round(math.degrees(st.tilt), 1),
                )
            )
        fn += truth and not p
        streak = streak + 1 if p else 0
        if streak >= consecutive and not fired:
            fired = True
            false_success = not truth
        if term or trunc:
            break
    if info["is_success"]:
        # the geometric env ended the episode at the seat; the vision detector needs `consecutive`
        # positive frames: keep the part seated (the planner's push) a few more periods
        for _ in range(5):
            if fired:
                break
            sim._run_period(env.planner.act()[0])
            env._push()
            p = det.predict(env._stereo[:, -1])
            truth = bool(sim.insertion_state().success)
            frames += 1
            pos += truth
            fp += p and not truth
            fn += truth and not p
            streak = streak + 1 if p else 0
            if streak >= consecutive:
                fired = True
                false_success = not truth
    return {
        "frames": frames,
        "geometric_positives": pos,
        "fp": fp,
        "fn": fn,
        "fired": fired,
        "false_success": false_success,
        "geometric_success": bool(info["is_success"]),
        "fp_where": where[:5],
    }


def evaluate(task: str, policy: str, episodes: int, first_seed: int, consecutive: int) -> dict:
    kwargs = {} if policy in ("planner_noise", "random") else dict(EXACT)
    env = InsertionGymEnv(task=task, obs_mode="pixels", force_limit=None, **kwargs)
    det = VisionSuccessDetector.load_default(task)
    rng = np.random.default_rng(first_seed + POLICIES.index(policy))
    eps = [run_episode(env, det, policy, first_seed + k, rng, consecutive) for k in range(episodes)]
    env.close()
    frames = sum(e["frames"] for e in eps)
    pos = sum(e["geometric_positives"] for e in eps)
    fp, fn = sum(e["fp"] for e in eps), sum(e["fn"] for e in eps)
    return {
        "task": task, "policy": policy, "episodes": episodes, "first_seed": first_seed,
        "vision_consecutive": consecutive, "frames": frames, "geometric_positive_frames": pos,
        "false_positive_frames": fp, "false_negative_frames": fn,
        "false_positive_rate": fp / max(1, frames - pos), "false_negative_rate": fn / pos if pos else None,
        "episodes_with_false_success": sum(e["false_success"] for e in eps),
        "episodes_geometric_success": sum(e["geometric_success"] for e in eps),
        "episodes_missed": sum(e["geometric_success"] and not e["fired"] for e in eps),
        "false_positive_examples_lx_lateral_tilt": [w for e in eps for w in e["fp_where"]][:10],
    }  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=300_000)
    ap.add_argument("--consecutive", type=int, default=2)
    ap.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    ap.add_argument("--tasks", nargs="+", default=["rj45", "sfp"], choices=["rj45", "sfp"])
    ap.add_argument("--out", default="benchmarks/results/insertion_vision_detector_errors.json")
    ap.add_argument(
        "--merge", action="store_true", help="replace only these rows in an existing --out"
    )
    args = ap.parse_args(argv)
    rows = []
    for task in args.tasks:
        for policy in args.policies:
            r = evaluate(task, policy, args.episodes, args.first_seed, args.consecutive)
            rows.append(r)
            fnr = (
                "—"
                if r["false_negative_rate"] is None
                else f"{100 * r['false_negative_rate']:.1f} %"
            )
            print(
                f"{task:5} {policy:14} frames {r['frames']:5d}  FP {100 * r['false_positive_rate']:5.1f} %  "
                f"FN {fnr:>7}  false successes {r['episodes_with_false_success']}/{r['episodes']}  "
                f"missed {r['episodes_missed']}/{r['episodes_geometric_success']}",
                flush=True,
            )
    if args.merge and Path(args.out).exists():
        new = {(r["task"], r["policy"]) for r in rows}
        old = [
            r
            for r in json.loads(Path(args.out).read_text())["rows"]
            if (r["task"], r["policy"]) not in new
        ]
        rows = sorted(old + rows, key=lambda r: (r["task"], POLICIES.index(r["policy"])))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "detector": "embodied_envs/insertion/weights/success_cnn.pt",
                "command": "python " + " ".join(sys.argv),
                "rows": rows,
            },
            indent=2,
        )
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
