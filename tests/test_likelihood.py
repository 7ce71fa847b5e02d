"""pi^L's censored-Gaussian likelihood and O_pred's transition-model expectation, against independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sb3_mo2.offline.objectives import pred_objective
from sb3_mo2.options.networks import censored_gaussian_log_prob
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.transition_model import TransitionModel

LOW, HIGH = torch.tensor([-1.0, -0.5]), torch.tensor([1.0, 2.0])


def _norm_cdf(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def test_censored_likelihood_matches_scipy_per_dimension():
    mean = torch.tensor([[0.3, 1.5], [2.5, -3.0], [-0.2, 0.4]])
    log_std = torch.tensor([[-1.0, 0.2], [0.5, -0.3], [0.0, 0.0]])
    x = torch.tensor([[0.1, 2.0], [1.0, -0.5], [-1.0, 0.7]])  # interior, at a bound, both kinds
    got = censored_gaussian_log_prob(x, mean, log_std, LOW, HIGH)
    expected = []
    for row in range(3):
        total = 0.0
        for d in range(2):
            mu, sigma, a = mean[row, d].item(), math.exp(log_std[row, d].item()), x[row, d].item()
            if a >= HIGH[d].item():
                total += math.log(_norm_cdf((mu - HIGH[d].item()) / sigma))
            elif a <= LOW[d].item():
                total += math.log(_norm_cdf((LOW[d].item() - mu) / sigma))
            else:
                total += -0.5 * ((a - mu) / sigma) ** 2 - math.log(sigma * math.sqrt(2 * math.pi))
        expected.append(total)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-5, atol=1e-5)


def test_censored_likelihood_is_the_law_of_clipped_gaussian_samples():
    # Monte Carlo: the point masses are the shares of clipped samples; the density integrates to the rest
    mu, sigma = torch.tensor([0.6]), 0.7
    low, high = torch.tensor([-1.0]), torch.tensor([1.0])
    gen = torch.Generator().manual_seed(0)
    samples = (mu + sigma * torch.randn(400_000, 1, generator=gen)).clamp(-1.0, 1.0)
    log_std = torch.full((1,), math.log(sigma))
    p_high = censored_gaussian_log_prob(torch.tensor([1.0]), mu, log_std, low, high).exp().item()
    p_low = censored_gaussian_log_prob(torch.tensor([-1.0]), mu, log_std, low, high).exp().item()
    assert (samples == 1.0).float().mean().item() == pytest.approx(p_high, abs=3e-3)
    assert (samples == -1.0).float().mean().item() == pytest.approx(p_low, abs=3e-3)

    def density(a: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(a, dtype=torch.float64).reshape(-1, 1)
        return censored_gaussian_log_prob(x, mu.double(), log_std.double(), low.double(), high.double()).exp().numpy()

    grid = np.linspace(-1.0 + 1e-5, 1.0 - 1e-5, 20001)  # outside the at-a-bound tolerance
    inside = np.trapezoid(density(grid), grid)
    assert inside + p_high + p_low == pytest.approx(1.0, abs=1e-5)
    # and the density inside matches a histogram of the unclipped samples
    interior = samples[(samples > -1.0) & (samples < 1.0)]
    hist, edges = np.histogram(interior.numpy(), bins=10, range=(-0.9, 0.9))
    centres = (edges[:-1] + edges[1:]) / 2
    np.testing.assert_allclose(hist / (samples.numel() * (edges[1] - edges[0])), density(centres), rtol=0.03)


def test_censored_likelihood_gradients_are_finite_far_in_the_tails():
    mean = torch.tensor([[5.0, -5.0]], requires_grad=True)
    log_std = torch.tensor([[math.log(0.01), math.log(0.01)]], requires_grad=True)
    value = censored_gaussian_log_prob(torch.tensor([[-1.0, 2.0]]), mean, log_std, LOW, HIGH)  # both at the far bound
    value.backward()
    assert torch.isfinite(value).all() and value.item() < -1e5
    assert torch.isfinite(mean.grad).all() and torch.isfinite(log_std.grad).all()


def test_option_policy_censored_model_round_trips_and_acts_consistently(tmp_path):
    torch.manual_seed(0)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=3, net_arch=(16,), likelihood="censored")
    assert options.mean_range == 5.0
    states = torch.randn(7, 4)
    actions = torch.tensor([[1.0, -1.0]]).expand(7, 2)
    out = options.evaluate(states, actions)
    mean, log_std = options.low_level(options.normalizer(states))
    bounds = torch.tensor([-1.0, -1.0]), torch.tensor([1.0, 1.0])
    reference = censored_gaussian_log_prob(actions.unsqueeze(-2), mean, log_std, *bounds)
    torch.testing.assert_close(out.log_pi_low, reference)
    # numpy acting: the deterministic action is clip(mean) with the widened mean range
    for o in range(3):
        np.testing.assert_allclose(
            options.act(states[0].numpy(), o, deterministic=True), mean[0, o].clamp(-1, 1).detach().numpy(), atol=1e-5
        )
    path = tmp_path / "censored.pt"
    options.save(path)
    payload = torch.load(path, weights_only=True)
    assert payload["format_version"] == 2 and payload["config"]["likelihood"] == "censored"
    loaded = OptionPolicy.load(path)
    assert loaded.likelihood == "censored" and loaded.mean_range == 5.0
    torch.testing.assert_close(loaded.evaluate(states, actions).log_pi_low, out.log_pi_low)


def test_gaussian_options_files_stay_readable_by_older_releases(tmp_path):
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=2, net_arch=(8,))
    options.save(tmp_path / "g.pt")
    payload = torch.load(tmp_path / "g.pt", weights_only=True)
    assert payload["format_version"] == 1 and "likelihood" not in payload["config"]
    assert OptionPolicy.load(tmp_path / "g.pt").likelihood == "gaussian"


def _quadrature_expected_log_prob(model: TransitionModel, state, onehot, action, n_points: int = 40) -> float:
    """E_{s_f ~ p~T}[log p~T(s_f)] by Gauss-Hermite quadrature per mixture component (a 2-dim product rule)."""
    with torch.no_grad():
        logits, means, sigmas = model._params(state, onehot, action)
        dist = model.distribution(state, onehot, action)
    nodes, weights = np.polynomial.hermite_e.hermegauss(n_points)
    weights = weights / weights.sum()
    grid = torch.tensor(np.stack(np.meshgrid(nodes, nodes, indexing="ij"), -1).reshape(-1, 2), dtype=torch.float64)
    grid_w = torch.tensor(np.outer(weights, weights).reshape(-1), dtype=torch.float64)
    w = torch.softmax(logits.double(), -1)
    total = 0.0
    for k in range(model.n_components):
        points = means[k].double() + sigmas[k].double() * grid
        total += w[k].item() * float((grid_w * dist.log_prob(points.float()).double()).sum())
    return total


def test_expected_log_prob_gradient_matches_quadrature_finite_differences():
    # the mixture weights depend on the action: sampling the component would drop that part of the gradient
    torch.manual_seed(3)
    model = TransitionModel(4, 2, 3, net_arch=(16,), n_components=3, sigma_min=0.05)
    state, onehot = torch.randn(4), torch.eye(3)[1]
    action = torch.tensor([0.3, -0.2])
    eps = 1e-3
    fd = []
    for d in range(2):
        step = torch.zeros(2)
        step[d] = eps
        plus = _quadrature_expected_log_prob(model, state, onehot, action + step)
        minus = _quadrature_expected_log_prob(model, state, onehot, action - step)
        fd.append((plus - minus) / (2 * eps))
    n = 20000
    a = action.expand(n, 2).clone().requires_grad_(True)
    gen = torch.Generator().manual_seed(0)
    values = model.expected_log_prob(state.expand(n, 4), onehot.expand(n, 3), a, generator=gen, detach_params=True)
    values.sum().backward()
    grads = a.grad.numpy()
    mean, err = grads.mean(0), grads.std(0) / math.sqrt(n)
    assert np.all(np.abs(mean - np.array(fd)) < 4 * err + 1e-3), (mean, fd, err)
    # and its value is unbiased
    assert values.mean().item() == pytest.approx(
        _quadrature_expected_log_prob(model, state, onehot, action), abs=4 * values.std().item() / math.sqrt(n)
    )


def test_pred_objective_clips_sampled_actions_to_the_bounds():
    # p~T sees only actions inside the bounds, even when pi^L's censored mean lies far beyond them
    torch.manual_seed(0)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=2, net_arch=(8,), likelihood="censored", mean_range=50.0)
    model = TransitionModel(4, 2, 2, net_arch=(8,), n_components=2)
    seen = []
    original = model._params

    def spy(states, onehot, actions, detach_params=False):
        seen.append(actions.detach())
        return original(states, onehot, actions, detach_params)

    model._params = spy
    states = torch.randn(2, 5, 4)
    actions = torch.rand(2, 5, 2) * 2 - 1
    post, out = options.posterior(states, actions)
    assert out.action_mean.abs().max() > 1.0
    pred_objective(
        post,
        out,
        states,
        torch.tensor([True, False]),
        model,
        1.0,
        model.max_log_prob,
        action_low=options.low_level.action_low,
        action_high=options.low_level.action_high,
    )
    assert seen and seen[0].abs().max() <= 1.0
