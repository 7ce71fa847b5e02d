"""Categorical MPO losses against analytic references (float64)."""

from __future__ import annotations

import math

import pytest
import torch as th
import torch.nn.functional as F

from sb3_mo2.mpo.losses import (
    MPO_FLOAT_EPSILON,
    categorical_mpo_loss,
    categorical_mpo_update,
    dual_value,
    e_step,
    intra_option_target,
    inverse_dual_value,
)

B, A = 64, 5


@pytest.fixture
def batch() -> dict[str, th.Tensor]:
    gen = th.Generator().manual_seed(0)
    return {
        "q": th.randn(B, A, generator=gen, dtype=th.float64) * 3.0,
        "target_logits": th.randn(B, A, generator=gen, dtype=th.float64),
        "online_logits": th.randn(B, A, generator=gen, dtype=th.float64),
    }


def kl_q_target(q: th.Tensor, target_logits: th.Tensor, eta: float) -> th.Tensor:
    """Brute-force KL(q || pi_target) with q built by explicit normalisation of pi_target * exp(Q / eta)."""
    prior = F.softmax(target_logits, -1)
    unnorm = prior * th.exp(q / eta)
    q_probs = unnorm / unnorm.sum(-1, keepdim=True)
    return (q_probs * (q_probs.log() - prior.log())).sum(-1).mean()


def solve_eta(q: th.Tensor, target_logits: th.Tensor, epsilon: float) -> float:
    """Bisection on log eta: KL(q_eta || pi_target) decreases in eta."""
    lo, hi = -8.0, 8.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if kl_q_target(q, target_logits, math.exp(mid)) > epsilon:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def test_e_step_matches_explicit_normalisation(batch):
    eta = th.tensor(0.7, dtype=th.float64)
    log_q, _ = e_step(batch["q"], F.log_softmax(batch["target_logits"], -1), eta, 0.1)
    prior = F.softmax(batch["target_logits"], -1)
    expected = prior * th.exp(batch["q"] / 0.7)
    expected = expected / expected.sum(-1, keepdim=True)
    th.testing.assert_close(log_q.exp(), expected)
    assert not log_q.requires_grad


def test_temperature_gradient_is_epsilon_minus_kl_and_zero_at_the_optimum(batch):
    epsilon = 0.1
    target_log_probs = F.log_softmax(batch["target_logits"], -1)
    for eta_value in (0.3, 1.0, 4.0):
        eta = th.tensor(eta_value, dtype=th.float64, requires_grad=True)
        _, loss = e_step(batch["q"], target_log_probs, eta, epsilon)
        (grad,) = th.autograd.grad(loss, eta)
        expected = epsilon - kl_q_target(batch["q"], batch["target_logits"], eta_value)
        assert float(grad) == pytest.approx(float(expected), abs=1e-10)
    # at the eta where the E-step constraint is active, the dual is stationary
    eta_star = solve_eta(batch["q"], batch["target_logits"], epsilon)
    eta = th.tensor(eta_star, dtype=th.float64, requires_grad=True)
    _, loss = e_step(batch["q"], target_log_probs, eta, epsilon)
    (grad,) = th.autograd.grad(loss, eta)
    assert abs(float(grad)) < 1e-9
    assert float(kl_q_target(batch["q"], batch["target_logits"], eta_star)) == pytest.approx(epsilon, abs=1e-9)


def test_kl_dual_gradient_is_epsilon_kl_minus_kl(batch):
    epsilon_kl = 0.05
    alpha = th.tensor(0.8, dtype=th.float64, requires_grad=True)
    eta = th.tensor(1.0, dtype=th.float64, requires_grad=True)
    out = categorical_mpo_loss(batch["online_logits"], batch["target_logits"], batch["q"], eta, alpha, 0.1, epsilon_kl)
    (grad,) = th.autograd.grad(out.loss_kl_dual, alpha)
    target = F.softmax(batch["target_logits"], -1)
    kl = (target * (F.log_softmax(batch["target_logits"], -1) - F.log_softmax(batch["online_logits"], -1))).sum(-1).mean()
    assert float(grad) == pytest.approx(float(epsilon_kl - kl), abs=1e-12)
    assert float(out.kl) == pytest.approx(float(kl), abs=1e-12)


