"""An episode depends on its seed, its rank and its actions only, never on what ran before.

The vertex-conflict leak fixed in f7365ad carried blocked cells from one episode into the next;
the sequential random stream before b6f03c4 made an episode depend on how many draws the earlier
ones made. Here episodes run first on a fresh core and again after other episodes (with
conflicts, sway and sudden obstacles) and are compared step for step, in every view: the core,
the PettingZoo env, the TorchRL env with partial resets and the BenchMARL task. ``reset()``
must leave a used core equal to a fresh one, array for array, and a get_state() snapshot must
continue like the original. And for one seed, two policies face the same requests and
sudden obstacles (paired comparisons).
"""

from __future__ import annotations

import numpy as np
import pettingzoo
import pytest
import torch

import embodied_envs
from embodied_envs.deck import DeckCore, DeckSwarmTorchEnv, HeuristicPolicy
from embodied_envs.deck.core import NUM_ACTIONS, ST_COLL_AGENT
from embodied_envs.deck.torchrl_env import GROUP
from embodied_envs.integrations.benchmarl import DeckSwarmTask

from .helpers import masked_random_actions

#: Short request windows: a 40-step episode issues, delivers and times out several requests.
REQUESTS = {"request_window": (5, 15), "request_lead": (0, 3), "request_rate": 0.2}
#: 12 robots on the small deck: random moves conflict every few steps.
CROWD = {"num_agents": 12, "layout": "small", "max_cycles": 40, **REQUESTS}


# ---------------------------------------------------------------------------- recording
def run_core_episode(core: DeckCore, policy) -> dict:
    """Step every deck of ``core`` to the end of its episode; the whole trajectory."""
    traj = {"pos": [], "rewards": [], "events": [], "state": [core.state()]}
    while not core.truncated.all():
        core.step(policy())
        traj["pos"].append(core.pos.copy())
        traj["rewards"].append(core.rewards.copy())
        traj["events"].append(core.events.copy())
        traj["state"].append(core.state())
    out = {k: np.stack(v) for k, v in traj.items()}
    out["metrics"] = core.episode_metrics()
    return out


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key == "metrics":
            assert a[key].keys() == b[key].keys()
            for name in a[key]:
                np.testing.assert_array_equal(a[key][name], b[key][name], err_msg=name)
        else:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def dirty(core: DeckCore, rng: np.random.Generator, episodes: int) -> None:
    """Run ``episodes`` episodes of random unmasked actions (conflicts, collisions, errors),
    alternating reseeded and unseeded resets, the last one cut off half way."""
    conflicts = 0
    for e in range(episodes):
        core.reset(seed=int(rng.integers(1000, 2000)) if e % 2 else None)
        steps = core.cfg.max_cycles if e < episodes - 1 else core.cfg.max_cycles // 2
        for _ in range(steps):
            core.step(rng.integers(1, 5, (core.num_envs, core.num_agents)))
        conflicts += int(core.episode_metrics()["collision_events_agent"].sum())
    assert conflicts > 0, "the earlier episodes should have had conflicts"


# ---------------------------------------------------------------------------- the core
@pytest.mark.parametrize("disturbance", ["none", "sway", "obstacles"])
def test_core_episode_is_the_same_on_a_fresh_and_on_a_used_core(disturbance):
    kw = {**CROWD, "disturbance": disturbance, "obstacle_rate": 0.3, "sway_amplitude_deg": 10.0}
    fresh = DeckCore(num_envs=3, **kw)
    fresh.reset(seed=11)
    first = run_core_episode(fresh, HeuristicPolicy(fresh, seed=5))
    used = DeckCore(num_envs=3, **kw)
    dirty(used, np.random.default_rng(0), episodes=3)
    used.reset(seed=11)
    again = run_core_episode(used, HeuristicPolicy(used, seed=5))
    assert_same(first, again)
    assert first["metrics"]["requests_delivered"].sum() > 0  # the policy did work
    assert first["metrics"]["collisions_agent"].sum() > 0  # ... among conflicts


