"""Constants shared by the insertion tests (a uniquely named module, no package needed)."""

ENV_IDS = {"rj45": "embodied_envs/RJ45Insertion-v0", "sfp": "embodied_envs/SFPInsertion-v0"}
EXACT = dict(pose_noise=(0.0, 0.0), grasp_noise=0.0)
