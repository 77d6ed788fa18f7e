"""Residual SAC for contact-rich insertion (Stable-Baselines3).

``ResidualSAC`` executes ``a_u = (1 - beta) a_p + beta a_t`` where ``a_p`` is the planner's action
from the observation and ``a_t`` the SAC action; ``MultimodalExtractor`` encodes stereo vision,
force/torque and proprioception; the DrQ-style policy trains that encoder with the critic only.
"""
