"""Success over training wall-clock and frames, recorded the same way for every deck algorithm.

A :class:`LearningCurve` is given the training loop's frames and a policy now and then; every
``eval_every_s`` seconds of *training* it evaluates the policy with
:func:`~embodied_algos.evaluation.evaluate_deck` and appends a point. The clock it reports
excludes its own evaluations, so a curve's minutes are the training time a user pays, whatever
the evaluation schedule. Evaluation episode ``k`` of every run uses seed ``eval_seed + k``, and the
deck's draws are counter-based, so two algorithms' points at the same index face the same requests.

EDPF-BDR calls :meth:`LearningCurve.step` from its own loop; BenchMARL's algorithms get the
:class:`BenchMARLCurveCallback`, which ends the experiment through
:class:`~embodied_algos.benchmarl_baselines.BudgetSpent` once the wall-clock budget is used up.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarl.experiment.callback import Callback
from tensordict import TensorDictBase

from embodied_algos.benchmarl_baselines import BenchMARLDeckPolicy, BudgetSpent
from embodied_algos.evaluation import DeckPolicy, evaluate_deck
from embodied_envs.deck.torchrl_env import GROUP

#: evaluation modes: the executed (sampled) policy and its most likely action
EVAL_MODES = ("sampled", "greedy")


def first_reaching(points: list[dict[str, Any]], success: float, mode: str = "sampled") -> dict[str, Any] | None:
    """The first point of a curve whose mean success in ``mode`` reaches ``success`` (None if none)."""
    return next((p for p in points if p[mode]["success_rate"]["mean"] >= success), None)


class LearningCurve:
    """Evaluate a training run on a wall-clock schedule that does not count its own evaluations.

    Args:
        env_kwargs: the deck kwargs to evaluate on (the training ones).
        budget_s: training seconds after which :attr:`spent` turns true.
        eval_every_s: training seconds between evaluations (the first comes after one interval).
        eval_episodes: episodes per evaluation and mode.
        eval_seed: seed of evaluation ``0``; evaluation ``k`` uses ``eval_seed + k``.
        modes: which of :data:`EVAL_MODES` to evaluate at every point.
        label: printed before every point when ``verbose``.
        verbose: print one line per point (minutes, frames, success per mode, load average).
        out: if given, :meth:`summary` (with ``"finished": false`` and ``meta``) is written there
            as JSON after every point, so a run that is stopped keeps its curve.
        meta: what that JSON carries besides the summary (algo, deck, command, ...).
    """

    def __init__(self, env_kwargs: dict[str, Any], budget_s: float, eval_every_s: float,
                 eval_episodes: int = 20, eval_seed: int = 10_000,
                 modes: tuple[str, ...] = EVAL_MODES, label: str = "", verbose: bool = False,
                 out: str | None = None, meta: dict[str, Any] | None = None) -> None:  # fmt: skip
        bad = [m for m in modes if m not in EVAL_MODES]
        if bad or not modes:
            raise ValueError(f"eval modes {list(modes)}; allowed: {', '.join(EVAL_MODES)}")
        if budget_s <= 0 or eval_every_s <= 0 or eval_episodes < 1:
            raise ValueError("budget_s and eval_every_s must be > 0 and eval_episodes >= 1")
        self.env_kwargs, self.budget_s, self.eval_every_s = dict(env_kwargs), float(budget_s), float(eval_every_s)
        self.eval_episodes, self.eval_seed, self.modes = int(eval_episodes), int(eval_seed), tuple(modes)
        self.label, self.verbose = label, verbose
        self.out, self.meta = out, dict(meta or {})
        self.points: list[dict[str, Any]] = []
        self._start: float | None = None
        self._eval_s = 0.0
        self._cpu_start = 0.0
        self._eval_cpu_s = 0.0
        self._next_eval = self.eval_every_s

    def start(self) -> None:
        """Start the training clock (the first :meth:`step` starts it if this was not called)."""
        if self._start is None:
            self._start = time.perf_counter()
            self._cpu_start = time.process_time()

    @property
    def train_seconds(self) -> float:
        """Seconds since :meth:`start`, less the time spent in evaluations."""
        if self._start is None:
            return 0.0
        return time.perf_counter() - self._start - self._eval_s

    @property
    def train_cpu_seconds(self) -> float:
        """CPU seconds of this process since :meth:`start`, less the evaluations' (all threads).

        On a machine shared with other work this, not the wall clock, is the "one core" budget a
        single-threaded run has used.
        """
        if self._start is None:
            return 0.0
        return time.process_time() - self._cpu_start - self._eval_cpu_s

    @property
    def spent(self) -> bool:
        """Whether the training budget is used up."""
        return self.train_seconds >= self.budget_s

    def step(self, frames: int, policies: Callable[[str], DeckPolicy], extra: dict[str, Any] | None = None,
             force: bool = False) -> bool:  # fmt: skip
        """Evaluate if one is due, the budget is spent or ``force``; returns whether a point was added.

        ``policies(mode)`` builds the policy for one of :data:`EVAL_MODES`; it is only called
        when an evaluation runs.
        """
        self.start()
        t = self.train_seconds
        if not force and t < self._next_eval and t < self.budget_s:
            return False
        while self._next_eval <= t:
            self._next_eval += self.eval_every_s
        t_eval, cpu_eval = time.perf_counter(), time.process_time()
        point: dict[str, Any] = {"frames": int(frames), "minutes": t / 60.0,
                                 "cpu_minutes": self.train_cpu_seconds / 60.0, "load_average": os.getloadavg()[0]}  # fmt: skip
        seed = self.eval_seed + len(self.points)
        for mode in self.modes:
            ev = evaluate_deck(policies(mode), self.env_kwargs, n_episodes=self.eval_episodes, seed=seed,
                               stochastic=mode == "sampled")  # fmt: skip
            m = ev["metrics"]
            point[mode] = {k: m[k] for k in ("success_rate", "cumulative_reward_mean", "collisions")}
        point.update(extra or {})
        self.points.append(point)
        self._eval_s += time.perf_counter() - t_eval
        self._eval_cpu_s += time.process_time() - cpu_eval
        if self.verbose:
            print(self.describe(point), flush=True)
        if self.out is not None:
            self.write(finished=False)
        return True

    def write(self, finished: bool, **extra: Any) -> None:
        """Write ``meta``, :meth:`summary`, ``extra`` and ``finished`` as JSON to :attr:`out`."""
        path = Path(self.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        body = {**self.meta, **extra, **self.summary(), "finished": finished}
        tmp = path.with_name(path.name + ".partial")
        tmp.write_text(json.dumps(body, indent=2, default=float))
        os.replace(tmp, path)

    def describe(self, point: dict[str, Any]) -> str:
        """One line: training minutes, frames, mean success [95 % interval] per mode, load."""
        per_mode = "  ".join(
            f"{mode} {point[mode]['success_rate']['mean']:.3f} [{point[mode]['success_rate']['ci95_low']:.3f}, "
            f"{point[mode]['success_rate']['ci95_high']:.3f}]"
            for mode in self.modes
        )  # fmt: skip
        return (f"{self.label} {point['minutes']:6.1f} min ({point['cpu_minutes']:.1f} CPU) {point['frames']:>10,d} frames"
                f"  success {per_mode}  "
                f"load {point['load_average']:.2f}").strip()  # fmt: skip

    def time_to(self, success: float, mode: str = "sampled") -> dict[str, float] | None:
        """Training minutes (wall and CPU) and frames of the first point whose mean success reaches ``success``."""
        p = first_reaching(self.points, success, mode)
        return None if p is None else {"minutes": p["minutes"], "cpu_minutes": p.get("cpu_minutes"), "frames": p["frames"]}

    def summary(self) -> dict[str, Any]:
        """The curve and its time-to-90 % / 95 % and final success per mode, as JSON-ready data."""
        out: dict[str, Any] = {"budget_minutes": self.budget_s / 60.0, "eval_every_minutes": self.eval_every_s / 60.0,
                               "eval_episodes": self.eval_episodes, "eval_seed": self.eval_seed,
                               "curve": self.points}  # fmt: skip
        for mode in self.modes:
            final = self.points[-1][mode]["success_rate"] if self.points else None
            best = max((p[mode]["success_rate"]["mean"] for p in self.points), default=math.nan)
            out[mode] = {"time_to_90": self.time_to(0.90, mode), "time_to_95": self.time_to(0.95, mode),
                         "final_success": final, "best_success": best}  # fmt: skip
        return out


class BenchMARLCurveCallback(Callback):
    """Feed a BenchMARL experiment's policy to a :class:`LearningCurve` after every iteration.

    BenchMARL pickles its callbacks when the experiment is set up; this one holds only the curve
    (plain data) until training starts. ``on_train_end`` runs once per iteration for the deck's
    single group; when the budget is spent it raises
    :class:`~embodied_algos.benchmarl_baselines.BudgetSpent`, which
    :func:`~embodied_algos.benchmarl_baselines.train_baseline` catches to end the run cleanly.
    """

    def __init__(self, curve: LearningCurve, algo: str) -> None:
        super().__init__()
        self.curve, self.algo = curve, algo

    def on_setup(self) -> None:
        self.curve.start()

    def on_train_end(self, training_td: TensorDictBase, group: str) -> None:
        exp = self.experiment
        obs_dim = exp.observation_spec[GROUP, "observation_flat"].shape[-1]

        def policies(mode: str) -> DeckPolicy:
            return BenchMARLDeckPolicy(exp.policy, self.algo, obs_dim, deterministic=mode == "greedy")

        # the collector acts with the policy after this update, as EDPF-BDR's next rollout does
        self.curve.step(int(exp.total_frames), policies)
        if self.curve.spent:
            exp._save_experiment()  # BenchMARL's end-of-run checkpoint, which the exception skips
            raise BudgetSpent(f"{self.curve.budget_s / 60:.1f} training minutes spent")
