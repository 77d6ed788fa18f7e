"""Residual SAC for contact-rich insertion (Stable-Baselines3).

``ResidualSAC`` executes ``a_u = (1 - beta) a_p + beta a_t`` where ``a_p`` is the planner's action
from the observation and ``a_t`` the SAC action; ``MultimodalExtractor`` encodes stereo vision,
force/torque and proprioception; the DrQ-style policy (``DrQSACPolicy``, alias ``"DrQPolicy"``)
trains that encoder with the critic only; ``FrameStackReplayBuffer`` stores every camera frame
once; ``InsertionVisionEnv`` (``embodied_envs/*InsertionVision-v0``) observes a frozen pretrained
stereo encoder's features instead of the images (``pretrain_vision_encoder`` makes its weights).
Like ``from sb3_contrib import TQC``::

    from embodied_algos.residual_sac import ResidualSAC

    model = ResidualSAC("DrQPolicy", "embodied_envs/RJ45InsertionState-v0", beta="phase")

The names load their modules (and Stable-Baselines3, torch) on first use, so importing this
package is cheap.
"""

from __future__ import annotations

from embodied_algos.lazy import lazy_exports

#: public name -> the module that defines it
_EXPORTS = {
    "ResidualSAC": "residual_sac",
    "check_residual_spaces": "residual_sac",
    "BetaSchedule": "blending",
    "blend": "blending",
    "DrQSACPolicy": "policies",
    "MultimodalExtractor": "extractors",
    "CausalConvAutoencoder": "extractors",
    "CausalConvEncoder": "extractors",
    "VisionEncoder": "extractors",
    "load_encoder_weights": "extractors",
    "shipped_weights": "extractors",
    "FrameStackReplayBuffer": "replay",
    "InsertionVisionEnv": "vision",
    "StereoPoseEncoder": "vision",
    "StereoAutoencoder": "vision",
    "load_vision_encoder": "vision",
    "shipped_vision_weights": "vision",
    "pretrain_vision_encoder": "pretrain_vision",
    "pretrain_encoders": "pretrain",
    "evaluate_insertion": "evaluation",
    "evaluate_robustness": "robustness",
    "SeededEvalCallback": "callbacks",
    "load_zoo_run": "runs",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