def test_core_episode_e_of_a_seed_does_not_depend_on_the_earlier_episodes():
    """Unseeded resets start the next episode of the seed: its draws, hence its trajectory
    under one policy, are the same whatever the earlier episodes did."""
    runs = []
    for earlier in ("wait", "random", "heuristic"):
        core = DeckCore(num_envs=3, **CROWD, disturbance="obstacles", obstacle_rate=0.3)
        core.reset(seed=4)
        rng = np.random.default_rng(1)
        policies = {
            "wait": lambda: np.zeros((3, 12), np.int64),
            "random": lambda: rng.integers(0, NUM_ACTIONS, (3, 12)),  # noqa: B023
        }
        for e in range(2):
            run_core_episode(core, policies.get(earlier) or HeuristicPolicy(core, seed=e))
            core.reset()
        runs.append(run_core_episode(core, HeuristicPolicy(core, seed=9)))  # episode 2
    assert_same(runs[0], runs[1])
    assert_same(runs[0], runs[2])
    # and episode 2 is not episode 0 replayed
    core = DeckCore(num_envs=3, **CROWD, disturbance="obstacles", obstacle_rate=0.3)
    core.reset(seed=4)
    assert not np.array_equal(run_core_episode(core, HeuristicPolicy(core, seed=9))["pos"],
                              runs[0]["pos"])  # fmt: skip


# ---------------------------------------------------------------------------- PettingZoo
def run_pz_episode(env, seed: int | None, policy_seed: int) -> dict:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(policy_seed)
    traj = {"state": [env.state()], "rewards": [], "view": []}
    infos = {}
    while env.agents:
        mask = np.stack([obs[a]["action_mask"] for a in env.agents])
        acts = masked_random_actions(mask, rng)
        mask_pref = mask[:, 5:7].astype(bool).any(-1)  # load / unload when the mask allows it
        acts[mask_pref] = 5 + mask[mask_pref, 6].astype(np.int64)
        obs, rew, _, _, infos = env.step(dict(zip(env.agents, acts.tolist())))
        traj["state"].append(env.state())
        traj["rewards"].append(list(rew.values()))
        traj["view"].append(np.stack([obs[a]["observation"]["view"] for a in obs]))
    out = {k: np.asarray(v) for k, v in traj.items()}
    out["metrics"] = {k: np.asarray(v) for k, v in infos["robot_0"]["episode"].items()}
    return out


@pytest.mark.parametrize("disturbance", ["sway", "obstacles"])
def test_pettingzoo_episode_is_the_same_after_other_episodes(disturbance):
    kw = {**CROWD, "disturbance": disturbance, "obstacle_rate": 0.3}

    def make():
        return pettingzoo.make("parallel", embodied_envs.DECK_ENV_ID, **kw)

    first = run_pz_episode(make(), seed=21, policy_seed=3)
    env = make()
    rng = np.random.default_rng(0)
    for e in range(3):  # other episodes with unmasked random actions, reseeded or not
        env.reset(seed=100 + e if e % 2 else None)
        for _ in range(kw["max_cycles"] - 5 * e):
            env.step({a: int(rng.integers(1, 5)) for a in env.possible_agents})
    assert env.core.stats[0, ST_COLL_AGENT] > 0  # collisions happened
    again = run_pz_episode(env, seed=21, policy_seed=3)
    assert_same(first, again)
    # episode 1 of the seed (an unseeded reset) is the same after a different episode 0
    a, b = make(), make()
    run_pz_episode(a, seed=21, policy_seed=3)
    run_pz_episode(b, seed=21, policy_seed=4)
    assert_same(run_pz_episode(a, seed=None, policy_seed=5), run_pz_episode(b, None, 5))
    assert first["metrics"]["collisions"] > 0 and first["metrics"]["requests_issued"] > 0


# ---------------------------------------------------------------------------- TorchRL
class DeckEpisodePolicy:
    """A policy over the action mask whose randomness is seeded by (seed, deck, episode):
    deck b's actions in its episode e depend on that episode's observations only."""

    def __init__(self, seed: int, num_decks: int) -> None:
        self.seed = seed
        self.episode = [-1] * num_decks
        self.rngs: list[np.random.Generator | None] = [None] * num_decks
        for b in range(num_decks):
            self.start(b)

    def start(self, b: int) -> None:
        self.episode[b] += 1
        self.rngs[b] = np.random.default_rng([self.seed, b, self.episode[b]])

    def __call__(self, mask: np.ndarray) -> np.ndarray:
        acts = np.stack([masked_random_actions(mask[b], self.rngs[b]) for b in range(len(mask))])
        prefer = mask[..., 5:7].any(-1)
        acts[prefer] = 5 + mask[..., 6][prefer].astype(np.int64)
        return acts


