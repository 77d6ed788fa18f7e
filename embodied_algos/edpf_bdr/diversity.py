"""Behavioural diversity: pairwise Wasserstein-2 between the agents' individual policies.

``D_batch`` is the mean over agent pairs (i < j) and over a batch of observations of
``W2(π_indep^i(·|o), π_indep^j(·|o))``, every agent evaluated on the *same* observations.

Two W2s:

* ``"logits"`` (default): the closed form that DiCo / SND use for Gaussian policies,
  ``W2 = ||μ_i − μ_j||₂`` for equal covariances, applied to each agent's *centred* logits
  ``z − mean(z)`` (centring removes the softmax's shift invariance, so equal policies have
  distance 0). Distances are then on the logit scale, where the paper's grid
  D_target ∈ {0, 0.5, 1, 2, 2.5, 3} is meaningful.
* ``"exact"``: the exact W2 between the two categorical distributions under the ground cost
  ``|e(a) − e(b)|²`` of the actions' physical effect (:data:`ACTION_EFFECTS`), solved as a small
  transport linear programme. It is bounded by the largest effect distance and is logged next to
  the default; it has no gradient.

:class:`DiversityRegulator` keeps ``D_current`` (an EMA) and gives ``λ = D_target / (D_current + ε)``.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linprog

#: Effect of each action (wait, up, down, left, right, load, unload, signal) as a point:
#: (row displacement, column displacement, ammunition transfer, communication).
ACTION_EFFECTS = np.array(
    [
        [0, 0, 0, 0],
        [-1, 0, 0, 0],
        [1, 0, 0, 0],
        [0, -1, 0, 0],
        [0, 1, 0, 0],
        [0, 0, 1, 0],
        [0, 0, -1, 0],
        [0, 0, 0, 1],
    ],
    dtype=np.float64,
)
W2_KINDS = ("logits", "exact")


def pairwise_logit_w2(logits: torch.Tensor) -> torch.Tensor:
    """Mean over observations and agent pairs of ``||z_i − z_j||₂`` on centred logits.

    Args:
        logits: ``(M, N, A)``, every agent's logits on the same M observations.
    Returns:
        a scalar tensor (differentiable); 0 when N < 2.
    """
    n = logits.shape[1]
    if n < 2:
        return logits.new_zeros(())
    z = logits - logits.mean(dim=-1, keepdim=True)
    diff = z.unsqueeze(2) - z.unsqueeze(1)  # (M, N, N, A)
    dist = torch.sqrt((diff**2).sum(-1) + 1e-12)
    iu = torch.triu_indices(n, n, offset=1, device=logits.device)
    return dist[:, iu[0], iu[1]].mean()


def exact_categorical_w2(p: np.ndarray, q: np.ndarray, effects: np.ndarray = ACTION_EFFECTS) -> float:
    """Exact W2 between two categorical distributions over the actions (transport LP)."""
    a = len(p)
    cost = ((effects[:, None, :] - effects[None, :, :]) ** 2).sum(-1).reshape(-1)
    a_eq = np.zeros((2 * a, a * a))
    for k in range(a):
        a_eq[k, k * a : (k + 1) * a] = 1.0  # rows sum to p
        a_eq[a + k, k::a] = 1.0  # columns sum to q
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    b_eq = np.concatenate([p / p.sum(), q / q.sum()])
    # one marginal constraint is redundant (both sum to 1); dropping it keeps the LP well posed
    res = linprog(cost, A_eq=a_eq[:-1], b_eq=b_eq[:-1], bounds=(0, None), method="highs")
    if res.status != 0:
        raise RuntimeError(f"transport LP failed: {res.message}")
    return float(np.sqrt(max(res.fun, 0.0)))


def pairwise_exact_w2(probs: np.ndarray, max_obs: int = 16) -> float:
    """Mean exact W2 over agent pairs and the first ``max_obs`` observations of ``(M, N, A)``."""
    m, n, _ = probs.shape
    if n < 2:
        return 0.0
    vals = [
        exact_categorical_w2(probs[o, i], probs[o, j])
        for o in range(min(m, max_obs))
        for i in range(n)
        for j in range(i + 1, n)
    ]
    return float(np.mean(vals))


class DiversityRegulator:
    """EMA estimate of the swarm's diversity and the fusion coefficient λ it implies.

    Modes: ``"target"`` (λ = D_target / (D_current + ε); with D_target = 0 that is λ = 0, a fully
    homogeneous MAPPO) and ``"unconstrained"`` (λ fixed at 1, no diversity loss).
    """

    def __init__(self, d_target: float, tau: float = 0.1, eps: float = 1e-3,
                 mode: str = "target", d_init: float | None = None) -> None:  # fmt: skip
        if mode not in ("target", "unconstrained"):
            raise ValueError(f"diversity_control must be 'target' or 'unconstrained', got {mode!r}")
        if d_target < 0:
            raise ValueError(f"D_target must be >= 0, got {d_target}")
        if not 0.0 < tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {tau}")
        if eps <= 0:
            raise ValueError(f"eps must be > 0, got {eps}")
        self.d_target, self.tau, self.eps, self.mode = float(d_target), float(tau), float(eps), mode
        self.d_current: float | None = d_init

    def ema(self, d_batch: torch.Tensor) -> torch.Tensor:
        """``(1 − τ)·D_current + τ·D_batch`` with the gradient of D_batch (first call: D_batch)."""
        if self.d_current is None:
            return d_batch
        return (1.0 - self.tau) * self.d_current + self.tau * d_batch

    def update(self, d_batch: float) -> float:
        """Commit a new batch measurement to the EMA; returns D_current."""
        self.d_current = float(self.ema(torch.as_tensor(float(d_batch))))
        return self.d_current

    @property
    def lam(self) -> float:
        """The fusion coefficient λ for the next rollout."""
        if self.mode == "unconstrained":
            return 1.0
        if self.d_target == 0.0:
            return 0.0
        d = self.d_current if self.d_current is not None else 0.0
        return self.d_target / (d + self.eps)

    def loss(self, d_batch: torch.Tensor) -> torch.Tensor:
        """L_d = (D_current − D_target)², differentiable through this batch's D_batch."""
        if self.mode == "unconstrained":
            return d_batch.new_zeros(())
        return (self.ema(d_batch) - self.d_target) ** 2

    def state_dict(self) -> dict:
        return {"d_current": self.d_current}

    def load_state_dict(self, state: dict) -> None:
        self.d_current = state["d_current"]
