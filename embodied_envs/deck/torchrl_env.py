"""Native TorchRL view of the batched deck core: one :class:`~torchrl.envs.EnvBase` for B decks.

:class:`DeckSwarmTorchEnv` wraps :class:`~embodied_envs.deck.core.DeckCore` directly: one env
step is one call into the compiled core for all B decks, then a handful of array copies into
tensors. There is no Python loop over decks or agents.

Keys (``batch_size = (B,)``, N agents, view ``(K, C, h, w)`` with ``K = frame_stack``,
``C = 9`` channels, ``h = w = 2 * view_radius + 1``)::

    ("agents", "observation", "view")     float32 (B, N, K, C, h, w)   local ego-centric view
    ("agents", "observation", "proprio")  float32 (B, N, 16)           load, last move, IMU, ...
    ("agents", "observation_flat")        float32 (B, N, K*C*h*w + 16) only with flat_observation
    ("agents", "action_mask")             bool    (B, N, 8)            valid actions now
    ("agents", "info", "events")          int32   (B, N, 8)            this step's reward events
    ("agents", "info", "congestion")      float32 (B, N)               this step's congestion term
    ("agents", "action")                  int64   (B, N)               Categorical(8), masked
    ("agents", "reward")                  float32 (B, N, 1)
    ("agents", "done" | "terminated" | "truncated")  bool (B, N, 1)
    "done" | "terminated" | "truncated"   bool    (B, 1)
    "state"                               float32 (B, state_dim)       global state (critic)
    ("episode", <metric>)                 float32 (B,)                 running episode metrics

Episodes end only by truncation at ``max_cycles`` (``terminated`` is always False). The
``("episode", ...)`` entries are the running metrics of the current episode; read them where
``("next", "done")`` is True to get the metrics of finished episodes (see
:func:`episode_metrics_at_done`). ``success_rate`` is NaN while an episode has issued no request.

Seeding: ``seed`` (or :meth:`set_seed`) reseeds every deck (deck ``b`` gets the root
``(seed, b)``); later resets, full or partial, start each deck's next episode of that seed (see
:mod:`embodied_envs.deck.rng`), so the same seed and the same actions give the same rollout bit for
bit. Without any seed the first reset draws fresh entropy.

Random actions: :meth:`rand_action` (what ``rollout()`` without a policy and ``rand_step()`` use)
draws each agent's action uniformly over the actions its mask allows, from torch's global
generator. ``rollout(T, break_when_any_done=False)`` without a policy takes a fast path that
returns exactly what TorchRL's loop returns (see :meth:`rollout`).

Example::

    from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv
    env = DeckSwarmTorchEnv(num_envs=32, num_agents=4, seed=0, disturbance="sway")
    td = env.rollout(200)          # random masked actions
    td["next", "agents", "reward"].shape   # (32, 200, 4, 1)
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from tensordict import LazyStackedTensorDict, TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from embodied_envs.deck.core import NUM_ACTIONS, DeckCore
from embodied_envs.deck.observations import NUM_PROPRIO
from embodied_envs.deck.rewards import NUM_EVENTS
from embodied_envs.typechecks import is_int

GROUP = "agents"

#: Episode metrics exposed under the root ``"episode"`` key (float32, one value per deck).
EPISODE_METRICS = (
    "success_rate",
    "requests_issued",
    "requests_delivered",
    "requests_timed_out",
    "collisions_agent",
    "collisions_obstacle",
    "cumulative_reward_mean",
)


class DeckSwarmTorchEnv(EnvBase):
    """B carrier decks with N robots each, as one batched TorchRL environment.

    Args:
        num_envs: number of decks B (the env's ``batch_size`` is ``(B,)``).
        num_agents: robots per deck N (``None``: the deck default, see ``DeckConfig``).
        seed: seed of every deck's random stream; ``None`` draws fresh entropy at the first reset.
        device: device of the returned tensors (the simulation runs on the CPU).
        flat_observation: also emit ``("agents", "observation_flat")``, the view flattened and
            concatenated with the proprioceptive vector, for MLP models (BenchMARL's ``Mlp``).
        structured_observation: emit ``("agents", "observation", "view" | "proprio")``; turn it
            off with ``flat_observation=True`` when only the flat vector is needed (this halves
            what a replay buffer stores; the BenchMARL task does so).
        rollout_buffers: rollout outputs whose memory fast rollouts keep for recycling (see
            :meth:`rollout`); ``0`` turns recycling off.
        **deck_kwargs: deck settings, see :class:`~embodied_envs.deck.config.DeckConfig`
            (``layout``, ``max_cycles``, ``disturbance``, ``congestion``, reward values, ...).

    Raises:
        DeckConfigError: for an unknown deck kwarg or a bad value (it names the kwarg).
        TypeError: for a non-bool ``flat_observation`` / ``structured_observation``.
        ValueError: when both observation kinds are switched off, or for a negative
            ``rollout_buffers``.
    """

    batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        num_agents: int | None = None,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        flat_observation: bool = False,
        structured_observation: bool = True,
        rollout_buffers: int = 2,
        **deck_kwargs: Any,
    ) -> None:
        for name, value in (
            ("flat_observation", flat_observation),
            ("structured_observation", structured_observation),
        ):
            if not isinstance(value, bool):
                raise TypeError(f"{name} must be True or False, got {value!r}")
        if not (flat_observation or structured_observation):
            raise ValueError(
                "flat_observation=False and structured_observation=False leave the agents "
                "without an observation; enable at least one"
            )
        if seed is not None and not is_int(seed, allow_numpy=True):
            raise TypeError(f"seed must be an integer or None, got {seed!r}")
        if not is_int(rollout_buffers) or rollout_buffers < 0:
            raise ValueError(f"rollout_buffers must be an integer >= 0, got {rollout_buffers!r}")
        if num_agents is not None:
            deck_kwargs["num_agents"] = num_agents
        self.core = DeckCore(num_envs, **deck_kwargs)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.flat_observation = flat_observation
        self.structured_observation = structured_observation
        self.num_envs = num_envs
        self.n_agents = self.core.num_agents
        self._started = False
        self._rollout_memory = _RolloutMemory(int(rollout_buffers))
        self._make_specs()
        if seed is not None:
            self.set_seed(int(seed))

    # ------------------------------------------------------------------ specs
    @property
    def group_map(self) -> dict[str, list[str]]:
        """The single agent group: ``{"agents": ["agent_0", ..., "agent_{N-1}"]}``."""
        return {GROUP: [f"agent_{i}" for i in range(self.n_agents)]}

    @property
    def flat_observation_dim(self) -> int:
        """Length of ``("agents", "observation_flat")``: ``K*C*h*w + 16``."""
        return int(np.prod(self.core.view.shape[2:])) + NUM_PROPRIO

    def _make_specs(self) -> None:
        b, n = self.num_envs, self.n_agents
        dev = self.device
        view_shape = self.core.view.shape  # (B, N, K, C, h, w)
        obs = Composite(
            view=Unbounded(shape=view_shape, dtype=torch.float32, device=dev),
            proprio=Unbounded(shape=(b, n, NUM_PROPRIO), dtype=torch.float32, device=dev),
            shape=(b, n),
            device=dev,
        )
        info = Composite(
            events=Unbounded(shape=(b, n, NUM_EVENTS), dtype=torch.int32, device=dev),
            congestion=Unbounded(shape=(b, n), dtype=torch.float32, device=dev),
            shape=(b, n),
            device=dev,
        )
        group = Composite(
            action_mask=Categorical(2, shape=(b, n, NUM_ACTIONS), dtype=torch.bool, device=dev),
            info=info,
            shape=(b, n),
            device=dev,
        )
        if self.structured_observation:
            group["observation"] = obs
        if self.flat_observation:
            group["observation_flat"] = Unbounded(
                shape=(b, n, self.flat_observation_dim), dtype=torch.float32, device=dev
            )
        episode = Composite(
            {
                name: Unbounded(shape=(b,), dtype=torch.float32, device=dev)
                for name in EPISODE_METRICS
            },
            shape=(b,),
            device=dev,
        )
        self.observation_spec = Composite(
            {
                GROUP: group,
                "state": Unbounded(shape=(b, self.core.state_dim), dtype=torch.float32, device=dev),
                "episode": episode,
            },
            shape=(b,),
            device=dev,
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    action=Categorical(NUM_ACTIONS, shape=(b, n), dtype=torch.int64, device=dev),
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    reward=Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev),
                    shape=(b, n),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )

        def flag(shape: tuple[int, ...]) -> Categorical:
            return Categorical(2, shape=shape, dtype=torch.bool, device=dev)

        self.done_spec = Composite(
            {
                "done": flag((b, 1)),
                "terminated": flag((b, 1)),
                "truncated": flag((b, 1)),
                GROUP: Composite(
                    done=flag((b, n, 1)),
                    terminated=flag((b, n, 1)),
                    truncated=flag((b, n, 1)),
                    shape=(b, n),
                    device=dev,
                ),
            },
            shape=(b,),
            device=dev,
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Reseed every deck's stream; the next reset starts from it (no reset happens here)."""
        self.core.seed(seed)

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """Start new episodes on every deck, or only where ``"_reset"`` is True (partial reset).

        A partially reset deck starts its next episode of the seed (no reseeding). The returned
        tensordict describes every deck: the reset ones from their new episode, the others as they
        are.
        """
        which = None
        if tensordict is not None and self._started:
            which = self._reset_mask(tensordict)
        if which is None:
            self.core.reset()
        else:
            if not which.any():
                return self._output(with_step=False)
            self.core.reset(which=which)
        self._started = True
        return self._output(with_step=False)

    def _reset_mask(self, tensordict: TensorDictBase) -> np.ndarray | None:
        """The ``(B,)`` bool mask of decks to reset from ``"_reset"`` entries, or None for all."""
        root = tensordict.get("_reset", None)
        nested = tensordict.get((GROUP, "_reset"), None)
        if root is None and nested is None:
            return None
        mask = torch.zeros(self.num_envs, dtype=torch.bool)
        if root is not None:
            mask |= root.reshape(self.num_envs, -1).any(-1).cpu()
        if nested is not None:
            mask |= nested.reshape(self.num_envs, -1).any(-1).cpu()
        return mask.numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Advance every deck by one step with ``("agents", "action")`` of shape ``(B, N)``.

        Raises:
            KeyError: when the action is missing.
            ValueError: for a wrong shape or an action outside ``[0, 8)`` (from the core).
        """
        if not self._started:
            raise RuntimeError("DeckSwarmTorchEnv.step() called before reset()")
        action = tensordict.get((GROUP, "action"), None)
        if action is None:
            raise KeyError(f"the input tensordict has no ({GROUP!r}, 'action') entry")
        if action.is_floating_point() or action.dtype == torch.bool:
            raise ValueError(
                f"actions must be integer action indices in [0, {NUM_ACTIONS}) of shape "
                f"({self.num_envs}, {self.n_agents}), got dtype {action.dtype}"
            )
        self.core.step(action.detach().cpu().numpy())
        return self._output(with_step=True)

    def _output(self, with_step: bool) -> TensorDictBase:
        """Tensors of the core's current buffers (copied: the core rewrites them in place).

        Every buffer is copied once; what the core hands out fresh (``state()``, dtype
        conversions) is wrapped as it is, and tensors are only cloned where two keys would share
        one (the done flags).
        """
        core, b, n, dev = self.core, self.num_envs, self.n_agents, self.device
        mask = torch.from_numpy(core.action_mask.copy())
        trunc = torch.from_numpy(core.truncated.copy()).reshape(b, 1)  # (B,): costs nothing
        trunc_a = trunc.unsqueeze(1).expand(b, n, 1)
        group = {
            "action_mask": mask,
            "info": TensorDict(
                {
                    "events": torch.from_numpy(core.events.copy()),
                    "congestion": torch.from_numpy(core.congestion.astype(np.float32)),
                },
                batch_size=(b, n),
            ),
            "done": trunc_a.clone(),
            "terminated": torch.zeros((b, n, 1), dtype=torch.bool),
            "truncated": trunc_a.clone(),
        }
        if self.structured_observation:
            view = torch.from_numpy(core.view.copy())
            proprio = torch.from_numpy(core.proprio.copy())
            group["observation"] = TensorDict({"view": view, "proprio": proprio}, batch_size=(b, n))
            if self.flat_observation:
                group["observation_flat"] = torch.cat((view.reshape(b, n, -1), proprio), dim=-1)
        else:  # flat only: one concatenation straight from the core's buffers (a new array)
            flat = np.concatenate((core.view.reshape(b, n, -1), core.proprio), axis=-1)
            group["observation_flat"] = torch.from_numpy(flat)
        if with_step:
            group["reward"] = torch.from_numpy(core.rewards.astype(np.float32)).unsqueeze(-1)
        out = TensorDict(
            {
                GROUP: TensorDict(group, batch_size=(b, n)),
                "state": torch.from_numpy(core.state()),  # state() returns a fresh array
                "episode": TensorDict(self._episode_tensors(), batch_size=(b,)),
                "done": trunc,
                "terminated": torch.zeros((b, 1), dtype=torch.bool),
                "truncated": trunc.clone(),
            },
            batch_size=(b,),
        )
        # the action spec's mask follows the env, so spec.rand() samples valid actions too
        self.full_action_spec[GROUP, "action"].update_mask(mask)
        return out.to(dev) if dev is not None and dev != torch.device("cpu") else out

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """Write uniformly random *valid* actions to ``("agents", "action")``.

        This is what :meth:`rollout` without a policy and :meth:`rand_step` call. Each agent's
        action is uniform over the actions its current mask allows (the mask of the action spec,
        which follows the env), drawn from torch's global generator, so ``torch.manual_seed``
        makes it reproducible. Same distribution as ``Categorical.rand`` with a mask
        (``torch.multinomial`` on the mask), at a fraction of its cost for large batches.

        Args:
            tensordict: where to write the action; ``None`` returns a new tensordict.

        Returns:
            ``tensordict`` (or a new one) with ``("agents", "action")`` set.

        Raises:
            ValueError: when some agent's mask allows no action at all.
        """
        mask = self.full_action_spec[GROUP, "action"].mask
        if mask is None:  # before the first reset: no mask yet, every action allowed
            return super().rand_action(tensordict)
        action = sample_masked_uniform(mask)
        if tensordict is None:
            return TensorDict(
                {GROUP: TensorDict({"action": action}, batch_size=action.shape)},
                batch_size=self.batch_size,
                device=self.device,
            )
        if GROUP in tensordict.keys():
            tensordict.set((GROUP, "action"), action)
        else:  # the group's sub-tensordict gets its (B, N) batch size, as from the spec
            tensordict.set(GROUP, TensorDict({"action": action}, batch_size=action.shape))
        return tensordict

    def rollout(
        self,
        max_steps: int,
        policy: Callable[[TensorDictBase], TensorDictBase] | None = None,
        callback: Callable[..., Any] | None = None,
        **kwargs: Any,
    ) -> TensorDictBase:
        """:meth:`EnvBase.rollout <torchrl.envs.EnvBase.rollout>`, with a fast path.

        ``rollout(T, break_when_any_done=False)`` without a policy (random masked actions, see
        :meth:`rand_action`) runs the same steps as TorchRL's loop (``rand_action``,
        ``step_and_maybe_reset``, ``step`` last) and returns the same ``(B, T)`` tensordict, key
        for key and bit for bit (contiguous tensors, one storage per leaf, the same names and
        batch sizes). It differs in where the data goes: each step is copied into a preallocated
        ``(B, T)`` tensordict, instead of keeping T step tensordicts alive and stacking them at
        the end, and that memory is recycled: once nothing references the output of an earlier
        fast rollout of the same length any more (no tensor, view or ``.numpy()`` array of it is
        alive), a later one writes into its memory instead of faulting in fresh pages, which on
        large batches costs more than the simulation. The env keeps the memory of at most
        ``rollout_buffers`` outputs (the constructor argument; :meth:`release_rollout_memory` or
        :meth:`close` frees it). The output's tensors cannot be resized in place
        (``Tensor.resize_``).

        Any other arguments (a policy, a callback, ``break_when_any_done`` left at TorchRL's
        default ``True``, ``auto_reset=False``, ``out``, ...) go to TorchRL's implementation
        unchanged.
        """
        if policy is None and callback is None and self._fast_rollout_applies(max_steps, kwargs):
            return self._rollout_random_nonstop(int(max_steps))
        return super().rollout(max_steps, policy, callback, **kwargs)

    #: ``rollout`` keyword arguments and the values the fast path serves (it is TorchRL's
    #: non-stopping rollout; every other combination goes to ``EnvBase.rollout``).
    _FAST_ROLLOUT_KWARGS: dict[str, tuple[Any, ...]] = {
        "break_when_any_done": (False,),
        "break_when_all_done": (None, False),
        "auto_reset": (True,),
        "auto_cast_to_device": (False,),
        "return_contiguous": (None, False, True),  # dense either way: every step has the same keys
        "tensordict": (None,),
        "set_truncated": (False,),
        "out": (None,),
        "trust_policy": (False, True),  # no policy to trust
        "storing_device": (None,),
    }

    def _fast_rollout_applies(self, max_steps: Any, kwargs: dict[str, Any]) -> bool:
        if kwargs.get("break_when_any_done", None) is not False:  # TorchRL's default is True
            return False
        if not is_int(max_steps) or max_steps < 1:
            return False
        if self.device is not None and self.device != torch.device("cpu"):
            return False
        allowed = self._FAST_ROLLOUT_KWARGS
        return all(
            key in allowed and any(value is v for v in allowed[key])
            for key, value in kwargs.items()
        )

    def _rollout_random_nonstop(self, max_steps: int) -> TensorDictBase:
        """TorchRL's ``_rollout_nonstop`` with ``rand_action``, into one ``(B, T)`` buffer."""
        lead = (slice(None),) * len(self.batch_size)
        tensordict_ = self.reset()
        out: TensorDictBase | None = None
        keys: set | None = None
        slots: list[tuple[Any, np.ndarray]] = []
        steps: list[TensorDictBase] | None = None  # only if a step's keys ever differ
        for i in range(max_steps):
            tensordict_ = self.rand_action(tensordict_)
            if i == max_steps - 1:
                tensordict = self.step(tensordict_)
            else:
                tensordict, tensordict_ = self.step_and_maybe_reset(tensordict_)
            if steps is not None:
                steps.append(tensordict)
                continue
            if out is None:
                keys = set(tensordict.keys(True, True))
                out = self._rollout_buffer(tensordict, max_steps)
                slots = [(key, out.get(key).numpy()) for key in keys]
            elif set(tensordict.keys(True, True)) != keys:
                # keys changed: fall back to TorchRL's own list-and-stack from here on
                steps = [*out[..., :i].unbind(-1), tensordict]
                continue
            for key, dst in slots:  # numpy copies: no thread-pool round trip per leaf
                dst[(*lead, i)] = tensordict.get(key).numpy()
        if steps is not None:
            out = LazyStackedTensorDict.maybe_dense_stack(steps, len(self.batch_size))
        out.refine_names(..., "time")
        return out

    def _rollout_buffer(self, step: TensorDictBase, max_steps: int) -> TensorDictBase:
        """An uninitialised ``(*batch, T)`` tensordict shaped like ``step``, on recycled memory."""
        template = step.unsqueeze(-1).expand(*self.batch_size, max_steps)
        layout = tuple((key, tuple(x.shape), x.dtype) for key, x in template.items(True, True))
        leaves = self._rollout_memory.take(layout)
        return template.named_apply(lambda key, x: leaves[key], nested_keys=True)

    def release_rollout_memory(self) -> None:
        """Free the memory kept for recycling by fast rollouts (outputs still in use stay valid)."""
        self._rollout_memory.clear()

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close the env (TorchRL's ``close``) and free the memory kept for rollouts."""
        self.release_rollout_memory()
        super().close(raise_if_closed=raise_if_closed)

    def _episode_tensors(self) -> dict[str, torch.Tensor]:
        m = self.core.episode_metrics()
        return {
            name: torch.from_numpy(np.asarray(m[name], dtype=np.float32))
            for name in EPISODE_METRICS
        }

    # ------------------------------------------------------------------ extras
    def render(self, mode: str = "rgb_array", deck: int = 0) -> np.ndarray:
        """An ``(H', W', 3)`` uint8 frame of deck ``deck`` (see :mod:`embodied_envs.deck.render`).

        Raises:
            ValueError: for a mode other than ``"rgb_array"`` or a deck outside ``[0, B)``.
        """
        if mode != "rgb_array":
            raise ValueError(f"render mode {mode!r} is not supported; allowed: 'rgb_array'")
        if not is_int(deck) or not 0 <= deck < self.num_envs:
            raise ValueError(f"deck must be an integer in [0, {self.num_envs}), got {deck!r}")
        from embodied_envs.deck.render import render_deck

        return render_deck(self.core, deck)

    def episode_metrics(self) -> dict[str, np.ndarray]:
        """The core's running per-deck metrics of the current episodes (see ``DeckCore``)."""
        return self.core.episode_metrics()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, num_agents={self.n_agents}, "
            f"layout={self.core.layout.name!r}, max_cycles={self.core.cfg.max_cycles}, "
            f"flat_observation={self.flat_observation}, "
            f"structured_observation={self.structured_observation}, device={self.device})"
        )


#: A rollout output's layout: each leaf's key, shape and dtype.
_Layout = tuple[tuple[Any, tuple[int, ...], torch.dtype], ...]


class _RolloutMemory:
    """Arrays for the outputs of fast rollouts, recycled once nothing uses them any more.

    A *set* holds one numpy array per leaf of a rollout's output (each leaf keeps a storage of
    its own, as in a stacked rollout, so saving or sending one leaf moves only that leaf). Each
    rollout wraps fresh numpy views of a set's arrays in torch tensors; a tensor's storage holds
    its numpy view alive for exactly as long as that tensor, any view of it or any ``.numpy()``
    array of it lives. Weak references to the views tell when all of them are gone and the set
    can be written again.

    Args:
        max_sets: sets kept at most; when all are in use a rollout gets unrecycled memory.
    """

    def __init__(self, max_sets: int) -> None:
        self.max_sets = max_sets
        self._sets: list[dict[str, Any]] = []  # {"layout", "arrays", "refs"}

    @staticmethod
    def _free(entry: dict[str, Any]) -> bool:
        return all(ref() is None for ref in entry["refs"])

    def take(self, layout: _Layout) -> dict[Any, torch.Tensor]:
        """Uninitialised tensors ``{key: tensor}`` of ``layout``, recycled if a set is free."""
        free = [e for e in self._sets if self._free(e)]
        entry = next((e for e in free if e["layout"] == layout), None)
        if entry is None:
            if len(self._sets) >= self.max_sets and free:
                self._sets.remove(free[0])  # another layout: make room for this one
            if len(self._sets) >= self.max_sets:  # all in use, or recycling off
                return {key: torch.empty(shape, dtype=dtype) for key, shape, dtype in layout}
            # torch's allocator, not numpy's: numpy asks for transparent huge pages, and the
            # kernel may stall compacting memory to fault them in
            arrays = [torch.empty(shape, dtype=dtype).numpy() for _, shape, dtype in layout]
            entry = {"layout": layout, "arrays": arrays, "refs": []}
            self._sets.append(entry)
        views = [a.view() for a in entry["arrays"]]  # new objects: they live as long as the output
        entry["refs"] = [weakref.ref(v) for v in views]
        return {key: torch.from_numpy(v) for (key, _, _), v in zip(layout, views)}

    def clear(self) -> None:
        """Forget every set (outputs still in use keep their arrays until they are gone)."""
        self._sets.clear()

    def __deepcopy__(self, memo: dict) -> _RolloutMemory:
        return _RolloutMemory(self.max_sets)

    def __getstate__(self) -> dict[str, Any]:
        return {"max_sets": self.max_sets}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["max_sets"])


