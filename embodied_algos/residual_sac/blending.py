"""The residual blend ``a_u = (1 - beta) a_p + beta a_t`` and its beta schedules.

``a_p`` is the planner's action (``obs["plan_action"]``), ``a_t`` the SAC action, and ``beta``
either a constant or a function of the planner's contact phase (``obs["contact_phase"]``: 0 in
free space, 1 in contact). The paper's values are the defaults: ``beta = 0`` in free space and
``beta = 0.7`` in contact. They live in one place, the fields of :class:`BetaSchedule`;
:class:`~embodied_algos.residual_sac.residual_sac.ResidualSAC`, the zoo check and the zoo YAML
files take them from there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

BETA_MODES = ("constant", "phase")
PLAN_KEY = "plan_action"
PHASE_KEY = "contact_phase"


@dataclass(frozen=True)
class BetaSchedule:
    """How much of the executed action comes from the RL policy.

    Args:
        mode: ``"phase"`` (``free`` in free space, ``contact`` in contact) or ``"constant"``
            (``value`` everywhere).
        value: the constant beta (``mode="constant"``); None (the default) is ``contact``.
        free: beta in free space (``mode="phase"``).
        contact: beta in contact (``mode="phase"``).
    """

    mode: str = "phase"
    value: float | None = None
    free: float = 0.0
    contact: float = 0.7

    def __post_init__(self) -> None:
        if self.value is None:
            object.__setattr__(self, "value", self.contact)  # frozen: set once, here
        if self.mode not in BETA_MODES:
            raise ValueError(f"beta mode {self.mode!r} is not valid; allowed: {list(BETA_MODES)}")
        for name in ("value", "free", "contact"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0.0 <= float(v) <= 1.0:
                raise ValueError(f"beta {name}={v!r} must be a number in [0, 1]")

    @classmethod
    def from_spec(cls, beta: BetaSchedule | float | str | dict[str, Any]) -> BetaSchedule:
        """Build a schedule from a number (constant), ``"phase"``, ``"constant"`` or a dict."""
        if isinstance(beta, BetaSchedule):
            return beta
        if isinstance(beta, bool):
            raise ValueError(f"beta={beta!r} is not valid; give a number in [0, 1], 'phase' or a dict")
        if isinstance(beta, (int, float, np.floating)):
            return cls(mode="constant", value=float(beta))
        if isinstance(beta, str):
            return cls(mode=beta)
        if isinstance(beta, dict):
            allowed = {"mode", "value", "free", "contact"}
            unknown = sorted(set(beta) - allowed)
            if unknown:
                raise ValueError(f"unknown beta key(s) {unknown}; allowed: {sorted(allowed)}")
            return cls(**beta)
        raise ValueError(f"beta={beta!r} is not valid; give a number in [0, 1], 'phase' or a dict")

    @classmethod
    def from_args(cls, beta: BetaSchedule | float | str | dict[str, Any] | None = None,
                  beta_free: float | None = None, beta_contact: float | None = None) -> BetaSchedule:
        """The schedule of :class:`ResidualSAC`'s ``beta, beta_free, beta_contact`` arguments.

        None takes this class's default (``mode``, ``free``, ``contact``). ``"phase"`` takes its
        values from ``beta_free`` / ``beta_contact``, ``"constant"`` from ``beta_contact``; any
        other ``beta`` (a number, a dict) goes through :meth:`from_spec` and says everything
        itself. A ``beta_free`` / ``beta_contact`` that the schedule would not read is an error
        (:func:`ignored_beta_settings`), and both are range-checked.
        """
        default = cls()
        phase_values = cls(free=default.free if beta_free is None else beta_free,
                           contact=default.contact if beta_contact is None else beta_contact)
        beta = default.mode if beta is None else beta
        if isinstance(beta, str) and beta in BETA_MODES:
            schedule = cls(mode=beta, free=phase_values.free, contact=phase_values.contact, value=phase_values.contact)
        else:
            schedule = cls.from_spec(beta)
        problem = ignored_beta_settings(beta, beta_free, beta_contact)
        if problem:
            raise ValueError(problem)
        return schedule

    def __call__(self, contact_phase: np.ndarray | int) -> np.ndarray:
        """Beta for each contact phase (same shape as ``contact_phase``)."""
        phase = np.asarray(contact_phase)
        if self.mode == "constant":
            return np.full(phase.shape, self.value, np.float32)
        return np.where(phase.astype(bool), self.contact, self.free).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (for logs and configs)."""
        return asdict(self)