def test_dual_losses_give_no_gradient_to_the_networks_and_policy_losses_none_to_the_duals(batch):
    online = batch["online_logits"].clone().requires_grad_(True)
    target = batch["target_logits"].clone().requires_grad_(True)
    q = batch["q"].clone().requires_grad_(True)
    eta = th.tensor(1.0, dtype=th.float64, requires_grad=True)
    alpha = th.tensor(0.5, dtype=th.float64, requires_grad=True)
    out = categorical_mpo_loss(online, target, q, eta, alpha, 0.1, 0.01)
    for dual_loss in (out.loss_temperature, out.loss_kl_dual):
        grads = th.autograd.grad(dual_loss, (online, target, q), allow_unused=True, retain_graph=True)
        assert all(g is None or th.count_nonzero(g) == 0 for g in grads)
    grads = th.autograd.grad(out.loss_policy + out.loss_kl, (eta, alpha, target, q), allow_unused=True)
    assert all(g is None or th.count_nonzero(g) == 0 for g in grads)


def test_m_step_gradient_matches_the_analytic_form(batch):
    alpha_value = 0.7
    online = batch["online_logits"].clone().requires_grad_(True)
    eta = th.tensor(0.9, dtype=th.float64)
    out = categorical_mpo_loss(
        online, batch["target_logits"], batch["q"], eta, th.tensor(alpha_value, dtype=th.float64), 0.1, 0.01
    )
    (grad,) = th.autograd.grad(out.loss_policy + out.loss_kl, online)
    # d/dlogits [-sum (q + alpha pi') log softmax(l)] = (1 + alpha) softmax(l) - (q + alpha pi'), per state / B
    weights = out.log_q.exp() + alpha_value * F.softmax(batch["target_logits"], -1)
    expected = ((1 + alpha_value) * F.softmax(batch["online_logits"], -1) - weights) / B
    th.testing.assert_close(grad, expected)


def test_fast_update_has_the_reference_gradients(batch):
    raw_eta = th.tensor(inverse_dual_value(0.8), dtype=th.float64, requires_grad=True)
    raw_alpha = th.tensor(inverse_dual_value(0.3), dtype=th.float64, requires_grad=True)
    online = batch["online_logits"].clone().requires_grad_(True)
    ref = categorical_mpo_loss(
        online, batch["target_logits"], batch["q"], dual_value(raw_eta), dual_value(raw_alpha), 0.1, 0.02
    )
    ref_grads = th.autograd.grad(ref.total, (online, raw_eta, raw_alpha))

    online_fast = batch["online_logits"].clone().requires_grad_(True)
    with th.no_grad():
        eta, alpha = dual_value(raw_eta), dual_value(raw_alpha)
    fast = categorical_mpo_update(online_fast, batch["target_logits"], batch["q"], eta, alpha, 0.1, 0.02)
    (logit_grad,) = th.autograd.grad(fast.policy_surrogate, online_fast)
    th.testing.assert_close(logit_grad, ref_grads[0])
    th.testing.assert_close(fast.grad_temperature * th.sigmoid(raw_eta.detach()), ref_grads[1])
    th.testing.assert_close(fast.grad_kl_dual * th.sigmoid(raw_alpha.detach()), ref_grads[2])
    th.testing.assert_close(fast.kl, ref.kl)
    th.testing.assert_close(fast.kl_q, ref.kl_q)
    assert fast.diagnostics is not None
    for name in ("loss_policy", "loss_temperature", "loss_kl_dual", "entropy_q", "entropy_pi"):
        th.testing.assert_close(fast.diagnostics[name], getattr(ref, name).detach())


def test_dual_parameterisation_round_trips():
    for value in (1e-4, 0.1, 1.0, 30.0):
        raw = th.tensor(inverse_dual_value(value), dtype=th.float64)
        assert float(dual_value(raw)) == pytest.approx(value, rel=1e-9)
    assert float(dual_value(th.tensor(-18.0))) > MPO_FLOAT_EPSILON
    with pytest.raises(ValueError, match="dual variable must be"):
        inverse_dual_value(0.0)


