"""Every setting of the deck simulator, with its default, its check and one place to read it.

``DeckConfig.from_kwargs(**kwargs)`` is what every view calls: an unknown kwarg or a bad value is
a :class:`DeckConfigError` that names the kwarg and what is allowed, never a silent default.
The defaults and the reasoning behind them are written down in ``docs/deck_swarm.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any

from embodied_envs.typechecks import is_finite_number, is_int

DISTURBANCES = ("none", "sway", "obstacles")


class DeckConfigError(ValueError):
    """A deck env kwarg that is unknown or out of range."""


@dataclass(frozen=True)
class RewardTable:
    """The paper's reward table (EDPF-BDR, §1.4). Every value is an env kwarg of the same name."""

    r_step: float = -0.1
    r_deliver: float = 3.0
    r_timeout: float = -0.5
    r_collision: float = -0.2
    r_overload: float = -0.4
    r_efficient: float = 0.5
    r_error: float = -1.0


@dataclass(frozen=True)
class DeckConfig:
    """Settings of one deck-swarm environment (all decks of a batch share them).

    Grouped as: deck and agents, requests, rewards, congestion term, disturbances, observations.
    """

    # --- deck and agents
    # The defaults are the calibrated deck `carrier` (docs/deck_swarm.md, "Calibration"): its
    # layout and request parameters are chosen together, so that the expert planner delivers
    # >= 95 % at N = 2..8 while the uncoordinated greedy heuristic falls with N.
    num_agents: int = 4
    layout: Any = "carrier"
    max_cycles: int = 300
    capacity: int = 4
    load_quantum: int = 2
    # --- requests (times in steps)
    request_rate: float = 0.02
    request_amount: tuple[int, int] = (1, 4)
    request_window: tuple[int, int] = (40, 80)
    request_lead: tuple[int, int] = (0, 20)
    initial_requests: bool = True
    # --- rewards
    rewards: RewardTable = field(default_factory=RewardTable)
    efficient_fraction: float = 0.8
    # --- optional potential-based shaping (0 = the paper's rewards exactly)
    shaping: float = 0.0
    # --- congestion term r^s = delta * (delta_v U_v / n + delta_e U_e / n)
    congestion: bool = True
    congestion_delta: float = -0.1
    congestion_delta_v: float = 1.0
    congestion_delta_e: float = 1.0
    congestion_beta_l: int = 2
    congestion_beta_h: int = 2
    congestion_norm: float | None = None
    # --- disturbances
    disturbance: str = "none"
    sway_amplitude_deg: float = 5.0
    sway_frequency_hz: float = 0.05
    step_seconds: float = 1.0
    slip_gain: float = 3.0
    handling_fail_gain: float = 2.0
    obstacle_rate: float = 0.05
    obstacle_duration: tuple[int, int] = (10, 30)
    max_dynamic_obstacles: int = 4
    # --- observations
    view_radius: int = 3
    frame_stack: int = 1

    # ------------------------------------------------------------------ derived
    @property
    def norm(self) -> float:
        """The congestion normaliser n (defaults to the window length beta_l + beta_h)."""
        if self.congestion_norm is not None:
            return float(self.congestion_norm)
        return float(max(1, self.congestion_beta_l + self.congestion_beta_h))

    @property
    def sway_amplitude_rad(self) -> float:
        """A in radians (0 unless ``disturbance == "sway"``)."""
        return math.radians(self.sway_amplitude_deg) if self.disturbance == "sway" else 0.0

    # ------------------------------------------------------------------ building
    @classmethod
    def allowed_kwargs(cls) -> list[str]:
        """Every kwarg the deck envs accept (reward names included)."""
        names = [f.name for f in dataclasses.fields(cls) if f.name != "rewards"]
        return names + [f.name for f in dataclasses.fields(RewardTable)]

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> DeckConfig:
        """Build and validate a config from env kwargs (reward values given flat, e.g. ``r_step``)."""
        allowed = cls.allowed_kwargs()
        unknown = [k for k in kwargs if k not in allowed]
        if unknown:
            hints = []
            for k in unknown:
                close = difflib.get_close_matches(k, allowed, n=1)
                hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            raise DeckConfigError(
                f"unknown deck env kwarg(s) {', '.join(hints)}; allowed: {', '.join(sorted(allowed))}"
            )
        reward_names = {f.name for f in dataclasses.fields(RewardTable)}
        reward_kwargs = {k: kwargs.pop(k) for k in list(kwargs) if k in reward_names}
        for k, v in reward_kwargs.items():
            _check_number(k, v)
        for key in ("request_amount", "request_window", "request_lead", "obstacle_duration"):
            if key in kwargs:
                kwargs[key] = _as_range(key, kwargs[key])
        cfg = cls(rewards=RewardTable(**{k: float(v) for k, v in reward_kwargs.items()}), **kwargs)
        cfg.validate()
        return cfg

    def to_kwargs(self) -> dict[str, Any]:
        """The config as the flat env kwargs that :meth:`from_kwargs` reads back (ranges as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "rewards":
                out.update(dataclasses.asdict(self.rewards))
            else:
                value = getattr(self, f.name)
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def validate(self) -> None:
        """Check every value; raise :class:`DeckConfigError` naming the first bad one."""
        _check_int("num_agents", self.num_agents, 1)
        _check_int("max_cycles", self.max_cycles, 1)
        _check_int("capacity", self.capacity, 1)
        _check_int("load_quantum", self.load_quantum, 1)
        _check_int("view_radius", self.view_radius, 1, 15)
        _check_int("frame_stack", self.frame_stack, 1, 16)
        _check_int("congestion_beta_l", self.congestion_beta_l, 0, 16)
        _check_int("congestion_beta_h", self.congestion_beta_h, 0, 16)
        _check_int("max_dynamic_obstacles", self.max_dynamic_obstacles, 0)
        _check_prob("request_rate", self.request_rate)
        _check_prob("obstacle_rate", self.obstacle_rate)
        _check_prob("efficient_fraction", self.efficient_fraction)
        lo, hi = self.request_amount
        if lo < 1:
            raise DeckConfigError(f"request_amount must be >= 1, got {self.request_amount}")
        if self.request_window[0] < 1:
            raise DeckConfigError(f"request_window must be >= 1 step, got {self.request_window}")
        if self.request_lead[0] < 0:
            raise DeckConfigError(f"request_lead must be >= 0, got {self.request_lead}")
        shortest = self.request_lead[0] + self.request_window[0]
        if shortest > self.max_cycles:
            raise DeckConfigError(
                f"max_cycles={self.max_cycles} holds no request: the shortest one (request_lead[0] "
                f"+ request_window[0] = {shortest} steps) must close inside the episode, so none "
                f"would ever be issued; use max_cycles >= {shortest} or shorter request_window / "
                "request_lead"
            )
        if self.obstacle_duration[0] < 1:
            raise DeckConfigError(f"obstacle_duration must be >= 1, got {self.obstacle_duration}")
        if self.disturbance not in DISTURBANCES:
            raise DeckConfigError(
                f"disturbance={self.disturbance!r} is not allowed; choose one of {DISTURBANCES}"
            )
        if not isinstance(self.congestion, bool):
            raise DeckConfigError(f"congestion must be True or False, got {self.congestion!r}")
        if not isinstance(self.initial_requests, bool):
            raise DeckConfigError(
                f"initial_requests must be True or False, got {self.initial_requests!r}"
            )
        for name in (
            "congestion_delta",
            "congestion_delta_v",
            "congestion_delta_e",
            "sway_amplitude_deg",
            "sway_frequency_hz",
            "step_seconds",
            "slip_gain",
            "handling_fail_gain",
            "shaping",
        ):
            _check_number(name, getattr(self, name))
        for name in ("sway_amplitude_deg", "sway_frequency_hz", "slip_gain", "handling_fail_gain",
                     "shaping"):  # fmt: skip
            if getattr(self, name) < 0:
                raise DeckConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.step_seconds <= 0:
            raise DeckConfigError(f"step_seconds must be > 0, got {self.step_seconds}")
        if self.congestion_norm is not None:
            _check_number("congestion_norm", self.congestion_norm)
            if self.congestion_norm <= 0:
                raise DeckConfigError(f"congestion_norm must be > 0, got {self.congestion_norm}")


def _check_int(name: str, value: Any, lo: int, hi: int | None = None) -> None:
    if not is_int(value):
        raise DeckConfigError(f"{name} must be an integer, got {value!r}")
    if value < lo or (hi is not None and value > hi):
        bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise DeckConfigError(f"{name} must be {bound}, got {value}")


def _check_number(name: str, value: Any) -> None:
    if not is_finite_number(value):
        raise DeckConfigError(f"{name} must be a finite number, got {value!r}")


def _check_prob(name: str, value: Any) -> None:
    _check_number(name, value)
    if not 0.0 <= value <= 1.0:
        raise DeckConfigError(f"{name} must be in [0, 1], got {value}")


def _as_range(name: str, value: Any) -> tuple[int, int]:
    """Accept ``(lo, hi)`` (inclusive) or a single int meaning ``(v, v)``."""
    if is_int(value):
        value = (value, value)
    try:
        lo, hi = (int(v) for v in value)
        ok = all(float(v) == int(v) for v in value)
    except (TypeError, ValueError):
        ok = False
    if not ok or lo > hi:
        raise DeckConfigError(f"{name} must be an integer or an inclusive (lo, hi) pair, got {value!r}")
    return lo, hi
