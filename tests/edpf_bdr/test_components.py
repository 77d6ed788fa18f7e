"""EDPF-BDR building blocks against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from embodied_algos.edpf_bdr.config import ConfigError, EDPFConfig, build_config
from embodied_algos.edpf_bdr.diversity import (
    DiversityRegulator,
    exact_categorical_w2,
    pairwise_logit_w2,
)
from embodied_algos.edpf_bdr.export import DecentralisedPolicy, agent_slice_state_dict
from embodied_algos.edpf_bdr.fusion import entropy, fuse, invalid_mass, log_prob, masked_probs
from embodied_algos.edpf_bdr.loss import EDPFLoss, clipped_policy_loss
from embodied_algos.edpf_bdr.networks import (
    AgentConv2d,
    CentralCritic,
    IndividualPolicies,
    SharedActor,
)

VIEW = (4, 9, 7, 7)


# ----------------------------------------------------------------------------- W2
def test_logit_w2_hand_cases():
    # two agents, one observation: centred logits [1, -1] and [-1, 1] -> distance sqrt(8)
    logits = torch.tensor([[[1.0, -1.0], [-1.0, 1.0]]])
    assert pairwise_logit_w2(logits).item() == pytest.approx(math.sqrt(8), rel=1e-6)
    # a constant shift of one agent's logits is the same policy: distance 0
    logits = torch.tensor([[[0.3, 1.2, -0.5], [5.3, 6.2, 4.5]]])
    assert pairwise_logit_w2(logits).item() == pytest.approx(0.0, abs=1e-5)
    # three agents: mean of the three pairwise distances, averaged over observations
    z = torch.tensor([[[0.0, 0.0], [1.0, -1.0], [2.0, -2.0]]])
    expected = (math.sqrt(2) + math.sqrt(8) + math.sqrt(2)) / 3
    assert pairwise_logit_w2(torch.cat([z, z])).item() == pytest.approx(expected, rel=1e-6)
    assert pairwise_logit_w2(torch.zeros(3, 1, 8)).item() == 0.0


def test_exact_w2_hand_cases():
    onehot = np.eye(8)
    wait, up, down, load = onehot[0], onehot[1], onehot[2], onehot[5]
    assert exact_categorical_w2(wait, up) == pytest.approx(1.0)
    assert exact_categorical_w2(up, down) == pytest.approx(2.0)
    assert exact_categorical_w2(up, load) == pytest.approx(math.sqrt(2))
    assert exact_categorical_w2(up, up) == pytest.approx(0.0, abs=1e-9)
    # half the mass moves from up to down (cost 4): W2 = sqrt(0.5 * 4)
    half = 0.5 * up + 0.5 * down
    assert exact_categorical_w2(up, half) == pytest.approx(math.sqrt(2.0))


def test_logit_w2_has_gradients():
    logits = torch.randn(5, 3, 8, requires_grad=True)
    pairwise_logit_w2(logits).backward()
    assert logits.grad is not None and torch.isfinite(logits.grad).all()


# ----------------------------------------------------------------------------- λ and EMA
def test_regulator_ema_and_lambda():
    reg = DiversityRegulator(d_target=2.0, tau=0.5, eps=1e-3)
    assert reg.lam == pytest.approx(2.0 / 1e-3)  # nothing measured: as homogeneous as it gets
    assert reg.update(1.0) == 1.0  # first measurement initialises the EMA
    assert reg.update(3.0) == pytest.approx(0.5 * 1.0 + 0.5 * 3.0)
    assert reg.lam == pytest.approx(2.0 / (2.0 + 1e-3))
    reg.update(10.0)  # too diverse -> λ shrinks below 1
    assert reg.lam < 1.0
    assert reg.loss(torch.tensor(10.0)).item() == pytest.approx((0.5 * 6.0 + 0.5 * 10.0 - 2.0) ** 2)


def test_regulator_modes():
    assert DiversityRegulator(0.0).lam == 0.0
    free = DiversityRegulator(2.0, mode="unconstrained")
    free.update(7.0)
    assert free.lam == 1.0 and free.loss(torch.tensor(7.0)).item() == 0.0
    with pytest.raises(ValueError, match="diversity_control"):
        DiversityRegulator(1.0, mode="free")


# ----------------------------------------------------------------------------- fusion
def test_fusion_normalises_and_respects_masks():
    s = torch.tensor([[2.0, 0.0, 1.0, -1.0]])
    i = torch.tensor([[-1.0, 3.0, 0.0, 5.0]])
    mask = torch.tensor([[True, True, True, False]])
    for lam in (0.0, 0.5, 2.0, 100.0):
        p = fuse(s, i, lam, mask)
        assert p.sum().item() == pytest.approx(1.0, abs=1e-6)
        assert p[0, 3].item() == 0.0
    ps = torch.softmax(torch.tensor([2.0, 0.0, 1.0]), 0)
    pi = torch.softmax(torch.tensor([-1.0, 3.0, 0.0]), 0)
    expected = (ps + 2.0 * pi) / 3.0
    assert torch.allclose(fuse(s, i, 2.0, mask)[0, :3], expected, atol=1e-6)
    assert torch.allclose(fuse(s, i, 0.0, mask), masked_probs(s, mask))
    assert invalid_mass(i, mask).item() == pytest.approx(torch.softmax(i, -1)[0, 3].item())


# ----------------------------------------------------------------------------- networks
def test_batched_individual_networks_equal_per_agent_calls():
    torch.manual_seed(0)
    n = 3
    net = IndividualPolicies(n, VIEW, 16, 8)
    view, proprio = torch.rand(5, n, *VIEW), torch.rand(5, n, 16)
    logits, value = net(view, proprio)
    for i in range(n):
        one = IndividualPolicies(1, VIEW, 16, 8)
        one.load_state_dict(agent_slice_state_dict(net, i))
        li, vi = one(view[:, i : i + 1], proprio[:, i : i + 1])
        assert torch.allclose(li[:, 0], logits[:, i], atol=1e-5)
        assert torch.allclose(vi[:, 0], value[:, i], atol=1e-5)
    # the agents really have different parameters
    assert not torch.allclose(logits[:, 0], logits[:, 1])


@pytest.mark.parametrize("stride,hw", [(1, (4, 4)), (2, (7, 7)), (1, (5, 3))])
def test_toeplitz_matrix_equals_the_grouped_convolution(stride, hw):
    torch.manual_seed(0)
    conv = AgentConv2d(3, 5, 8, 3, stride=stride)
    x = torch.randn(6, 3, 5, *hw)
    dense, bias = conv.toeplitz(*hw)
    y = torch.einsum("mni,nio->mno", x.flatten(start_dim=2), dense) + bias
    assert torch.allclose(y, conv(x).flatten(start_dim=2), atol=1e-5)


def _reference_individual_forward(net: IndividualPolicies, view, proprio):
    """The textbook recurrence, one frame at a time, with real convolutions and concatenations."""
    m, n, k_frames = view.shape[:3]
    hid_c, hid = net.convlstm.hidden_channels, net.lstm.hidden
    h = c = torch.zeros(m, n, hid_c, *net.project_hw)
    hl = cl = torch.zeros(m, n, hid)
    for k in range(k_frames):
        x = torch.relu(net.project(view[:, :, k]))
        i, f, o, g = net.convlstm.gates(torch.cat([x, h], dim=2)).chunk(4, dim=2)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        feat = torch.relu(net.encode(h.flatten(start_dim=2)))
        i, f, o, g = net.lstm.gates(torch.cat([feat, proprio, hl], dim=-1)).chunk(4, dim=-1)
        cl = torch.sigmoid(f) * cl + torch.sigmoid(i) * torch.tanh(g)
        hl = torch.sigmoid(o) * torch.tanh(cl)
    return net.policy_head(hl), net.value_head(hl).squeeze(-1)


def test_individual_networks_equal_the_step_by_step_convlstm_lstm():
    torch.manual_seed(2)
    net = IndividualPolicies(3, VIEW, 16, 8)
    with torch.no_grad():  # un-shrink the policy head so the logits are not all ~0
        net.policy_head.weight.normal_()
    view, proprio = torch.rand(7, 3, *VIEW), torch.rand(7, 3, 16)
    logits, value = net(view, proprio)
    ref_logits, ref_value = _reference_individual_forward(net, view, proprio)
    assert torch.allclose(logits, ref_logits, atol=1e-5)
    assert torch.allclose(value, ref_value, atol=1e-5)
    # and the gradients reach the convolution kernels the same way
    grads = torch.autograd.grad((logits.sum() + value.sum()), [net.convlstm.gates.weight, net.project.weight])
    ref = torch.autograd.grad((ref_logits.sum() + ref_value.sum()), [net.convlstm.gates.weight, net.project.weight])
    for g, r in zip(grads, ref):
        assert torch.allclose(g, r, atol=1e-4, rtol=1e-4)


def test_evaluate_all_on_same_observations():
    net = IndividualPolicies(2, VIEW, 16, 8)
    view, proprio = torch.rand(4, *VIEW), torch.rand(4, 16)
    all_logits = net.evaluate_all_on(view, proprio)
    direct, _ = net(torch.stack([view, view], 1), torch.stack([proprio, proprio], 1))
    assert torch.allclose(all_logits, direct)


def test_decentralised_policy_matches_the_swarm():
    torch.manual_seed(1)
    n = 2
    shared, indep = SharedActor(VIEW, 16, 8), IndividualPolicies(n, VIEW, 16, 8)
    view, proprio = torch.rand(6, n, *VIEW), torch.rand(6, n, 16)
    mask = torch.rand(6, n, 8) > 0.3
    mask[..., 0] = True
    full = fuse(shared(view, proprio), indep(view, proprio)[0], 1.7, mask)
    for i in range(n):
        one = IndividualPolicies(1, VIEW, 16, 8)
        one.load_state_dict(agent_slice_state_dict(indep, i))
        pol = DecentralisedPolicy(shared, one, 1.7, i)
        assert torch.allclose(pol.probs(view[:, i], proprio[:, i], mask[:, i]), full[:, i], atol=1e-5)


# ----------------------------------------------------------------------------- loss
def _batch(m: int, n: int) -> dict:
    g = torch.Generator().manual_seed(0)
    mask = torch.rand(m, n, 8, generator=g) > 0.3
    mask[..., 0] = True
    action = torch.zeros(m, n, dtype=torch.long)  # always valid
    return {
        "view": torch.rand(m, n, *VIEW, generator=g), "proprio": torch.rand(m, n, 16, generator=g),
        "mask": mask, "action": action, "old_logp": torch.log(torch.full((m, n), 0.2)),
        "lam": torch.full((m,), 1.5), "state": torch.rand(m, 20, generator=g),
        "adv_shared": torch.randn(m, generator=g), "ret_shared": torch.randn(m, generator=g),
        "adv_ind": torch.randn(m, n, generator=g), "ret_ind": torch.randn(m, n, generator=g),
    }  # fmt: skip


def test_loss_terms_match_a_reference_computation():
    from tensordict import TensorDict

    torch.manual_seed(2)
    m, n = 6, 3
    cfg = EDPFConfig(beta_p=1.0, beta_v=0.5, beta_i=0.1, beta_e=0.01, beta_d=0.3, D_target=2.0,
                     diversity_batch=m * n)  # fmt: skip
    shared, critic, indep = SharedActor(VIEW, 16, 8), CentralCritic(20), IndividualPolicies(n, VIEW, 16, 8)
    reg = DiversityRegulator(2.0, tau=0.25)
    reg.update(1.0)
    loss = EDPFLoss(shared, critic, indep, reg, cfg)
    b = _batch(m, n)
    out = loss(TensorDict(b, batch_size=[m]))

    # reference, written out term by term
    s_logits = shared(b["view"], b["proprio"])
    i_logits, v_ind = indep(b["view"], b["proprio"])
    lam, mask, a = 1.5, b["mask"], b["action"]
    p_final = (masked_probs(s_logits, mask) + lam * masked_probs(i_logits, mask)) / (1 + lam)
    logp = torch.log(p_final.gather(-1, a.unsqueeze(-1)).squeeze(-1))
    ratio = torch.exp(logp - b["old_logp"])
    adv_t = b["adv_shared"].unsqueeze(-1).expand(m, n)

    def surrogate(adv):
        return -torch.min(ratio * adv, torch.clamp(ratio, 0.8, 1.2) * adv).mean()

    ref_pi_s, ref_pi_i = surrogate(adv_t), surrogate(b["adv_ind"])
    ref_v_s = ((critic(b["state"]) - b["ret_shared"]) ** 2).mean()
    ref_v_i = ((v_ind - b["ret_ind"]) ** 2).mean()
    ref_valid_s = (torch.softmax(s_logits, -1) * ~mask).sum(-1).mean()
    ref_h_s = entropy(masked_probs(s_logits, mask)).mean()
    for key, ref in (("loss_pi_shared", ref_pi_s), ("loss_pi_indep", ref_pi_i), ("loss_v_shared", ref_v_s),
                     ("loss_v_indep", ref_v_i), ("invalid_mass_shared", ref_valid_s),
                     ("entropy_shared", ref_h_s)):  # fmt: skip
        assert out[key].item() == pytest.approx(ref.item(), rel=1e-5, abs=1e-7), key
    d = out["d_batch"].item()
    assert out["loss_diversity"].item() == pytest.approx((0.75 * 1.0 + 0.25 * d - 2.0) ** 2, rel=1e-5)
    ref_share = ref_pi_s + 0.5 * ref_v_s + 0.1 * ref_valid_s - 0.01 * ref_h_s
    assert out["loss_share"].item() == pytest.approx(ref_share.item(), rel=1e-5)


def test_each_loss_moves_only_its_own_parameters():
    from tensordict import TensorDict

    m, n = 4, 2
    cfg = EDPFConfig(diversity_batch=8)
    shared, critic, indep = SharedActor(VIEW, 16, 8), CentralCritic(20), IndividualPolicies(n, VIEW, 16, 8)
    loss = EDPFLoss(shared, critic, indep, DiversityRegulator(2.0), cfg)
    out = loss(TensorDict(_batch(m, n), batch_size=[m]))
    out["loss_share"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in indep.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in shared.parameters())
    for p in list(shared.parameters()) + list(indep.parameters()):
        p.grad = None
    loss(TensorDict(_batch(m, n), batch_size=[m]))["loss_indep"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in shared.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in indep.parameters())


def _reference_logit_w2(logits: torch.Tensor) -> torch.Tensor:
    """Mean over observations and agent pairs i < j of ||centred z_i − centred z_j||, by loops."""
    m, n, _ = logits.shape
    dists = []
    for o in range(m):
        for i in range(n):
            for j in range(i + 1, n):
                zi, zj = logits[o, i] - logits[o, i].mean(), logits[o, j] - logits[o, j].mean()
                dists.append(torch.sqrt(((zi - zj) ** 2).sum()))
    return torch.stack(dists).mean()


@pytest.mark.parametrize("beta_e_indep", [None, 0.2])
def test_individual_loss_matches_a_reference_computation(beta_e_indep):
    """L_indep as a whole: policy, value, validity, entropy (with its sign and weight) and β_d·L_d."""
    from tensordict import TensorDict

    torch.manual_seed(4)
    m, n = 5, 3
    cfg = EDPFConfig(beta_p=0.7, beta_v=0.4, beta_i=0.2, beta_e=0.05, beta_d=0.3, D_target=2.0,
                     beta_e_indep=beta_e_indep,
                     diversity_batch=m * n)  # every observation is pooled, so D_batch is deterministic
    shared, critic, indep = SharedActor(VIEW, 16, 8), CentralCritic(20), IndividualPolicies(n, VIEW, 16, 8)
    reg = DiversityRegulator(2.0, tau=0.25)
    reg.update(1.0)
    b = _batch(m, n)
    out = EDPFLoss(shared, critic, indep, reg, cfg)(TensorDict(b, batch_size=[m]))

    s_logits = shared(b["view"], b["proprio"]).detach()
    i_logits, v_ind = indep(b["view"], b["proprio"])
    lam, mask, a = 1.5, b["mask"], b["action"]
    p_final = (masked_probs(s_logits, mask) + lam * masked_probs(i_logits, mask)) / (1 + lam)
    ratio = torch.exp(torch.log(p_final.gather(-1, a.unsqueeze(-1)).squeeze(-1)) - b["old_logp"])
    adv = b["adv_ind"]
    ref_pi = -torch.min(ratio * adv, torch.clamp(ratio, 0.8, 1.2) * adv).mean()
    ref_v = ((v_ind - b["ret_ind"]) ** 2).mean()
    ref_valid = (torch.softmax(i_logits, -1) * ~mask).sum(-1).mean()
    p_ind = torch.softmax(i_logits.masked_fill(~mask, float("-inf")), -1)
    ref_h = -(p_ind * torch.log(p_ind.clamp_min(1e-8))).sum(-1).mean()
    # D_batch: every agent's network on every observation of the minibatch (all agents' views)
    pool_v, pool_p = b["view"].reshape(m * n, *VIEW), b["proprio"].reshape(m * n, 16)
    # (M*N, N, A): column k is agent k's network on every pooled observation
    all_logits, _ = indep(pool_v.unsqueeze(1).expand(-1, n, *VIEW), pool_p.unsqueeze(1).expand(-1, n, 16))
    ref_d = _reference_logit_w2(all_logits)
    assert out["d_batch"].item() == pytest.approx(ref_d.item(), rel=1e-5)
    ref_ld = (0.75 * 1.0 + 0.25 * ref_d - 2.0) ** 2
    w_h = 0.05 if beta_e_indep is None else beta_e_indep
    ref_indep = 0.7 * ref_pi + 0.4 * ref_v + 0.2 * ref_valid - w_h * ref_h + 0.3 * ref_ld
    assert out["entropy_indep"].item() == pytest.approx(ref_h.item(), rel=1e-5)
    assert out["loss_indep"].item() == pytest.approx(ref_indep.item(), rel=1e-5)


def _diversity_only_loss(beta_d: float, m: int = 4, n: int = 3):
    from tensordict import TensorDict

    cfg = EDPFConfig(beta_p=0.0, beta_v=0.0, beta_i=0.0, beta_e=0.0, beta_d=beta_d, D_target=2.0,
                     diversity_batch=m * n)  # fmt: skip
    torch.manual_seed(5)
    shared, critic, indep = SharedActor(VIEW, 16, 8), CentralCritic(20), IndividualPolicies(n, VIEW, 16, 8)
    reg = DiversityRegulator(2.0, tau=0.25)
    return EDPFLoss(shared, critic, indep, reg, cfg), TensorDict(_batch(m, n), batch_size=[m]), reg


def test_the_diversity_loss_reaches_the_individual_networks():
    loss, batch, _ = _diversity_only_loss(beta_d=1.0)
    loss(batch)["loss_indep"].backward()
    grads = [p.grad.abs().sum().item() for p in loss.indep.parameters() if p.grad is not None]
    assert grads and sum(grads) > 0.0
    loss0, batch0, _ = _diversity_only_loss(beta_d=0.0)
    loss0(batch0)["loss_indep"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in loss0.indep.parameters())


def test_d_current_approaches_d_target_faster_with_the_diversity_loss():
    def gap_after(beta_d: float, steps: int = 60) -> float:
        loss, batch, reg = _diversity_only_loss(beta_d)
        opt = torch.optim.Adam(loss.indep.parameters(), lr=1e-2)
        for _ in range(steps):
            out = loss(batch)
            opt.zero_grad()
            (out["loss_indep"] + 1e-3 * out["loss_v_indep"]).backward()  # keep a gradient at β_d = 0
            opt.step()
            reg.update(float(out["d_batch"]))
        return abs(reg.d_current - 2.0)

    start = abs(_diversity_only_loss(1.0)[0].diversity_batch(*[_batch(4, 3)[k] for k in ("view", "proprio")]).item()
                - 2.0)  # fmt: skip
    with_ld, without = gap_after(1.0), gap_after(0.0)
    assert with_ld < 0.5 * without, (with_ld, without)
    assert with_ld < 0.5 * start, (with_ld, start)


def test_clipped_loss_clips():
    adv = torch.ones(3)
    old = torch.zeros(3)
    big = torch.log(torch.full((3,), 2.0))  # ratio 2 -> clipped at 1.2
    assert clipped_policy_loss(big, old, adv, 0.2).item() == pytest.approx(-1.2)
    assert log_prob(torch.tensor([[0.25, 0.75]]), torch.tensor([1])).item() == pytest.approx(math.log(0.75))


# ----------------------------------------------------------------------------- config
def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="-params: unknown key 'D_targt'.*did you mean 'D_target'"):
        build_config(None, "embodied_envs/DeckSwarm-v0", {"D_targt": 1.0})
    with pytest.raises(ConfigError, match="diversity_control='free'"):
        build_config(None, "embodied_envs/DeckSwarm-v0", {"diversity_control": "free"})
    with pytest.raises(ConfigError, match=r"beta_e_indep must be a number >= 0 or null \(= beta_e\), got -0.1"):
        build_config(None, "embodied_envs/DeckSwarm-v0", {"beta_e_indep": -0.1})
    bad = tmp_path / "bad.yml"
    bad.write_text("default:\n  learning_rte: 0.1\n")
    with pytest.raises(ConfigError, match="bad.yml: unknown key 'learning_rte'"):
        build_config(bad, "embodied_envs/DeckSwarm-v0")
    good = tmp_path / "good.yml"
    good.write_text("default:\n  D_target: 1.0\n  env_kwargs: {num_agents: 3}\n"
                    "embodied_envs/DeckSwarm-v0:\n  env_kwargs: {layout: small}\n")  # fmt: skip
    cfg = build_config(good, "embodied_envs/DeckSwarm-v0", {"tau": 0.2}, {"max_cycles": 50}, 1000)
    assert cfg.D_target == 1.0 and cfg.tau == 0.2 and cfg.n_timesteps == 1000
    assert cfg.env_kwargs == {"num_agents": 3, "layout": "small", "max_cycles": 50}


def test_an_env_kwarg_that_the_config_owns_is_a_conflict_not_an_override():
    deck = "embodied_envs/DeckSwarm-v0"
    with pytest.raises(ConfigError, match=r"env_kwargs frame_stack=2 conflicts with the hyperparameter "
                                          r"frame_stack=4.*-params frame_stack:2"):
        build_config(None, deck, {}, {"frame_stack": 2})
    with pytest.raises(ConfigError, match="env_kwargs num_envs=8 conflicts with the hyperparameter num_envs"):
        build_config(None, deck, {}, {"num_envs": 8})
    with pytest.raises(ConfigError, match="env_kwargs seed=1 conflicts with the run's seed"):
        build_config(None, deck, {}, {"seed": 1})
    # the same value twice is one setting, and the hyperparameter alone is the way to change it
    assert build_config(None, deck, {}, {"frame_stack": 4}).frame_stack == 4
    assert build_config(None, deck, {"frame_stack": 2}, {"frame_stack": 2}).frame_stack == 2


def test_value_norm_standardises_returns_and_inverts():
    from embodied_algos.edpf_bdr.trainer import ValueNorm

    norm = ValueNorm(beta=0.9)
    assert norm.stats == (0.0, 1.0)  # the identity before any update (value_norm: false stays here)
    g = torch.Generator().manual_seed(0)
    returns = -10.0 + 0.5 * torch.randn(4096, generator=g)
    norm.update(returns)  # debiased: one update gives the batch's own statistics
    mean, std = norm.stats
    assert mean == pytest.approx(float(returns.mean()), abs=1e-6)
    assert std == pytest.approx(float(returns.std(unbiased=False)), rel=1e-4)
    z = norm.normalize(returns)
    assert float(z.mean()) == pytest.approx(0.0, abs=1e-5) and float(z.std()) == pytest.approx(1.0, rel=1e-3)
    assert torch.allclose(norm.denormalize(z), returns, atol=1e-5)
    norm.update(returns + 2.0)  # the EMA moves towards the new batch
    assert mean < norm.stats[0] < mean + 2.0
