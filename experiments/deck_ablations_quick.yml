# The paper's two ablations beside the full method, at the budget of deck_main_quick (120k frames
# a cell, 3 seeds, the same evaluation), N in {2, 4, 8}, small deck, no disturbance:
#   full:           EDPF-BDR, D_target = 2 (deck_main_quick's D_target = 2 column);
#   fixed_lambda_1: lambda fixed at 1, no diversity loss (deck_main_quick's "unconstrained" column);
#   no_congestion:  EDPF-BDR, D_target = 2, with the env's congestion reward term off.
# Cell ids are config hashes, so the full and fixed_lambda_1 cells are the same cells as
# deck_main_quick's: copy their JSON from results/deck_main_quick/cells/ into this sweep's cells/
# to skip them under --resume; then only no_congestion trains (~3.5 / 6 / 12 min a cell on one
# core at N = 2 / 4 / 8):
#   embodied sweep --conf-file experiments/deck_ablations_quick.yml --max-concurrent 1 --resume
#   embodied report results/deck_ablations_quick
# deck_ablations.yml is the same grid at 500k frames a cell, N in {4, 8}; its variants have the same
# names but its cells are not these (other budget).
name: deck_ablations_quick
description: >-
  EDPF-BDR (D_target = 2) beside its two ablations, lambda fixed at 1 without the diversity loss
  and the congestion reward term off (env congestion: false), N in {2, 4, 8}, small deck, no
  disturbance, 120k training frames a cell: the task, budget, seeds and evaluation of
  deck_main_quick. The paper reports these ablations only in words ("performance degradation",
  "increased localized traffic jams").
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 120000
env_kwargs: {layout: carrier, disturbance: none}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [2, 4, 8]
  variant:
    variants:
      full: {hyperparams.D_target: 2.0}
      no_congestion: {hyperparams.D_target: 2.0, env_kwargs.congestion: false}
      fixed_lambda_1: {hyperparams.diversity_control: unconstrained}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions, lambda]
  pivot: {rows: N, columns: variant}
