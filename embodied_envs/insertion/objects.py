"""robosuite objects for the plugs/modules and their receptacles (MJCF in ``assets/``)."""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import MujocoXMLObject

from embodied_envs.insertion.geometry import ConnectorGeometry, get_geometry
from embodied_envs.insertion.mjcf import asset_path

# contype/conaffinity bits. robosuite's table, floor and arm links are (1, 1). The receptacle
# collides with everything (3, 3). A part held in the hand (grasp "compliant" or "rigid") is
# (contype 2, conaffinity 3): it meets the table, the arm and the receptacle like a real part;
# the hand and finger pads are moved to (4, 5) so that they still meet the table, the arm and the
# receptacle but not the part they hold (the grasp itself is the mount, not finger contacts). A
# part squeezed by the fingers (grasp "fingers") is (3, 3) and the gripper keeps robosuite's bits.
PART_BITS_HELD = (2, 3)
GRIPPER_BITS_HELD = (4, 5)
PART_BITS_FINGERS = (3, 3)
RECEPTACLE_BITS = (3, 3)


class PartObject(MujocoXMLObject):
    """The plug (RJ45) or optical module (SFP).

    Args:
        task: ``"rj45"`` or ``"sfp"``.
        free: give the part a free joint (fingers grasp); otherwise it has no joint and is
            attached rigidly to the gripper by the environment.
    """

    def __init__(self, task: str, free: bool = False) -> None:
        self.geometry: ConnectorGeometry = get_geometry(task)
        joints = [dict(type="free", damping="0.0")] if free else None
        super().__init__(str(asset_path(task, "part")), name="part", joints=joints,
                         obj_type="all", duplicate_collision_geoms=False)

    @property
    def tip_site(self) -> str:
        """Name of the tip site (origin of the part frame)."""
        return self.naming_prefix + "tip"


class ReceptacleObject(MujocoXMLObject):
    """The jack (RJ45) or cage (SFP), a fixed body built from boxes."""

    def __init__(self, task: str) -> None:
        self.geometry: ConnectorGeometry = get_geometry(task)
        super().__init__(str(asset_path(task, "receptacle")), name="receptacle", joints=None,
                         obj_type="all", duplicate_collision_geoms=False)

    @property
    def seat_site(self) -> str:
        """Name of the seat site (origin of the receptacle frame)."""
        return self.naming_prefix + "seat"

    @property
    def bottom_offset(self) -> np.ndarray:  # robosuite API
        """Offset from the body origin to the underside of the floor."""
        return np.array([0.0, 0.0, -self.geometry.wall])
