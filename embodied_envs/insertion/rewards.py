"""The paper's case-by-case insertion reward, with every constant a parameter.

With ``l_x`` the remaining insertion distance of the part tip to the seat along the insertion
axis (millimetres; ``l_x = d`` at the mouth, ``0`` when seated), ``d`` the insertion depth and
``F`` the magnitude of the bias-compensated wrist force (N):

* ``l_x >= d`` (not yet in the receptacle):            ``lambda1 * (c_a - l_x)``
* ``l_x <  d`` and ``F > force_threshold`` (jamming):    ``lambda2 * (c_b - l_x)``
* ``l_x <  d`` and ``F <= force_threshold`` (the case the paper leaves open, defined here as
  compliant progress, rewarded more than forceful progress): ``lambda3 * (c_b - l_x)``
* success: ``success_bonus`` (and the episode terminates).

"In the receptacle" means *inside the aperture*, not only below the mouth plane: the paper's cases
assume the tip can only get below the mouth through the opening, but in simulation it can also go
around the receptacle, and with the cases keyed on ``l_x`` alone a policy is paid the insertion
reward for pushing the plug down *beside* the jack (ResidualSAC found exactly that), or, once
past the floor's level, for sliding it *under* the receptacle, where ``l_x < 0`` pays more than
seating (plain SAC found that on SFP: the module 48 mm below the seat, 1.8 a step, return 318 in
200 steps against 200 for a success). So a tip that is not inside the cavity is always in the
approach case, with ``l_eff = max(l_x, d) + e`` where ``e`` (mm) is how far the tip is outside
the cavity (sideways beyond the aperture, and below the floor's underside;
:meth:`~embodied_envs.insertion.geometry.ConnectorGeometry.distance_outside_cavity`): above the
opening (``e = 0``) this is the paper's ``lambda1 (c_a - l_x)`` unchanged.

``c_a`` and ``c_b`` default to ``d`` (in mm) so the reward is continuous at the mouth: negative
and rising while approaching, positive and rising while inserting.

The approach distance is capped at ``max_approach_mm`` (300 mm, farther than the part ever
starts), so the worst step reward is finite: ``lambda1 (c_a - max_approach_mm)``
(:func:`approach_floor`). A stopped episode (force reflex, Panda joint limit, numerical
divergence) ends with ``stop_penalty``, by default ``horizon`` times that worst step reward: no
continuation can return less, so stopping is never worth more than going on (a diverged step
used to pay 0, more than a step of the approach). That bound is for the undiscounted return. A
learner that maximises the return discounted by ``gamma`` needs less: no continuation is worth
less than ``worst * (1 - gamma**horizon) / (1 - gamma)`` to it (-140 for gamma 0.98 on RJ45,
against -570), and a penalty four times that large makes it shy of every contact that might
trip the reflex. ``discount=gamma`` makes this discounted bound the default and the limit
(:func:`stop_penalty_bound`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class RewardConfig:
    """Reward constants (see the module docstring). ``None`` for ``c_a``/``c_b`` means ``d``."""

    lambda1: float = 0.01
    lambda2: float = 0.005
    lambda3: float = 0.02
    c_a: float | None = None
    c_b: float | None = None
    force_threshold: float = 10.0
    success_bonus: float = 200.0
    max_approach_mm: float = 300.0
    stop_penalty: float | None = None
    discount: float | None = None  # the learner's gamma: bound the stop penalty on the discounted return

    @classmethod
    def from_kwargs(cls, values: dict | None) -> RewardConfig:
        """Build from a dict, rejecting unknown keys with the list of allowed ones."""
        values = dict(values or {})
        allowed = {f.name for f in fields(cls)}
        bad = sorted(set(values) - allowed)
        if bad:
            raise ValueError(f"reward_config: unknown key(s) {bad}; allowed keys: {sorted(allowed)}")
        for k, v in values.items():
            if v is not None and not isinstance(v, (int, float)):
                raise ValueError(f"reward_config[{k!r}] must be a number, got {v!r}")
        if values.get("force_threshold", 1.0) is not None and values.get("force_threshold", 1.0) <= 0:
            raise ValueError("reward_config['force_threshold'] must be > 0")
        if values.get("max_approach_mm", 1.0) is None or values.get("max_approach_mm", 1.0) <= 0:
            raise ValueError("reward_config['max_approach_mm'] must be > 0")
        if values.get("discount") is not None and not 0.0 < values["discount"] < 1.0:
            raise ValueError(f"reward_config['discount']={values['discount']!r} must be in (0, 1) "
                             f"(the learner's gamma) or None (undiscounted)")
        return cls(**values)

    def as_dict(self) -> dict:
        """Plain dict of the constants."""
        return asdict(self)


def approach_floor(cfg: RewardConfig, depth_mm: float) -> float:
    """The lowest reward a step can pay (the approach case at ``max_approach_mm``), or 0 if higher."""
    c_a = depth_mm if cfg.c_a is None else cfg.c_a
    return min(0.0, float(cfg.lambda1 * (c_a - max(cfg.max_approach_mm, depth_mm))),
               float(cfg.lambda2 * ((depth_mm if cfg.c_b is None else cfg.c_b) - depth_mm)),
               float(cfg.lambda3 * ((depth_mm if cfg.c_b is None else cfg.c_b) - depth_mm)))


def stop_penalty_bound(cfg: RewardConfig, depth_mm: float, horizon: int) -> float:
    """The least return any continuation of an episode can have: ``horizon`` times the worst step
    reward, or its discounted sum ``worst (1 - gamma**horizon) / (1 - gamma)`` with
    ``cfg.discount = gamma``. A stop penalty at or below it never makes stopping pay."""
    worst = approach_floor(cfg, depth_mm)
    if cfg.discount is None:
        return worst * int(horizon)
    g = float(cfg.discount)
    return worst * (1.0 - g ** int(horizon)) / (1.0 - g)


def insertion_reward(cfg: RewardConfig, l_x_mm: float, depth_mm: float, force: float,
                     success: bool, outside_mm: float = 0.0) -> tuple[float, str]:
    """Reward and the name of the case that produced it (``approach``/``jam``/``insert``/``success``).

    ``outside_mm`` is how far the tip is outside the cavity (sideways beyond the opening's
    outline or below the floor; 0 within the column above the floor); a tip outside the cavity
    is never "in" (module docstring).
    """
    if success:
        return float(cfg.success_bonus), "success"
    c_a = depth_mm if cfg.c_a is None else cfg.c_a
    c_b = depth_mm if cfg.c_b is None else cfg.c_b
    if l_x_mm >= depth_mm or outside_mm > 0.0:
        l_eff = min(max(l_x_mm, depth_mm) + outside_mm, max(cfg.max_approach_mm, depth_mm))
        return float(cfg.lambda1 * (c_a - l_eff)), "approach"
    if force > cfg.force_threshold:
        return float(cfg.lambda2 * (c_b - l_x_mm)), "jam"
    return float(cfg.lambda3 * (c_b - l_x_mm)), "insert"
