"""Algorithms of embodied-rl (EDPF-BDR on TorchRL, residual SAC on Stable-Baselines3) and the
``embodied`` command line."""

__version__ = "0.1.0"
