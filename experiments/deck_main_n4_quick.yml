# A reduced version of the paper's main table that fits one CPU core for about an hour and a half: N = 4
# only, 120k training frames per cell (~4.5 min), 7 D_target variants x 3 seeds = 21 cells.
#   embodied sweep --conf-file experiments/deck_main_n4_quick.yml --max-concurrent 1
#   embodied report results/deck_main_n4_quick
# deck_main.yml is the full grid (N in {2, 4, 6, 8}, 500k frames a cell, ~1 day of one core).
name: deck_main_n4_quick
description: >-
  Task success rate (%), mean cumulative reward and collisions of EDPF-BDR vs D_target for N = 4
  on the small deck, no disturbance, at a reduced budget of 120k frames a cell (the N = 4 row of
  the EDPF-BDR paper's main table). Every cell has the
  same training budget; "unconstrained" is diversity_control: unconstrained (lambda fixed at 1,
  no diversity loss).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 120000
env_kwargs: {layout: small, disturbance: none}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [4]
  D_target:
    variants:
      unconstrained: {hyperparams.diversity_control: unconstrained}
      "0": {hyperparams.D_target: 0.0}
      "0.5": {hyperparams.D_target: 0.5}
      "1": {hyperparams.D_target: 1.0}
      "2": {hyperparams.D_target: 2.0}
      "2.5": {hyperparams.D_target: 2.5}
      "3": {hyperparams.D_target: 3.0}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions, D_current, lambda]
  pivot: {rows: N, columns: D_target}
paper:
  source: >-
    EDPF-BDR paper (/work/shared/papers/000_*.txt), table "Task Success Rate (%) vs. Diversity and
    Swarm Size (No Disturbance)"
  note: the paper states no training budget; "~0.00" is entered as 0
  entries:
    - {N: 4, D_target: unconstrained, success_rate: 10.50}
    - {N: 4, D_target: "0", success_rate: 8.80}
    - {N: 4, D_target: "0.5", success_rate: 53.47}
    - {N: 4, D_target: "1", success_rate: 69.84}
    - {N: 4, D_target: "2", success_rate: 95.00}
    - {N: 4, D_target: "2.5", success_rate: 85.00}
    - {N: 4, D_target: "3", success_rate: 67.92}
