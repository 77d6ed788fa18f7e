# Sudden obstacles, N = 8: {unconstrained, 0, 2} (3 x 3 = 9 cells).
#   embodied sweep --conf-file experiments/deck_obstacles.yml && embodied report results/deck_obstacles
name: deck_obstacles
description: >-
  EDPF-BDR with sudden obstacles (disturbance: obstacles), N = 8 on the small deck, D_target in
  {unconstrained, 0, 2}: success, reward curve and collisions. The paper gives numbers for the
  success rate only ("Low, Unstable" / "Very High" for the rest).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 500000
env_kwargs: {layout: carrier, disturbance: obstacles, num_agents: 8}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  D_target:
    variants:
      unconstrained: {hyperparams.diversity_control: unconstrained}
      "0": {hyperparams.D_target: 0.0}
      "2": {hyperparams.D_target: 2.0}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
    - {name: collisions_obstacle, label: obstacle collisions}
  curves: [success_rate, reward, collisions, D_current, lambda]
  targets: {D_current: hyperparams.D_target}
paper:
  source: EDPF-BDR paper, table "Performance Comparison Under Sudden Obstacle Conditions (8 Robots)"
  note: "~0.00 is entered as 0"
  entries:
    - {D_target: unconstrained, success_rate: 0.0}
    - {D_target: "0", success_rate: 0.0}
    - {D_target: "2", success_rate: 45.83}
