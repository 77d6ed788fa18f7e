"""FrameStackReplayBuffer: bitwise equivalence with SB3's DictReplayBuffer, memory, errors.

Both buffers are fed the same transitions, the way SB3's ``_store_transition`` feeds them
(``infos[i]["terminal_observation"]`` as next_obs at episode ends, ``TimeLimit.truncated`` from
the VecEnv), then sampled under the same NumPy seeds: every key of every batch must be equal.
"""

from __future__ import annotations

import copy
import inspect

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv

from embodied_algos.residual_sac.replay import FrameStackReplayBuffer, buffer_nbytes

th.set_num_threads(1)

T = 8  # frames per stack, as in the insertion envs


class StackEnv(gym.Env):
    """A cheap stand-in with the insertion env's stack semantics and small frames.

    ``stereo`` is ``uint8 (2, T, S, S, 3)``, time on axis 1, oldest first; reset fills the stack
    with copies of the first frame; each step shifts in one frame (with probability
    ``p_static`` a copy of the previous one, never at reset); a "diverged" step returns a copy of the last
    observation and terminates; episodes also terminate at random and truncate at ``horizon``.
    ``distinct_frames`` counts rendered frames that differ from the frame before them.
    """

    def __init__(self, size: int = 6, horizon: int = 12, p_term: float = 0.05,
                 p_diverge: float = 0.04, p_static: float = 0.15) -> None:
        self.size, self.horizon = size, horizon
        self.p_term, self.p_diverge, self.p_static = p_term, p_diverge, p_static
        self.observation_space = spaces.Dict({
            "stereo": spaces.Box(0, 255, (2, T, size, size, 3), np.uint8),
            "ft": spaces.Box(-np.inf, np.inf, (6, T), np.float32),
            "plan_action": spaces.Box(-1.0, 1.0, (6,), np.float32),
            "contact_phase": spaces.Discrete(2),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.distinct_frames = 0
        self._last_frame: np.ndarray | None = None

    def _frame(self, new: bool = False) -> np.ndarray:
        if not new and self.np_random.random() < self.p_static:
            frame = self._last_frame.copy()
        else:
            frame = self.np_random.integers(0, 256, (2, self.size, self.size, 3), dtype=np.uint8)
        if self._last_frame is None or not np.array_equal(frame, self._last_frame):
            self.distinct_frames += 1
        self._last_frame = frame
        return frame

    def _obs(self) -> dict:
        return {"stereo": self._stereo.copy(), "ft": self._ft.copy(),
                "plan_action": self.np_random.uniform(-1, 1, 6).astype(np.float32),
                "contact_phase": int(self.np_random.integers(2))}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._stereo = np.repeat(self._frame(new=True)[:, None], T, axis=1)
        self._ft = np.repeat(self.np_random.normal(size=(6, 1)).astype(np.float32), T, axis=1)
        self._last_obs = self._obs()
        return self._last_obs, {}

    def step(self, action):
        self._t += 1
        reward = float(self.np_random.normal())
        if self.np_random.random() < self.p_diverge:
            obs = copy.deepcopy(self._last_obs)
            return obs, reward, True, False, {"sim_diverged": True}
        self._stereo[:, :-1] = self._stereo[:, 1:]
        self._stereo[:, -1] = self._frame()
        self._ft[:, :-1] = self._ft[:, 1:]
        self._ft[:, -1] = self.np_random.normal(size=6)
        self._last_obs = self._obs()
        terminated = bool(self.np_random.random() < self.p_term)
        truncated = self._t >= self.horizon and not terminated
        return self._last_obs, reward, terminated, truncated, {"sim_diverged": False}


def make_vec(n_envs: int = 1, seed: int = 0, **kw) -> DummyVecEnv:
    vec = DummyVecEnv([lambda: StackEnv(**kw) for _ in range(n_envs)])
    vec.seed(seed)
    return vec


def feed(vec, buffers, steps: int, seed: int = 0, policy=None) -> int:
    """Step ``vec`` and add each transition to every buffer as SB3 does; return episode starts."""
    rng = np.random.default_rng(seed)
    obs = vec.reset()
    starts = vec.num_envs
    for _ in range(steps):
        if policy is None:
            action = rng.uniform(-1, 1, (vec.num_envs, *vec.action_space.shape)).astype(np.float32)
        else:
            action = policy(obs)
        new_obs, reward, dones, infos = vec.step(action)
        next_obs = copy.deepcopy(new_obs)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                for key in next_obs:
                    next_obs[key][i] = infos[i]["terminal_observation"][key]
        for buf in buffers:
            buf.add(copy.deepcopy(obs), copy.deepcopy(next_obs), action.copy(), reward.copy(),
                    dones.copy(), copy.deepcopy(infos))
        starts += int(np.sum(dones))
        obs = new_obs
    return starts


def pair(space, buffer_size: int, n_envs: int = 1, **kw):
    act = spaces.Box(-1.0, 1.0, (6,), np.float32)
    naive = DictReplayBuffer(buffer_size, space, act, device="cpu", n_envs=n_envs)
    ours = FrameStackReplayBuffer(buffer_size, space, act, device="cpu", n_envs=n_envs, **kw)
    return naive, ours


def assert_same_samples(naive, ours, seeds=range(5), batch_size: int = 64) -> None:
    for seed in seeds:
        np.random.seed(seed)
        a = naive.sample(batch_size)
        np.random.seed(seed)
        b = ours.sample(batch_size)
        for field in ("observations", "next_observations"):
            da, db = getattr(a, field), getattr(b, field)
            assert list(da) == list(db)
            for key in da:
                assert da[key].dtype == db[key].dtype and da[key].shape == db[key].shape, key
                assert th.equal(da[key], db[key]), f"{field}[{key!r}] differs (seed {seed})"
        for field in ("actions", "dones", "rewards"):
            assert th.equal(getattr(a, field), getattr(b, field)), field


def assert_every_transition_equal(naive, ours) -> None:
    """Every stored (row, env) rebuilds to exactly the naive stacks; all are still valid."""
    upper = ours.buffer_size if ours.full else ours.pos
    rows, envs = (g.ravel() for g in np.meshgrid(np.arange(upper), np.arange(ours.n_envs),
                                                 indexing="ij"))
    assert ours.valid_mask(rows, envs).all()
    key = ours.frame_key
    for tables, stored in ((ours.obs_frames, naive.observations[key]),
                           (ours.next_obs_frames, naive.next_observations[key])):
        np.testing.assert_array_equal(ours.gather_stacks(tables[rows, envs]), stored[rows, envs])


# ---------------------------------------------------------------------- equivalence
def test_matches_naive_single_env_with_episode_ends_timeouts_divergence():
    vec = make_vec(1)
    naive, ours = pair(vec.observation_space, 400)
    feed(vec, [naive, ours], 300)
    assert 0 < naive.timeouts[:300].sum() and naive.dones[:300].sum() > naive.timeouts[:300].sum()
    assert_every_transition_equal(naive, ours)
    assert_same_samples(naive, ours)
    # every distinct frame written once, none twice: exactly what the env rendered anew
    assert ours.frames_written == vec.envs[0].distinct_frames


def test_matches_naive_two_envs_and_wraparound():
    vec = make_vec(2, seed=3)
    naive, ours = pair(vec.observation_space, 40, n_envs=2)  # 20 rows x 2 envs, wraps 15 times
    feed(vec, [naive, ours], 300, seed=3)
    assert naive.full and ours.full and naive.pos == ours.pos
    assert ours.frames_written > 2 * ours.frame_capacity  # the frame ring wrapped too
    assert_every_transition_equal(naive, ours)
    assert_same_samples(naive, ours, batch_size=128)


def test_counts_distinct_frames_two_envs():
    vec = make_vec(2, seed=5)
    naive, ours = pair(vec.observation_space, 1000, n_envs=2)
    feed(vec, [naive, ours], 200, seed=5)
    assert ours.frames_written == sum(e.distinct_frames for e in vec.envs)
    assert_same_samples(naive, ours)


def test_long_static_scene_does_not_pin_overwritten_frames():
    # env 0 never changes its picture, env 1 always does: env 0's single frame would be
    # referenced for ever while env 1's writes lap the ring; it must be rewritten in time
    vec = make_vec(2, seed=1, p_term=0.0, p_diverge=0.0, horizon=10_000)
    vec.envs[0].p_static = 1.0
    vec.envs[1].p_static = 0.0
    naive, ours = pair(vec.observation_space, 40, n_envs=2)
    feed(vec, [naive, ours], 400, seed=1)
    assert ours.frames_written > 2 * ours.frame_capacity
    assert ours.frames_written > 400 + 2  # env 1's frames, the two first ones and refreshes
    assert_every_transition_equal(naive, ours)
    assert_same_samples(naive, ours)


def test_overwritten_frames_are_never_sampled():
    vec = make_vec(1, seed=2)
    act = spaces.Box(-1.0, 1.0, (6,), np.float32)
    naive = DictReplayBuffer(200, vec.observation_space, act, device="cpu")
    minimum = 6 * T + 1
    ours = FrameStackReplayBuffer(200, vec.observation_space, act, device="cpu",
                                  frame_capacity=minimum)
    feed(vec, [naive, ours], 200, seed=2)
    rows = np.arange(200)
    valid = ours.valid_mask(rows, np.zeros(200, dtype=int))
    assert 0 < valid.sum() < 200 and valid[-1] and not valid[0]
    key = ours.frame_key
    ok = rows[valid]
    np.testing.assert_array_equal(ours.gather_stacks(ours.obs_frames[ok, 0]),
                                  naive.observations[key][ok, 0])
    for seed in range(3):
        np.random.seed(seed)
        bi, ei = ours._valid_indices(np.random.randint(0, 200, size=256))
        assert ours.valid_mask(bi, ei).all()
        np.random.seed(seed)
        s = ours.sample(256)
        np.testing.assert_array_equal(s.observations[key].numpy(), naive.observations[key][bi, ei])
        np.testing.assert_array_equal(s.next_observations[key].numpy(),
                                      naive.next_observations[key][bi, ei])
        np.testing.assert_array_equal(s.observations["ft"].numpy(), naive.observations["ft"][bi, ei])


@pytest.fixture(scope="module")
def rj45_rollout():
    import embodied_envs  # noqa: F401  (registers the ids)

    vec = DummyVecEnv([lambda: gym.make("embodied_envs/RJ45Insertion-v0", horizon=25,
                                        pose_noise=(0.0, 0.0), grasp_noise=0.0)])
    vec.seed(0)
    naive, ours = pair(vec.observation_space, 64)
    starts = feed(vec, [naive, ours], 60, policy=lambda obs: obs["plan_action"].copy())
    vec.close()
    return naive, ours, starts


def test_real_rj45_pixel_rollout_matches_naive(rj45_rollout):
    naive, ours, starts = rj45_rollout
    assert ours.observation_space["stereo"].shape == (2, 8, 84, 84, 3)
    assert naive.timeouts[:60].sum() == 2  # truncated at 25 and 50 steps
    assert_every_transition_equal(naive, ours)
    assert_same_samples(naive, ours, seeds=range(3), batch_size=32)
    # one new stereo frame per step plus one per episode start, at most
    assert ours.frames_written <= 60 + starts
    assert "stereo" not in ours.observations and "stereo" not in ours.next_observations


# ---------------------------------------------------------------------- SB3 integration
def _sac(env, buffer_class, **kw):
    return SAC("MultiInputPolicy", env, buffer_size=300, learning_starts=40, batch_size=32,
               policy_kwargs=dict(net_arch=[32, 32]), replay_buffer_class=buffer_class,
               seed=0, device="cpu", **kw)


def test_sac_trains_bit_identically_to_naive():
    models = []
    for cls, kw in ((DictReplayBuffer, {}),
                    (FrameStackReplayBuffer, dict(frame_key="stereo", stack_axis=1))):
        model = _sac(make_vec(2), cls, replay_buffer_kwargs=kw)
        model.learn(120)
        models.append(model)
    naive, ours = models
    assert isinstance(ours.replay_buffer, FrameStackReplayBuffer)
    for (name, p), q in zip(naive.policy.state_dict().items(), ours.policy.state_dict().values()):
        assert th.equal(p, q), name
    assert_every_transition_equal(naive.replay_buffer, ours.replay_buffer)


def test_save_load_round_trip(tmp_path):
    model = _sac(make_vec(1, seed=4), FrameStackReplayBuffer)
    model.learn(60)
    path = tmp_path / "replay.pkl"
    model.save_replay_buffer(path)
    before = model.replay_buffer
    model.load_replay_buffer(path)
    after = model.replay_buffer
    assert after is not before and isinstance(after, FrameStackReplayBuffer)
    assert after.frames_written == before.frames_written and after.pos == before.pos
    assert_same_samples(before, after)
    # the per-env continuation state came along: adding more keeps them in lock step
    feed(make_vec(1, seed=9), [before, after], 30, seed=9)
    assert after.frames_written == before.frames_written
    assert_same_samples(before, after)


def test_defaults_are_stereo_axis_1():
    sig = inspect.signature(FrameStackReplayBuffer.__init__).parameters
    assert sig["frame_key"].default == "stereo" and sig["stack_axis"].default == 1


# ---------------------------------------------------------------------- memory
def test_bytes_per_transition_far_below_naive():
    stack = spaces.Dict({  # RJ45Insertion-v0's pixel observation space
        "stereo": spaces.Box(0, 255, (2, 8, 84, 84, 3), np.uint8),
        "ft": spaces.Box(-1e3, 1e3, (6, 8), np.float32),
        "proprio": spaces.Box(-4.0, 4.0, (7, 8), np.float32),
        "plan_action": spaces.Box(-1.0, 1.0, (6,), np.float32),
        "contact_phase": spaces.Discrete(2),
    })
    naive, ours = pair(stack, 2000)
    naive_per = buffer_nbytes(naive) / 2000
    assert naive_per > 0.67e6
    assert ours.memory_bytes() == buffer_nbytes(ours)
    assert ours.memory_bytes() >= ours.frames.nbytes + ours.obs_frames.nbytes
    assert ours.bytes_per_transition() < naive_per / 8
    assert not any(v.shape[2:] == (2, 8, 84, 84, 3) for v in ours.observations.values())


# ---------------------------------------------------------------------- errors
def _space(stereo):
    return spaces.Dict({"stereo": stereo, "ft": spaces.Box(-1, 1, (6, T), np.float32)})


ACT = spaces.Box(-1.0, 1.0, (6,), np.float32)
GOOD = spaces.Box(0, 255, (2, T, 6, 6, 3), np.uint8)


@pytest.mark.parametrize("kwargs, match", [
    (dict(frame_key="rgb"), r"frame_key='rgb' is not a key .* allowed keys: \['ft', 'stereo'\]"),
    (dict(stack_axis=5), r"stack_axis=5 is not valid .* allowed: an integer in \[-5, 4\]"),
    (dict(stack_axis="1"), r"stack_axis='1' is not valid"),
    (dict(stack_axis=True), r"stack_axis=True is not valid"),
    (dict(optimize_memory_usage=True), r"optimize_memory_usage=True.*allowed: False"),
    (dict(frame_capacity=10), r"frame_capacity=10 is too small; allowed: an integer >= 49"),
])
def test_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FrameStackReplayBuffer(100, _space(GOOD), ACT, device="cpu", **kwargs)


@pytest.mark.parametrize("stereo", [spaces.Box(0, 1, (2, T, 6, 6, 3), np.float32),
                                    spaces.Discrete(3)])
def test_frame_space_must_be_uint8_box(stereo):
    with pytest.raises(ValueError, match=r"observation_space\['stereo'\] must be a uint8 Box"):
        FrameStackReplayBuffer(100, _space(stereo), ACT, device="cpu")


def test_non_dict_space_and_bad_stack_shape():
    with pytest.raises(ValueError, match="needs a gymnasium.spaces.Dict"):
        FrameStackReplayBuffer(100, GOOD, ACT, device="cpu")
    buf = FrameStackReplayBuffer(100, _space(GOOD), ACT, device="cpu")
    obs = {"stereo": np.zeros((1, 2, T, 6, 6), np.uint8), "ft": np.zeros((1, 6, T), np.float32)}
    with pytest.raises(ValueError, match=r"obs\['stereo'\] must have shape \(1, 2, 8, 6, 6, 3\)"):
        buf.add(obs, obs, np.zeros((1, 6)), np.zeros(1), np.zeros(1), [{}])
