"""π_final = Normalize(π_shared + λ·π_indep^i) over action probabilities, with masks."""

from __future__ import annotations

import torch

#: probabilities below this are treated as zero inside logs (never reached by valid actions)
PROB_FLOOR = 1e-8


def masked_probs(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Softmax over the valid actions only (invalid ones get exactly 0)."""
    return torch.softmax(logits.masked_fill(~mask, float("-inf")), dim=-1)


def fuse(
    shared_logits: torch.Tensor,
    indep_logits: torch.Tensor,
    lam: torch.Tensor | float,
    mask: torch.Tensor,
) -> torch.Tensor:
    """The executed policy's probabilities ``(..., A)``.

    Both policies are first restricted to the valid actions (masked softmax), then mixed as
    ``p_shared + λ p_indep`` and renormalised by ``1 + λ``. λ = 0 gives π_shared; λ → ∞ gives
    π_indep. Invalid actions keep probability 0 whatever λ is.
    """
    lam = torch.as_tensor(lam, dtype=shared_logits.dtype, device=shared_logits.device)
    p = masked_probs(shared_logits, mask) + lam * masked_probs(indep_logits, mask)
    return p / (1.0 + lam)


def log_prob(probs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """log π(a) for integer actions ``(...)`` under probabilities ``(..., A)``."""
    return torch.log(probs.gather(-1, action.unsqueeze(-1)).squeeze(-1).clamp_min(PROB_FLOOR))


def entropy(probs: torch.Tensor) -> torch.Tensor:
    """Entropy of categorical probabilities, 0·log 0 = 0."""
    return -(probs * torch.log(probs.clamp_min(PROB_FLOOR))).sum(-1)


def invalid_mass(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L_valid's per-sample term: the probability the *unmasked* softmax puts on invalid actions."""
    return (torch.softmax(logits, dim=-1) * (~mask)).sum(-1)
