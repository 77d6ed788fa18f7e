"""DrQ-style SAC policy: one encoder, trained by the critic, detached for the actor.

Stable-Baselines3's ``SACPolicy(share_features_extractor=True)`` lets the *actor* loss train the
shared extractor and blocks the critic's gradient. DrQ / DrQ-v2 do the opposite: the critic's
TD loss is what shapes the representation (it is the denser, lower-variance signal), and the
actor reads the same features with the gradient stopped. :class:`DrQSACPolicy` does that:

* the actor and the critic hold the *same* :class:`MultimodalExtractor` instance;
* the critic computes features with gradients and its optimiser owns the extractor's parameters;
* the actor detaches the features and its optimiser excludes the extractor;
* the target critic has its own extractor copy, Polyak-averaged with the rest of the critic
  (SB3's ``polyak_update(critic.parameters(), critic_target.parameters())`` covers it).
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import Actor, SACPolicy

from embodied_algos.residual_sac.extractors import MultimodalExtractor

ENCODER_PREFIX = "features_extractor."


class DetachedFeaturesActor(Actor):
    """SAC actor that reads the shared encoder's features without back-propagating into it."""

    def extract_features(self, obs: Any, features_extractor: BaseFeaturesExtractor | None = None) -> th.Tensor:
        """Features of ``obs`` with the gradient stopped (DrQ: the actor loss never moves the encoder)."""
        return super().extract_features(obs, features_extractor or self.features_extractor).detach()


class DrQSACPolicy(SACPolicy):
    """SAC policy whose shared multimodal encoder is trained by the critic only (DrQ).

    Accepts every :class:`~stable_baselines3.sac.policies.SACPolicy` argument; the features
    extractor defaults to :class:`MultimodalExtractor` and is always shared between actor and
    critic (``share_features_extractor=False`` is refused: that would be SB3's usual
    ``MultiInputPolicy``).
    """

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = MultimodalExtractor,
                 share_features_extractor: bool = True, **kwargs: Any) -> None:
        if not share_features_extractor:
            raise ValueError("DrQSACPolicy always shares one encoder between actor and critic; "
                             "use policy='MultiInputPolicy' for separate extractors")
        super().__init__(*args, features_extractor_class=features_extractor_class,
                         share_features_extractor=True, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> DetachedFeaturesActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return DetachedFeaturesActor(**actor_kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        # SB3's flag only decides whether the critic computes features under no_grad; here the
        # critic is the one that trains them
        critic_kwargs["share_features_extractor"] = False
        return ContinuousCritic(**critic_kwargs).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        actor_params = [p for name, p in self.actor.named_parameters() if not name.startswith(ENCODER_PREFIX)]
        self.actor.optimizer = self.optimizer_class(actor_params, lr=lr_schedule(1), **self.optimizer_kwargs)
        self.critic = self.make_critic(features_extractor=self.actor.features_extractor)
        self.critic.optimizer = self.optimizer_class(
            [p for p in self.critic.parameters() if p.requires_grad], lr=lr_schedule(1), **self.optimizer_kwargs)
        self.critic_target = self.make_critic(features_extractor=None)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.set_training_mode(False)
        online, target = self.critic.features_extractor, self.critic_target.features_extractor
        if getattr(online, "freeze_encoders", False):
            # frozen encoders are the same fixed function in the target (Polyak averaging of equal
            # frozen weights changes nothing), so the target reuses the features the actor just
            # computed at s' instead of evaluating the encoders a third time per update
            target.share_frozen_cache(online)
