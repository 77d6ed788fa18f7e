"""Training callbacks: seeded evaluations on a training-time budget.

:class:`SeededEvalCallback` is what the learning benchmark adds to an rl_zoo3 run (rl_zoo3's
``callback:`` hyperparameter): every ``eval_freq`` steps it stops the training clock, runs
``n_eval_episodes`` seeded episodes with :func:`evaluate_insertion` (the same seeds every time, so
the points of the curve are comparable), appends the point to a JSON curve, and ends training once
the training time exceeds ``budget_minutes`` or (optionally) the success rate reaches ``target``.
Evaluation time is not training time and is reported separately.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from embodied_algos.residual_sac.evaluation import evaluate_insertion


class SeededEvalCallback(BaseCallback):
    """Seeded periodic evaluation with a training-time budget and an optional early stop.

    Args:
        env_id: the insertion env to evaluate on.
        out: JSON file for the curve (rewritten after every evaluation).
        env_kwargs: the env kwargs (the training ones).
        eval_freq: environment steps between evaluations.
        n_eval_episodes: episodes per evaluation (episode ``k`` uses seed ``eval_seed + k``).
        budget_minutes: stop once this much *training* time has passed (``None``: no limit).
        target: stop once the success rate reaches it (``None``: never stop early).
        algo: label stored in the JSON.
        extra: anything else to store in the JSON (command, config).
        best_model_path: if given, the model with the highest success so far is saved there
            (``.zip``; the first of equal ones), for later evaluations such as robustness.
    """

    def __init__(self, env_id: str, out: str | Path, env_kwargs: dict[str, Any] | None = None,
                 eval_freq: int = 5000, n_eval_episodes: int = 100, eval_seed: int = 100_000,
                 budget_minutes: float | None = None, target: float | None = None, algo: str = "",
                 extra: dict[str, Any] | None = None, best_model_path: str | Path | None = None,
                 verbose: int = 1) -> None:
        super().__init__(verbose)
        if eval_freq < 1 or n_eval_episodes < 1:
            raise ValueError(f"eval_freq ({eval_freq}) and n_eval_episodes ({n_eval_episodes}) must be >= 1")
        self.env_id, self.env_kwargs = env_id, dict(env_kwargs or {})
        self.out = Path(out)
        self.eval_freq, self.n_eval_episodes, self.eval_seed = int(eval_freq), int(n_eval_episodes), int(eval_seed)
        self.budget_s = None if budget_minutes is None else 60.0 * float(budget_minutes)
        self.target, self.algo, self.extra = target, algo, dict(extra or {})
        self.curve: list[dict[str, Any]] = []
        self.reached: dict[str, Any] | None = None
        self.best_model_path = None if best_model_path is None else Path(best_model_path)
        self._best_success = -1.0
        self._train_s = 0.0
        self._eval_s = 0.0
        self._t0 = 0.0
        self._last_eval_step = 0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()

    def _train_time(self) -> float:
        return self._train_s + (time.perf_counter() - self._t0)

    def _on_step(self) -> bool:
        over_budget = self.budget_s is not None and self._train_time() >= self.budget_s
        if self.num_timesteps - self._last_eval_step < self.eval_freq and not over_budget:
            return True
        self._last_eval_step = self.num_timesteps
        self._train_s = self._train_time()
        t_eval = time.perf_counter()
        result = evaluate_insertion(self.model, self.env_id, self.env_kwargs, n_episodes=self.n_eval_episodes,
                                    seed=self.eval_seed, algo=self.algo, progress=False)
        self._eval_s += time.perf_counter() - t_eval
        m = result["metrics"]
        point = {"steps": int(self.num_timesteps), "train_minutes": self._train_s / 60.0,
                 "eval_minutes": self._eval_s / 60.0, "success": m["success"]["mean"],
                 "success_wilson95": [m["success"]["wilson95_low"], m["success"]["wilson95_high"]],
                 "return": m["return"]["mean"], "mean_q": m["mean_q"]["mean"],
                 "steps_per_episode": m["steps"]["mean"], "peak_force": m["peak_force"]["mean"],
                 # what a force-limited table needs: the reflex-stop rate and the filtered peak
                 "reflex": m["reflex"]["mean"], "stops": result["stops"],
                 "peak_ext_force_median": m["peak_ext_force"].get("median"),
                 "peak_ext_force_p95": m["peak_ext_force"].get("p95")}
        self.curve.append(point)
        if self.verbose:
            print(f"[seeded eval] {point['steps']:>8} steps  {point['train_minutes']:6.1f} min  "
                  f"success {point['success']:.3f}  return {point['return']:.1f}  Q {point['mean_q']:.1f}  "
                  f"reflex {point['reflex']:.2f}", flush=True)
        if self.best_model_path is not None and point["success"] > self._best_success:
            self._best_success = point["success"]
            self.best_model_path.parent.mkdir(parents=True, exist_ok=True)
            self.model.save(self.best_model_path)
        if self.target is not None and self.reached is None and point["success"] >= self.target:
            self.reached = point
        self._write()
        self._t0 = time.perf_counter()
        return not (over_budget or self.reached is not None)

    def _write(self) -> None:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        data = {"algo": self.algo, "env_id": self.env_id, "env_kwargs": self.env_kwargs,
                "n_eval_episodes": self.n_eval_episodes, "eval_seed": self.eval_seed,
                "budget_minutes": None if self.budget_s is None else self.budget_s / 60.0,
                "target": self.target, "reached": self.reached, "curve": self.curve, **self.extra}
        self.out.write_text(json.dumps(data, indent=2))
