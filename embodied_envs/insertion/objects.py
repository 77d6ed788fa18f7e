"""robosuite objects for the plugs/modules and their receptacles (MJCF in ``assets/``)."""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import MujocoXMLObject

from embodied_envs.insertion.geometry import ConnectorGeometry, get_geometry
from embodied_envs.insertion.mjcf import asset_path

# contype/conaffinity bits: receptacle geoms collide with everything (3); a rigidly held part
# collides with the receptacle only (2), so the fingers that hold it cannot fight it; a part
# grasped by the fingers also collides with them (3).
PART_BITS_RIGID = 2
PART_BITS_FINGERS = 3
RECEPTACLE_BITS = 3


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
