# Sudden obstacles, N = 8: {unconstrained, 0, 2} (3 x 3 = 9 cells) at the budget of deck_main_quick
# (120k training frames a cell, 3 seeds).
#   embodied sweep --conf-file experiments/deck_obstacles_quick.yml --max-concurrent 1 --resume
#   python scripts/deck/reevaluate.py --sweep results/deck_obstacles_quick --out results/deck_obstacles_quick_sampled
#   embodied report results/deck_obstacles_quick
# deck_obstacles.yml is the same grid at 500k frames a cell.
name: deck_obstacles_quick
description: >-
  EDPF-BDR with sudden obstacles (disturbance: obstacles), N = 8 on the small deck, D_target in
  {unconstrained, 0, 2}: success, reward curve and collisions, at 120k training frames a cell. The paper gives numbers for the
  success rate only ("Low, Unstable" / "Very High" for the rest).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 120000
env_kwargs: {layout: small, disturbance: obstacles, num_agents: 8}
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
paper:
  source: EDPF-BDR paper, table "Performance Comparison Under Sudden Obstacle Conditions (8 Robots)"
  note: "~0.00 is entered as 0"
  entries:
    - {D_target: unconstrained, success_rate: 0.0}
    - {D_target: "0", success_rate: 0.0}
    - {D_target: "2", success_rate: 45.83}
