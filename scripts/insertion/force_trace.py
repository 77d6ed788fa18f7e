"""Force trace of one exact-pose planner insertion per task, with the force limit drawn (issue 39).

    python scripts/insertion/force_trace.py [--seed 0] [--after 10]

Writes ``docs/figures/insertion_force_trace.png``: for RJ45 and SFP, the filtered tool-frame
force the reflex watches (axial and lateral, every 1 ms substep), the raw wrist force, the
connector's mating force and the reflex thresholds, over the planner's phases (approach, align,
touch = descend, insert), with the insertion depth below; ``--after`` more control periods are
simulated after the success that ends the episode (the part seated and latched, the planner
still pressing) to show the seated force too. Also writes
``docs/figures/insertion_mating_curves.png`` (the modelled force-displacement curves of the
connectors with their specified maximum and the axial limit) and
``benchmarks/results/insertion_force_trace.json`` with the peaks.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from embodied_envs.insertion.connector import CURVES, ConnectorResistance  # noqa: E402
from embodied_envs.insertion.gym_env import InsertionGymEnv  # noqa: E402

EXACT = dict(pose_noise=(0.0, 0.0), grasp_noise=0.0)
FIG = Path("docs/figures")
PHASE_COLOURS = {
    "approach": "#f2f2f2",
    "align": "#e3eefc",
    "descend": "#fdf1dc",
    "insert": "#e4f5e4",
}
PHASE_LABELS = {"approach": "approach", "align": "align", "descend": "touch", "insert": "insert"}


def trace(task: str, seed: int, after: int) -> dict:
    """Substep log, phases and depth of one planner episode (plus ``after`` periods past success)."""
    env = InsertionGymEnv(task=task, obs_mode="state", **EXACT)
    obs, _ = env.reset(seed=seed)
    sim = env.sim
    sim.substep_log = []
    phases, depth = [], []
    while True:
        phase = env.planner.phase
        obs, r, term, trunc, info = env.step(obs["plan_action"])
        phases.append((sim._d.time, phase))
        depth.append((sim._d.time, info.get("l_x", np.nan)))
        if term or trunc:
            break
    end = sim._d.time
    for _ in range(after):  # the episode is over; keep simulating the planner's push
        phases.append((sim._d.time + sim.control_timestep, env.planner.phase))
        sim._run_period(env.planner.act()[0])
        depth.append((sim._d.time, sim.insertion_state().l_x))
    out = {
        "log": np.array(sim.substep_log),
        "phases": phases,
        "depth": np.array(depth),
        "end": end,
        "info": info,
        "limit": sim.force_limit.copy(),
        "latch": sim.latch_force,
        "insert_force": env.planner.insert_force(),
        "depth_m": sim.geometry.depth,
    }
    env.close()
    return out


def force_figure(seed: int, after: int) -> dict:
    fig, axes = plt.subplots(
        2, 2, figsize=(12, 6.5), sharex="col", gridspec_kw={"height_ratios": [2.2, 1]}
    )
    summary = {}
    for j, task in enumerate(("rj45", "sfp")):
        t = trace(task, seed, after)
        log, lim = t["log"], t["limit"]
        time = log[:, 0]
        raw = np.linalg.norm(log[:, 1:4], axis=1)
        fx, fy, fz = log[:, 5], log[:, 6], log[:, 7]
        lateral = np.hypot(fx, fy)
        ax = axes[0, j]
        start = 0.0
        for tp, phase in t["phases"]:
            ax.axvspan(start, tp, color=PHASE_COLOURS[phase], lw=0)
            start = tp
        ax.plot(time, raw, color="0.6", lw=0.6, label="|F| raw wrist force (1 kHz)")
        ax.plot(time, np.abs(fz), color="C0", lw=1.2, label="|F_z| axial, filtered (reflex input)")
        ax.plot(time, lateral, color="C1", lw=1.0, label="|F_xy| lateral, filtered")
        ax.plot(
            time, log[:, 8], color="C2", lw=1.0, ls="--", label="connector mating force (model)"
        )
        ax.axhline(lim[2], color="C3", lw=1.2, label=f"axial reflex limit {lim[2]:g} N")
        ax.axhline(lim[0], color="C3", lw=1.0, ls=":", label=f"lateral reflex limit {lim[0]:g} N")
        ax.axhline(
            t["latch"], color="C2", lw=0.8, ls=":", label=f"peak mating force {t['latch']:g} N"
        )
        ax.axvline(t["end"], color="k", lw=0.8, ls="--")
        ax.text(t["end"], lim[2] * 1.02, " success (episode ends)", fontsize=7, va="bottom")
        ax.set_ylim(0, lim[2] * 1.15)
        ax.set_ylabel("force [N]")
        ax.set_title(f"{task.upper()}: exact-pose planner, seed {seed}", fontsize=10)
        handles = [plt.Rectangle((0, 0), 1, 1, color=PHASE_COLOURS[p]) for p in PHASE_COLOURS]
        leg = ax.legend(fontsize=7, loc="upper left")
        ax.add_artist(leg)
        ax.legend(handles, [PHASE_LABELS[p] for p in PHASE_COLOURS], fontsize=7, loc="center left", title="phase",
                  title_fontsize=7)  # fmt: skip
        ax = axes[1, j]
        ax.plot(t["depth"][:, 0], 1e3 * t["depth"][:, 1], "k.-", lw=0.8, ms=3)
        ax.axhline(1e3 * t["depth_m"], color="gray", ls="--", lw=0.8)
        ax.text(0.0, 1e3 * t["depth_m"], " mouth", fontsize=7, va="bottom")
        ax.axvline(t["end"], color="k", lw=0.8, ls="--")
        ax.set_ylim(-1, 1e3 * t["depth_m"] + 25)
        ax.set_ylabel("l_x: to the seat [mm]")
        ax.set_xlabel("time [s]")
        in_ep = time <= t["end"]
        summary[task] = {
            "seed": seed, "success": bool(t["info"]["is_success"]), "steps": len(t["phases"]) - after,
            "force_limit": lim.tolist(), "latch_force_N": t["latch"], "planner_insert_force_N": t["insert_force"],
            "peak_axial_filtered_N": float(np.abs(fz[in_ep]).max()),
            "peak_lateral_filtered_N": float(lateral[in_ep].max()),
            "peak_raw_wrist_N": float(raw[in_ep].max()),
            "peak_axial_filtered_after_success_N": float(np.abs(fz[~in_ep]).max()) if (~in_ep).any() else None,
            "peak_raw_after_success_N": float(raw[~in_ep].max()) if (~in_ep).any() else None,
        }  # fmt: skip
    fig.tight_layout()
    fig.savefig(FIG / "insertion_force_trace.png", dpi=110)
    plt.close(fig)
    return summary


def curves_figure() -> None:
    from embodied_envs.insertion.connector import default_force_limit

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for ax, (task, curve) in zip(axes, sorted(CURVES.items())):
        conn = ConnectorResistance(curve, curve.default_peak)
        u = np.linspace(0.0, conn.u_max, 3000)
        ins = [conn.force(x, 0.01) for x in u]
        out = [conn.force(x, -0.01) for x in u]
        ax.plot(1e3 * u, ins, color="C0", label="inserting (E + R)")
        ax.plot(1e3 * u, out, color="C1", label="withdrawing (E - R)")
        ax.axhline(
            curve.spec_max_force,
            color="k",
            ls="--",
            lw=0.8,
            label=f"spec max {curve.spec_max_force:g} N",
        )
        ax.axhline(
            default_force_limit(task)[2],
            color="C3",
            lw=1.0,
            label=f"axial limit {default_force_limit(task)[2]:g} N",
        )
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.invert_xaxis()
        if conn.u_max > 0.01:  # the SFP's travel is long: zoom on its last millimetres
            ins_ax = ax.inset_axes([0.08, 0.42, 0.42, 0.5])
            near = u < 0.006
            ins_ax.plot(1e3 * u[near], np.array(ins)[near], color="C0")
            ins_ax.plot(1e3 * u[near], np.array(out)[near], color="C1")
            ins_ax.axhline(0.0, color="0.5", lw=0.5)
            ins_ax.invert_xaxis()
            ins_ax.tick_params(labelsize=7)
            ins_ax.set_title("last 6 mm", fontsize=7)
        ax.set_xlabel("l_x: remaining distance to the seat [mm]")
        ax.set_ylabel("axial mating force [N]")
        ax.set_title(
            f"{task.upper()}: modelled mating force (peak {curve.default_peak:g} N)", fontsize=10
        )
        if conn.u_max > 0.01:
            ax.legend(fontsize=7, loc="upper right", bbox_to_anchor=(1.0, 0.9))
        else:
            ax.legend(fontsize=7, loc="center right")
    fig.tight_layout()
    fig.savefig(FIG / "insertion_mating_curves.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--after", type=int, default=10, help="control periods simulated after the success"
    )
    args = p.parse_args(argv)
    FIG.mkdir(parents=True, exist_ok=True)
    summary = force_figure(args.seed, args.after)
    curves_figure()
    out = Path("benchmarks/results/insertion_force_trace.json")
    out.write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
