# The no-congestion-reward ablation at the budget of deck_main_quick (N = 8, 120k frames a
# cell, 3 seeds, ~10 min a cell on one core). Its two other arms are N = 8 cells of deck_main_quick
# already (same seeds, budget and evaluation): the full method is its D_target = 2 column, the
# fixed-lambda = 1 ablation its "unconstrained" column.
#   embodied sweep --conf-file experiments/deck_ablations_n8_quick.yml --max-concurrent 1
#   embodied report results/deck_ablations_n8_quick
# deck_ablations.yml is the full grid (N in {4, 8}, 500k frames a cell).
name: deck_ablations_n8_quick
description: >-
  EDPF-BDR (D_target = 2) without the congestion reward term (env congestion: false), N = 8, small
  deck, no disturbance, 120k training frames a cell, the task, budget, seeds and evaluation of
  deck_main_quick (N = 8). The paper reports this ablation only in words (more traffic jams).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 120000
env_kwargs: {layout: small, disturbance: none}
hyperparams: {D_target: 2.0}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [8]
  variant:
    variants:
      no_congestion: {env_kwargs.congestion: false}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions, lambda]
  pivot: {rows: N, columns: variant}
