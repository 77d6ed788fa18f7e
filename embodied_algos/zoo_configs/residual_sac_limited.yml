# ResidualSAC under the insertion envs' default force limits, state and vision ids, in rl-baselines3-zoo's format.
# This file sets only what differs from the defaults (BetaSchedule's beta, Stable-Baselines3's SAC:
# learning_rate 3e-4, batch_size 256, ...; tests/test_zoo_configs.py checks that no key repeats one).
#   embodied train --algo residual_sac --env embodied_envs/RJ45InsertionState-v0 \
#       --conf-file zoo_configs/residual_sac_limited.yml --env-kwargs "reward_config:dict(discount=0.98)"
# The first configuration seen to learn under the limit (docs/results_insertion.md, "Two changes that
# make beta = 0.3 learn"): beta 0.5 in contact on RJ45 and 0.3 on SFP (each the better of the two measured
# on that task), the pose as a symlog in millimetres (pose_units), the
# privileged expert's warm-up and cloning (warmup: expert, bc_steps: learning from demonstrations, not
# the paper's method), gSDE with a small initial noise and a fixed entropy weight. Train it with the
# stop penalty bounded for the discounted return (env kwarg reward_config: {discount: 0.98}).

embodied_envs/RJ45InsertionState-v0: &limited
  n_timesteps: 60000                 # the single runs levelled off by 30k-35k steps
  policy: DrQPolicy
  buffer_size: 100000
  learning_starts: 5000              # the expert's warm-up: ~85 episodes
  gamma: 0.98
  tau: 0.02
  beta_contact: 0.5                  # RJ45: 0.92-0.96 over 55k-75k steps at 0.5, 0.78-0.86 at 0.3
  warmup: expert
  bc_steps: 2000
  use_sde: true
  ent_coef: 0.01
  policy_kwargs: "dict(net_arch=[256, 256], log_std_init=-3, features_extractor_kwargs=dict(encoder_weights='rj45', freeze_encoders=True, pose_units=(0.001, 0.01)))"

embodied_envs/SFPInsertionState-v0: &limited_sfp
  <<: *limited
  beta_contact: 0.3                  # SFP: 0.90-0.92 over 35k-65k steps at 0.3, 0.82 at 50k (rising) at 0.5
  policy_kwargs: "dict(net_arch=[256, 256], log_std_init=-3, features_extractor_kwargs=dict(encoder_weights='sfp', freeze_encoders=True, pose_units=(0.001, 0.01)))"

# Vision ids: the frozen stereo encoder's features instead of the pose; pose_units scale their first
# 6 values, the shipped "pose" design's pose estimate (docs/residual_sac.md, "The vision route")
embodied_envs/RJ45InsertionVision-v0:
  <<: *limited

embodied_envs/SFPInsertionVision-v0:
  <<: *limited_sfp
