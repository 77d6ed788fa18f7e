"""EDPF-BDR training on the batched TorchRL deck env: collect, estimate advantages, update.

One iteration: ``rollout_len`` steps of all ``num_envs`` decks under π_final (λ frozen for the
iteration), GAE for the team (V_shared on the global state) and for every agent (V_indep),
``n_epochs`` passes of shuffled minibatches through :class:`EDPFLoss`, the EMA of the diversity
updated after every minibatch, then λ recomputed. Logs go to TensorBoard and ``progress.csv``;
checkpoints hold everything needed to resume bit for bit (networks, optimiser, regulator, the
env's full state, the carried observation and every RNG).
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.objectives.value.functional import generalized_advantage_estimate

from embodied_algos.edpf_bdr.config import ConfigError, EDPFConfig
from embodied_algos.edpf_bdr.diversity import DiversityRegulator, pairwise_exact_w2
from embodied_algos.edpf_bdr.fusion import entropy, fuse, log_prob, masked_probs
from embodied_algos.edpf_bdr.loss import EDPFLoss
from embodied_algos.edpf_bdr.networks import CentralCritic, IndividualPolicies, SharedActor
from embodied_envs.deck.core import NUM_ACTIONS, SIGNAL, WAIT
from embodied_envs.deck.observations import NUM_CHANNELS, NUM_PROPRIO
from embodied_envs.deck.torchrl_env import DeckSwarmTorchEnv

GROUP = "agents"
CHECKPOINT = "checkpoint.pt"
LOG_KEYS = ("success_rate", "reward", "collisions", "D_current", "lambda")
#: what every checkpoint written by :meth:`EDPFTrainer.save` holds (see ``state_dict``)
CHECKPOINT_KEYS = ("agent", "optim", "regulator", "iteration", "frames", "core", "carry", "gen", "torch_rng",
                   "cfg", "seed", "n_agents", "view_shape", "state_dim")  # fmt: skip


class CheckpointError(ConfigError):
    """A checkpoint file that cannot be read, or that is not one of this trainer's."""


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """``torch.load`` an EDPF-BDR checkpoint, with a clear error for a corrupt or foreign file."""
    try:
        ckpt = torch.load(path, weights_only=False)
    except Exception as err:  # torch raises pickle, zip and value errors for a damaged file
        raise CheckpointError(f"{path} is not a readable checkpoint ({type(err).__name__}: {err})") from err
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(ckpt, dict) or k not in ckpt]
    if missing:
        raise CheckpointError(f"{path} is not an EDPF-BDR checkpoint (missing {', '.join(map(repr, missing))})")
    return ckpt


def explained_variance(value: torch.Tensor, target: torch.Tensor) -> float:
    """``1 − Var(target − value) / Var(target)`` (SB3's definition): 1 is a perfect critic, 0 no
    better than a constant, negative worse; NaN when the targets do not vary."""
    var = float(target.var())
    return math.nan if var == 0.0 else 1.0 - float((target - value).var()) / var


def idle_share(probs: torch.Tensor) -> float:
    """Share of states whose most likely action is wait or signal (neither moves nor transfers)."""
    best = probs.argmax(-1)
    return float(((best == WAIT) | (best == SIGNAL)).float().mean())


def finished_episode_means(batch: TensorDict) -> dict[str, float]:
    """Mean success rate, reward and collisions of the episodes that ended in ``batch``."""
    done = batch["done"]
    out = {}
    for name, key in (("success_rate", "success_rate"), ("reward", "ep_reward"), ("collisions", "collisions")):
        out[name] = float(torch.nanmean(batch[key][done]).item()) if done.any() else math.nan
    return out


