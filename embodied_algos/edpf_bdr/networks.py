"""EDPF-BDR's networks: per-agent individual policies (batched), the shared actor, the critic.

Per-agent parameters live in stacked tensors with a leading agent dimension, and every layer
evaluates all agents in one call. There is no Python loop over agents; the only loop is over the
4 frames of the observation history, which the recurrences consume in order.

The convolutions act on tiny maps (7x7 views, 4x4 after the stride-2 projection), where a CPU
convolution is dominated by layout conversions rather than arithmetic. The individual networks
therefore apply each convolution as one batched matrix product with its Toeplitz matrix
(:meth:`AgentConv2d.toeplitz`), built from the convolution kernel on every call, so the parameters,
the gradients and the function are those of the convolution. That also lets the recurrences take
the input half of every gate product for all K frames in one product before the loop (the
standard LSTM trick); only the hidden-state half stays inside the loop.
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
        return agent_matmul(x, self.weight) + self.bias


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

    def output_hw(self, h: int, w: int) -> tuple[int, int]:
        """The output map size for an ``h x w`` input."""
        return _conv_output_hw(h, w, self.weight.shape[-1], self.stride, self.padding)

    def toeplitz(self, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The convolution on ``h x w`` maps as a matrix: ``(N, C*h*w, O*h'*w')`` and bias ``(N, O*h'*w')``.

        Maps are flattened channel-major (``(C, h, w).flatten()``), so ``x.flatten() @ W + b`` equals
        ``forward(x).flatten()`` for each agent. Built from ``weight`` (differentiably) on each call.
        """
        n, o = self.n_agents, self.out_channels
        c, k = self.weight.shape[1], self.weight.shape[-1]
        ho, wo = self.output_hw(h, w)
        taps = _conv_taps(h, w, k, self.stride, self.padding, self.weight.device)  # (k*k, h*w, ho*wo)
        kernel = self.weight.reshape(n, o, c, k * k)
        dense = torch.einsum("noct,tpq->ncpoq", kernel, taps).reshape(n, c * h * w, o * ho * wo)
        bias = self.bias.reshape(n, o, 1).expand(n, o, ho * wo).reshape(n, o * ho * wo)
        return dense, bias


_TAPS_CACHE: dict[tuple, torch.Tensor] = {}


def _conv_output_hw(h: int, w: int, k: int, stride: int, padding: int) -> tuple[int, int]:
    return (h + 2 * padding - k) // stride + 1, (w + 2 * padding - k) // stride + 1


def _conv_taps(h: int, w: int, k: int, stride: int, padding: int, device: torch.device) -> torch.Tensor:
    """0/1 tensor ``(k*k, h*w, h'*w')``: tap t of output pixel q reads input pixel p."""
    key = (h, w, k, stride, padding, str(device))
    if key not in _TAPS_CACHE:
        ho, wo = _conv_output_hw(h, w, k, stride, padding)
        taps = torch.zeros(k * k, h * w, ho * wo)
        for ky in range(k):
            for kx in range(k):
                for oy in range(ho):
                    for ox in range(wo):
                        iy, ix = oy * stride + ky - padding, ox * stride + kx - padding
                        if 0 <= iy < h and 0 <= ix < w:
                            taps[ky * k + kx, iy * w + ix, oy * wo + ox] = 1.0
        _TAPS_CACHE[key] = taps.to(device)
    return _TAPS_CACHE[key]


