# Insertion in state mode under the default force limits (docs/insertion_forces.md): planner alone,
# plain SAC, and ResidualSAC with the phase beta (0 free space; in contact 0.5 on RJ45, 0.3 on SFP) and a
# constant beta (0.5 / 0.3), on RJ45 and SFP (2 x 4 x 5 = 40 cells).
#   embodied sweep --conf-file experiments/insertion_limited.yml && embodied report results/insertion_limited
# The ResidualSAC cells use zoo_configs/residual_sac_limited.yml, the first configuration seen to
# learn under the limit (symlog pose, the privileged expert's warm-up and cloning: learning from
# demonstrations, not the paper's method). Plain SAC keeps its State-id configuration
# (zoo_configs/sac.yml). Every cell gets the stop penalty bounded for the discounted return.
name: insertion_limited
description: >-
  Planner alone, SAC, ResidualSAC (phase beta; in contact 0.5 on RJ45, 0.3 on SFP) and ResidualSAC (constant beta 0.5 / 0.3),
  both ResidualSACs with the expert warm-up, on the RJ45 and SFP insertion tasks in state mode under
  the default force limits, 5 seeds, the last model of each run evaluated on 100 seeded episodes.
  The planner is not trained: its seed picks the evaluation episodes.
env: embodied_envs/RJ45InsertionState-v0
n_timesteps: 60000
env_kwargs: {reward_config: {discount: 0.98}}
eval: {n_episodes: 100, seed: 10000, model: last}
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
      residual_sac_phase_expert: {algo: residual_sac, conf_file: zoo_configs/residual_sac_limited.yml}
      residual_sac_constant_expert:
        algo: residual_sac
        conf_file: zoo_configs/residual_sac_limited.yml
        hyperparams.beta: constant
report:
  metrics:
    - {name: success, label: success (%), scale: 100}
    - {name: reflex, label: reflex stops (%), scale: 100}
    - {name: peak_ext_force.median, label: peak force median (N)}
    - {name: peak_ext_force.p95, label: peak force p95 (N)}
    - {name: return, label: return}
  curves: [eval_return, eval_success]
  pivot: {rows: method, columns: task}
  x: method
paper:
  source: >-
    ResidualSAC paper (/work/shared/papers/001_*.txt), "Training Metric / Value at Convergence"
    (pixel mode, 1.25M steps, 10 seeds, no force limit stated; placed beside our phase-beta ResidualSAC)
  note: the paper's setting is the pixel mode without a stated force limit; these cells are the state mode under the limit
  entries:
    - {task: RJ45, method: residual_sac_phase_expert, success: 98.5}
    - {task: SFP, method: residual_sac_phase_expert, success: 98.5}