class ValueNorm:
    """Running mean and standard deviation of a critic's return targets (MAPPO's value normalisation).

    The critic learns ``(G − μ) / σ``; its outputs are mapped back with :meth:`denormalize` before
    GAE. Without it a value head starts at 0 against per-robot returns near −10 (the step cost
    over an episode) with a spread of ~1: the squared error is all offset, the head spends
    thousands of updates on the mean and explains none of the variance (measured: explained
    variance 0.005 on the individual critic after 160k frames, where a plain MLP on the same
    observations reaches 0.27). The statistics are debiased exponential moving averages updated
    once per iteration with that iteration's returns (Yu et al., "The Surprising Effectiveness of
    PPO in Cooperative Multi-Agent Games", 2022, §A: value normalisation).
    """

    def __init__(self, beta: float = 0.9, eps: float = 1e-5) -> None:
        self.beta, self.eps = float(beta), float(eps)
        self.mean = self.mean_sq = self.weight = 0.0

    @property
    def stats(self) -> tuple[float, float]:
        """The debiased mean and standard deviation (0, 1 before the first update)."""
        if self.weight == 0.0:
            return 0.0, 1.0
        mean, mean_sq = self.mean / self.weight, self.mean_sq / self.weight
        return mean, max(mean_sq - mean * mean, self.eps) ** 0.5

    def update(self, returns: torch.Tensor) -> None:
        b = self.beta
        self.mean = b * self.mean + (1 - b) * float(returns.mean())
        self.mean_sq = b * self.mean_sq + (1 - b) * float((returns.double() ** 2).mean())
        self.weight = b * self.weight + (1 - b)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats
        return (x - mean) / std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats
        return x * std + mean

    def state_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "mean_sq": self.mean_sq, "weight": self.weight}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.mean, self.mean_sq, self.weight = state["mean"], state["mean_sq"], state["weight"]


class EDPFAgent(torch.nn.Module):
    """The three networks and λ: what acts, what is saved, what is exported."""

    def __init__(self, cfg: EDPFConfig, n_agents: int, view_shape: tuple[int, int, int, int],
                 state_dim: int) -> None:  # fmt: skip
        super().__init__()
        self.view_shape = tuple(view_shape)
        self.shared = SharedActor(view_shape, NUM_PROPRIO, NUM_ACTIONS, hidden=cfg.shared_hidden)
        self.critic = CentralCritic(state_dim, hidden=cfg.critic_hidden,
                                    n_values=n_agents if cfg.shared_reward == "agent" else 1)  # fmt: skip
        self.indep = IndividualPolicies(
            n_agents, view_shape, NUM_PROPRIO, NUM_ACTIONS, conv_hidden=cfg.conv_hidden,
            feature_dim=cfg.feature_dim, lstm_hidden=cfg.lstm_hidden,
        )  # fmt: skip

    @torch.no_grad()
    def act(self, view, proprio, mask, lam: float, greedy: bool = False, generator=None):
        """Sample from π_final for ``(B, N, ...)`` observations.

        Returns the action, its log-probability, the probabilities and the individual values
        V_indep (the trainer keeps them so GAE needs no second pass over the rollout).
        """
        s_logits = self.shared(view, proprio)
        i_logits, v_ind = self.indep(view, proprio)
        probs = fuse(s_logits, i_logits, lam, mask)
        if greedy:
            action = probs.argmax(-1)
        else:
            flat = probs.reshape(-1, probs.shape[-1])
            action = torch.multinomial(flat, 1, generator=generator).reshape(probs.shape[:-1])
        return action, log_prob(probs, action), probs, v_ind

    def policy(self, lam: float, greedy: bool = False, generator: torch.Generator | None = None):
        """π_final at ``lam`` as a deck policy (tensordict of ``B`` decks -> ``(B, N)`` actions)."""

        def act(td: TensorDict) -> torch.Tensor:
            obs = td[GROUP]
            return self.act(obs["observation", "view"], obs["observation", "proprio"], obs["action_mask"], lam,
                            greedy=greedy, generator=generator)[0]  # fmt: skip

        return act


