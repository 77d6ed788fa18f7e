# BenchMARL baselines (`embodied train --algo mappo|qmix|ippo`), rl-zoo style: keyed by env id,
# extending `default`. Under each algorithm: overrides of BenchMARL's algorithm config or its
# ExperimentConfig, routed by field name (an unknown key is an error). `-params k:v` on the
# command line wins over this file.
# This file sets only what differs from the defaults, and they live in one place:
# embodied_algos/benchmarl_baselines.py (EXPERIMENT_DEFAULTS, ALGORITHM_DEFAULTS over BenchMARL's
# own YAML, and N_TIMESTEPS, the budget); tests/test_zoo_configs.py checks that no key here
# repeats one.
# env_kwargs pin the deck this configuration is meant for (the deck's own defaults may change).
default: {}

embodied_envs/DeckSwarm-v0:
  env_kwargs:
    num_agents: 4
    layout: carrier
