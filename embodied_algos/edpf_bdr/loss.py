"""EDPF-BDR's two PPO objectives as one TorchRL ``LossModule``.

For a minibatch of deck-steps (each with all N agents)::

    L_share = β_p L_π^shared + β_v L_v^shared + β_i L_valid^shared − β_e H_shared   (MAPPO)
    L_indep = β_p L_π^indep  + β_v L_v^indep  + β_i L_valid^indep  − β_e' H_indep
              + β_d (D_current − D_target)²                                      (IPPO)

β_e' is ``beta_e_indep``, equal to β_e unless set (the paper has one β_e).

Both clipped policy losses use the importance ratio of the *executed* policy π_final (the
samples come from it): ``r = π_final(a|o) / π_final_old(a|o)``. In L_share the ratio is computed
with the individual logits detached, in L_indep with the shared logits detached, so each loss only
moves its own parameters; λ is the value used when the samples were collected. The shared
advantage comes from the team reward and V_shared(s) (centralised), the individual one from the
agent's own reward and V_indep. L_valid is the probability each network's *unmasked* softmax puts
on invalid actions; the entropies are those of each network's masked policy.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from embodied_algos.edpf_bdr.config import EDPFConfig
from embodied_algos.edpf_bdr.diversity import DiversityRegulator, pairwise_logit_w2
from embodied_algos.edpf_bdr.fusion import entropy, fuse, invalid_mass, log_prob, masked_probs
from embodied_algos.edpf_bdr.networks import CentralCritic, IndividualPolicies, SharedActor


def clipped_policy_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                        clip: float) -> torch.Tensor:  # fmt: skip
    """PPO's clipped surrogate, to be minimised: ``−mean(min(r A, clip(r) A))``."""
    ratio = torch.exp(logp - old_logp)
    return -torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv).mean()


class EDPFLoss(LossModule):
    """The joint loss of the shared actor + critic and the N individual networks.

    Expects a flat minibatch tensordict of deck-steps with keys ``view (M, N, K, C, h, w)``,
    ``proprio (M, N, P)``, ``mask (M, N, A)``, ``action (M, N)``, ``old_logp (M, N)``,
    ``lam (M,)``, ``state (M, S)``, ``adv_shared (M,)``, ``ret_shared (M,)``, ``adv_ind (M, N)``,
    ``ret_ind (M, N)``.
    """

    def __init__(self, shared: SharedActor, critic: CentralCritic, indep: IndividualPolicies,
                 regulator: DiversityRegulator, cfg: EDPFConfig) -> None:  # fmt: skip
        super().__init__()
        self.shared, self.critic, self.indep = shared, critic, indep
        self.regulator, self.cfg = regulator, cfg

    def forward(self, batch: TensorDictBase) -> TensorDict:
        cfg = self.cfg
        view, proprio, mask = batch["view"], batch["proprio"], batch["mask"]
        action, old_logp = batch["action"], batch["old_logp"]
        lam = batch["lam"].unsqueeze(-1).unsqueeze(-1)  # (M, 1, 1)
        s_logits = self.shared(view, proprio)
        i_logits, v_ind = self.indep(view, proprio)

        p_for_shared = fuse(s_logits, i_logits.detach(), lam, mask)
        p_for_indep = fuse(s_logits.detach(), i_logits, lam, mask)
        adv_shared = batch["adv_shared"]
        if adv_shared.dim() == 1:  # team advantage: the same for every agent of a deck-step
            adv_shared = adv_shared.unsqueeze(-1).expand_as(old_logp)
        loss_pi_s = clipped_policy_loss(log_prob(p_for_shared, action), old_logp, adv_shared, cfg.clip_epsilon)
        loss_pi_i = clipped_policy_loss(log_prob(p_for_indep, action), old_logp, batch["adv_ind"], cfg.clip_epsilon)
        loss_v_s = ((self.critic(batch["state"]) - batch["ret_shared"]) ** 2).mean()
        loss_v_i = ((v_ind - batch["ret_ind"]) ** 2).mean()
        valid_s = invalid_mass(s_logits, mask).mean()
        valid_i = invalid_mass(i_logits, mask).mean()
        ent_s = entropy(masked_probs(s_logits, mask)).mean()
        ent_i = entropy(masked_probs(i_logits, mask)).mean()

        d_batch = self.diversity_batch(view, proprio)
        loss_d = self.regulator.loss(d_batch)

        beta_e_indep = cfg.beta_e if cfg.beta_e_indep is None else cfg.beta_e_indep
        loss_share = cfg.beta_p * loss_pi_s + cfg.beta_v * loss_v_s + cfg.beta_i * valid_s - cfg.beta_e * ent_s
        loss_indep = (
            cfg.beta_p * loss_pi_i + cfg.beta_v * loss_v_i + cfg.beta_i * valid_i - beta_e_indep * ent_i
            + cfg.beta_d * loss_d
        )  # fmt: skip
        return TensorDict(
            {
                "loss_share": loss_share,
                "loss_indep": loss_indep,
                "loss_pi_shared": loss_pi_s.detach(),
                "loss_pi_indep": loss_pi_i.detach(),
                "loss_v_shared": loss_v_s.detach(),
                "loss_v_indep": loss_v_i.detach(),
                "invalid_mass_shared": valid_s.detach(),
                "invalid_mass_indep": valid_i.detach(),
                "entropy_shared": ent_s.detach(),
                "entropy_indep": ent_i.detach(),
                "loss_diversity": loss_d.detach(),
                "d_batch": d_batch.detach(),
            },
            batch_size=[],
        )

    def diversity_batch(self, view: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """D_batch on ``diversity_batch`` observations pooled from every agent of the minibatch."""
        m, n = view.shape[:2]
        pool_v = view.reshape(m * n, *view.shape[2:])
        pool_p = proprio.reshape(m * n, proprio.shape[-1])
        k = min(self.cfg.diversity_batch, m * n)
        idx = torch.randperm(m * n, device=view.device)[:k]
        logits = self.indep.evaluate_all_on(pool_v[idx], pool_p[idx])
        return pairwise_logit_w2(logits)
