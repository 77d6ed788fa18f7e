"""Export a trained EDPF-BDR swarm for decentralised execution.

Each robot gets its own :class:`DecentralisedPolicy`: the shared actor, *its* slice of the
individual networks and the λ at export time. It needs nothing but the robot's own local
observation history (the ``(K, C, h, w)`` view stack, the proprioceptive vector and the action
mask) — no global state, no other robot's network.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from embodied_algos.edpf_bdr.fusion import fuse
from embodied_algos.edpf_bdr.networks import (
    AgentConv2d,
    AgentLinear,
    IndividualPolicies,
    SharedActor,
)


def agent_slice_state_dict(indep: IndividualPolicies, i: int) -> dict[str, torch.Tensor]:
    """The parameters of agent ``i`` alone, shaped for an ``IndividualPolicies(n_agents=1)``."""
    out = {}
    for name, module in indep.named_modules():
        if isinstance(module, AgentLinear):
            out[f"{name}.weight"] = module.weight[i : i + 1].detach().clone()
            out[f"{name}.bias"] = module.bias[i : i + 1].detach().clone()
        elif isinstance(module, AgentConv2d):
            o = module.out_channels
            out[f"{name}.weight"] = module.weight[i * o : (i + 1) * o].detach().clone()
            out[f"{name}.bias"] = module.bias[i * o : (i + 1) * o].detach().clone()
    return out


class DecentralisedPolicy(nn.Module):
    """Robot ``agent_index``'s fused policy π_final on its own observation history."""

    def __init__(self, shared: SharedActor, indep_one: IndividualPolicies, lam: float, agent_index: int) -> None:
        super().__init__()
        self.shared, self.indep, self.agent_index = shared, indep_one, agent_index
        self.register_buffer("lam", torch.tensor(float(lam)))

    @torch.no_grad()
    def probs(self, view: torch.Tensor, proprio: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Action probabilities for ``view (M, K, C, h, w)``, ``proprio (M, P)``, ``mask (M, A)``."""
        s_logits = self.shared(view, proprio)
        i_logits, _ = self.indep(view.unsqueeze(1), proprio.unsqueeze(1))
        return fuse(s_logits, i_logits.squeeze(1), self.lam, mask)

    @torch.no_grad()
    def forward(self, view: torch.Tensor, proprio: torch.Tensor, mask: torch.Tensor,
                greedy: bool = True) -> torch.Tensor:  # fmt: skip
        """Actions ``(M,)``: the most likely valid action, or a sample with ``greedy=False``."""
        p = self.probs(view, proprio, mask)
        return p.argmax(-1) if greedy else torch.multinomial(p, 1).squeeze(-1)


def export_policies(agent, lam: float, cfg, view_shape, path: str | Path) -> Path:
    """Write every robot's decentralised policy to one file (``torch.load``-able dict)."""
    n = agent.indep.n_agents
    payload = {
        "shared": agent.shared.state_dict(),
        "agents": [agent_slice_state_dict(agent.indep, i) for i in range(n)],
        "lam": float(lam),
        "view_shape": tuple(view_shape),
        "net": {k: getattr(cfg, k) for k in ("conv_hidden", "feature_dim", "lstm_hidden", "shared_hidden")},
    }
    path = Path(path)
    torch.save(payload, path)
    return path


def load_policies(path: str | Path) -> list[DecentralisedPolicy]:
    """Rebuild the robots' decentralised policies from :func:`export_policies`' file."""
    from embodied_envs.deck.core import NUM_ACTIONS
    from embodied_envs.deck.observations import NUM_PROPRIO

    payload = torch.load(path, weights_only=False)
    net = payload["net"]
    policies = []
    for i, sd in enumerate(payload["agents"]):
        shared = SharedActor(payload["view_shape"], NUM_PROPRIO, NUM_ACTIONS, hidden=net["shared_hidden"])
        shared.load_state_dict(payload["shared"])
        one = IndividualPolicies(1, payload["view_shape"], NUM_PROPRIO, NUM_ACTIONS,
                                 conv_hidden=net["conv_hidden"], feature_dim=net["feature_dim"],
                                 lstm_hidden=net["lstm_hidden"])  # fmt: skip
        one.load_state_dict(sd)
        policies.append(DecentralisedPolicy(shared, one, payload["lam"], i).eval())
    return policies


def export_run(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Export the robots' decentralised policies of an ``embodied train --algo edpf_bdr`` run."""
    from embodied_algos.edpf_bdr.trainer import load_run_agent

    agent, cfg, lam, _ = load_run_agent(run_dir)
    out = out or Path(run_dir) / "decentralised_policies.pt"
    return export_policies(agent, lam, cfg, agent.view_shape, out)
