"""Generate the MJCF of the parts and receptacles from :mod:`geometry`.

The shipped files in ``assets/`` are produced by :func:`write_assets` (run
``python -m embodied_envs.insertion.mjcf``); a test checks that they are up to date.

Frames. The part frame has its origin at the centre of the part tip (the face that enters
first) and its +z axis pointing from the tip to the back. The receptacle frame has its origin at
the centre of the cavity floor (the seat) and +z pointing out of the mouth. A fully seated part
has its frame on the receptacle frame.

Hollow receptacle. MuJoCo collides meshes through their convex hull, which would fill the
cavity. The receptacle is therefore built only from boxes: a floor, four walls and four
45-degree lead-in boxes at the mouth, none of which reaches into the cavity.
"""

from __future__ import annotations

import math
from pathlib import Path

from embodied_envs.insertion.geometry import TASKS, ConnectorGeometry

ASSET_DIR = Path(__file__).resolve().parent / "assets"

# Contact parameters shared by part and receptacle. The solref time constant 4 ms is four times
# the 1 ms physics step (MuJoCo needs at least twice it to stay stable); solimp reaches 0.99 impedance within 0.1 mm, so that
# contacts are stiff next to the 0.1-0.3 mm clearances.
SOLREF = "0.004 1"
SOLIMP = "0.99 0.999 0.0001 0.5 2"
# The seat (cavity floor) stands in for the plastic stop and latch/EMI spring compliance of a
# real connector: softer, so that seating at speed does not produce kN impact spikes.
SOLREF_SEAT = "0.01 1"
SOLIMP_SEAT = "0.9 0.99 0.0005 0.5 2"


def _f(x: float) -> str:
    return f"{x:.6g}"


