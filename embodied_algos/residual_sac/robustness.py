"""Robustness of trained insertion policies: success under perturbed conditions.

A trained policy is evaluated, with the same seeded episodes, under the conditions it was trained
in and under perturbed ones (issue 6): the receptacle pose estimate's noise doubled, and the
part/receptacle friction at 50 % and 150 % of nominal (a fixed multiplier instead of the
training range ``friction_range = (0.8, 1.2)``). The conditions are env kwargs layered on top of
the run's own, so the perturbation is relative to whatever the run was trained with.

In state mode ``obs["pose"]`` is the simulator's truth, so ``pose_noise_x2`` perturbs only the
planner's half of the action. ``pose_estimate`` and ``pose_estimate_noise_x2`` give the policy the
planner's estimate instead (``state_pose="estimate"``: the same noisy draws, at the default and at
twice the default noise), as a real cell without a privileged pose would; they apply to state-mode
envs only (the env refuses ``state_pose`` elsewhere).
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any

import gymnasium as gym

from embodied_algos.residual_sac.evaluation import evaluate_insertion
from embodied_envs.insertion.env import InsertionEnv

_DEFAULTS = {k: p.default for k, p in inspect.signature(InsertionEnv.__init__).parameters.items()}

#: condition name -> one-line description (the report's row labels)
CONDITIONS = {
    "nominal": "training conditions",
    "pose_noise_x2": "receptacle pose-estimate noise doubled (position and yaw std)",
    "friction_x0.5": "friction 50 % of nominal (fixed)",
    "friction_x1.5": "friction 150 % of nominal (fixed)",
    "pose_estimate": "the policy observes the planner's pose estimate, not the exact pose",
    "pose_estimate_noise_x2": "the policy observes the planner's pose estimate, its noise doubled",
}


def condition_env_kwargs(name: str, run_env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env kwargs of condition ``name`` for a run trained with ``run_env_kwargs``."""
    if name not in CONDITIONS:
        raise ValueError(f"unknown robustness condition {name!r}; allowed: {list(CONDITIONS)}")
    kwargs = dict(run_env_kwargs or {})
    # a condition's name composes its perturbations: noise doubled, the policy on the estimate, friction
    if name.endswith("noise_x2"):
        pos, yaw = kwargs.get("pose_noise", _DEFAULTS["pose_noise"])
        kwargs["pose_noise"] = (2.0 * float(pos), 2.0 * float(yaw))
    if name.startswith("pose_estimate"):
        kwargs["state_pose"] = "estimate"
    if name.startswith("friction_x"):
        scale = float(name.removeprefix("friction_x"))
        kwargs["friction_range"] = (scale, scale)
    return kwargs


def evaluate_robustness(policy: Any, env_id: str, run_env_kwargs: dict[str, Any] | None = None,
                        conditions: list[str] | None = None, n_episodes: int = 100, seed: int = 100_000,
                        algo: str = "", out_dir: str | Path | None = None,
                        progress: bool = True) -> dict[str, dict[str, Any]]:
    """Evaluate ``policy`` (as :func:`evaluate_insertion` takes it) under each condition.

    Every condition uses the same episode seeds (``seed + k``). With ``out_dir``, each result is
    written to ``<out_dir>/<algo>__<condition>.json``. Returns ``{condition: result}``.
    """
    # every condition is resolved and its env built before the first (long) evaluation, so a bad
    # name, or a state-mode condition on a pixel env, fails at once
    kwargs = {name: condition_env_kwargs(name, run_env_kwargs) for name in conditions or CONDITIONS}
    for env_kwargs in kwargs.values():
        gym.make(env_id, **env_kwargs).close()
    results = {}
    for name, env_kwargs in kwargs.items():
        out = None if out_dir is None else Path(out_dir) / f"{algo or 'policy'}__{name}.json"
        result = evaluate_insertion(policy, env_id, env_kwargs, n_episodes=n_episodes, seed=seed, algo=algo,
                                    progress=progress)
        result["condition"] = name
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(result, indent=2))
        results[name] = result
    return results


def condition_summary(result: dict[str, Any]) -> dict[str, Any]:
    """The figures of one condition's evaluation that the robustness table shows.

    Evaluations under a force limit (they record ``reflex`` and ``peak_ext_force``) also give the
    reflex-stop rate and the median and p95 over episodes of the peak force the reflex watches.
    """
    m = result["metrics"]
    out = {"success": 100 * m["success"]["mean"],
           "wilson95": [100 * m["success"]["wilson95_low"], 100 * m["success"]["wilson95_high"]],
           "return": m["return"]["mean"], "peak_force": m["peak_force"]["mean"],
           "env_kwargs": result["env_kwargs"]}  # fmt: skip
    if result.get("force_limit") is not None and "peak_ext_force" in m:
        out.update(reflex=100 * m["reflex"]["mean"], peak_ext_force_median=m["peak_ext_force"]["median"],
                   peak_ext_force_p95=m["peak_ext_force"]["p95"])
    return out


def summary_table(summary: dict) -> str:
    """Markdown: one row per condition, one column per policy.

    A cell is success % [Wilson 95 %] and the mean peak contact force; when every evaluation ran
    under a force limit, the reflex-stop rate and the median / p95 peak force instead of the mean.
    """
    policies = list(summary["policies"])
    entries = [summary["policies"][p][c] for p in policies for c in summary["conditions"]]
    limited = bool(entries) and all("reflex" in e for e in entries)
    what = "success [95 %], reflex stops, peak force median / p95" if limited else "success [95 %], mean peak force"
    lines = ["| condition | " + " | ".join(f"{p}: {what}" for p in policies) + " |",
             "| --- |" + " --- |" * len(policies)]
    for cond in summary["conditions"]:
        cells = []
        for pol in policies:
            s = summary["policies"][pol][cond]
            cell = f"{s['success']:.0f} % [{s['wilson95'][0]:.0f}, {s['wilson95'][1]:.0f}]"
            if limited:
                cell += f", {s['reflex']:.0f} %, {s['peak_ext_force_median']:.1f} / {s['peak_ext_force_p95']:.1f} N"
            else:
                cell += f", {s['peak_force']:.0f} N"
            cells.append(cell)
        lines.append(f"| {cond}: {CONDITIONS[cond]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
