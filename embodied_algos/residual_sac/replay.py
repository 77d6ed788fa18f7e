"""A Dict replay buffer that stores each frame of a frame-stacked image observation once.

With 8-frame stereo stacks (``uint8 (2, 8, 84, 84, 3)``), SB3's :class:`DictReplayBuffer` keeps
``obs`` and ``next_obs`` of every transition in full: about 0.68 MB a transition, although
consecutive stacks share 7 of their 8 frames and ``next_obs`` shares 7 with ``obs``.
:class:`FrameStackReplayBuffer` keeps every other key in the parent's ordinary arrays and the
frames in a ring of distinct frames; each transition holds two small tables of frame serials
(``obs`` and ``next_obs``, one per stack slot) and :meth:`_get_samples` rebuilds the stacks by
fancy indexing. Usage::

    SAC("MultiInputPolicy", env, replay_buffer_class=FrameStackReplayBuffer,
        replay_buffer_kwargs=dict(frame_key="stereo", stack_axis=1))

Deduplication is exact (bitwise comparison, never a hash): a frame is reused when the ``obs``
stack continues the env's previous ``next_obs``, when ``next_obs`` is ``obs`` shifted by one
(or repeats it, as on a diverged step), and when a frame equals its predecessor in the same
stack (the reset fill); otherwise it is written to the ring. Every ring slot records the serial
of the frame it holds, so a transition whose frames have been overwritten is detected and never
sampled (the ring is sized with a margin, see ``frame_capacity``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from embodied_envs.typechecks import is_int

__all__ = ["FrameStackReplayBuffer", "buffer_nbytes"]

_RESAMPLE_ROUNDS = 16


def buffer_nbytes(buffer: Any) -> int:
    """Bytes of every NumPy array held by ``buffer`` (directly or in a dict attribute).

    Works for any SB3 buffer; it counts allocated sizes (``ndarray.nbytes``), not resident pages.
    """
    total = 0
    for value in vars(buffer).values():
        arrays = value.values() if isinstance(value, dict) else (value,)
        total += sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))
    return total


def _check_frame_space(observation_space: spaces.Space, frame_key: str, stack_axis: int) -> int:
    """Validate the frame key and stack axis; return the axis as a non-negative int."""
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"FrameStackReplayBuffer needs a gymnasium.spaces.Dict observation space, "
                         f"got {type(observation_space).__name__}")
    if frame_key not in observation_space.spaces:
        raise ValueError(f"frame_key={frame_key!r} is not a key of the observation space; allowed "
                         f"keys: {sorted(observation_space.spaces)}")
    space = observation_space.spaces[frame_key]
    if not isinstance(space, spaces.Box) or space.dtype != np.uint8:
        raise ValueError(f"observation_space[{frame_key!r}] must be a uint8 Box (a stack of "
                         f"frames), got {space}")
    ndim = len(space.shape)
    if not is_int(stack_axis, allow_numpy=True) or not -ndim <= stack_axis < ndim:
        raise ValueError(f"stack_axis={stack_axis!r} is not valid for {frame_key!r} of shape "
                         f"{space.shape}; allowed: an integer in [{-ndim}, {ndim - 1}]")
    return int(stack_axis) % ndim


class FrameStackReplayBuffer(DictReplayBuffer):
    """SB3 Dict replay buffer storing each distinct frame of a frame-stack key once.

    Args:
        buffer_size: maximum number of transitions (over all envs, as in SB3).
        observation_space: the env's Dict observation space (with ``frame_key``).
        action_space: the env's action space.
        device: torch device of the sampled tensors.
        n_envs: number of parallel envs (each env's stream is deduplicated on its own).
        optimize_memory_usage: must be ``False`` (SB3's variant does not apply to Dict spaces).
        handle_timeout_termination: as in SB3 (``info["TimeLimit.truncated"]`` is not a done).
        frame_key: the uint8 Box key holding the frame stack.
        stack_axis: the time axis of that key (oldest frame first); the frame is the key's
            value with this axis removed (for ``stereo`` the camera pair of one time step).
        frame_capacity: frames in the ring; default ``ceil(1.1 * capacity) + 8 * T * n_envs``
            with ``capacity`` the transition capacity and ``T`` the stack length. One step
            writes about one new frame per env (two at an episode start), so the margin keeps
            frames alive as long as the transitions that use them.

    Attributes:
        frames_written: how many frames have been written to the ring so far.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        frame_key: str = "stereo",
        stack_axis: int = 1,
        frame_capacity: int | None = None,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("FrameStackReplayBuffer does not support optimize_memory_usage=True "
                             "(it already stores each frame once); allowed: False")
        axis = _check_frame_space(observation_space, frame_key, stack_axis)
        rest = spaces.Dict({k: s for k, s in observation_space.spaces.items() if k != frame_key})
        super().__init__(buffer_size, rest, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=False,
                         handle_timeout_termination=handle_timeout_termination)
        # the public view is the full space; the parent's arrays exist for the other keys only
        self.observation_space = observation_space
        self.obs_shape = {k: (tuple(observation_space[k].shape) if k == frame_key else
                              self.obs_shape[k]) for k in observation_space.spaces}
        self.frame_key, self.stack_axis = frame_key, axis
        self.stack_shape = tuple(observation_space[frame_key].shape)
        self.stack_len = self.stack_shape[axis]
        self.frame_shape = self.stack_shape[:axis] + self.stack_shape[axis + 1:]
        self._init_frame_storage(frame_capacity)

    # ------------------------------------------------------------------ storage
    def _init_frame_storage(self, frame_capacity: int | None) -> None:
        """Allocate the frame ring, its serials, the per-transition tables and env state."""
        T, n = self.stack_len, self.n_envs
        # a reused frame may be at most this many writes old (a normal stack's frames are at
        # most ~2 T n_envs writes old); older ones are written afresh so that a long run of
        # identical frames never pins one slot that the ring is about to overwrite
        self.max_reuse_age = 4 * T * n
        minimum = self.max_reuse_age + 2 * T * n + 1
        if frame_capacity is None:
            frame_capacity = math.ceil(1.1 * self.buffer_size * n) + 8 * T * n
        if not is_int(frame_capacity, allow_numpy=True) or frame_capacity < minimum:
            raise ValueError(f"frame_capacity={frame_capacity!r} is too small; allowed: an "
                             f"integer >= {minimum} (6 * stack length * n_envs + 1), or None")
        self.frame_capacity = int(frame_capacity)
        self.frames = np.zeros((self.frame_capacity, *self.frame_shape), dtype=np.uint8)
        self.frame_serial = np.full(self.frame_capacity, -1, dtype=np.int64)
        self.obs_frames = np.full((self.buffer_size, n, T), -1, dtype=np.int64)
        self.next_obs_frames = np.full((self.buffer_size, n, T), -1, dtype=np.int64)
        self.frames_written = 0
        self._prev_next = np.zeros((n, T, self._words_per_frame()), dtype=self._word_dtype())
        self._prev_next_serials = np.full((n, T), -1, dtype=np.int64)
        self._has_prev = np.zeros(n, dtype=bool)

    def _word_dtype(self) -> type:
        """Widest unsigned dtype that tiles a frame (fewer elements to compare)."""
        nbytes = math.prod(self.frame_shape)
        return next(d for d in (np.uint64, np.uint32, np.uint16, np.uint8)
                    if nbytes % np.dtype(d).itemsize == 0)

    def _words_per_frame(self) -> int:
        return math.prod(self.frame_shape) // np.dtype(self._word_dtype()).itemsize

    def _frames_major(self, stack: np.ndarray) -> np.ndarray:
        """``(T, *frame_shape)`` contiguous copy of one env's stack, time first."""
        return np.ascontiguousarray(np.moveaxis(stack, self.stack_axis, 0))

    def _write_frame(self, frame: np.ndarray) -> int:
        """Write one frame to the ring; return its serial."""
        serial = self.frames_written
        slot = serial % self.frame_capacity
        self.frames[slot] = frame
        self.frame_serial[slot] = serial
        self.frames_written += 1
        return serial

    def _reusable(self, serial: int) -> bool:
        """Whether an earlier frame can be referenced by a new transition."""
        return (serial >= 0 and self.frames_written - serial <= self.max_reuse_age
                and self.frame_serial[serial % self.frame_capacity] == serial)

    def _store_obs_stack(self, env: int, frames: np.ndarray, words: np.ndarray) -> np.ndarray:
        """Serials of the ``obs`` stack of ``env``: continue its last ``next_obs`` or write."""
        T = self.stack_len
        out = np.empty(T, dtype=np.int64)
        prev, prev_serials = self._prev_next[env], self._prev_next_serials[env]
        for t in range(T):
            if self._has_prev[env] and self._reusable(int(prev_serials[t])) \
                    and np.array_equal(words[t], prev[t]):
                out[t] = prev_serials[t]
            elif t > 0 and np.array_equal(words[t], words[t - 1]):
                out[t] = out[t - 1]
            else:
                out[t] = self._write_frame(frames[t])
        return out

    def _store_next_stack(self, frames: np.ndarray, words: np.ndarray, obs_words: np.ndarray,
                          obs_serials: np.ndarray) -> np.ndarray:
        """Serials of a ``next_obs`` stack: ``obs`` shifted by one, repeated, or written."""
        T = self.stack_len
        out = np.empty(T, dtype=np.int64)
        for t in range(T):
            if t + 1 < T and np.array_equal(words[t], obs_words[t + 1]):
                out[t] = obs_serials[t + 1]
            elif np.array_equal(words[t], obs_words[t]):
                out[t] = obs_serials[t]
            elif t > 0 and np.array_equal(words[t], words[t - 1]):
                out[t] = out[t - 1]
            else:
                out[t] = self._write_frame(frames[t])
        return out

    def _check_stack(self, name: str, stack: Any) -> np.ndarray:
        arr = np.asarray(stack)
        want = (self.n_envs, *self.stack_shape)
        if arr.shape != want:
            raise ValueError(f"{name}[{self.frame_key!r}] must have shape {want} (n_envs, "
                             f"*stack shape), got {arr.shape}")
        return arr

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Add one transition per env (SB3 layout: every value has a leading ``n_envs`` axis)."""
        key, word = self.frame_key, self._word_dtype()
        obs_stack = self._check_stack("obs", obs[key])
        next_stack = self._check_stack("next_obs", next_obs[key])
        pos = self.pos
        for env in range(self.n_envs):
            of, nf = self._frames_major(obs_stack[env]), self._frames_major(next_stack[env])
            ow = of.reshape(self.stack_len, -1).view(word)
            nw = nf.reshape(self.stack_len, -1).view(word)
            o_serials = self._store_obs_stack(env, of, ow)
            n_serials = self._store_next_stack(nf, nw, ow, o_serials)
            self.obs_frames[pos, env] = o_serials
            self.next_obs_frames[pos, env] = n_serials
            self._prev_next[env] = nw
            self._prev_next_serials[env] = n_serials
            self._has_prev[env] = True
        rest_obs = {k: v for k, v in obs.items() if k != key}
        rest_next = {k: v for k, v in next_obs.items() if k != key}
        super().add(rest_obs, rest_next, action, reward, done, infos)

    def reset(self) -> None:
        """Empty the buffer (the frame ring is reused; old serials can no longer be sampled)."""
        super().reset()
        self._has_prev[:] = False

    # ------------------------------------------------------------------ sampling
    def valid_mask(self, batch_inds: np.ndarray, env_inds: np.ndarray) -> np.ndarray:
        """True where transition ``(batch_inds, env_inds)`` still has all its frames."""
        ser = np.concatenate([self.obs_frames[batch_inds, env_inds],
                              self.next_obs_frames[batch_inds, env_inds]], axis=1)
        return np.all((ser >= 0) & (self.frame_serial[ser % self.frame_capacity] == ser), axis=1)

    def _valid_indices(self, batch_inds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Env indices as SB3 draws them; invalid pairs are redrawn (extra draws only then)."""
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        batch_inds = np.array(batch_inds, copy=True)
        upper = self.buffer_size if self.full else self.pos
        for _ in range(_RESAMPLE_ROUNDS):
            bad = np.flatnonzero(~self.valid_mask(batch_inds, env_inds))
            if bad.size == 0:
                return batch_inds, env_inds
            batch_inds[bad] = np.random.randint(0, upper, size=bad.size)
            env_inds[bad] = np.random.randint(0, self.n_envs, size=bad.size)
        bad = np.flatnonzero(~self.valid_mask(batch_inds, env_inds))
        if bad.size:
            rows, envs = np.meshgrid(np.arange(upper), np.arange(self.n_envs), indexing="ij")
            rows, envs = rows.ravel(), envs.ravel()
            ok = np.flatnonzero(self.valid_mask(rows, envs))
            if ok.size == 0:
                raise RuntimeError("no stored transition has all its frames in the ring; raise "
                                   f"frame_capacity (now {self.frame_capacity})")
            pick = ok[np.random.randint(0, ok.size, size=bad.size)]
            batch_inds[bad], env_inds[bad] = rows[pick], envs[pick]
        return batch_inds, env_inds

    def gather_stacks(self, serials: np.ndarray) -> np.ndarray:
        """Rebuild ``(n, *stack_shape)`` stacks from an ``(n, T)`` array of frame serials."""
        n, a, T = len(serials), self.stack_axis, self.stack_len
        slots = (serials % self.frame_capacity).reshape(n, *([1] * a), T)
        # the advanced indices (frame slot, then the leading frame axes) are adjacent, so the
        # result is laid out (n, leading axes, T, trailing axes) in a single gather
        lead = tuple(np.arange(d).reshape([1] * (k + 1) + [d] + [1] * (a - k))
                     for k, d in enumerate(self.stack_shape[:a]))
        return self.frames[(slots, *lead)]

    def _get_samples(  # type: ignore[override]
        self,
        batch_inds: np.ndarray,
        env: VecNormalize | None = None,
    ) -> DictReplayBufferSamples:
        batch_inds, env_inds = self._valid_indices(batch_inds)
        obs, next_obs = {}, {}
        for k in self.observation_space.spaces:
            if k == self.frame_key:
                obs[k] = self.gather_stacks(self.obs_frames[batch_inds, env_inds])
                next_obs[k] = self.gather_stacks(self.next_obs_frames[batch_inds, env_inds])
            else:
                obs[k] = self.observations[k][batch_inds, env_inds]
                next_obs[k] = self.next_observations[k][batch_inds, env_inds]
        obs_, next_obs_ = self._normalize_obs(obs, env), self._normalize_obs(next_obs, env)
        assert isinstance(obs_, dict) and isinstance(next_obs_, dict)
        dones = self.dones[batch_inds, env_inds] * (1 - self.timeouts[batch_inds, env_inds])
        rewards = self._normalize_reward(self.rewards[batch_inds, env_inds].reshape(-1, 1), env)
        return DictReplayBufferSamples(
            observations=self._tensors(obs_),
            actions=self.to_torch(self.actions[batch_inds, env_inds]),
            next_observations=self._tensors(next_obs_),
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=self.to_torch(rewards),
        )

    def _tensors(self, obs: dict[str, np.ndarray]) -> dict[str, th.Tensor]:
        # the rebuilt stacks are fresh arrays: hand them to torch without a second copy
        return {k: self.to_torch(v, copy=k != self.frame_key) for k, v in obs.items()}

    # ------------------------------------------------------------------ accounting
    def memory_bytes(self) -> int:
        """Total allocated bytes: frame ring, tables, env state and the parent's arrays."""
        return buffer_nbytes(self)

    def bytes_per_transition(self) -> float:
        """:meth:`memory_bytes` divided by the transition capacity (``buffer_size * n_envs``)."""
        return self.memory_bytes() / (self.buffer_size * self.n_envs)
