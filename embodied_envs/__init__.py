"""Environments of embodied-rl.

Importing this package registers every environment (idempotently):

* ``embodied_envs/DeckSwarm-v0`` in PettingZoo's parallel registry
  (``pettingzoo.make("parallel", "embodied_envs/DeckSwarm-v0", num_agents=8)``, see
  :mod:`embodied_envs.registration`);
* ``embodied_envs/RJ45Insertion-v0`` and ``embodied_envs/SFPInsertion-v0`` in Gymnasium's
  registry (``gym.make("embodied_envs/RJ45Insertion-v0")``).

Gymnasium 1.x has no plugin entry point, so ``gym.register_envs(embodied_envs)`` is the
documented idiom that keeps the import from looking unused.
"""

import os

# Headless MuJoCo rendering: EGL works through Mesa without a display. Respect a user's choice
# (e.g. MUJOCO_GL=osmesa); robosuite reads this when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")
# OpenMP threads that spin-wait (libgomp's default, used by PyTorch) collapse when the cores are
# shared with anything else: a training step ran 12-17x slower on a busy 2-core machine. Passive
# waiting costs little when idle. It only takes effect if set before torch is first imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from embodied_envs.registration import (  # noqa: E402
    DECK_ENV_ID,
    INSERTION_ENV_IDS,
    INSERTION_STATE_ENV_IDS,
    register_all,
)

__version__ = "0.1.0"

register_all()

__all__ = ["DECK_ENV_ID", "INSERTION_ENV_IDS", "INSERTION_STATE_ENV_IDS", "register_all", "__version__"]