def _vec(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _box(name: str, pos: tuple, half: tuple, rgba: str, friction: float, quat: tuple | None = None,
         mass: float | None = None, solref: str = SOLREF, solimp: str = SOLIMP, priority: int = 0) -> str:
    q = f' quat="{_vec(*quat)}"' if quat is not None else ""
    m = f' mass="{_f(mass)}"' if mass is not None else ""
    m += f' priority="{priority}"' if priority else ""
    return (
        f'<geom name="{name}" type="box" pos="{_vec(*pos)}" size="{_vec(*half)}"{q}{m} '
        f'rgba="{rgba}" group="0" friction="{_f(friction)} 0.005 0.0001" condim="4" '
        f'solref="{solref}" solimp="{solimp}"/>'
    )


def part_xml(g: ConnectorGeometry) -> str:
    """MJCF of the plug / module: body box plus handle box, tip at the origin."""
    body_mass = g.mass * 0.7
    handle_mass = g.mass * 0.3
    geoms = [
        _box("body", (0, 0, g.length / 2), (g.width / 2, g.height / 2, g.length / 2),
             "0.85 0.85 0.80 1" if g.name == "rj45" else "0.70 0.72 0.75 1", g.friction,
             mass=body_mass),
        _box("handle", (0, 0, g.length + g.handle_length / 2),
             (g.handle_width / 2, g.handle_height / 2, g.handle_length / 2),
             "0.15 0.35 0.75 1" if g.name == "rj45" else "0.10 0.10 0.12 1", g.friction,
             mass=handle_mass),
    ]
    # a dark stripe on the tip face (contacts / optical port), visual only, helps the cameras
    stripe = (
        f'<geom name="tip_mark" type="box" pos="{_vec(0, 0, 0.0002)}" '
        f'size="{_vec(g.width * 0.4, g.height * 0.25, 0.00025)}" rgba="0.8 0.6 0.1 1" '
        f'group="1" contype="0" conaffinity="0" mass="0"/>'
    )
    sites = [
        '<site name="tip" pos="0 0 0" size="0.001" rgba="1 0 0 0" group="1"/>',
        f'<site name="grasp" pos="0 0 {_f(g.grasp_from_tip)}" size="0.001" rgba="0 1 0 0" group="1"/>',
    ]
    top = g.length + g.handle_length
    return _wrap(f"{g.name}_part", geoms + [stripe] + sites, bottom=0.0, top=top,
                 radius=max(g.width, g.handle_width))


def receptacle_xml(g: ConnectorGeometry) -> str:
    """MJCF of the jack / cage: floor, 4 walls, 4 lead-in boxes; seat at the origin."""
    W, H, d, t, c = g.cavity_width, g.cavity_height, g.depth, g.wall, g.chamfer
    if t < c:
        raise ValueError("wall thickness must be at least the chamfer width")
    rgba = "0.20 0.20 0.22 1" if g.name == "rj45" else "0.75 0.76 0.78 1"
    fr = g.friction
    wall_h = d - c  # straight walls stop where the lead-in starts
    geoms = [
        _box("floor", (0, 0, -t / 2), (W / 2 + t, H / 2 + t, t / 2), rgba, fr,
             solref=SOLREF_SEAT, solimp=SOLIMP_SEAT, priority=1),
        _box("wall_px", (W / 2 + t / 2, 0, wall_h / 2), (t / 2, H / 2 + t, wall_h / 2), rgba, fr),
        _box("wall_nx", (-W / 2 - t / 2, 0, wall_h / 2), (t / 2, H / 2 + t, wall_h / 2), rgba, fr),
        _box("wall_py", (0, H / 2 + t / 2, wall_h / 2), (W / 2, t / 2, wall_h / 2), rgba, fr),
        _box("wall_ny", (0, -H / 2 - t / 2, wall_h / 2), (W / 2, t / 2, wall_h / 2), rgba, fr),
    ]
    # Lead-in: a slab whose inner face is the 45-degree plane from (inner wall, z=d-c) to
    # (inner wall + c, z=d). The slab lies entirely outside the cavity.
    tc = c  # slab thickness (normal to the bevel face)
    half_len = c * math.sqrt(2) / 2 + tc / 2  # extends past the outer end (closes the corner)
    for sign, axis in ((1, "px"), (-1, "nx"), (1, "py"), (-1, "ny")):
        # inner-face midpoint and outward normal of the bevel (pointing away from the cavity)
        if axis.endswith("x"):
            mid = (sign * (W / 2 + c / 2), 0.0, d - c / 2)
            n = (sign / math.sqrt(2), 0.0, -1 / math.sqrt(2))
            u = (sign / math.sqrt(2), 0.0, 1 / math.sqrt(2))
            # slab's thin local x axis along +-n: rotate about y by +-45 degrees
            ang = sign * math.pi / 4
            quat = (math.cos(ang / 2), 0.0, math.sin(ang / 2), 0.0)
            half = (tc / 2, H / 2 + t, half_len)
        else:
            mid = (0.0, sign * (H / 2 + c / 2), d - c / 2)
            n = (0.0, sign / math.sqrt(2), -1 / math.sqrt(2))
            u = (0.0, sign / math.sqrt(2), 1 / math.sqrt(2))
            ang = -sign * math.pi / 4
            quat = (math.cos(ang / 2), math.sin(ang / 2), 0.0, 0.0)
            half = (W / 2 + t, tc / 2, half_len)
        # shift up the bevel by the extension so the slab's lower end stays at the cavity edge
        pos = tuple(m + ni * tc / 2 + ui * tc / 2 for m, ni, ui in zip(mid, n, u))
        geoms.append(_box(f"leadin_{axis}", pos, half, rgba, fr, quat=quat))
    sites = [
        '<site name="seat" pos="0 0 0" size="0.001" rgba="1 0 0 0" group="1"/>',
        f'<site name="mouth" pos="0 0 {_f(d)}" size="0.001" rgba="0 0 1 0" group="1"/>',
    ]
    return _wrap(f"{g.name}_receptacle", geoms + sites, bottom=-t, top=d,
                 radius=max(W, H) / 2 + t)


def _wrap(model: str, elements: list[str], bottom: float, top: float, radius: float) -> str:
    inner = "\n        ".join(elements)
    return f"""<!-- generated by embodied_envs.insertion.mjcf from geometry.py; do not edit -->
<mujoco model="{model}">
  <worldbody>
    <body>
      <body name="object">
        {inner}
      </body>
      <site rgba="0 0 0 0" size="0.001" pos="0 0 {_f(bottom)}" name="bottom_site"/>
      <site rgba="0 0 0 0" size="0.001" pos="0 0 {_f(top)}" name="top_site"/>
      <site rgba="0 0 0 0" size="0.001" pos="{_f(radius)} {_f(radius)} 0" name="horizontal_radius_site"/>
    </body>
  </worldbody>
</mujoco>
"""


def asset_path(task: str, kind: str) -> Path:
    """Path of the shipped MJCF for ``task`` and ``kind`` (``"part"`` or ``"receptacle"``)."""
    return ASSET_DIR / f"{task}_{kind}.xml"


def generated(task: str, kind: str) -> str:
    """The MJCF text that :func:`write_assets` writes for ``task`` / ``kind``."""
    g = TASKS[task]
    return part_xml(g) if kind == "part" else receptacle_xml(g)


def write_assets() -> list[Path]:
    """(Re)write every asset file; returns the paths written."""
    ASSET_DIR.mkdir(parents=True, exist_ok=True)
    out = []
    for task in TASKS:
        for kind in ("part", "receptacle"):
            p = asset_path(task, kind)
            p.write_text(generated(task, kind))
            out.append(p)
    return out


if __name__ == "__main__":
    for p in write_assets():
        print(p)
