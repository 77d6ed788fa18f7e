# BenchMARL baselines (`embodied train --algo mappo|qmix|ippo`), rl-zoo style: keyed by env id,
# extending `default`. Under each algorithm: overrides of BenchMARL's algorithm config or its
# ExperimentConfig, routed by field name (embodied_algos/benchmarl_baselines.py lists the defaults;
# an unknown key is an error). `-params k:v` on the command line wins over this file.
default:
  n_timesteps: 500000
  mappo: {}
  ippo: {}
  qmix:
    off_policy_memory_size: 100000

embodied_envs/DeckSwarm-v0:
  env_kwargs:
    num_agents: 4
    layout: small