def run_torchrl(env, steps: int, forced: dict[int, set[int]]) -> list[list[list]]:
    """Step ``env``; deck ``b`` is also reset at the steps ``forced[b]``. Returns per deck the
    list of its episodes, each a list of (state, reward, metrics-at-done) per step."""
    b_total = env.num_envs
    policy = DeckEpisodePolicy(seed=0, num_decks=b_total)
    episodes = [[[]] for _ in range(b_total)]
    td = env.reset()
    for t in range(steps):
        acts = policy(td[GROUP, "action_mask"].numpy())
        td = env.step(td.set((GROUP, "action"), torch.from_numpy(acts)))
        nxt = td["next"]
        done = nxt["done"].reshape(-1).numpy()
        redo = done.copy()
        for b in range(b_total):
            metrics = {k: float(v[b]) for k, v in nxt["episode"].items()} if done[b] else None
            record = (nxt["state"][b].numpy().copy(), nxt[GROUP, "reward"][b].numpy().copy(),
                      metrics)  # fmt: skip
            episodes[b][-1].append(record)
            if t + 1 in forced.get(b, ()):
                redo[b] = True
        td = nxt
        if redo.any():
            td = env.reset(td.set("_reset", torch.from_numpy(redo).unsqueeze(-1)))
            for b in np.flatnonzero(redo):
                policy.start(int(b))
                episodes[b].append([])
    return episodes


def same_steps(a: list, b: list) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) and x[2] == y[2]
        for x, y in zip(a, b)
    )


def test_torchrl_deck_episodes_do_not_depend_on_the_other_decks_resets():
    kw = {"num_agents": 16, "layout": "small", "max_cycles": 30, "disturbance": "obstacles",
          "obstacle_rate": 0.3, **REQUESTS}  # fmt: skip
    steps = 75
    forced = {0: {7, 44}, 2: {3, 5, 50}}  # decks 0 and 2 are also reset mid-episode
    plain = run_torchrl(DeckSwarmTorchEnv(num_envs=3, seed=3, **kw), steps, {})
    mixed = run_torchrl(DeckSwarmTorchEnv(num_envs=3, seed=3, **kw), steps, forced)
    # deck 1 never reset early: all its episodes are the same whatever decks 0 and 2 did
    assert len(plain[1]) == 3 and same_steps(plain[1][0], mixed[1][0])
    assert all(same_steps(p, m) for p, m in zip(plain[1], mixed[1]))
    # a deck's episode e is the same whenever it starts: deck 0's episode 1 began at step 7
    # instead of 30, and ran to its end at step 37
    assert len(mixed[0][1]) == 30 and same_steps(mixed[0][1], plain[0][1])
    assert same_steps(mixed[0][0], plain[0][0][:7])  # episode 0 until it was cut off
    assert same_steps(mixed[0][2], plain[0][2][:7])  # episode 2: steps 37-44 against 60-67
    assert len(mixed[2][2]) == 30 and same_steps(mixed[2][2][:15], plain[2][2])
    # a fresh env with the same seed replays deck 1's first episode
    fresh = run_torchrl(DeckSwarmTorchEnv(num_envs=3, seed=3, **kw), 30, {})
    assert same_steps(fresh[1][0], mixed[1][0])
    # the episodes are not trivially equal: episodes 0 and 1 of a deck differ
    assert not same_steps(plain[1][0], plain[1][1])
    ends = [rec[2] for ep in plain[1] for rec in ep if rec[2] is not None]
    assert len(ends) == 2 and all(m["collisions_agent"] > 0 for m in ends)  # with conflicts


# ---------------------------------------------------------------------------- BenchMARL
def test_benchmarl_task_env_episodes_do_not_depend_on_earlier_ones():
    config = {"num_agents": 12, "layout": "small", "max_cycles": 30, **REQUESTS}
    task = DeckSwarmTask.SMALL.get_task(config=config)
    make = task.get_env_fun(num_envs=2, continuous_actions=False, seed=5, device="cpu")
    runs = []
    for forced in ({}, {0: {4, 9}, 1: {17}}):
        episodes = run_torchrl(make(), 60, forced)
        runs.append(episodes)
    plain, mixed = runs
    # deck 1's second episode is the same whether it started at step 17 or 30, and so are the
    # first steps of deck 0's episodes cut off by resets at steps 4 and 9
    assert len(mixed[1][1]) == 30 and same_steps(plain[1][1], mixed[1][1])
    assert same_steps(plain[0][0][:4], mixed[0][0])
    assert same_steps(plain[0][1][:5], mixed[0][1])
    ends = [rec[2] for rec in plain[1][0] + plain[1][1] if rec[2] is not None]
    assert len(ends) == 2 and all(m["collisions_agent"] > 0 for m in ends)
    env = make()  # reseeding after a used episode replays episode 0
    run_torchrl(env, 13, {})
    env.set_seed(5)
    assert same_steps(run_torchrl(env, 30, {})[0][0], plain[0][0])