class EDPFTrainer:
    """Train EDPF-BDR on ``embodied_envs/DeckSwarm-v0``.

    Args:
        cfg: hyperparameters (see :class:`EDPFConfig`).
        seed: seeds the env's decks, torch and the minibatch shuffles.
        log_dir: run folder: ``config.json``, ``progress.csv``, TensorBoard events, checkpoints.
    """

    def __init__(self, cfg: EDPFConfig, seed: int = 0, log_dir: str | Path = "logs/edpf_bdr",
                 progress: bool = True, tensorboard: bool = True) -> None:  # fmt: skip
        cfg.validate()
        self.cfg, self.seed, self.progress = cfg, int(seed), progress
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if cfg.torch_threads is not None:
            torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(self.seed)
        # the config's frame_stack (validate() refused an env kwarg that disagrees with it)
        env_kwargs = {**cfg.env_kwargs, "frame_stack": cfg.frame_stack}
        self.env = DeckSwarmTorchEnv(num_envs=cfg.num_envs, seed=self.seed, **env_kwargs)
        core = self.env.core
        self.n_agents = core.num_agents
        side = 2 * core.cfg.view_radius + 1
        self.view_shape = (cfg.frame_stack, NUM_CHANNELS, side, side)
        self.agent = EDPFAgent(cfg, self.n_agents, self.view_shape, core.state_dim)
        self.regulator = DiversityRegulator(cfg.D_target, cfg.tau, cfg.eps, cfg.diversity_control)
        self.loss = EDPFLoss(self.agent.shared, self.agent.critic, self.agent.indep, self.regulator, cfg)
        self.optim = torch.optim.Adam(self.agent.parameters(), lr=cfg.learning_rate)
        self.gen = torch.Generator().manual_seed(self.seed + 1)
        # one normaliser per critic; with value_norm off they stay at (0, 1), the identity
        self.value_norms = {"shared": ValueNorm(), "indep": ValueNorm()}
        self.iteration = 0
        self.frames = 0
        self._elapsed_before = 0.0  # training seconds of the run before a resume (progress.csv's time_s)
        self._carry = None
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.log_dir / "tb"))
        (self.log_dir / "config.json").write_text(
            json.dumps({"algo": "edpf_bdr", "seed": seed, **asdict(cfg)}, indent=2, default=str)
        )

    # ------------------------------------------------------------------ λ
    @property
    def lam(self) -> float:
        """λ for the next rollout, capped at ``lambda_max``."""
        return min(self.regulator.lam, self.cfg.lambda_max)

    # ------------------------------------------------------------------ collection
    def collect(self) -> TensorDict:
        """``rollout_len`` steps of every deck; returns a ``(B, T)`` tensordict of samples."""
        env, cfg, lam = self.env, self.cfg, self.lam
        td = self._carry if self._carry is not None else env.reset()
        steps = []
        for _ in range(cfg.rollout_len):
            obs = td[GROUP]
            view, proprio, mask = obs["observation", "view"], obs["observation", "proprio"], obs["action_mask"]
            action, logp, _, v_ind = self.agent.act(view, proprio, mask, lam, generator=self.gen)
            td.set((GROUP, "action"), action)
            stepped, td = env.step_and_maybe_reset(td)
            nxt = stepped["next"]
            steps.append(
                TensorDict(
                    {
                        "view": view, "proprio": proprio, "mask": mask, "action": action,
                        "old_logp": logp, "state": stepped["state"], "v_ind": v_ind,
                        "next_state": nxt["state"],
                        "next_view": nxt[GROUP, "observation", "view"],
                        "next_proprio": nxt[GROUP, "observation", "proprio"],
                        "reward": nxt[GROUP, "reward"].squeeze(-1),
                        "done": nxt["done"].squeeze(-1),
                        "terminated": nxt["terminated"].squeeze(-1),
                        "success_rate": nxt["episode", "success_rate"],
                        "collisions": nxt["episode", "collisions_agent"] + nxt["episode", "collisions_obstacle"],
                        "ep_reward": nxt["episode", "cumulative_reward_mean"],
                    },
                    batch_size=[env.num_envs],
                )  # fmt: skip
            )
        self._carry = td
        batch = torch.stack(steps, dim=1)  # (B, T)
        batch["lam"] = torch.full(batch.batch_size, lam)
        self.frames += env.num_envs * cfg.rollout_len
        return batch

    @torch.no_grad()
    def advantages(self, batch: TensorDict) -> dict[str, float]:
        """Team GAE on V_shared(s) and per-agent GAE on V_indep, written into ``batch``.

        Returns the explained variance of each critic on this rollout (the values it predicted
        while collecting against the GAE returns), the diagnostic SB3 logs. With ``value_norm``
        the critics' outputs are denormalised for GAE, each normaliser is then updated with the
        returns, and ``ret_shared`` / ``ret_ind`` are left normalised: the critics' targets.

        V_indep(o_t) comes from the rollout; the value of the next observation is the next step's
        value, except where an episode ended or the rollout stops: only those next observations
        are evaluated here.
        """
        cfg = self.cfg
        b, t = batch.batch_size
        norm_s, norm_i = self.value_norms["shared"], self.value_norms["indep"]
        v_team = norm_s.denormalize(self.agent.critic(batch["state"]))
        v_team_next = norm_s.denormalize(self.agent.critic(batch["next_state"]))
        v_ind = norm_i.denormalize(batch["v_ind"])
        v_ind_next = torch.empty_like(v_ind)
        v_ind_next[:, :-1] = v_ind[:, 1:]
        done, term = batch["done"], batch["terminated"]
        fresh = done.clone()
        fresh[:, -1] = True  # the rollout's last next-observation was never acted on
        if fresh.any():
            _, v_fresh = self.agent.indep(batch["next_view"][fresh], batch["next_proprio"][fresh])
            v_ind_next[fresh] = norm_i.denormalize(v_fresh)
        if cfg.shared_reward == "team":
            team_reward = batch["reward"].sum(-1)
            adv, ret = generalized_advantage_estimate(
                cfg.gamma, cfg.gae_lambda, v_team.unsqueeze(-1), v_team_next.unsqueeze(-1),
                team_reward.unsqueeze(-1), done.unsqueeze(-1), term.unsqueeze(-1), time_dim=1,
            )  # fmt: skip
            batch["adv_shared"], batch["ret_shared"] = adv.squeeze(-1), ret.squeeze(-1)
        else:  # per-agent rewards, per-agent centralised values
            batch["adv_shared"], batch["ret_shared"] = self._per_agent_gae(batch, v_team, v_team_next)
        batch["adv_ind"], batch["ret_ind"] = self._per_agent_gae(batch, v_ind, v_ind_next)
        diagnostics = {
            "explained_variance_shared": explained_variance(v_team, batch["ret_shared"]),
            "explained_variance_indep": explained_variance(v_ind, batch["ret_ind"]),
        }
        if cfg.value_norm:
            for key, norm in (("ret_shared", norm_s), ("ret_ind", norm_i)):
                norm.update(batch[key])
                batch[key] = norm.normalize(batch[key])
        return diagnostics

    def _per_agent_gae(self, batch: TensorDict, value: torch.Tensor, next_value: torch.Tensor):
        """GAE of each agent's own reward; values ``(B, T, N)`` -> advantages, returns ``(B, T, N)``."""
        b, t = batch.batch_size
        n = value.shape[-1]

        def per_agent(x: torch.Tensor) -> torch.Tensor:  # (B, T, N) -> (B, N, T, 1)
            return x.transpose(1, 2).unsqueeze(-1)

        done = batch["done"].unsqueeze(1).expand(b, n, t).unsqueeze(-1)
        term = batch["terminated"].unsqueeze(1).expand(b, n, t).unsqueeze(-1)
        adv, ret = generalized_advantage_estimate(
            self.cfg.gamma, self.cfg.gae_lambda, per_agent(value), per_agent(next_value),
            per_agent(batch["reward"]), done, term, time_dim=2,
        )  # fmt: skip
        return adv.squeeze(-1).transpose(1, 2), ret.squeeze(-1).transpose(1, 2)

    def update(self, batch: TensorDict) -> dict[str, float]:
        """``n_epochs`` of minibatch updates; returns the mean of every logged loss term."""
        cfg = self.cfg
        flat = batch.reshape(-1)
        keys = ("view", "proprio", "mask", "action", "old_logp", "lam", "state", "adv_shared",
                "ret_shared", "adv_ind", "ret_ind")  # fmt: skip
        flat = flat.select(*keys)
        logs: dict[str, list[float]] = {}
        n = flat.batch_size[0]
        mb = min(cfg.minibatch_size, n)
        for _ in range(cfg.n_epochs):
            perm = torch.randperm(n, generator=self.gen)
            for start in range(0, n - mb + 1, mb):
                sample = flat[perm[start : start + mb]]  # index gathers: already a copy
                if cfg.normalize_advantage:
                    for k in ("adv_shared", "adv_ind"):
                        a = sample[k]
                        sample[k] = (a - a.mean()) / (a.std() + 1e-8)
                out = self.loss(sample)
                total = out["loss_share"] + out["loss_indep"]
                self.optim.zero_grad(set_to_none=True)
                total.backward()
                # clip each network on its own: one joint norm is dominated by the critic early on,
                # which shrinks the actors' steps by orders of magnitude and then lets them jump
                for net in (self.agent.shared, self.agent.critic, self.agent.indep):
                    torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
                self.optim.step()
                self.regulator.update(float(out["d_batch"]))
                for k, v in out.items():
                    logs.setdefault(k, []).append(float(v.detach()))
        # KL between π_final before and after this update, on a slice of the batch
        with torch.no_grad():
            probe = flat[: min(n, 1024)]
            lam = probe["lam"].unsqueeze(-1).unsqueeze(-1)
            s = self.agent.shared(probe["view"], probe["proprio"])
            i_logits, _ = self.agent.indep(probe["view"], probe["proprio"])
            new_p = fuse(s, i_logits, lam, probe["mask"])
            new_logp = log_prob(new_p, probe["action"])
            # sample-based KL(old || new) estimator (Schulman's k3), non-negative
            ratio = torch.exp(new_logp - probe["old_logp"])
            kl = ((ratio - 1) - torch.log(ratio)).mean()
            # per-network diagnostics of the updated policies: is a branch still near-random, or
            # has it collapsed onto doing nothing?
            per_net = {"shared": masked_probs(s, probe["mask"]), "indep": masked_probs(i_logits, probe["mask"]),
                       "final": new_p}  # fmt: skip
        out = {k: float(np.mean(v)) for k, v in logs.items()}
        out["kl_final"] = float(kl)
        out["entropy_final"] = float(entropy(per_net["final"]).mean())
        for name, p in per_net.items():
            out[f"idle_share_{name}"] = idle_share(p)
        out["d_exact_w2"] = math.nan  # a transport LP per pair: every 10th iteration only
        if self.cfg.w2 == "exact" or self.iteration % 10 == 0:
            out["d_exact_w2"] = pairwise_exact_w2(
                self.agent.indep.evaluate_all_on(probe["view"][:16, 0], probe["proprio"][:16, 0])
                .softmax(-1).detach().numpy()
            )
        return out

    # ------------------------------------------------------------------ loop
    def train(self, n_timesteps: int | None = None) -> dict[str, float]:
        """Train until ``n_timesteps`` frames (default ``cfg.n_timesteps``); returns last metrics."""
        from tqdm import tqdm

        total = int(n_timesteps or self.cfg.n_timesteps)
        last: dict[str, float] = {}
        bar = tqdm(total=total, initial=min(self.frames, total), unit="frame", disable=not self.progress,
                   desc="edpf_bdr", dynamic_ncols=True)  # fmt: skip
        t0 = time.perf_counter()
        while self.frames < total:
            lam_used = self.lam
            batch = self.collect()
            critics = self.advantages(batch)
            losses = self.update(batch)
            self.iteration += 1
            last = {
                "iteration": self.iteration,
                "frames": self.frames,
                "time_s": self._elapsed_before + time.perf_counter() - t0,
                **finished_episode_means(batch),
                "D_current": self.regulator.d_current,
                "lambda": lam_used,
                **losses,
                **critics,
            }
            self._log(last)
            bar.update(self.env.num_envs * self.cfg.rollout_len)
            bar.set_postfix({k: f"{last[k]:.3g}" for k in LOG_KEYS if last.get(k) is not None})
            if self.iteration % self.cfg.checkpoint_every == 0:
                self.save()
        bar.close()
        self.save()
        return last

    def _log(self, row: dict[str, float]) -> None:
        path = self.log_dir / "progress.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            # every row has the same keys, in the same order (the header's): a row missing one
            # would shift the columns after it
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self._tb is not None:
            for k, v in row.items():
                if v is not None and not (isinstance(v, float) and math.isnan(v)):
                    self._tb.add_scalar(f"edpf_bdr/{k}", v, self.frames)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        core = self.env.core
        return {
            "agent": self.agent.state_dict(),
            "optim": self.optim.state_dict(),
            "regulator": self.regulator.state_dict(),
            "value_norms": {k: v.state_dict() for k, v in self.value_norms.items()},
            "iteration": self.iteration,
            "frames": self.frames,
            "core": core.get_state(),
            "carry": self._carry,
            "gen": self.gen.get_state(),
            "torch_rng": torch.get_rng_state(),
            "cfg": asdict(self.cfg),
            "seed": self.seed,
            "n_agents": self.n_agents,
            "view_shape": self.view_shape,
            "state_dim": core.state_dim,
        }

    def save(self, path: str | Path | None = None) -> Path:
        """Write the checkpoint (default ``<log_dir>/checkpoint.pt``)."""
        path = Path(path) if path else self.log_dir / CHECKPOINT
        partial = path.with_name(path.name + ".partial")
        torch.save(self.state_dict(), partial)
        os.replace(partial, path)  # a run killed while saving keeps its previous checkpoint whole
        return path

    @classmethod
    def from_run(cls, run_dir: str | Path, progress: bool = True) -> EDPFTrainer:
        """Rebuild the trainer of ``run_dir`` from its ``config.json`` and resume its checkpoint."""
        run_dir = Path(run_dir)
        ckpt = run_dir / CHECKPOINT
        if not ckpt.is_file():
            raise FileNotFoundError(f"{run_dir} has no {CHECKPOINT} to resume from")
        saved = json.loads((run_dir / "config.json").read_text())
        seed = saved.pop("seed")
        saved.pop("algo", None)
        trainer = cls(EDPFConfig.from_dict(saved, where=str(run_dir / "config.json")), seed=seed,
                      log_dir=run_dir, progress=progress)  # fmt: skip
        trainer.load(ckpt)
        return trainer

    def load(self, path: str | Path) -> None:
        """Restore a checkpoint written by :meth:`save` into this trainer (same config)."""
        ckpt = read_checkpoint(path)
        try:
            self.agent.load_state_dict(ckpt["agent"])
        except RuntimeError as err:  # shapes differ: the checkpoint is of another swarm or network size
            raise CheckpointError(f"{path} does not fit this run's config: {err}") from err
        self.optim.load_state_dict(ckpt["optim"])
        self.regulator.load_state_dict(ckpt["regulator"])
        for key, state in ckpt.get("value_norms", {}).items():  # absent from checkpoints before value_norm
            self.value_norms[key].load_state_dict(state)
        self.iteration, self.frames = ckpt["iteration"], ckpt["frames"]
        try:
            self.env.core.set_state(ckpt["core"])
        except ValueError as err:  # a checkpoint of an older simulator or other deck settings
            raise CheckpointError(f"{path}: {err}") from err
        self.env._started = True
        self._carry = ckpt["carry"]
        self.gen.set_state(ckpt["gen"])
        torch.set_rng_state(ckpt["torch_rng"])
        self._truncate_log(self.iteration)

    def _truncate_log(self, iteration: int) -> None:
        """Drop ``progress.csv`` rows written after the checkpoint (they will be redone).

        The last row kept also gives the training time so far, so ``time_s`` keeps counting on.
        """
        path = self.log_dir / "progress.csv"
        if not path.exists():
            return
        with path.open() as f:
            rows = list(csv.reader(f))
        kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= iteration]
        with path.open("w", newline="") as f:
            csv.writer(f).writerows(kept)
        if len(kept) > 1 and "time_s" in rows[0]:
            self._elapsed_before = float(kept[-1][rows[0].index("time_s")])


