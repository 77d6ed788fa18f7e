"""Offscreen stereo rendering of the two wrist cameras, tuned for speed.

What the wrist cameras draw is chosen for the frame rate: only the fingers, the part, the
receptacle and the table top are drawn (the arm links and pedestal, ~150k mesh faces, are out of
view of a downward wrist camera anyway, and so are the floor and walls); shadows, reflections,
the skybox and multisampling are off. Geometry to draw is put in geom group 2; everything else
that robosuite makes visible (group 1) is moved to group 3, which the cameras do not draw.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

DRAW_GROUP = 2
HIDDEN_GROUP = 3


def preload_triton() -> None:
    """Import ``triton`` (if installed) before the first GL context exists.

    Mesa's llvmpipe (the headless EGL/OSMesa renderer here) and triton each bring an LLVM;
    loading triton *after* a Mesa context is up crashes the process (segfault). torch 2.14
    imports triton lazily, e.g. on the first ``torch.optim.Adam.step()``, so training on pixel
    observations would crash. Loading triton first avoids the clash.
    """
    try:
        import triton  # noqa: F401
    except Exception:  # not installed, or no usable backend: nothing to clash with
        pass


def prepare_model_for_wrist_cameras(env) -> None:
    """Move geoms between groups so that the cameras draw only what is in view."""
    m = env._m
    keep_bodies = set()
    for name in ("gripper0_right_leftfinger", "gripper0_right_rightfinger",
                 "gripper0_right_finger_joint1_tip", "gripper0_right_finger_joint2_tip"):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid >= 0:
            keep_bodies.add(bid)
    table_vis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table_visual")
    own = set(env._part_geoms) | set(env._rec_geoms)
    for i in range(m.ngeom):
        if i in own:
            m.geom_group[i] = DRAW_GROUP
        elif m.geom_group[i] == 1 and (m.geom_bodyid[i] in keep_bodies or i == table_vis):
            m.geom_group[i] = DRAW_GROUP
        elif m.geom_group[i] == 1 and m.geom_bodyid[i] == env._part_body:
            m.geom_group[i] = DRAW_GROUP  # visual marks on the part
        elif m.geom_group[i] == 1:
            m.geom_group[i] = HIDDEN_GROUP
    m.vis.quality.offsamples = 0


class StereoRenderer:
    """Renders the two wrist cameras of an insertion env into uint8 arrays.

    Args:
        env: an :class:`~embodied_envs.insertion.env.InsertionEnv`.
        height, width: image size (84 x 84 by default).
    """

    def __init__(self, env, height: int = 84, width: int = 84) -> None:
        preload_triton()
        prepare_model_for_wrist_cameras(env)
        self.env = env
        self.renderer = mujoco.Renderer(env._m, height=height, width=width)
        scn = self.renderer.scene
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG):
            scn.flags[flag] = False
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 0
        self.option.geomgroup[DRAW_GROUP] = 1
        self.option.sitegroup[:] = 0
        self.shape = (2, height, width, 3)

    def render(self, out: np.ndarray | None = None) -> np.ndarray:
        """Both cameras as a (2, H, W, 3) uint8 array (left, right)."""
        if out is None:
            out = np.empty(self.shape, dtype=np.uint8)
        r = self.renderer
        for k, cam in enumerate(self.env._cams):
            r.update_scene(self.env._d, camera=cam, scene_option=self.option)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                r.scene.flags[flag] = False
            r.render(out=out[k])
        return out

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()