# ---------------------------------------------------------------------------- reset() and snapshots
def arrays(core: DeckCore) -> dict[str, np.ndarray]:
    return {k: v for k, v in vars(core).items() if isinstance(v, np.ndarray)}


@pytest.mark.parametrize("disturbance", ["sway", "obstacles"])
def test_reset_makes_a_used_core_equal_to_a_fresh_one(disturbance):
    kw = {**CROWD, "disturbance": disturbance, "obstacle_rate": 0.5, "sway_amplitude_deg": 15.0,
          "frame_stack": 3, "shaping": 1.0, "congestion_beta_l": 3}  # fmt: skip
    used = DeckCore(num_envs=3, **kw)
    rng = np.random.default_rng(2)
    dirty(used, rng, episodes=3)
    used.step(rng.integers(0, NUM_ACTIONS, (3, 12)))
    stats = used.episode_metrics()
    assert stats["collision_events_agent"].sum() > 0
    assert used.dyn.any() or stats["slips"].sum() > 0, "the used core met its disturbance"
    used.state()
    used.reset(seed=6)
    fresh = DeckCore(num_envs=3, **kw)
    fresh.reset(seed=6)
    a, b = arrays(used), arrays(fresh)
    assert a.keys() == b.keys() and len(a) > 30
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_array_equal(used.state(), fresh.state())


def test_partial_reset_makes_a_used_deck_equal_to_a_fresh_one():
    kw = {**CROWD, "disturbance": "obstacles", "obstacle_rate": 0.5}
    used, fresh = DeckCore(num_envs=3, **kw), DeckCore(num_envs=3, **kw)
    used.reset(seed=8)
    rng = np.random.default_rng(4)
    for _ in range(35):
        used.step(rng.integers(0, NUM_ACTIONS, (3, 12)))
    used.reset(which=np.array([True, False, True]))
    for _ in range(20):
        used.step(rng.integers(0, NUM_ACTIONS, (3, 12)))
    assert used.episode_metrics()["collisions_agent"].sum() > 0
    used.reset(which=np.array([True, False, False]))  # deck 0: episode 2, deck 2: episode 1
    used.reset(which=np.array([False, False, True]))
    fresh.reset(seed=8)
    fresh.reset(which=np.array([True, False, True]))
    fresh.reset(which=np.array([True, False, True]))
    fresh.reset(which=np.array([False, False, True]))  # deck 2 is one episode further
    used.reset(which=np.array([False, False, True]))
    per_deck = {k: v for k, v in arrays(used).items() if v.shape[:1] == (3,) and k[1:] not in
                ("all", "none")}  # fmt: skip
    assert {"cnt", "occ", "tgt", "pred", "blocked", "scratch", "obst", "dyn"} <= per_deck.keys()
    for name, value in per_deck.items():
        for b in (0, 2):
            np.testing.assert_array_equal(value[b], getattr(fresh, name)[b], err_msg=name)
    np.testing.assert_array_equal(used.state()[[0, 2]], fresh.state()[[0, 2]])


def test_get_state_set_state_continues_exactly():
    kw = {**CROWD, "disturbance": "obstacles", "obstacle_rate": 0.5, "shaping": 1.0}
    core = DeckCore(num_envs=2, **kw)
    core.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(25):
        core.step(rng.integers(0, NUM_ACTIONS, (2, 12)))
    assert core.dyn.any(), "obstacles are on the deck at the snapshot"
    snap = core.get_state()
    future = rng.integers(0, NUM_ACTIONS, (40, 2, 12))

    def replay(c: DeckCore) -> dict:
        out = {"pos": [], "rewards": [], "view": [], "state": [], "mask": []}
        for acts in future:
            if c.truncated.any():  # the next episode of the seed, counted from the snapshot
                c.reset(which=c.truncated)
            c.step(acts)
            for k, v in (("pos", c.pos), ("rewards", c.rewards), ("view", c.view),
                         ("mask", c.action_mask)):  # fmt: skip
                out[k].append(v.copy())
            out["state"].append(c.state())
        out = {k: np.stack(v) for k, v in out.items()}
        out["metrics"] = c.episode_metrics()
        return out

    original = replay(core)
    other = DeckCore(num_envs=2, **kw)  # a used core of the same settings, another seed
    other.reset(seed=99)
    for _ in range(30):
        other.step(rng.integers(0, NUM_ACTIONS, (2, 12)))
    other.set_state(snap)
    assert_same(original, replay(other))
    core.set_state(snap)  # rewinding the original works too, and the snapshot was a copy
    assert_same(original, replay(core))
    with pytest.raises(ValueError, match="lacks"):
        other.set_state({k: v for k, v in snap.items() if k != "obst"})


