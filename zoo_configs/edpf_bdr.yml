# EDPF-BDR hyperparameters, rl-zoo style: one section per env id, extending `default`.
# Every key is checked (embodied_algos/edpf_bdr/config.py): an unknown key is an error.
# Frames = deck-steps summed over the batch of decks (each step moves all N robots).
default:
  n_timesteps: 500000
  num_envs: 64
  rollout_len: 32
  frame_stack: 4
  gamma: 0.99
  gae_lambda: 0.95
  clip_epsilon: 0.2
  n_epochs: 4
  minibatch_size: 512
  learning_rate: 0.0003
  max_grad_norm: 0.5
  beta_p: 1.0
  beta_v: 0.5
  beta_i: 0.0   # L_valid off: with action masks it suppressed load/unload everywhere (docs/edpf_bdr.md)
  beta_e: 0.01
  beta_d: 0.1
  diversity_control: target
  D_target: 2.0
  tau: 0.05
  eps: 0.001
  lambda_max: 10.0
  w2: logits

embodied_envs/DeckSwarm-v0:
  env_kwargs:
    num_agents: 4
    layout: small
