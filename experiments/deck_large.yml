# Beyond the paper: does the non-monotonic effect of D_target survive at scale? N in {16, 32, 64}
# on the `large` deck (48 x 24, four aircraft, four supply points), no disturbance, D_target in
# {unconstrained, 0, 1, 2, 3} (5 x 3 x 3 = 45 cells).
#   embodied sweep --conf-file experiments/deck_large.yml && embodied report results/deck_large
# Cost: an N = 16 cell trained at 85 frames/s on one thread of this 2-core machine, with two
# one-core sweeps beside it (~1.6 h a cell at this budget); N = 32 and 64 cost about 2x and 4x that. This grid is sized for a cluster
# (--address), not for this machine.
name: deck_large
description: >-
  EDPF-BDR on the large deck, N in {16, 32, 64}, D_target in {unconstrained, 0, 1, 2, 3}, no
  disturbance, 500k training frames a cell (deck_main's budget). Not in the paper.
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 500000
env_kwargs: {layout: carrier_large, disturbance: none}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [16, 32, 64]
  D_target:
    variants:
      unconstrained: {hyperparams.diversity_control: unconstrained}
      "0": {hyperparams.D_target: 0.0}
      "1": {hyperparams.D_target: 1.0}
      "2": {hyperparams.D_target: 2.0}
      "3": {hyperparams.D_target: 3.0}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions, D_current, lambda]
  targets: {D_current: hyperparams.D_target}
  pivot: {rows: N, columns: D_target}
