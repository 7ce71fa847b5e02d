"""O_bc, O_pred (eq. 9) and O_tran (eq. 7): values against independent references and gradient flow."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sb3_mo2.offline.objectives import (
    bc_objective,
    compute_losses,
    pred_mask,
    pred_objective,
    sample_termination_times,
    tran_objective,
)
from sb3_mo2.options.inference import hindsight_option_posterior
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.transition_model import TransitionModel


def make_models(num_options=3, seed=0):
    torch.manual_seed(seed)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=num_options, net_arch=(16, 16), controller_component_size=8)
    model = TransitionModel(4, 2, num_options, net_arch=(16, 16), n_components=2)
    return options, model


def make_batch(batch=4, seq_len=6, seed=0):
    gen = torch.Generator().manual_seed(seed)
    states = torch.randn(batch, seq_len, 4, generator=gen)
    actions = torch.rand(batch, seq_len, 2, generator=gen) * 2 - 1
    episode_start = torch.tensor([True, False] * (batch // 2))
    return states, actions, episode_start


def test_bc_is_mean_log_likelihood():
    options, _ = make_models()
    states, actions, _ = make_batch()
    post, out = options.posterior(states, actions)
    ref = hindsight_option_posterior(out.log_pi_low, out.controller_logits, out.termination_logits).log_likelihood.mean()
    torch.testing.assert_close(bc_objective(post), ref)


def test_pred_mask_counts_t0_only_at_episode_starts():
    mask = pred_mask(torch.tensor([True, False, True]), 4)
    np.testing.assert_array_equal(mask.numpy(), [[1, 1, 1, 1], [0, 1, 1, 1], [1, 1, 1, 1]])


def test_pred_objective_matches_loop_reference():
    options, model = make_models()
    states, actions, episode_start = make_batch()
    post, out = options.posterior(states, actions)
    alpha, m = 0.7, model.max_log_prob
    value, _ = pred_objective(post, out, states, episode_start, model, alpha, m, torch.Generator().manual_seed(5))

    # reference: replay the same random draws (action noise, then one Gaussian draw per component) term by term
    gen = torch.Generator().manual_seed(5)
    batch, seq_len, num_options = post.log_prior.shape
    action_noise = torch.randn(out.action_mean.shape, generator=gen)
    acts = (out.action_mean + out.action_log_std.exp() * action_noise).clamp(-1.0, 1.0)  # clipped like the env
    logits, means, sigmas = model._params(
        states.unsqueeze(-2).expand(-1, -1, num_options, -1),
        torch.eye(num_options).expand(batch, seq_len, -1, -1),
        acts,
    )
    gauss = torch.randn(means.shape, generator=gen)
    total, count = 0.0, 0
    for b in range(batch):
        for t in range(seq_len):
            if t == 0 and not episode_start[b]:
                continue
            count += 1
            inner = 0.0
            for o in range(num_options):
                mix = torch.distributions.MixtureSameFamily(
                    torch.distributions.Categorical(logits=logits[b, t, o]),
                    torch.distributions.Independent(torch.distributions.Normal(means[b, t, o], sigmas[b, t, o]), 1),
                )
                weights = torch.softmax(logits[b, t, o], -1)
                expected = sum(
                    weights[k] * mix.log_prob(means[b, t, o, k] + sigmas[b, t, o, k] * gauss[b, t, o, k])
                    for k in range(model.n_components)
                )
                inner = inner + post.log_prior[b, t, o].exp() * (expected - m)
            total = total + post.init_prob[b, t] * inner
    torch.testing.assert_close(value, alpha * total / count, rtol=1e-5, atol=1e-5)
    assert value.item() <= 0.0  # log p~T - m <= 0 with m = max_log_prob


def test_pred_objective_expectation_matches_closed_form():
    # p~T with one component and a sigma that ignores its inputs: E[log p~T(s_f)] = -(d/2) log(2 pi sigma^2) - d/2
    options, _ = make_models()
    torch.manual_seed(1)
    model = TransitionModel(4, 2, 3, net_arch=(8,), n_components=1)
    with torch.no_grad():
        model.net[-1].weight.zero_()
        model.net[-1].bias.copy_(torch.tensor([0.0, 0.1, -0.2, 0.3, -0.4]))
    states, actions, episode_start = make_batch(batch=64, seq_len=5)
    post, out = options.posterior(states, actions)
    sigma = model.sigma_min + torch.nn.functional.softplus(torch.tensor([0.3, -0.4]))
    expected_log_p = (-0.5 * torch.log(2 * math.pi * sigma**2) - 0.5).sum()
    m = 2.0
    mask = pred_mask(episode_start, 5)
    expected = (post.init_prob * mask).sum() / mask.sum() * (expected_log_p - m)
    gen = torch.Generator().manual_seed(0)
    estimates = [pred_objective(post, out, states, episode_start, model, 1.0, m, gen)[0].item() for _ in range(200)]
    assert np.mean(estimates) == pytest.approx(expected.item(), abs=4 * np.std(estimates) / np.sqrt(200) + 1e-6)


def test_gradient_flow_between_options_and_transition_model():
    options, model = make_models()
    states, actions, episode_start = make_batch()
    post, out = options.posterior(states, actions)
    o_pred, _ = pred_objective(
        post, out, states, episode_start, model, 1.0, model.max_log_prob, torch.Generator().manual_seed(0)
    )
    o_pred.backward()
    assert all(p.grad is None for p in model.parameters()), "p~T must get no gradient from O_pred"
    for name in ("controller", "low_level", "termination"):
        grads = [p.grad for p in getattr(options, name).parameters()]
        assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0, name

    options.zero_grad(set_to_none=True)
    post, out = options.posterior(states, actions)
    o_tran, _ = tran_objective(post, out, states, actions, model, "drop", torch.Generator().manual_seed(0))
    o_tran.backward()
    assert all(p.grad is None for p in options.parameters()), "the options must get no gradient from O_tran"
    assert all(p.grad is not None for p in model.parameters())


def test_termination_times_follow_first_success_law():
    # beta differs per step; with one option, P(k = t + j) = beta_{t+j} prod_{t < i < t+j} (1 - beta_i)
    betas = torch.tensor([0.5, 0.2, 0.6, 0.3, 0.9])
    seq_len = betas.numel()
    n = 40000
    logits = torch.logit(betas).view(1, seq_len, 1).expand(n, -1, -1)
    k = sample_termination_times(logits, torch.zeros(n, seq_len, dtype=torch.long), torch.Generator().manual_seed(0))
    for t in range(seq_len):
        survive = 1.0
        for j in range(t + 1, seq_len):
            p = survive * betas[j].item()
            assert (k[:, t] == j).float().mean().item() == pytest.approx(p, abs=0.012)
            survive *= 1 - betas[j].item()
        assert (k[:, t] == seq_len).float().mean().item() == pytest.approx(survive, abs=0.012)  # censored


def test_termination_times_use_each_steps_own_option():
    # option 0 always terminates, option 1 never: the option chosen at t decides
    logits = torch.tensor([50.0, -50.0]).expand(1, 4, 2)
    options = torch.tensor([[0, 1, 0, 1]])
    k = sample_termination_times(logits, options, torch.Generator().manual_seed(0))
    np.testing.assert_array_equal(k.numpy(), [[1, 4, 3, 4]])


def test_tran_objective_censoring_modes():
    options, model = make_models()
    states, actions, _ = make_batch()
    with torch.no_grad():
        options.termination.net[-1].bias.fill_(-50.0)  # nothing ever terminates
        options.termination.net[-1].weight.zero_()
    post, out = options.posterior(states, actions)
    dropped, frac = tran_objective(post, out, states, actions, model, "drop", torch.Generator().manual_seed(0))
    assert dropped.item() == 0.0 and frac.item() == 1.0
    last, _ = tran_objective(post, out, states, actions, model, "last", torch.Generator().manual_seed(0))
    # "last": every t < T-1 targets the snippet's last state, with the option drawn from pi^H(o_t | h_t)
    gen = torch.Generator().manual_seed(0)
    drawn = torch.multinomial(post.log_prior.exp().reshape(-1, 3), 1, generator=gen).reshape(4, 6)
    onehot = torch.nn.functional.one_hot(drawn, 3).float()
    log_p = model.log_prob(states[:, -1:].expand(-1, 6, -1), states, onehot, actions)
    torch.testing.assert_close(last, log_p[:, :-1].mean())
    with pytest.raises(ValueError, match="censored"):
        tran_objective(post, out, states, actions, model, "keep")


def test_compute_losses_methods():
    options, model = make_models()
    states, actions, episode_start = make_batch()
    ho2 = compute_losses(
        options, model, states, actions, episode_start, alpha=0.0, m=12.0, generator=torch.Generator().manual_seed(0)
    )
    post, _ = options.posterior(states, actions)
    torch.testing.assert_close(ho2.options_loss, -post.log_likelihood.mean())
    assert "pred" not in ho2.stats
    lim = compute_losses(
        options,
        model,
        states,
        actions,
        episode_start,
        alpha=0.0,
        m=12.0,
        max_switches=1,
        generator=torch.Generator().manual_seed(0),
    )
    post1, _ = options.posterior(states, actions, max_switches=1)
    torch.testing.assert_close(lim.options_loss, -post1.log_likelihood.mean())
    mo2 = compute_losses(
        options, model, states, actions, episode_start, alpha=1.0, m=12.0, generator=torch.Generator().manual_seed(0)
    )
    assert mo2.stats["pred"] < 0 and mo2.options_loss.item() == pytest.approx(-(mo2.stats["bc"] + mo2.stats["pred"]), rel=1e-5)
    assert 0 <= mo2.stats["switch_rate"] <= 1 and 0 <= mo2.stats["censored_frac"] <= 1


def _pred_from_leaves(termination_logits, action_mean, model, states, episode_start, log_pi_low, controller_logits, seed):
    """O_pred as a function of explicit leaf tensors (posterior recomputed from them), with fixed random draws."""
    post = hindsight_option_posterior(log_pi_low, controller_logits, termination_logits)
    from sb3_mo2.options.policy import OptionOutputs

    outputs = OptionOutputs(log_pi_low, controller_logits, termination_logits, action_mean, torch.full_like(action_mean, -1.0))
    value, _ = pred_objective(
        post, outputs, states, episode_start, model, 1.0, model.max_log_prob, torch.Generator().manual_seed(seed)
    )
    return value


def test_pred_gradient_wrt_terminations_and_actions_matches_finite_differences():
    """dO_pred / d(termination logits) and d(action means) equal central differences (same random draws), so neither
    the path through init_prob / pi^H nor the reparameterised action can be detached unnoticed; and more termination
    lowers O_pred (every term log p~T - m is <= 0: O_pred acts as a switching cost)."""
    torch.manual_seed(0)
    batch, seq_len, num_options = 2, 4, 3
    model = TransitionModel(4, 2, num_options, net_arch=(8,), n_components=1).double()
    gen = torch.Generator().manual_seed(3)
    states = torch.randn(batch, seq_len, 4, generator=gen, dtype=torch.float64)
    episode_start = torch.tensor([True, False])
    log_pi_low = torch.randn(batch, seq_len, num_options, generator=gen, dtype=torch.float64)
    controller_logits = torch.randn(batch, seq_len, num_options, generator=gen, dtype=torch.float64)
    termination_logits = torch.randn(batch, seq_len, num_options, generator=gen, dtype=torch.float64).requires_grad_(True)
    action_mean = (0.5 * torch.randn(batch, seq_len, num_options, 2, generator=gen, dtype=torch.float64)).requires_grad_(True)
    args = (model, states, episode_start, log_pi_low, controller_logits, 11)

    value = _pred_from_leaves(termination_logits, action_mean, *args)
    grad_beta, grad_action = torch.autograd.grad(value, (termination_logits, action_mean))

    def central(leaf: torch.Tensor, index: tuple[int, ...], other_is_beta: bool) -> float:
        eps = 1e-6
        plus, minus = leaf.detach().clone(), leaf.detach().clone()
        plus[index] += eps
        minus[index] -= eps
        if other_is_beta:
            f_plus = _pred_from_leaves(termination_logits.detach(), plus, *args)
            f_minus = _pred_from_leaves(termination_logits.detach(), minus, *args)
        else:
            f_plus = _pred_from_leaves(plus, action_mean.detach(), *args)
            f_minus = _pred_from_leaves(minus, action_mean.detach(), *args)
        return float((f_plus - f_minus) / (2 * eps))

    for index in [(0, 1, 0), (0, 2, 1), (1, 3, 2), (1, 1, 1), (0, 3, 0)]:
        assert grad_beta[index].item() == pytest.approx(central(termination_logits, index, False), rel=1e-4, abs=1e-8)
    for index in [(0, 1, 0, 0), (1, 2, 1, 1), (1, 3, 2, 0)]:
        assert grad_action[index].item() == pytest.approx(central(action_mean, index, True), rel=1e-4, abs=1e-8)
    assert grad_action.abs().sum() > 0
    # t = 0 of a snippet that starts mid-episode is not counted; beta at t = 0 is unused by the posterior
    assert (grad_beta[:, 0] == 0).all()
    # raising every termination logit (more switching) lowers O_pred
    with torch.no_grad():
        higher = _pred_from_leaves(termination_logits + 0.5, action_mean, *args)
    assert higher.item() < value.item()
    assert grad_beta[:, 1:].sum().item() < 0
