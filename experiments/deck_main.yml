# The EDPF-BDR paper's main table: task success rate vs D_target x swarm size N, no disturbance.
#   embodied sweep --conf-file experiments/deck_main.yml      (7 x 4 x 3 = 84 cells)
#   embodied report results/deck_main
# Cost: EDPF-BDR trains at ~540 frames/s for N = 4 on one core (docs/edpf_bdr.md), so one cell of
# 500k frames is ~15 min at N = 4 and longer at N = 8: ~1 day of single-core time for the sweep.
name: deck_main
description: >-
  Task success rate (%), mean cumulative reward and collisions of EDPF-BDR vs D_target and swarm
  size N on the small deck, no disturbance (the EDPF-BDR paper's main table). Every cell has the
  same training budget; "unconstrained" is diversity_control: unconstrained (lambda fixed at 1,
  no diversity loss).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 500000
env_kwargs: {layout: carrier, disturbance: none}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [2, 4, 6, 8]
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
  targets: {D_current: hyperparams.D_target}
  pivot: {rows: N, columns: D_target}
paper:
  source: >-
    EDPF-BDR paper (/work/shared/papers/000_*.txt), table "Task Success Rate (%) vs. Diversity and
    Swarm Size (No Disturbance)"
  note: the paper states no training budget; "~0.00" is entered as 0
  entries:
    - {N: 2, D_target: unconstrained, success_rate: 28.73}
    - {N: 2, D_target: "0", success_rate: 20.16}
    - {N: 2, D_target: "0.5", success_rate: 73.13}
    - {N: 2, D_target: "1", success_rate: 85.92}
    - {N: 2, D_target: "2", success_rate: 98.67}
    - {N: 2, D_target: "2.5", success_rate: 95.93}
    - {N: 2, D_target: "3", success_rate: 91.40}
    - {N: 4, D_target: unconstrained, success_rate: 10.50}
    - {N: 4, D_target: "0", success_rate: 8.80}
    - {N: 4, D_target: "0.5", success_rate: 53.47}
    - {N: 4, D_target: "1", success_rate: 69.84}
    - {N: 4, D_target: "2", success_rate: 95.00}
    - {N: 4, D_target: "2.5", success_rate: 85.00}
    - {N: 4, D_target: "3", success_rate: 67.92}
    - {N: 6, D_target: unconstrained, success_rate: 4.20}
    - {N: 6, D_target: "0", success_rate: 3.49}
    - {N: 6, D_target: "0.5", success_rate: 47.12}
    - {N: 6, D_target: "1", success_rate: 58.01}
    - {N: 6, D_target: "2", success_rate: 74.08}
    - {N: 6, D_target: "2.5", success_rate: 66.85}
    - {N: 6, D_target: "3", success_rate: 59.45}
    - {N: 8, D_target: unconstrained, success_rate: 0.63}
    - {N: 8, D_target: "0", success_rate: 0.0}
    - {N: 8, D_target: "0.5", success_rate: 31.84}
    - {N: 8, D_target: "1", success_rate: 43.32}
    - {N: 8, D_target: "2", success_rate: 57.60}
    - {N: 8, D_target: "2.5", success_rate: 51.27}
    - {N: 8, D_target: "3", success_rate: 44.91}
