"""Idempotent registration of every embodied-rl environment.

PettingZoo and Gymnasium both keep a global registry; registering twice makes them warn, so each
id is only added when it is missing. Entry points are strings, so registering imports nothing
heavy (robosuite and MuJoCo are only imported when an insertion env is made).
"""

from __future__ import annotations

DECK_ENV_ID = "embodied_envs/DeckSwarm-v0"
INSERTION_ENV_IDS = {
    "embodied_envs/RJ45Insertion-v0": "rj45",
    "embodied_envs/SFPInsertion-v0": "sfp",
}
#: the same tasks with ``obs_mode="state"`` as the registered default (privileged pose instead of
#: the stereo cameras; nothing is rendered), so that a zoo YAML can key a CPU-minutes
#: configuration by env id, like Gymnasium's ``-ram`` variants of the Atari games
INSERTION_STATE_ENV_IDS = {
    "embodied_envs/RJ45InsertionState-v0": "rj45",
    "embodied_envs/SFPInsertionState-v0": "sfp",
}
#: the same tasks observing a frozen, pretrained stereo encoder's features (``vision_features``)
#: instead of the images, F/T and joints, nothing privileged
#: (:class:`embodied_algos.residual_sac.vision.InsertionVisionEnv`, docs/residual_sac.md)
INSERTION_VISION_ENV_IDS = {
    "embodied_envs/RJ45InsertionVision-v0": "rj45",
    "embodied_envs/SFPInsertionVision-v0": "sfp",
}
VISION_ENTRY_POINT = "embodied_algos.residual_sac.vision:InsertionVisionEnv"


def insertion_task(env_id: str) -> str:
    """The task (``"rj45"`` / ``"sfp"``) of a registered insertion id, pixel, state or vision; a
    ValueError naming the vision ids (the ones a user most often means) for any other id."""
    for ids in (INSERTION_ENV_IDS, INSERTION_STATE_ENV_IDS, INSERTION_VISION_ENV_IDS):
        if env_id in ids:
            return ids[env_id]
    raise ValueError(f"{env_id!r} is not an insertion id; the vision ids are {', '.join(INSERTION_VISION_ENV_IDS)}")


def register_deck() -> None:
    """Register ``embodied_envs/DeckSwarm-v0`` in PettingZoo's parallel registry."""
    import pettingzoo

    if DECK_ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register(
            "parallel",
            DECK_ENV_ID,
            entry_point="embodied_envs.deck.parallel_env:DeckSwarmParallelEnv",
        )


def register_insertion() -> None:
    """Register the two connector-insertion tasks (pixel, state and vision-feature variants) in Gymnasium's registry."""
    import gymnasium as gym

    gym_env = "embodied_envs.insertion.gym_env:InsertionGymEnv"
    variants = [(env_id, {"task": task}, gym_env) for env_id, task in INSERTION_ENV_IDS.items()]
    variants += [(env_id, {"task": task, "obs_mode": "state"}, gym_env)
                 for env_id, task in INSERTION_STATE_ENV_IDS.items()]
    variants += [(env_id, {"task": task}, VISION_ENTRY_POINT) for env_id, task in INSERTION_VISION_ENV_IDS.items()]
    for env_id, kwargs, entry_point in variants:
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                kwargs=kwargs,
                # The env truncates itself at its own ``horizon``; Gymnasium's TimeLimit is not
                # added so the two limits can never disagree.
                max_episode_steps=None,
                disable_env_checker=False,
            )


def register_all() -> None:
    """Register every environment of the package (safe to call more than once)."""
    register_deck()
    register_insertion()
