# A diagnostic next to deck_main_quick's N = 2 row: the shared policy trained on each robot's own
# reward with a per-robot centralised value (shared_reward: agent, as BenchMARL's MAPPO does)
# instead of the team reward, for D_target in {0, 2}. 6 cells, ~3.5 min a cell on one core.
#   embodied sweep --conf-file experiments/deck_reward_n2_quick.yml --max-concurrent 1
#   embodied report results/deck_reward_n2_quick
name: deck_reward_n2_quick
description: >-
  EDPF-BDR with shared_reward: agent (per-robot rewards and values for the shared MAPPO policy),
  N = 2, small deck, no disturbance, 120k training frames a cell, the task, budget, seeds and
  evaluation of deck_main_quick, whose N = 2 cells use the team reward (shared_reward: team).
algo: edpf_bdr
env: embodied_envs/DeckSwarm-v0
n_timesteps: 120000
env_kwargs: {layout: small, disturbance: none, num_agents: 2}
hyperparams: {shared_reward: agent}
eval: {n_episodes: 20, seed: 10000}
seeds: [0, 1, 2]
grid:
  D_target:
    variants:
      "0": {hyperparams.D_target: 0.0}
      "2": {hyperparams.D_target: 2.0}
report:
  metrics:
    - {name: success_rate, label: success (%), scale: 100}
    - {name: cumulative_reward_mean, label: mean cumulative reward}
    - {name: collisions, label: collisions}
  curves: [success_rate, reward, collisions, D_current, lambda]
  targets: {D_current: hyperparams.D_target}
