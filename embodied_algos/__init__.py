"""Algorithms of embodied-rl (EDPF-BDR on TorchRL, residual SAC on Stable-Baselines3) and the
``embodied`` command line.

The Python API (:mod:`embodied_algos.api`) is what the command runs::

    import embodied_algos as ea

    run = ea.train("edpf_bdr", n_timesteps=200_000, env_kwargs={"num_agents": 4})
    ea.evaluate(run, n_episodes=20)["metrics"]["success_rate"]
    policy = ea.load_policy(run)

The algorithms themselves: :mod:`embodied_algos.edpf_bdr` (``EDPFConfig``, ``EDPFTrainer``) and
:mod:`embodied_algos.residual_sac` (``ResidualSAC``, ``MultimodalExtractor``, ``DrQSACPolicy``,
``FrameStackReplayBuffer``). Every name is loaded on first use: importing the package imports
neither torch nor any trainer.
"""

import os
from importlib import resources
from pathlib import Path

from embodied_algos.lazy import lazy_exports

# see embodied_envs/__init__.py: passive OpenMP waiting, set before torch is imported
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

#: the deck algorithms ``embodied train`` runs itself (ours and BenchMARL's); any other --algo goes to rl_zoo3
DECK_ALGOS = ("edpf_bdr", "mappo", "qmix", "ippo")

#: the zoo-style YAML files (``embodied train``'s default ``--conf-file``): package data in
#: ``embodied_algos/zoo_configs/``, so a wheel has them too; ``zoo_configs/`` at the top of a checkout
#: is a symbolic link to this folder. Found through :mod:`importlib.resources`, which gives a plain
#: directory for every install pip makes (wheels are unpacked; rl_zoo3 needs a real file path).
ZOO_CONFIGS = Path(str(resources.files(__name__).joinpath("zoo_configs")))

#: public name -> the module that defines it (loaded on first use)
_EXPORTS = {
    "train": "embodied_algos.api",
    "evaluate": "embodied_algos.api",
    "load_policy": "embodied_algos.api",
    "run_info": "embodied_algos.api",
    "RunInfo": "embodied_algos.api",
    "UsageError": "embodied_algos.errors",
    "evaluate_deck": "embodied_algos.evaluation",
    "confidence_interval": "embodied_algos.evaluation",
    "evaluate_insertion": "embodied_algos.residual_sac.evaluation",
    "EDPFConfig": "embodied_algos.edpf_bdr.config",
    "EDPFTrainer": "embodied_algos.edpf_bdr.trainer",
    "ResidualSAC": "embodied_algos.residual_sac.residual_sac",
}

__all__ = ["DECK_ALGOS", "ZOO_CONFIGS", "__version__", *sorted(_EXPORTS)]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
