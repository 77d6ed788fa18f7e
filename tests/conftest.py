"""Project-wide test settings (set before any test module imports torch or MuJoCo)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
