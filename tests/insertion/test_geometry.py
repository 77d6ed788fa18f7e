"""Assets: generated from the cited dimensions, hollow, with the stated clearances."""

import mujoco
import numpy as np
import pytest

from embodied_envs.insertion.geometry import TASKS, get_geometry
from embodied_envs.insertion.mjcf import asset_path, generated


@pytest.mark.parametrize("task", sorted(TASKS))
@pytest.mark.parametrize("kind", ["part", "receptacle"])
def test_shipped_assets_match_generator(task, kind):
    assert asset_path(task, kind).read_text() == generated(task, kind), (
        "assets are stale: run python -m embodied_envs.insertion.mjcf")


@pytest.mark.parametrize("task", sorted(TASKS))
def test_receptacle_is_hollow_and_open(task):
    g = get_geometry(task)
    m = mujoco.MjModel.from_xml_path(str(asset_path(task, "receptacle")))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert all(m.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX for i in range(m.ngeom))
    rng = np.random.default_rng(0)
    n = 20000
    pts = np.c_[rng.uniform(-0.4995, 0.4995, n) * g.cavity_width,
                rng.uniform(-0.4995, 0.4995, n) * g.cavity_height,
                rng.uniform(1e-6, g.depth + 0.003, n)]
    for i in range(m.ngeom):
        local = (pts - d.geom_xpos[i]) @ d.geom_xmat[i].reshape(3, 3)
        assert not np.any(np.all(np.abs(local) < m.geom_size[i], axis=1)), "cavity is filled"
    # a ray down the axis reaches the seat; a ray on the lead-in hits the bevel at mid-height
    gid = np.array([-1], dtype=np.int32)
    top = g.depth + 0.01
    dist = mujoco.mj_ray(m, d, np.array([0, 0, top]), np.array([0, 0, -1.0]), None, 1, -1, gid)
    assert dist == pytest.approx(top, abs=1e-6)
    x = g.cavity_width / 2 + g.chamfer / 2
    dist = mujoco.mj_ray(m, d, np.array([x, 0, top]), np.array([0, 0, -1.0]), None, 1, -1, gid)
    assert top - dist == pytest.approx(g.depth - g.chamfer / 2, abs=1e-6)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_clearances_are_sub_millimetre_and_positive(task):
    g = get_geometry(task)
    for c in (g.clearance_width, g.clearance_height):
        assert 0.0 < c < 0.001
    m = mujoco.MjModel.from_xml_path(str(asset_path(task, "part")))
    body = m.geom("body")
    assert 2 * body.size[0] == pytest.approx(g.width)
    assert 2 * body.size[1] == pytest.approx(g.height)


def test_unknown_task_is_a_clear_error():
    with pytest.raises(ValueError, match="allowed values"):
        get_geometry("usb")
