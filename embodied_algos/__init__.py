"""Algorithms of embodied-rl (EDPF-BDR on TorchRL, residual SAC on Stable-Baselines3) and the
``embodied`` command line."""

import os

# see embodied_envs/__init__.py: passive OpenMP waiting, set before torch is imported
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

#: the deck algorithms ``embodied train`` runs itself (ours and BenchMARL's); any other --algo goes to rl_zoo3
DECK_ALGOS = ("edpf_bdr", "mappo", "qmix", "ippo")