# ---------------------------------------------------------------------------- paired episodes
def issued_this_step(core: DeckCore, before: dict) -> np.ndarray:
    """``(B, A)`` bool: aircraft that issued a request in the step just taken."""
    changed = np.zeros_like(core.req_active, dtype=bool)
    for name in ("req_amount", "req_open", "req_due"):
        changed |= getattr(core, name) != before[name]
    return core.req_active.astype(bool) & (~before["req_active"].astype(bool) | changed)


def spawned_this_step(core: DeckCore, before_ttl: np.ndarray) -> list:
    """Per deck the (row, col, ttl) of the sudden obstacle that appeared this step, or None."""
    out = []
    for b in range(core.num_envs):
        new = (core.obst[b, :, 2] > 0) & (before_ttl[b] <= 1)
        assert new.sum() <= 1
        out.append(tuple(core.obst[b, np.argmax(new)].tolist()) if new.any() else None)
    return out


def test_two_policies_face_the_same_requests_and_obstacles_for_one_seed():
    """Always-wait robots and heuristic robots on one seed: every aircraft that is free at a
    step issues the same request (amount, t_open, t_due) in both runs, and the same sudden
    obstacle appears on the same cell unless a robot stands on that cell in one of them."""
    kw = {"num_agents": 4, "layout": "small", "max_cycles": 200, "request_rate": 0.1,
          "request_lead": (0, 5), "request_window": (30, 60), "disturbance": "obstacles",
          "obstacle_rate": 0.3, "obstacle_duration": (3, 12)}  # fmt: skip
    wait, heur = DeckCore(num_envs=4, **kw), DeckCore(num_envs=4, **kw)
    wait.reset(seed=17)
    heur.reset(seed=17)
    policy = HeuristicPolicy(heur, seed=0)
    for name in ("req_active", "req_amount", "req_open", "req_due"):  # requests of the reset
        np.testing.assert_array_equal(getattr(wait, name), getattr(heur, name))
    paired = only_one_free = matched_obstacles = 0
    in_sync = [True] * 4
    names = ("req_active", "req_amount", "req_open", "req_due")
    for _ in range(200):
        bw = {k: getattr(wait, k).copy() for k in names}
        bh = {k: getattr(heur, k).copy() for k in names}
        ttl_w, ttl_h = wait.obst[:, :, 2].copy(), heur.obst[:, :, 2].copy()
        wait.step(np.zeros((4, 4), np.int64))
        heur.step(policy())
        iw, ih = issued_this_step(wait, bw), issued_this_step(heur, bh)
        free_w = iw | ~wait.req_active.astype(bool)  # free when the step's arrivals were drawn
        free_h = ih | ~heur.req_active.astype(bool)
        both = free_w & free_h
        np.testing.assert_array_equal(iw[both], ih[both])
        for name in ("req_amount", "req_open", "req_due"):
            x, y = getattr(wait, name), getattr(heur, name)
            np.testing.assert_array_equal(x[iw & ih], y[iw & ih], err_msg=name)
        paired += int((iw & ih).sum())
        only_one_free += int((free_w ^ free_h).sum())
        for b, (sw, sh) in enumerate(zip(spawned_this_step(wait, ttl_w),
                                         spawned_this_step(heur, ttl_h))):  # fmt: skip
            for core, s in ((wait, sw), (heur, sh)):
                if s is not None:  # never under a robot, on a supply or a service point
                    assert core.walkable_floor[s[0], s[1]]
                    assert not (core.pos[b] == s[:2]).all(-1).any()
            if not in_sync[b]:
                continue
            if sw == sh:
                matched_obstacles += sw is not None
                continue
            # they differ only because a robot of one run stood on the other run's cell
            vetoed = (sw is not None and (heur.pos[b] == sw[:2]).all(-1).any()) or (
                sh is not None and (wait.pos[b] == sh[:2]).all(-1).any()
            )
            assert vetoed, f"deck {b}: obstacle {sw} (wait) against {sh} (heuristic)"
            in_sync[b] = False  # from here on the obstacle slots of the two runs differ
    assert heur.episode_metrics()["requests_delivered"].sum() > 5
    assert paired > 10 and only_one_free > 100  # many paired draws, and the runs did differ
    assert matched_obstacles > 20