def agent_matmul(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``(..., N, in) @ (N, in, out) -> (..., N, out)``: every agent's own matrix, one batched product."""
    lead = x.shape[:-2]
    n, i = x.shape[-2:]
    y = torch.bmm(x.reshape(-1, n, i).transpose(0, 1), weight)  # (N, B, out)
    return y.transpose(0, 1).reshape(*lead, n, weight.shape[-1])


def lstm_gates(gates: torch.Tensor, c: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """One LSTM update from pre-activations ``[i, f, o, g]`` (chunks of the last dim); ``c=None`` is a zero state."""
    i, f, o, g = gates.chunk(4, dim=-1)
    c = torch.sigmoid(i) * torch.tanh(g) if c is None else torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    return torch.sigmoid(o) * torch.tanh(c), c


class AgentConvLSTMCell(nn.Module):
    """A ConvLSTM (Shi et al., 2015) per agent: gates from one ``k x k`` conv over ``[x, h]``."""

    def __init__(self, n_agents: int, in_channels: int, hidden_channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.in_channels, self.hidden_channels = in_channels, hidden_channels
        self.gates = AgentConv2d(n_agents, in_channels + hidden_channels, 4 * hidden_channels, kernel_size)

    def scan(self, x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
        """Run over a sequence from a zero state, agent-major: ``x (N, K, M, C*h*w) -> h (N, K, M, H*h*w)``.

        Maps are flattened channel-major; the gate convolution is applied as its Toeplitz matrix.
        """
        n, k_frames, m, _ = x.shape
        dense, bias = self.gates.toeplitz(*hw)
        split = self.in_channels * hw[0] * hw[1]  # [x, h] rows: the input's channels come first
        w_x, w_h = dense[:, :split], dense[:, split:]
        pre = torch.baddbmm(bias.unsqueeze(1), x.reshape(n, k_frames * m, split), w_x)
        h = c = None
        hidden = []
        # unbind, not pre[:, k]: each indexing's backward would fill a zero tensor of pre's size
        for pre_k in pre.reshape(n, k_frames, m, -1).unbind(1):
            gates = pre_k if h is None else torch.baddbmm(pre_k, h, w_h)  # zero state: no h term
            h, c = lstm_gates(gates, c)
            hidden.append(h)
        return torch.stack(hidden, dim=1)


class AgentLSTMCell(nn.Module):
    """An LSTM per agent, gates from one linear layer over ``[x, static, h]``."""

    def __init__(self, n_agents: int, in_features: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        self.gates = AgentLinear(n_agents, in_features + hidden, 4 * hidden)

    def scan(self, x: torch.Tensor, static: torch.Tensor) -> torch.Tensor:
        """Run over a sequence from a zero state, agent-major, and return the last output.

        ``x (N, K, M, F)`` changes every step, ``static (N, M, P)`` is the same input at every step
        (the step's input is ``[x_k, static]``, ``F + P = in_features``); output ``(N, M, hidden)``.
        """
        n, k_frames, m, f = x.shape
        p = static.shape[-1]
        weight = self.gates.weight
        w_x, w_s, w_h = weight[:, :f], weight[:, f : f + p], weight[:, f + p :]
        const = torch.baddbmm(self.gates.bias.unsqueeze(1), static, w_s)  # (N, M, 4H), once
        pre = torch.bmm(x.reshape(n, k_frames * m, f), w_x).reshape(n, k_frames, m, -1) + const.unsqueeze(1)
        h = c = None
        for pre_k in pre.unbind(1):
            gates = pre_k if h is None else torch.baddbmm(pre_k, h, w_h)
            h, c = lstm_gates(gates, c)
        return h


def agent_affine(x: torch.Tensor, layer: AgentLinear) -> torch.Tensor:
    """``layer`` on agent-major input: ``(N, B, in) -> (N, B, out)``."""
    return torch.baddbmm(layer.bias.unsqueeze(1), x, layer.weight)


class IndividualPolicies(nn.Module):
    """π_indep^i for every agent i, each with its own parameters θ_indep^i.

    Each of the K frames of the local view is first projected by a stride-2 convolution
    (``C x h x w -> conv_hidden x ceil(h/2) x ceil(w/2)``); the projected frames pass, oldest first,
    through a ConvLSTM; after each frame its hidden map is encoded to a vector, joined with the
    agent's proprioceptive vector and fed to an LSTM. After the last frame the LSTM's output gives
    the action logits and the local value V_indep. The recurrence runs over the K-frame window only
    (no state crosses env steps), so the policy is a function of the last K observations: PPO
    minibatches stay i.i.d. and decentralised execution needs nothing but the observation history.

    Input ``view (M, N, K, C, h, w)``, ``proprio (M, N, P)``; output logits ``(M, N, A)`` and
    value ``(M, N)``. ``M`` may be any batch size; agent j always uses parameters j. Inside, tensors
    are agent-major ``(N, ...)`` so every layer is one batched matrix product over the agents.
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
        # stride 2 shrinks the 7x7 window to 4x4
        self.project = AgentConv2d(n_agents, c, conv_hidden, 3, stride=2)
        self.convlstm = AgentConvLSTMCell(n_agents, conv_hidden, conv_hidden)
        hp, wp = self.project.output_hw(h, w)
        self.project_hw = (hp, wp)
        self.encode = AgentLinear(n_agents, conv_hidden * hp * wp, feature_dim)
        self.lstm = AgentLSTMCell(n_agents, feature_dim + proprio_dim, lstm_hidden)
        self.policy_head = AgentLinear(n_agents, lstm_hidden, n_actions)
        self.value_head = AgentLinear(n_agents, lstm_hidden, 1)
        with torch.no_grad():  # small initial logits: near-uniform policies at the start
            self.policy_head.weight.mul_(0.01)
            self.policy_head.bias.zero_()

    def forward(self, view: torch.Tensor, proprio: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        m, n, k_frames, c, h, w = view.shape
        # agent-major, frames before batch: (N, K, M, C*h*w)
        frames = view.permute(1, 2, 0, 3, 4, 5).reshape(n, k_frames * m, c * h * w)
        w_proj, b_proj = self.project.toeplitz(h, w)
        projected = torch.relu(torch.baddbmm(b_proj.unsqueeze(1), frames, w_proj))
        conv_h = self.convlstm.scan(projected.reshape(n, k_frames, m, -1), self.project_hw)
        feat = torch.relu(agent_affine(conv_h.reshape(n, k_frames * m, -1), self.encode))
        out = self.lstm.scan(feat.reshape(n, k_frames, m, -1), proprio.transpose(0, 1))
        logits = agent_affine(out, self.policy_head).transpose(0, 1)
        value = agent_affine(out, self.value_head).squeeze(-1).transpose(0, 1)
        return logits, value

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
