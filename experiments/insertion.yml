# Insertion in state mode: planner alone, plain SAC, ResidualSAC with the phase beta (0 free space,
# 0.7 in contact) and with a constant beta = 0.7, on RJ45 and SFP (2 x 4 x 5 = 40 cells).
#   embodied sweep --conf-file experiments/insertion.yml && embodied report results/insertion
# Budgets are zoo_configs/{residual_sac,sac}.yml's State-id settings (100k timesteps per cell: what 60 minutes on one core holds).
name: insertion
description: >-
  Planner alone, SAC, ResidualSAC (phase beta) and ResidualSAC (constant beta = 0.7) on the RJ45 and
  SFP insertion tasks in state mode (the privileged pose instead of the cameras), 5 seeds, the best
  model of each run evaluated on 100 seeded episodes. The planner is not trained: its seed picks
  the evaluation episodes.
env: embodied_envs/RJ45InsertionState-v0
n_timesteps: 100000
eval: {n_episodes: 100, seed: 10000, model: best}
seeds: [0, 1, 2, 3, 4]
fresh_worker: true    # MuJoCo and rl_zoo3 keep process-wide state: one process per cell
grid:
  task:
    variants:
      RJ45: {env: embodied_envs/RJ45InsertionState-v0}
      SFP: {env: embodied_envs/SFPInsertionState-v0}
  method:
    variants:
      planner: {algo: planner}
      sac: {algo: sac}
      residual_sac_phase: {algo: residual_sac}
      residual_sac_beta0.7: {algo: residual_sac, hyperparams.beta: 0.7}
report:
  metrics:
    - {name: success, label: success (%), scale: 100}
    - {name: return, label: return}
    - {name: mean_q, label: Q}
    - {name: peak_force, label: peak force (N)}
  curves: [eval_return, eval_success]
  pivot: {rows: method, columns: task}
  x: method
paper:
  source: >-
    ResidualSAC paper (/work/shared/papers/001_*.txt), "Training Metric / Value at Convergence"
    (pixel mode, 1.25M steps, 10 seeds; placed beside our phase-beta ResidualSAC)
  note: the paper's setting is the pixel mode; these cells are the state mode
  entries:
    - {task: RJ45, method: residual_sac_phase, success: 98.5, return: 180, mean_q: 75}
    - {task: SFP, method: residual_sac_phase, success: 98.5, return: 180, mean_q: 75}
