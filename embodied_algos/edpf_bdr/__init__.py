"""EDPF-BDR: dual-policy MAPPO with behavioural-diversity regulation, on the carrier deck (TorchRL).

``EDPFConfig`` holds every hyperparameter (and is where their defaults live), ``EDPFTrainer``
trains on the batched TorchRL deck env and resumes bit for bit, ``EDPFAgent`` holds the three
networks that act, ``load_run_policy`` gives a trained run's policy and ``export_run`` one
decentralised policy per robot. Like ``from benchmarl.algorithms import MappoConfig``::

    from embodied_algos.edpf_bdr import EDPFConfig, EDPFTrainer

    trainer = EDPFTrainer(EDPFConfig(n_timesteps=100_000, env_kwargs={"num_agents": 4}),
                          seed=0, log_dir="logs/edpf_bdr/run")
    trainer.train()

The names load their modules (and torch, TorchRL) on first use, so importing this package is cheap.
"""

from __future__ import annotations

from embodied_algos.lazy import lazy_exports

#: public name -> the module that defines it
_EXPORTS = {
    "EDPFConfig": "config",
    "ConfigError": "config",
    "build_config": "config",
    "load_zoo_yaml": "config",
    "EDPFTrainer": "trainer",
    "EDPFAgent": "trainer",
    "CheckpointError": "trainer",
    "load_run_agent": "trainer",
    "load_run_policy": "trainer",
    "read_checkpoint": "trainer",
    "EDPFLoss": "loss",
    "DiversityRegulator": "diversity",
    "SharedActor": "networks",
    "IndividualPolicies": "networks",
    "CentralCritic": "networks",
    "DecentralisedPolicy": "export",
    "export_run": "export",
    "load_policies": "export",
    "record_behaviour": "behaviour",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
