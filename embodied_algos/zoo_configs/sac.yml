# Plain SAC (the RL action alone is executed) hyperparameters in rl-baselines3-zoo's format: one section per env id.
# `embodied train --algo sac --env <id>` reads this file by default (--conf-file to change)
# and checks every key before rl_zoo3 sees it (embodied_algos/zoo.py): an unknown key is an error.
#
# This file sets only what differs from Stable-Baselines3's SAC defaults (learning_rate 3e-4 with
# Adam, gamma 0.99, batch_size 256, train_freq 1, gradient_steps 1, ent_coef auto), which live there;
# tests/test_zoo_configs.py checks that no key here repeats one.
#
# The baseline of the comparison: the same encoder, networks and budget as zoo_configs/residual_sac.yml,
# without the planner blend. Pixel ids (stereo 2 x 8 x 84 x 84, force/torque 6 x 8, joints 7 x 8): the
# paper's settings -- batch 128, Adam, 500 epochs x 2,500 steps.
# State ids (*State-v0: the privileged pose replaces the cameras): a configuration that trains in CPU
# minutes on 2 cores (docs/results_insertion.md, "Learning over training time").
# Vision ids (*Vision-v0: the frozen pretrained stereo encoder's features instead of the pose): the
# state configuration on the features, as in residual_sac.yml (docs/residual_sac.md, "The vision route").
#
# Names usable inside string values (evaluated by rl_zoo3): FrameStackReplayBuffer, MultimodalExtractor.

embodied_envs/RJ45Insertion-v0: &paper
  n_timesteps: !!float 1.25e6        # 500 epochs x 2,500 steps
  policy: embodied_algos.residual_sac.policies.DrQSACPolicy   # same encoder and DrQ training as ResidualSAC
  batch_size: 128
  buffer_size: 100000                # frames stored once: ~45 KB a transition (docs)
  replay_buffer_class: FrameStackReplayBuffer
  learning_starts: 2500
  tau: 0.01
  policy_kwargs: "dict(net_arch=[1024, 1024], features_extractor_kwargs=dict(encoder_weights='rj45', freeze_encoders=False))"

embodied_envs/SFPInsertion-v0:
  <<: *paper
  policy_kwargs: "dict(net_arch=[1024, 1024], features_extractor_kwargs=dict(encoder_weights='sfp', freeze_encoders=False))"

embodied_envs/RJ45InsertionState-v0: &state
  n_timesteps: 100000
  policy: embodied_algos.residual_sac.policies.DrQSACPolicy
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.98
  tau: 0.02
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_kwargs=dict(encoder_weights='rj45', freeze_encoders=True))"

embodied_envs/SFPInsertionState-v0:
  <<: *state
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_kwargs=dict(encoder_weights='sfp', freeze_encoders=True))"

embodied_envs/RJ45InsertionVision-v0:
  <<: *state

embodied_envs/SFPInsertionVision-v0:
  <<: *state
  policy_kwargs: "dict(net_arch=[256, 256], features_extractor_kwargs=dict(encoder_weights='sfp', freeze_encoders=True))"