def test_intra_option_target():
    gen = th.Generator().manual_seed(1)
    rewards, next_q = th.randn(6, 1, generator=gen), th.randn(6, 3, generator=gen)
    next_logits = th.randn(6, 3, generator=gen)
    actions = th.tensor([[0], [1], [2], [0], [1], [2]])
    dones = th.tensor([[0.0], [0.0], [1.0], [0.0], [0.0], [0.0]])
    discounts = th.tensor([[0.9], [0.81], [0.9], [0.9], [0.5], [0.9]])
    betas = th.tensor([[1.0], [0.0], [0.3], [0.3], [1.0], [0.6]])
    value = (F.softmax(next_logits, -1) * next_q).sum(-1, keepdim=True)
    q_same = next_q.gather(1, actions)
    expected = rewards + (1 - dones) * discounts * ((1 - betas) * q_same + betas * value)
    th.testing.assert_close(intra_option_target(rewards, dones, discounts, next_q, next_logits, actions, betas), expected)
    # beta = None is the semi-MDP / plain TD(0) target r + discount * V(s')
    th.testing.assert_close(
        intra_option_target(rewards, dones, discounts, next_q, next_logits, actions, None),
        rewards + (1 - dones) * discounts * value,
    )


def _random_masks(batch_size: int, n_actions: int, seed: int) -> th.Tensor:
    gen = th.Generator().manual_seed(seed)
    masks = th.rand(batch_size, n_actions, generator=gen) < 0.6
    masks[th.arange(batch_size), th.randint(n_actions, (batch_size,), generator=gen)] = True  # >= 1 available per row
    return masks


def test_masked_update_equals_the_update_over_the_available_actions_alone(batch):
    """Row by row, masking is the same as deleting the unavailable actions (an independent reference)."""
    masks = _random_masks(B, A, seed=3)
    eta, alpha = th.tensor(0.6, dtype=th.float64), th.tensor(0.4, dtype=th.float64)
    online = batch["online_logits"].clone().requires_grad_(True)
    masked = categorical_mpo_update(online, batch["target_logits"], batch["q"], eta, alpha, 0.1, 0.02, action_masks=masks)
    (grad,) = th.autograd.grad(masked.policy_surrogate, online)
    assert th.isfinite(grad).all() and (grad[~masks] == 0).all()

    kl_q, kl, entropy_q, entropy_pi = [], [], [], []
    for row in range(B):
        keep = masks[row]
        online_row = batch["online_logits"][row : row + 1, keep].clone().requires_grad_(True)
        ref = categorical_mpo_loss(
            online_row, batch["target_logits"][row : row + 1, keep], batch["q"][row : row + 1, keep], eta, alpha, 0.1, 0.02
        )
        (ref_grad,) = th.autograd.grad(ref.loss_policy + ref.loss_kl, online_row)
        th.testing.assert_close(grad[row, keep] * B, ref_grad[0])  # the batch mean divides by B
        kl_q.append(ref.kl_q)
        kl.append(ref.kl)
        entropy_q.append(ref.entropy_q)
        entropy_pi.append(ref.entropy_pi)
    th.testing.assert_close(masked.kl_q, th.stack(kl_q).mean())
    th.testing.assert_close(masked.kl, th.stack(kl).mean())
    th.testing.assert_close(masked.grad_temperature, 0.1 - th.stack(kl_q).mean())
    assert masked.diagnostics is not None
    th.testing.assert_close(masked.diagnostics["entropy_q"], th.stack(entropy_q).mean())
    th.testing.assert_close(masked.diagnostics["entropy_pi"], th.stack(entropy_pi).mean())


