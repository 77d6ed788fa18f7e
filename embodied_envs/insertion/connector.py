"""What a connector resists with, and what the arm may press: mating-force curves, force limits.

Mating resistance. A real RJ45 plug has to deflect the jack's eight contact springs and push its
latch tab under the jack's top wall until the tab snaps up into the latch window; an SFP module
has to slide through the cage's EMI spring fingers, press its latch boss past the cage's latch
tab and push its edge contacts into the 20-pin host connector. None of these parts is in the
collision geometry (the receptacle is a rigid box cavity), so their resistance is applied as an
axial force on the part, a function of the insertion travel and of the direction of motion:

    F(u, v) = scale * ( E(u) + R(u) tanh(v / v0) )

with ``u`` the remaining distance of the tip to the seat (``l_x``, mm), ``v`` the insertion speed
(positive going in), ``E`` the elastic part (springs: positive resists insertion, negative is the
snap that pulls the part in once the latch crest is passed), ``R >= 0`` the friction of the
sliding spring contacts (opposes the motion; ``v0 = 1 mm/s`` smooths its sign), and ``scale``
chosen so that the largest quasi-static insertion force ``max(E + R)`` equals ``mating_force``
(the env's ``latch_force``). The force acts at the part tip along the receptacle axis, and only
while the tip is inside the cavity's outline; the F/T sensor and the force reflex see it like
any contact force.

Sources of the numbers (the curve shapes are modelling choices, scaled to these):

* RJ45 (8P8C): IEC 60603-7 specifies an insertion force of at most 20 N for the free connector
  into the fixed one, latch included; eight jack contacts of about 1 N normal force each
  (IEC 60603-7 / FCC part 68 minimum 100 gf) with a friction coefficient of about 0.25 give the
  ~2 N of contact drag; the latch ramp and its snap take the rest. Default peak 12 N (60 % of the
  specified maximum: a connector in the middle of its tolerance).
* SFP: the SFP MSA (INF-8074i, appendix A4) specifies a module insertion force of at most 40 N;
  the drag of the cage's EMI fingers (~3 N), the latch boss and the host connector's contact
  wipe in the last millimetres make up the curve. Default peak 20 N (half the maximum).

Force limits. :func:`default_force_limit` gives the reflex thresholds (N, N, N, N m, N m, N m)
in the tool frame (z = insertion axis): libfranka's example collision thresholds are
20 N per Cartesian axis and 25 N m per rotation axis; the lateral axes keep them (mating
needs no lateral force beyond what the lead-in takes), the insertion axis is raised to 1.5x the
connector's specified maximum mating force (RJ45 30 N, SFP 60 N), the margin a cell
engineer leaves for the transient of a latch snapping in. ``docs/insertion_forces.md`` shows the
curves and the derivation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: libfranka's example Cartesian collision thresholds (x, y, z in N; R, P, Y in N m)
FRANKA_EXAMPLE_THRESHOLDS = (20.0, 20.0, 20.0, 25.0, 25.0, 25.0)
#: margin of the axial reflex threshold over the connector's specified maximum mating force
AXIAL_MARGIN = 1.5
#: speed (m/s) below which the friction term fades out (smooth sign of the motion)
FRICTION_V0 = 0.001


@dataclass(frozen=True)
class MatingCurve:
    """Piecewise-linear mating resistance of one connector (see the module docstring).

    Attributes:
        task: ``"rj45"`` or ``"sfp"``.
        spec_max_force: the standard's maximum insertion force (N).
        default_peak: default peak quasi-static insertion force (N).
        elastic: ``((u_mm, E), ...)``, ``u`` decreasing from the mouth to the seat, E in units
            of the curve (scaled so that ``max(E + R) = 1``).
        friction: ``((u_mm, R), ...)`` likewise.
        source: where the numbers come from.
    """

    task: str
    spec_max_force: float
    default_peak: float
    elastic: tuple
    friction: tuple
    source: str

    def raw(self, u_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unscaled ``E(u), R(u)`` (N of the shape tables) at remaining distances ``u`` (mm)."""
        u = np.asarray(u_mm, dtype=float)
        eu, ev = np.array(self.elastic, dtype=float).T
        fu, fv = np.array(self.friction, dtype=float).T
        # np.interp needs increasing abscissae; outside the tables the force is 0
        e = np.interp(u, eu[::-1], ev[::-1], left=0.0, right=0.0)
        r = np.interp(u, fu[::-1], fv[::-1], left=fv[-1], right=0.0)
        return e, r

    def peak_raw(self) -> float:
        """``max(E + R)`` of the shape tables."""
        u = np.linspace(0.0, 60.0, 60001)
        e, r = self.raw(u)
        return float(np.max(e + r))

    def curve(self, u_mm: np.ndarray, peak: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``E(u), R(u)`` in newtons for a peak quasi-static insertion force ``peak``."""
        peak = self.default_peak if peak is None else float(peak)
        e, r = self.raw(u_mm)
        s = peak / self.peak_raw()
        return s * e, s * r


# Shape tables in newtons at the default peak; the rows are (u_mm, value) from mouth to seat.
RJ45_CURVE = MatingCurve(
    task="rj45",
    spec_max_force=20.0,
    default_peak=12.0,
    elastic=(
        (6.5, 0.0),
        (5.0, 1.0),  # the plug's nose deflects the 8 contact springs
        (4.5, 1.0),
        (2.0, 9.0),  # the latch tab's ramp is pressed down by the jack's top wall
        (1.9, 1.5),
        (1.3, 1.5),  # tab sliding flat under the wall (contacts still loaded)
        (1.1, -2.0),
        (0.8, -2.0),
        (0.6, 1.0),
        (0.0, 1.0),  # snap into the window, then seated
    ),
    friction=(
        (6.5, 0.0),
        (5.0, 2.0),  # 8 contacts x ~1 N x mu ~0.25
        (4.5, 2.0),
        (2.0, 3.0),
        (1.1, 3.0),
        (0.8, 2.0),
        (0.0, 2.0),  # + the latch tab's rub
    ),
    source="IEC 60603-7 (insertion force <= 20 N, latch included); contact normal force ~1 N "
    "(FCC 47 CFR 68.500 minimum 100 gf)",
)

SFP_CURVE = MatingCurve(
    task="sfp",
    spec_max_force=40.0,
    default_peak=20.0,
    elastic=(
        (5.0, 0.0),
        (3.0, 10.0),  # the module's PCB edge spreads the host connector's contacts
        (2.6, 4.0),  # contacts on the pads
        (2.0, 6.5),  # latch boss pressing the cage's latch tab down
        (1.5, 6.5),
        (1.2, -2.0),
        (0.9, -2.0),
        (0.7, 2.0),
        (0.0, 2.0),  # snap, then seated
    ),
    friction=(
        (41.0, 0.0),
        (39.0, 3.0),  # the cage's EMI spring fingers on the module shell
        (5.0, 3.0),
        (3.0, 5.0),
        (0.0, 5.0),  # + the host connector's contact wipe
    ),
    source="SFP MSA INF-8074i appendix A4 (module insertion force <= 40 N); SFF-8432 cage",
)

CURVES: dict[str, MatingCurve] = {"rj45": RJ45_CURVE, "sfp": SFP_CURVE}


def default_force_limit(task: str) -> tuple[float, ...]:
    """Default reflex thresholds (x, y, z in N; rx, ry, rz in N m) in the tool frame, z axial."""
    fx, fy, _, tx, ty, tz = FRANKA_EXAMPLE_THRESHOLDS
    return (fx, fy, AXIAL_MARGIN * CURVES[task].spec_max_force, tx, ty, tz)


class ConnectorResistance:
    """Evaluates the mating force quickly at every physics substep (a lookup table).

    Args:
        curve: the connector's :class:`MatingCurve`.
        peak: peak quasi-static insertion force (N), > 0.
        resolution: table step (m).
    """

    def __init__(self, curve: MatingCurve, peak: float, resolution: float = 1e-5) -> None:
        self.curve_def = curve
        self.peak = float(peak)
        self.du = float(resolution)
        self.u_max = max(max(u for u, _ in curve.elastic), max(u for u, _ in curve.friction)) * 1e-3
        u = np.arange(0.0, self.u_max + 2 * self.du, self.du)
        e, r = curve.curve(u * 1e3, self.peak)
        self._e = e.tolist()
        self._r = r.tolist()
        self._n = len(u)

    def force(self, u: float, v: float) -> float:
        """Axial force (N, positive pushes the part out) at remaining distance ``u`` (m) and
        insertion speed ``v`` (m/s, positive going in); 0 outside ``[0, u_max]``."""
        if u < 0.0 or u > self.u_max:
            return 0.0
        i = int(u / self.du)
        if i >= self._n:
            return 0.0
        x = v / FRICTION_V0
        # tanh without the call overhead for the saturated cases
        if x > 3.0:
            t = 1.0
        elif x < -3.0:
            t = -1.0
        else:
            t = math.tanh(x)
        return self._e[i] + self._r[i] * t
