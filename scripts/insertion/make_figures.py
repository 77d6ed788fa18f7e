"""Figures for docs/insertion.md: what the wrist cameras see, and a force profile.

    python scripts/insertion/make_figures.py

Writes ``docs/figures/insertion_cameras.png`` (both tasks, left/right wrist camera at 84x84,
above the mouth / entering / seated) and ``docs/figures/insertion_force_profile.png`` (wrist
force at every 1 ms substep and insertion depth during one planner insertion per task, exact
pose), plus ``benchmarks/results/insertion_force_profile.json`` with the peak values.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from embodied_envs.insertion.gym_env import InsertionGymEnv  # noqa: E402

EXACT = dict(pose_noise=(0.0, 0.0), grasp_noise=0.0)
FIG = Path("docs/figures")


def camera_figure() -> None:
    """3 moments x 2 tasks x 2 cameras."""
    rows, labels = [], []
    for task in ("rj45", "sfp"):
        env = InsertionGymEnv(task=task, obs_mode="pixels", **EXACT)
        obs, _ = env.reset(seed=0)
        shots = {}
        while True:
            st = env.sim.insertion_state()
            d = env.sim.geometry.depth
            if "above" not in shots and st.l_x < d + 0.004:
                shots["above"] = obs["stereo"][:, -1].copy()
            if "entering" not in shots and st.l_x < d * 0.6:
                shots["entering"] = obs["stereo"][:, -1].copy()
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            if term or trunc:
                shots["seated"] = obs["stereo"][:, -1].copy()
                break
        env.close()
        for k in ("above", "entering", "seated"):
            rows.append(shots[k])
            labels.append(f"{task.upper()} {k}")
    fig, axes = plt.subplots(2, 6, figsize=(12, 4.4))
    for j, (pair, lab) in enumerate(zip(rows, labels)):
        for i, side in enumerate(("left", "right")):
            ax = axes[i, j]
            ax.imshow(pair[i], interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(lab, fontsize=9)
            if j == 0:
                ax.set_ylabel(f"wrist_{side}", fontsize=9)
    fig.suptitle("What the two 84x84 wrist cameras see (obs['stereo'][:, -1])", fontsize=10)
    fig.tight_layout()
    fig.savefig(FIG / "insertion_cameras.png", dpi=110)
    plt.close(fig)


def force_figure() -> dict:
    """Per-substep wrist force and depth during one exact-pose planner insertion per task."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex="col")
    summary = {}
    for j, task in enumerate(("rj45", "sfp")):
        env = InsertionGymEnv(task=task, obs_mode="state", **EXACT)
        obs, _ = env.reset(seed=0)
        sim = env.sim
        sim.substep_log = []
        depth_t, depth = [], []
        while True:
            obs, r, term, trunc, info = env.step(obs["plan_action"])
            depth_t.append(sim._d.time)
            depth.append(info["l_x"] * 1e3)
            if term or trunc:
                break
        log = np.array(sim.substep_log)
        env.close()
        t = log[:, 0]
        fmag = np.linalg.norm(log[:, 1:4], axis=1)
        ax = axes[0, j]
        ax.plot(t, fmag, lw=0.8, label="|F| wrist (bias-compensated)")
        ax.plot(t, log[:, 4], lw=0.8, alpha=0.8, label="part/receptacle normal force")
        ax.set_ylabel("force [N]")
        ax.set_title(f"{task.upper()}: planner, exact pose, seed 0 (1 ms samples)", fontsize=10)
        ax.legend(fontsize=8)
        ax = axes[1, j]
        ax.plot(depth_t, depth, "k.-", lw=0.8)
        ax.axhline(sim.geometry.depth * 1e3, color="gray", ls="--", lw=0.8)
        ax.text(depth_t[0], sim.geometry.depth * 1e3, " mouth (l_x = d)", fontsize=8, va="bottom")
        ax.set_ylabel("l_x: distance to seat [mm]")
        ax.set_xlabel("time [s]")
        summary[task] = {"peak_wrist_force_N": float(fmag.max()),
                         "peak_contact_normal_force_N": float(log[:, 4].max()),
                         "steps": len(depth), "success": bool(info["success"])}
    fig.tight_layout()
    fig.savefig(FIG / "insertion_force_profile.png", dpi=110)
    plt.close(fig)
    return summary


def main() -> None:
    """Write both figures."""
    FIG.mkdir(parents=True, exist_ok=True)
    camera_figure()
    summary = force_figure()
    out = Path("benchmarks/results/insertion_force_profile.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