def test_masked_reference_loss_and_fast_update_agree(batch):
    masks = _random_masks(B, A, seed=4)
    raw_eta = th.tensor(inverse_dual_value(0.8), dtype=th.float64, requires_grad=True)
    raw_alpha = th.tensor(inverse_dual_value(0.3), dtype=th.float64, requires_grad=True)
    online = batch["online_logits"].clone().requires_grad_(True)
    ref = categorical_mpo_loss(
        online, batch["target_logits"], batch["q"], dual_value(raw_eta), dual_value(raw_alpha), 0.1, 0.02, action_masks=masks
    )
    ref_grads = th.autograd.grad(ref.total, (online, raw_eta, raw_alpha))
    assert all(th.isfinite(g).all() for g in ref_grads)
    online_fast = batch["online_logits"].clone().requires_grad_(True)
    with th.no_grad():
        eta, alpha = dual_value(raw_eta), dual_value(raw_alpha)
    fast = categorical_mpo_update(online_fast, batch["target_logits"], batch["q"], eta, alpha, 0.1, 0.02, action_masks=masks)
    (logit_grad,) = th.autograd.grad(fast.policy_surrogate, online_fast)
    th.testing.assert_close(logit_grad, ref_grads[0])
    th.testing.assert_close(fast.grad_temperature * th.sigmoid(raw_eta.detach()), ref_grads[1])
    th.testing.assert_close(fast.grad_kl_dual * th.sigmoid(raw_alpha.detach()), ref_grads[2])
    assert (ref.log_q[~masks] == float("-inf")).all()  # q puts exactly zero mass on unavailable actions


def test_all_true_masks_change_nothing(batch):
    masks = th.ones(B, A, dtype=th.bool)
    eta, alpha = th.tensor(0.6, dtype=th.float64), th.tensor(0.4, dtype=th.float64)
    grads = []
    for action_masks in (None, masks):
        online = batch["online_logits"].clone().requires_grad_(True)
        update = categorical_mpo_update(
            online, batch["target_logits"], batch["q"], eta, alpha, 0.1, 0.02, action_masks=action_masks
        )
        grads.append((th.autograd.grad(update.policy_surrogate, online)[0], update.kl, update.kl_q))
    for unmasked, masked in zip(*grads):
        th.testing.assert_close(masked, unmasked, rtol=0, atol=0)


def test_masked_bootstrap_value_is_the_value_over_the_available_actions():
    gen = th.Generator().manual_seed(2)
    rewards, next_q = th.randn(8, 1, generator=gen), th.randn(8, 4, generator=gen) * 10
    next_logits = th.randn(8, 4, generator=gen)
    actions = th.randint(4, (8, 1), generator=gen)
    dones, discounts, betas = th.zeros(8, 1), th.full((8, 1), 0.9), th.full((8, 1), 0.25)
    masks = _random_masks(8, 4, seed=5)
    expected = []
    for row in range(8):
        keep = masks[row]
        value = (F.softmax(next_logits[row, keep], -1) * next_q[row, keep]).sum()
        continuing = next_q[row, actions[row, 0]]
        expected.append(rewards[row, 0] + 0.9 * (0.75 * continuing + 0.25 * value))
    got = intra_option_target(rewards, dones, discounts, next_q, next_logits, actions, betas, next_action_masks=masks)
    th.testing.assert_close(got[:, 0], th.stack(expected))


def test_the_earlier_field_names_read_the_kl_dual_fields_and_warn(batch):
    eta, kl_dual = th.tensor(0.6, dtype=th.float64), th.tensor(0.4, dtype=th.float64)
    loss = categorical_mpo_loss(batch["online_logits"], batch["target_logits"], batch["q"], eta, kl_dual, 0.1, 0.02)
    update = categorical_mpo_update(batch["online_logits"], batch["target_logits"], batch["q"], eta, kl_dual, 0.1, 0.02)
    with pytest.warns(
        FutureWarning, match=r"CategoricalMPOLoss\.loss_alpha is deprecated, use CategoricalMPOLoss\.loss_kl_dual"
    ):
        assert loss.loss_alpha is loss.loss_kl_dual
    with pytest.warns(FutureWarning, match=r"CategoricalMPOUpdate\.grad_alpha is deprecated"):
        assert update.grad_alpha is update.grad_kl_dual
    assert update.diagnostics is not None and "loss_kl_dual" in update.diagnostics
