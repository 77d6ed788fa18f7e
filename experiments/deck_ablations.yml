# Ablations at the paper's best D_target = 2: no congestion reward; fixed lambda = 1 (no diversity
# regulation). N in {4, 8} (3 x 2 x 3 = 18 cells).
#   embodied sweep --conf-file experiments/deck_ablations.yml && embodied report results/deck_ablations
name: deck_ablations
description: >-
  EDPF-BDR ablations, no disturbance: the full method (D_target = 2), without the congestion reward
  term (env congestion: false), and with the diversity regulation off (diversity_control:
  unconstrained, i.e. lambda fixed at 1 and no diversity loss). The paper reports these only in
  words (more traffic jams; a suboptimal equilibrium).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 500000
env_kwargs: {layout: carrier, disturbance: none}
hyperparams: {D_target: 2.0}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  N:
    param: env_kwargs.num_agents
    values: [4, 8]
  variant:
    variants:
      full: {}
      no_congestion: {env_kwargs.congestion: false}
      fixed_lambda_1: {hyperparams.diversity_control: unconstrained}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions, lambda]
  pivot: {rows: N, columns: variant}
