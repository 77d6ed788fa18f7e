"""Same seed, same rollout (bit for bit); different seeds, different episodes."""

import gymnasium as gym
import numpy as np
from insertion_helpers import ENV_IDS


def _rollout(env, seed, n=12):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [obs]
    rewards = []
    for _ in range(n):
        a = np.clip(obs["plan_action"] + 0.3 * rng.standard_normal(6), -1, 1).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return out, rewards


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def test_same_seed_same_rollout_state(rj45_state):
    o1, r1 = _rollout(rj45_state, seed=7)
    o2, r2 = _rollout(rj45_state, seed=7)
    assert r1 == r2
    for a, b in zip(o1, o2):
        _same(a, b)


def test_same_seed_same_rollout_across_instances_pixels():
    e1 = gym.make(ENV_IDS["sfp"], obs_mode="pixels")
    e2 = gym.make(ENV_IDS["sfp"], obs_mode="pixels")
    try:
        o1, r1 = _rollout(e1, seed=11, n=4)
        o2, r2 = _rollout(e2, seed=11, n=4)
        assert r1 == r2
        for a, b in zip(o1, o2):
            _same(a, b)
    finally:
        e1.close()
        e2.close()


def test_different_seeds_randomise_the_episode(rj45_state):
    sim = rj45_state.unwrapped.sim
    poses = []
    for seed in (1, 2):
        rj45_state.reset(seed=seed)
        poses.append((sim.receptacle_pos.copy(), sim.receptacle_yaw, sim.grasp_offset.copy(),
                      sim.friction_scale))
    assert not np.allclose(poses[0][0], poses[1][0])
    assert poses[0][1] != poses[1][1]
    assert not np.allclose(poses[0][2], poses[1][2])
    assert poses[0][3] != poses[1][3]
    # within the configured ranges
    for pos, yaw, off, fr in poses:
        assert np.all(np.abs(pos[:2] - sim._nominal_rec_pos[:2]) <= sim.receptacle_pos_range + 1e-12)
        assert abs(yaw - sim._nominal_rec_yaw) <= sim.receptacle_yaw_range + 1e-12
        assert np.all(np.abs(off) <= sim.grasp_offset_range + 1e-12)
        assert sim.friction_range[0] <= fr <= sim.friction_range[1]