#: Draws in ``[0, L)`` with ``L = lcm(1, ..., NUM_ACTIONS)``: ``r % k`` is exactly uniform on
#: ``[0, k)`` for every possible count ``k`` of valid actions.
_LCM_COUNTS = math.lcm(*range(1, NUM_ACTIONS + 1))


def _mask_tables() -> tuple[np.ndarray, np.ndarray]:
    """For each 8-bit mask code: its number of set bits, and the index of its j-th set bit."""
    count = np.zeros(256, np.int64)
    nth = np.zeros((256, NUM_ACTIONS), np.int64)
    for code in range(256):
        bits = [i for i in range(NUM_ACTIONS) if code >> i & 1]
        count[code] = len(bits)
        if bits:
            nth[code] = [bits[j % len(bits)] for j in range(NUM_ACTIONS)]
    return count, nth


_MASK_COUNT, _MASK_NTH = _mask_tables() if NUM_ACTIONS == 8 else (None, None)


def sample_masked_uniform(
    mask: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """One index per row of ``mask``, uniform over the row's True entries (exactly).

    One ``torch.randint`` draw per row, ``r`` in ``[0, lcm(1..8)) = [0, 840)``; the row's action is
    its ``(r mod k)``-th allowed action, ``k`` the number allowed (k divides 840, so every allowed
    action has probability exactly 1/k). On the CPU the rows are looked up in tables by their
    8-bit code, a few microseconds per thousand rows (``torch.multinomial`` on the mask, what
    ``Categorical.rand`` does, costs milliseconds).

    Args:
        mask: bool ``(..., NUM_ACTIONS)``.
        generator: torch generator; ``None`` uses the global one (``torch.manual_seed``).

    Returns:
        int64 ``(...)`` indices ``i`` with ``mask[..., i]`` True, on ``mask``'s device.

    Raises:
        ValueError: for a mask that is not bool ``(..., NUM_ACTIONS)``, or when a row of ``mask``
            has no True entry.
    """
    if mask.shape[-1] != NUM_ACTIONS or mask.dtype != torch.bool:
        raise ValueError(
            f"mask must be bool (..., {NUM_ACTIONS}), got {mask.dtype} {tuple(mask.shape)}"
        )
    r = torch.randint(
        0, _LCM_COUNTS, mask.shape[:-1], device=mask.device, dtype=torch.int64, generator=generator
    )
    if mask.device.type == "cpu" and _MASK_COUNT is not None:
        return _nth_allowed_table(mask, r)
    return _nth_allowed_torch(mask, r)


def _nth_allowed_table(mask: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """The ``(r mod k)``-th True entry of each row (CPU, 8 actions): by table lookup."""
    code = np.packbits(mask.numpy(), axis=-1, bitorder="little")[..., 0]
    count = _MASK_COUNT[code]
    if not count.all():
        raise ValueError("an agent's action mask allows no action; cannot sample a valid one")
    return torch.from_numpy(_MASK_NTH[code, r.numpy() % count])


def _nth_allowed_torch(mask: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """The ``(r mod k)``-th True entry of each row, with torch ops (any device)."""
    counts = mask.sum(-1)
    if not bool(counts.all()):
        raise ValueError("an agent's action mask allows no action; cannot sample a valid one")
    nth = (r % counts).unsqueeze(-1)
    return (mask.cumsum(-1) <= nth).sum(-1)


def episode_metrics_at_done(rollout: TensorDictBase) -> dict[str, float]:
    """Mean of each ``("next", "episode", metric)`` over the steps where an episode ended.

    Args:
        rollout: a rollout / collector batch of :class:`DeckSwarmTorchEnv` (any batch shape).

    Returns:
        ``{metric: mean over finished episodes}`` (NaN-aware); empty when no episode ended.
    """
    nxt = rollout.get("next")
    if "episode" not in nxt.keys():
        return {}
    done = nxt.get("done").reshape(-1)
    if not bool(done.any()):
        return {}
    out = {}
    for name, value in nxt.get("episode").items():
        v = value.reshape(-1)[done].to(torch.float64)
        out[name] = float(torch.nanmean(v)) if bool((~torch.isnan(v)).any()) else float("nan")
    return out
