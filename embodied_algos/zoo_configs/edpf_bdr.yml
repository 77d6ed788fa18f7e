# EDPF-BDR hyperparameters, rl-zoo style: one section per env id, extending `default`.
# This file sets only what differs from the defaults, and they live in one place: the EDPFConfig
# dataclass in embodied_algos/edpf_bdr/config.py (n_timesteps 500000, num_envs 64, rollout_len 32,
# frame_stack 4, D_target 2.0, beta_i 0.0, ...; tests/test_zoo_configs.py checks that no key here
# repeats one). Every key is checked there: an unknown key is an error.
# Frames = deck-steps summed over the batch of decks (each step moves all N robots).
# env_kwargs pin the deck this configuration is meant for (the deck's own defaults may change).
default: {}

embodied_envs/DeckSwarm-v0:
  env_kwargs:
    num_agents: 4
    layout: carrier