def load_run_agent(run_dir: str | Path) -> tuple[EDPFAgent, EDPFConfig, float, dict[str, Any]]:
    """The trained networks of a run folder, its config, its last λ and the env kwargs it used."""
    run_dir = Path(run_dir)
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} has no {CHECKPOINT}; is it an 'embodied train --algo edpf_bdr' run?")
    ckpt = read_checkpoint(path)
    cfg = EDPFConfig.from_dict(ckpt["cfg"], where=str(path))
    agent = EDPFAgent(cfg, ckpt["n_agents"], tuple(ckpt["view_shape"]), ckpt["state_dim"])
    agent.load_state_dict(ckpt["agent"])
    agent.eval()
    reg = DiversityRegulator(cfg.D_target, cfg.tau, cfg.eps, cfg.diversity_control)
    reg.load_state_dict(ckpt["regulator"])
    lam = min(reg.lam, cfg.lambda_max)
    env_kwargs = {**cfg.env_kwargs, "frame_stack": cfg.frame_stack}
    return agent, cfg, lam, env_kwargs


def load_run_policy(run_dir: str | Path, greedy: bool = True, seed: int = 0):
    """A deck policy (tensordict -> ``(B, N)`` actions) of the run's π_final, and its env kwargs."""
    agent, _, lam, env_kwargs = load_run_agent(run_dir)
    return agent.policy(lam, greedy=greedy, generator=torch.Generator().manual_seed(seed)), env_kwargs
