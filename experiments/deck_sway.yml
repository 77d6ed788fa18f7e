# Deck sway (sinusoidal roll): N in {4, 8} x {unconstrained, 0, 2, 3} (4 x 2 x 3 = 24 cells).
#   embodied sweep --conf-file experiments/deck_sway.yml && embodied report results/deck_sway
name: deck_sway
description: >-
  EDPF-BDR under deck sway (disturbance: sway, the deck config's default amplitude and frequency),
  N in {4, 8}, D_target in {unconstrained, 0, 2, 3}; same budget as deck_main.
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 500000
env_kwargs: {layout: carrier, disturbance: sway}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [4, 8]
  D_target:
    variants:
      unconstrained: {hyperparams.diversity_control: unconstrained}
      "0": {hyperparams.D_target: 0.0}
      "2": {hyperparams.D_target: 2.0}
      "3": {hyperparams.D_target: 3.0}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, D_current, lambda]
  targets: {D_current: hyperparams.D_target}
  pivot: {rows: N, columns: D_target}
paper:
  source: EDPF-BDR paper, table "Task Success Rate (%) Under Deck Sway Conditions"
  note: the paper states neither the sway amplitude/frequency nor the budget; "~0.00" is entered as 0
  entries:
    - {N: 4, D_target: unconstrained, success_rate: 8.41}
    - {N: 4, D_target: "0", success_rate: 6.72}
    - {N: 4, D_target: "2", success_rate: 83.62}
    - {N: 4, D_target: "3", success_rate: 57.31}
    - {N: 8, D_target: unconstrained, success_rate: 0.31}
    - {N: 8, D_target: "0", success_rate: 0.0}
    - {N: 8, D_target: "2", success_rate: 47.55}
    - {N: 8, D_target: "3", success_rate: 36.01}
