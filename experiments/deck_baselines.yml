# BenchMARL baselines beside EDPF-BDR (D_target = 2) on the deck_main tasks and budget
# (4 algorithms x 4 N x 3 seeds = 48 cells).
#   embodied sweep --conf-file experiments/deck_baselines.yml && embodied report results/deck_baselines
name: deck_baselines
description: >-
  EDPF-BDR (D_target = 2) against BenchMARL's MAPPO, QMIX and IPPO (zoo_configs/benchmarl.yml),
  same env, same number of training frames (one frame = one step of one deck), no disturbance.
  The paper claims higher reward and clearly fewer collisions for EDPF-BDR, without numbers.
env: embodied_envs/DeckSwarm-v0
n_timesteps: 500000
env_kwargs: {layout: carrier, disturbance: none}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [2, 4, 6, 8]
  algo:
    variants:
      edpf_bdr: {algo: edpf_bdr, hyperparams.D_target: 2.0}
      mappo: {algo: mappo}
      qmix: {algo: qmix}
      ippo: {algo: ippo}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions]
  pivot: {rows: N, columns: algo}