def ignored_beta_settings(beta: Any, beta_free: float | None = None, beta_contact: float | None = None) -> str | None:
    """Why ``beta_free`` / ``beta_contact`` would be ignored beside ``beta``, or None when they are not.

    ``beta_free`` is read by ``beta="phase"`` only (the default, None); ``beta_contact`` by
    ``"phase"`` and ``"constant"``. A number or a dict states the whole schedule itself.
    """
    given = [f"{name}={value!r}" for name, value in (("beta_free", beta_free), ("beta_contact", beta_contact))
             if value is not None]  # fmt: skip
    if not given or beta is None or beta == "phase":
        return None
    if beta == "constant":
        if beta_free is None:
            return None
        return (f"beta_free={beta_free!r} only applies to beta 'phase' (beta in free space); beta 'constant' uses "
                f"beta_contact everywhere: drop beta_free, or use beta 'phase'")  # fmt: skip
    settings = " and ".join(given)
    names = " and ".join(g.split("=", 1)[0] for g in given)
    if isinstance(beta, dict | BetaSchedule):
        return (f"{settings} beside a beta dict would be ignored: the dict gives the whole schedule "
                f"(keys mode, value, free, contact); drop {names}, or set them as the dict's free / contact")  # fmt: skip
    if beta_free is None:
        return (f"{settings} only applies to beta 'phase' (beta in contact) or 'constant' (beta everywhere); with "
                f"a numeric beta ({beta!r}) it would be ignored: drop beta_contact, or give beta 'constant' with "
                f"beta_contact instead of the number")  # fmt: skip
    return (f"{settings} only {'applies' if len(given) == 1 else 'apply'} to beta 'phase' (beta_free in free "
            f"space, beta_contact in contact); with a numeric beta ({beta!r}) {names} would be ignored: drop "
            f"{names}, or use beta 'phase'")  # fmt: skip


def _plan_and_beta(observation: dict[str, Any], action: np.ndarray, schedule: BetaSchedule
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The planner's action shaped like ``action`` and beta broadcastable against it, both in its dtype."""
    if not isinstance(observation, dict) or PLAN_KEY not in observation or PHASE_KEY not in observation:
        keys = sorted(observation) if isinstance(observation, dict) else type(observation).__name__
        raise ValueError(f"ResidualSAC needs dict observations with {PLAN_KEY!r} and {PHASE_KEY!r}; got {keys}")
    a_p = np.asarray(observation[PLAN_KEY], dtype=action.dtype).reshape(action.shape)
    beta = schedule(np.asarray(observation[PHASE_KEY]).reshape(action.shape[:-1])).astype(action.dtype)[..., None]
    return a_p, beta


def blend(observation: dict[str, Any], rl_action: np.ndarray, schedule: BetaSchedule) -> np.ndarray:
    """``(1 - beta) a_p + beta a_t`` for one observation or a batch of them.

    ``rl_action`` is ``(6,)`` with an unbatched observation or ``(n, 6)`` with a batched one;
    the result has the same shape and dtype.
    """
    a_t = np.asarray(rl_action)
    a_p, beta = _plan_and_beta(observation, a_t, schedule)
    return (1.0 - beta) * a_p + beta * a_t


def residual_for(observation: dict[str, Any], executed_action: np.ndarray, schedule: BetaSchedule) -> np.ndarray:
    """The SAC action ``a_t`` whose blend comes closest to ``executed_action``: the inverse of :func:`blend`.

    ``clip((a_u - (1 - beta) a_p) / beta, -1, 1)``; where ``beta = 0`` the SAC action has no effect
    and is 0. Shapes as in :func:`blend`.
    """
    a_u = np.asarray(executed_action)
    a_p, beta = _plan_and_beta(observation, a_u, schedule)
    safe = np.where(beta > 0, beta, 1.0)
    return np.where(beta > 0, np.clip((a_u - (1.0 - beta) * a_p) / safe, -1.0, 1.0), 0.0).astype(a_u.dtype)
