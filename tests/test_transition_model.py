"""TransitionModel p~T: mixture density, sigma floor and m, reparameterised sampling, detached parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sb3_mo2.options.transition_model import TransitionModel


def make_model(**kwargs) -> TransitionModel:
    torch.manual_seed(0)
    defaults = {
        "state_dim": 4,
        "action_dim": 2,
        "num_options": 3,
        "net_arch": (16, 16),
        "n_components": 4,
        "state_mean": [1.0, 2.0, 0.0, 0.0],
        "state_std": [2.0, 3.0, 1.0, 1.0],
    }
    defaults.update(kwargs)
    return TransitionModel(**defaults)


def inputs(n=6, seed=0):
    gen = torch.Generator().manual_seed(seed)
    states = torch.randn(n, 4, generator=gen) * 2
    onehot = torch.nn.functional.one_hot(torch.randint(0, 3, (n,), generator=gen), 3).float()
    actions = torch.rand(n, 2, generator=gen) * 2 - 1
    return states, onehot, actions


def test_max_log_prob_is_m():
    model = make_model()
    assert model.max_log_prob == pytest.approx(-math.log(2 * math.pi * 1e-6))  # d = 2
    assert model.max_log_prob == pytest.approx(11.978, abs=1e-3)
    model3 = make_model(target_dims=(0, 1, 2), sigma_min=1e-2)
    assert model3.max_log_prob == pytest.approx(-1.5 * math.log(2 * math.pi * 1e-4))


def test_log_prob_matches_manual_mixture():
    model = make_model()
    states, onehot, actions = inputs()
    terminal = torch.randn(6, 4) * 2
    log_p = model.log_prob(terminal, states, onehot, actions)
    logits, means, sigmas = model._params(states, onehot, actions)
    ref = []
    for i in range(6):
        x = terminal[i, :2].double().numpy()
        w = torch.log_softmax(logits[i], -1).double().detach().numpy()
        mu, sd = means[i].double().detach().numpy(), sigmas[i].double().detach().numpy()
        comp = w + (-0.5 * ((x - mu) / sd) ** 2 - np.log(sd) - 0.5 * np.log(2 * np.pi)).sum(-1)
        ref.append(np.logaddexp.reduce(comp))
    np.testing.assert_allclose(log_p.detach().double().numpy(), ref, atol=1e-4)
    # the means are offsets from the start state's xy
    torch.testing.assert_close(model.project(states), states[:, :2])


def test_sigma_floor_bounds_the_density():
    model = make_model()
    with torch.no_grad():
        model.net[-1].bias[4 + 8 :] = -1e3  # every spread output far negative -> sigma -> sigma_min
        model.net[-1].weight.zero_()
    states, onehot, actions = inputs()
    _, _, sigmas = model._params(states, onehot, actions)
    assert (sigmas >= 1e-3).all()
    torch.testing.assert_close(sigmas, torch.full_like(sigmas, 1e-3))
    _, means, _ = model._params(states, onehot, actions)
    log_p = model.log_prob_projected(means[:, 0], states, onehot, actions)  # at a component mean: the peak
    assert (log_p <= model.max_log_prob + 1e-4).all()
    assert log_p.max().item() > model.max_log_prob - math.log(4) - 1e-3  # one component of weight >= 1/4 reaches it


def test_samples_follow_the_mixture_and_are_reparameterised():
    model = make_model(n_components=2)
    states, onehot, actions = inputs(1)
    n = 20000
    s, o, a = states.expand(n, -1), onehot.expand(n, -1), actions.expand(n, -1).clone().requires_grad_(True)
    gen = torch.Generator().manual_seed(3)
    samples = model.sample(s, o, a, generator=gen)
    dist = model.distribution(states, onehot, actions)
    torch.testing.assert_close(samples.mean(0), dist.mean[0].detach(), atol=0.05 * dist.stddev.max().item(), rtol=0)
    torch.testing.assert_close(samples.std(0), dist.stddev[0].detach(), rtol=0.05, atol=0)
    samples.sum().backward()
    assert a.grad is not None and a.grad.abs().sum() > 0  # gradient through the chosen component's mean / sigma
    gen2 = torch.Generator().manual_seed(3)
    torch.testing.assert_close(model.sample(s, o, a, generator=gen2), samples)


def test_sample_and_log_prob_consistent():
    model = make_model()
    states, onehot, actions = inputs()
    samples, log_p = model.sample_and_log_prob(states, onehot, actions, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(log_p, model.log_prob_projected(samples, states, onehot, actions))


def test_detached_params_pass_gradient_to_inputs_only():
    model = make_model()
    states, onehot, actions = inputs()
    actions.requires_grad_(True)
    _, log_p = model.sample_and_log_prob(states, onehot, actions, detach_params=True)
    log_p.sum().backward()
    assert actions.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.parameters())
    model.log_prob(states, states, onehot, actions).sum().backward()
    assert all(p.grad is not None for p in model.parameters())


def test_config_round_trip_and_validation():
    model = make_model(target_dims=(1, 0))
    clone = TransitionModel.from_config(model.config(), model.state_dict())
    states, onehot, actions = inputs()
    torch.testing.assert_close(
        clone.log_prob(states, states, onehot, actions), model.log_prob(states, states, onehot, actions)
    )
    with pytest.raises(ValueError, match="target_dims"):
        make_model(target_dims=(0, 7))
    with pytest.raises(ValueError, match="sigma_min"):
        make_model(sigma_min=0.0)
