"""EDPF-BDR's networks: per-agent individual policies (batched), the shared actor, the critic.

Per-agent parameters live in stacked tensors with a leading agent dimension, and every layer
evaluates all agents in one call: linear layers as a batched ``einsum``, convolutions as one
grouped ``conv2d`` (``groups = N``). There is no Python loop over agents; the only loop is over the
4 frames of the observation history, which the ConvLSTM consumes in order.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class AgentLinear(nn.Module):
    """N independent linear layers: ``(..., N, in) -> (..., N, out)``."""

    def __init__(self, n_agents: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(torch.empty(n_agents, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_agents, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("...ni,nio->...no", x, self.weight) + self.bias


class AgentConv2d(nn.Module):
    """N independent ``k x k`` convolutions as one grouped conv: ``(M, N, C, H, W) -> (M, N, O, H, W)``."""

    def __init__(
        self, n_agents: int, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1
    ) -> None:
        super().__init__()
        self.n_agents, self.out_channels = n_agents, out_channels
        self.padding, self.stride = kernel_size // 2, stride
        fan_in = in_channels * kernel_size * kernel_size
        bound = 1.0 / math.sqrt(fan_in)
        self.weight = nn.Parameter(
            torch.empty(n_agents * out_channels, in_channels, kernel_size, kernel_size).uniform_(-bound, bound)
        )
        self.bias = nn.Parameter(torch.empty(n_agents * out_channels).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m, n, c, h, w = x.shape
        # oneDNN's grouped convolution is ~5x faster on the CPU in channels-last layout
        x = x.reshape(m, n * c, h, w).contiguous(memory_format=torch.channels_last)
        weight = self.weight.contiguous(memory_format=torch.channels_last)
        y = F.conv2d(x, weight, self.bias, self.stride, self.padding, groups=n)
        return y.reshape(m, n, self.out_channels, *y.shape[-2:])


class AgentConvLSTMCell(nn.Module):
    """A ConvLSTM cell (Shi et al., 2015) per agent: gates from one conv over ``[x, h]``."""

    def __init__(self, n_agents: int, in_channels: int, hidden_channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.hidden_channels = hidden_channels
        self.gates = AgentConv2d(n_agents, in_channels + hidden_channels, 4 * hidden_channels, kernel_size)

    def forward(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if state is None:
            zeros = x.new_zeros(*x.shape[:2], self.hidden_channels, *x.shape[3:])
            state = (zeros, zeros)
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], dim=2)).chunk(4, dim=2)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


class AgentLSTMCell(nn.Module):
    """An LSTM cell per agent: ``(..., N, in)`` with state ``(..., N, hidden)``."""

    def __init__(self, n_agents: int, in_features: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        self.gates = AgentLinear(n_agents, in_features + hidden, 4 * hidden)

    def forward(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if state is None:
            zeros = x.new_zeros(*x.shape[:-1], self.hidden)
            state = (zeros, zeros)
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], dim=-1)).chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


class IndividualPolicies(nn.Module):
    """π_indep^i for every agent i, each with its own parameters θ_indep^i.

    Each of the K frames of the local view is first projected by a stride-2 convolution
    (``C x h x w -> conv_hidden x ceil(h/2) x ceil(w/2)``); the projected frames pass, oldest first,
    through a ConvLSTM; after each frame its hidden map is encoded to a vector, joined with the agent's proprioceptive vector and fed to an
    LSTM. After the last frame the LSTM's output gives the action logits and the local value
    V_indep. The recurrence runs over the K-frame window only (no state crosses env steps), so the
    policy is a function of the last K observations: PPO minibatches stay i.i.d. and decentralised
    execution needs nothing but the observation history.

    Input ``view (M, N, K, C, h, w)``, ``proprio (M, N, P)``; output logits ``(M, N, A)`` and
    value ``(M, N)``. ``M`` may be any batch size; agent j always uses parameters j.
    """

    def __init__(
        self,
        n_agents: int,
        view_shape: tuple[int, int, int, int],
        proprio_dim: int,
        n_actions: int,
        conv_hidden: int = 8,
        feature_dim: int = 64,
        lstm_hidden: int = 64,
    ) -> None:
        super().__init__()
        _, c, h, w = view_shape
        self.n_agents = n_agents
        # stride 2 shrinks the 7x7 window to 4x4 and keeps the ConvLSTM's channel counts aligned
        # (multiples of 8), which oneDNN runs ~7x faster on the CPU than odd channel counts
        self.project = AgentConv2d(n_agents, c, conv_hidden, 3, stride=2)
        self.convlstm = AgentConvLSTMCell(n_agents, conv_hidden, conv_hidden)
        hp, wp = (h + 1) // 2, (w + 1) // 2
        self.project_hw = (hp, wp)
        self.encode = AgentLinear(n_agents, conv_hidden * hp * wp, feature_dim)
        self.lstm = AgentLSTMCell(n_agents, feature_dim + proprio_dim, lstm_hidden)
        self.policy_head = AgentLinear(n_agents, lstm_hidden, n_actions)
        self.value_head = AgentLinear(n_agents, lstm_hidden, 1)
        with torch.no_grad():  # small initial logits: near-uniform policies at the start
            self.policy_head.weight.mul_(0.01)
            self.policy_head.bias.zero_()

    def forward(self, view: torch.Tensor, proprio: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        m, n, k_frames = view.shape[:3]
        # the projection does not depend on the recurrence: all K frames in one grouped conv
        frames = view.transpose(1, 2).reshape(m * k_frames, n, *view.shape[3:])
        projected = torch.relu(self.project(frames)).reshape(m, k_frames, n, -1, *self.project_hw)
        conv_state = None
        lstm_state = None
        for k in range(k_frames):
            conv_state = self.convlstm(projected[:, k], conv_state)
            feat = torch.relu(self.encode(conv_state[0].flatten(start_dim=2)))
            lstm_state = self.lstm(torch.cat([feat, proprio], dim=-1), lstm_state)
        out = lstm_state[0]
        return self.policy_head(out), self.value_head(out).squeeze(-1)

    def evaluate_all_on(self, view: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """Every agent's logits on the *same* observations: ``(M, ...) -> (M, N, A)``.

        ``view (M, K, C, h, w)`` and ``proprio (M, P)`` are broadcast to all agents; this is what
        the diversity measure compares.
        """
        n = self.n_agents
        logits, _ = self.forward(
            view.unsqueeze(1).expand(-1, n, *view.shape[1:]),
            proprio.unsqueeze(1).expand(-1, n, proprio.shape[-1]),
        )
        return logits


class SharedActor(nn.Module):
    """π_shared: one set of parameters for all agents, on the latest local frame + proprio."""

    def __init__(self, view_shape: tuple[int, int, int, int], proprio_dim: int, n_actions: int,
                 channels: int = 16, hidden: int = 128) -> None:  # fmt: skip
        super().__init__()
        _, c, h, w = view_shape
        self.conv = nn.Sequential(nn.Conv2d(c, channels, 3, padding=1), nn.ReLU())
        self.mlp = nn.Sequential(
            nn.Linear(channels * h * w + proprio_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, n_actions),
        )
        with torch.no_grad():
            self.mlp[-1].weight.mul_(0.01)
            self.mlp[-1].bias.zero_()

    def forward(self, view: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """``view (..., K, C, h, w)`` (uses frame K-1), ``proprio (..., P)`` -> logits ``(..., A)``."""
        frame = view[..., -1, :, :, :]
        lead = frame.shape[:-3]
        z = self.conv(frame.reshape(-1, *frame.shape[-3:])).flatten(start_dim=1)
        z = torch.cat([z, proprio.reshape(-1, proprio.shape[-1])], dim=-1)
        return self.mlp(z).reshape(*lead, -1)


class CentralCritic(nn.Module):
    """V_shared(s) from the global state (centralised training).

    ``n_values = 1``: the team value; ``n_values = N``: one value per agent (MAPPO with per-agent
    rewards, as BenchMARL's MAPPO does), output ``(..., N)``.
    """

    def __init__(self, state_dim: int, hidden: int = 256, n_values: int = 1) -> None:
        super().__init__()
        self.n_values = n_values
        self.net = nn.Sequential(
            nn.Linear(state_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, n_values),
        )  # fmt: skip

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        out = self.net(state)
        return out.squeeze(-1) if self.n_values == 1 else out
