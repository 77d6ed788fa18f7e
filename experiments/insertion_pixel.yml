# Insertion in the paper's pixel mode (stereo 2 x 8 x 84 x 84 + force/torque + joints), RJ45:
# the largest run this 2-core CPU machine affords in one session, beside the planner alone on the
# same pixel env and episodes. 3,000 steps = the 2,500 random-action learning_starts of the
# paper's configuration (zoo_configs/residual_sac.yml) + 500 updates (~0.14-0.2 updates/s here,
# docs/residual_sac.md#training-speed), ~1 hour of one core. The paper trains 1.25 M steps.
#   embodied sweep --conf-file experiments/insertion_pixel.yml --max-concurrent 1
#   embodied report results/insertion_pixel
name: insertion_pixel
description: >-
  ResidualSAC (phase beta) in the paper's pixel configuration on RJ45Insertion-v0 for 3,000
  environment steps (500 updates), its final model evaluated on 50 seeded episodes, beside the
  planner alone on the same episodes. Not a converged result: where the pixel mode stands after
  the largest budget this CPU machine affords in a session.
env: embodied_envs/RJ45Insertion-v0
n_timesteps: 3000
eval: {n_episodes: 50, seed: 10000, model: last}
seeds: [0, 1, 2]    # all three run here (ResidualSAC seeds 1 and 2 on 2026-12-18)
fresh_worker: true    # MuJoCo and rl_zoo3 keep process-wide state: one process per cell
grid:
  method:
    variants:
      planner: {algo: planner}
      residual_sac_phase: {algo: residual_sac}
report:
  metrics:
    - {name: success, label: success (%), scale: 100}
    - {name: return, label: return}
    - {name: mean_q, label: Q}
    - {name: peak_force, label: peak force (N)}
  x: method
paper:
  source: >-
    ResidualSAC paper (/work/shared/papers/001_*.txt), "Training Metric / Value at Convergence"
    (pixel mode, 1.25M steps, 10 seeds)
  note: the paper's budget is 1.25 M steps; this cell had 3,000 (500 updates)
  entries:
    - {method: residual_sac_phase, success: 98.5, return: 180, mean_q: 75}
