"""Connector dimensions for the insertion tasks, with their sources.

All lengths are in metres. Each part (plug / module) is a rectangular body of cross-section
``width x height`` that enters a rectangular cavity of ``cavity_width x cavity_height`` to a
depth ``depth``. The clearances (cavity minus body, total over both sides) are what makes the
tasks hard; they come from the interface dimensions of the standards below.

Sources (interface dimensions only; housings and boots are modelling choices):

* RJ45 / 8P8C: IEC 60603-7 (identical mating interface to the FCC 47 CFR 68.500 Subpart F
  8-position modular plug and jack figures). Plug width 11.68 mm (0.460 in), jack opening
  11.81 mm (0.465 in); plug body height 8.00 mm (0.315 in) into a 8.26 mm (0.325 in) opening
  (latch tab not modelled in collision).
* SFP: SFF-8432 "Improved Pluggable Formfactor" (module and cage mechanical) with the
  INF-8074i SFP MSA. Module body 13.70 mm x 8.50 mm x 56.5 mm, cage aperture 14.00 mm x 8.80 mm.

The numbers above are the nominal values as tabulated in those documents; the tolerance
stack is not modelled (nominal parts into nominal cavities). ``docs/insertion.md`` lists the
resulting clearances. The lead-in chamfer at the mouth is a modelling choice that stands in for
the rounded entry edges of real jacks and the flared EMI fingers of real cages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MM = 1e-3


@dataclass(frozen=True)
class ConnectorGeometry:
    """Dimensions of one part and its receptacle (metres, kilograms).

    Attributes:
        name: task name (``"rj45"`` or ``"sfp"``).
        width: part body width (x in the part frame).
        height: part body height (y in the part frame).
        length: part body length from tip to back (z in the part frame).
        handle_width, handle_height, handle_length: the grasped segment behind the body (RJ45
            cable boot, SFP bail/LC receptacle end).
        grasp_from_tip: distance from the part tip to the grasp centre.
        mass: part mass.
        cavity_width, cavity_height: receptacle aperture.
        depth: insertion depth ``d`` from the mouth to the seat (the stop at the cavity floor).
        wall: receptacle wall thickness (collision boxes).
        chamfer: lead-in width at the mouth (45 degrees).
        friction: nominal sliding friction part/receptacle.
        source: citation string.
    """

    name: str
    width: float
    height: float
    length: float
    handle_width: float
    handle_height: float
    handle_length: float
    grasp_from_tip: float
    mass: float
    cavity_width: float
    cavity_height: float
    depth: float
    wall: float
    chamfer: float
    friction: float
    source: str

    def distance_outside_cavity(self, l_x: float, l_y: float, l_z: float) -> float:
        """How far a point (receptacle frame, seat at the origin) is outside the cavity's column.

        Zero inside the aperture's outline above the floor's underside; otherwise the distance
        sideways beyond the outline combined with the distance below the floor. Above the mouth
        it is the sideways distance only (a tip over the opening is 0).
        """
        side = math.hypot(max(0.0, abs(l_y) - self.cavity_width / 2), max(0.0, abs(l_z) - self.cavity_height / 2))
        # under the receptacle: the tip can get there only by going around it, never through it
        below = max(0.0, -l_x - self.wall)
        return math.hypot(side, below)

    @property
    def clearance_width(self) -> float:
        """Total clearance across the width (both sides together)."""
        return self.cavity_width - self.width

    @property
    def clearance_height(self) -> float:
        """Total clearance across the height (both sides together)."""
        return self.cavity_height - self.height


RJ45 = ConnectorGeometry(
    name="rj45",
    width=11.68 * MM,
    height=8.00 * MM,
    length=22.0 * MM,
    handle_width=10.0 * MM,
    handle_height=9.0 * MM,
    handle_length=16.0 * MM,
    grasp_from_tip=31.0 * MM,
    mass=0.004,
    cavity_width=11.81 * MM,
    cavity_height=8.26 * MM,
    depth=15.0 * MM,
    wall=1.5 * MM,
    chamfer=0.8 * MM,
    friction=0.35,
    source="IEC 60603-7 / FCC 47 CFR 68.500 (8-position modular plug and jack)",
)

SFP = ConnectorGeometry(
    name="sfp",
    width=13.70 * MM,
    height=8.50 * MM,
    length=56.5 * MM,
    handle_width=12.0 * MM,
    handle_height=8.5 * MM,
    handle_length=12.0 * MM,
    grasp_from_tip=62.0 * MM,
    mass=0.018,
    cavity_width=14.00 * MM,
    cavity_height=8.80 * MM,
    depth=42.0 * MM,
    wall=1.2 * MM,
    chamfer=1.0 * MM,
    friction=0.25,
    source="SFF-8432 / INF-8074i (SFP module and cage)",
)

TASKS: dict[str, ConnectorGeometry] = {"rj45": RJ45, "sfp": SFP}


def get_geometry(task: str) -> ConnectorGeometry:
    """Return the geometry of ``task``; raise ``ValueError`` naming the allowed tasks."""
    if task not in TASKS:
        raise ValueError(f"task={task!r} is not valid; allowed values: {sorted(TASKS)}")
    return TASKS[task]
