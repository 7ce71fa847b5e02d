"""The option-transition model p~T(s_f | s, o, a) (paper section 3.2): a diagonal Gaussian mixture over a projection
of the option's terminal state.

The network (appendix A: feed-forward (256, 256), ELU) reads ``concat(normalised s, one-hot o, a)`` and outputs, per
component k, a logit, a mean and a standard deviation over the ``d`` predicted dims (default: the xy position,
state dims 0 and 1 in both maze layouts). Means are predicted as ``proj(s) + scale * output`` (the offset from where
the option starts, in units of the dataset's spread) and standard deviations as ``sigma_min + scale * softplus(.)``,
so ``sigma >= sigma_min`` everywhere and the density can never exceed ``exp(max_log_prob)`` with
``max_log_prob = -(d / 2) log(2 pi sigma_min^2)`` (the ``m`` of eq. 9). Densities are in the state's own units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch.distributions import Categorical, Independent, MixtureSameFamily, Normal

from sb3_mo2.options.networks import StateNormalizer, mlp

__all__ = ["TransitionModel"]


class TransitionModel(nn.Module):
    """p~T(s_f | s, o, a), a ``n_components``-component diagonal GMM over ``s_f[..., target_dims]``.

    :param state_dim: D
    :param action_dim: A
    :param num_options: M (the option enters as a one-hot vector)
    :param net_arch: hidden layers (paper: (256, 256))
    :param n_components: mixture components (paper: 4)
    :param target_dims: state dims that are predicted (default ``(0, 1)``, the xy position)
    :param sigma_min: floor of every component's standard deviation (paper: 1e-3)
    :param state_mean: state mean for input normalisation (``None``: none)
    :param state_std: state std for input normalisation and for the scale of the predicted offsets / spreads
    """

    # buffers, declared for type checkers (nn.Module holds them)
    target_index: torch.Tensor
    target_scale: torch.Tensor

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        num_options: int,
        net_arch: Sequence[int] = (256, 256),
        n_components: int = 4,
        target_dims: Sequence[int] = (0, 1),
        sigma_min: float = 1e-3,
        state_mean: Any = None,
        state_std: Any = None,
    ) -> None:
        super().__init__()
        target_dims = [int(d) for d in target_dims]
        if not target_dims or any(not 0 <= d < state_dim for d in target_dims) or len(set(target_dims)) != len(target_dims):
            raise ValueError(f"target_dims must be distinct state dims in [0, {state_dim}), got {target_dims}")
        if n_components < 1:
            raise ValueError(f"n_components must be >= 1, got {n_components}")
        if sigma_min <= 0:
            raise ValueError(f"sigma_min must be positive, got {sigma_min}")
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.num_options = int(num_options)
        self.net_arch = [int(w) for w in net_arch]
        self.n_components = int(n_components)
        self.target_dims = target_dims
        self.target_dim = len(target_dims)
        self.sigma_min = float(sigma_min)

        mean = None if state_mean is None else torch.as_tensor(state_mean, dtype=torch.float32)
        std = None if state_std is None else torch.as_tensor(state_std, dtype=torch.float32)
        self.normalizer = StateNormalizer(self.state_dim, mean, std)
        self.register_buffer("target_index", torch.tensor(target_dims, dtype=torch.long))
        self.register_buffer("target_scale", self.normalizer.std[target_dims].clone())
        k, d = self.n_components, self.target_dim
        self.net = mlp(self.state_dim + self.num_options + self.action_dim, self.net_arch, k * (1 + 2 * d))

    @property
    def max_log_prob(self) -> float:
        """m = -(d/2) log(2 pi sigma_min^2): the largest log-density the model can reach."""
        return -0.5 * self.target_dim * math.log(2 * math.pi * self.sigma_min**2)

    def project(self, states: torch.Tensor) -> torch.Tensor:
        """The predicted part of a state, ``states[..., target_dims]``."""
        return states.index_select(-1, self.target_index)

    def _params(
        self, states: torch.Tensor, options_onehot: torch.Tensor, actions: torch.Tensor, detach_params: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        # The first layer on [s, o, a] is W_s s + W_o o + W_a a + b, computed part by part on each input's own shape and
        # broadcast: O_pred passes states [B, T, 1, D] shared by the M options' [B, T, M, A] actions, so the state part
        # runs once per (b, t) instead of M times, and no [..., D + M + A] input is copied together.
        # detach_params: gradients reach the inputs but not the model's parameters (O_pred trains the options only).
        def param(t: torch.Tensor) -> torch.Tensor:
            return t.detach() if detach_params else t

        first, *rest = self.net
        assert isinstance(first, nn.Linear)
        weight, d_s, d_o = param(first.weight), self.state_dim, self.num_options
        x = F.linear(self.normalizer(states), weight[:, :d_s], param(first.bias))
        x = x + F.linear(options_onehot.to(states.dtype), weight[:, d_s : d_s + d_o])
        x = x + F.linear(actions, weight[:, d_s + d_o :])
        for module in rest:
            x = F.linear(x, param(module.weight), param(module.bias)) if isinstance(module, nn.Linear) else module(x)
        return self._mixture_params(x, states)

    def _mixture_params(self, x: torch.Tensor, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The network's output ``[..., K (1 + 2 d)]`` as mixture logits, means (offsets from the projected state, in
        units of its std) and standard deviations (``sigma_min`` plus a softplus)."""
        k, d = self.n_components, self.target_dim
        offsets = x[..., k : k + k * d].unflatten(-1, (k, d))
        spreads = x[..., k + k * d :].unflatten(-1, (k, d))
        means = self.project(states).unsqueeze(-2) + self.target_scale * offsets
        return x[..., :k], means, self.sigma_min + self.target_scale * F.softplus(spreads)

    def distribution(
        self, states: torch.Tensor, options_onehot: torch.Tensor, actions: torch.Tensor, detach_params: bool = False
    ) -> MixtureSameFamily:
        """p~T(. | s, o, a) over the projected terminal state, batch shape ``states.shape[:-1]``.

        :param states: ``[..., D]`` option start states
        :param options_onehot: ``[..., M]`` one-hot options
        :param actions: ``[..., A]`` actions
        :param detach_params: block gradients into the model's parameters (they still reach the inputs)
        """
        return _mixture(*self._params(states, options_onehot, actions, detach_params))

    def log_prob(
        self,
        terminal_states: torch.Tensor,
        states: torch.Tensor,
        options_onehot: torch.Tensor,
        actions: torch.Tensor,
        detach_params: bool = False,
    ) -> torch.Tensor:
        """``log p~T(proj(s_f) | s, o, a)``.

        :param terminal_states: ``[..., D]`` full terminal states (projected here)
        :param states: ``[..., D]``
        :param options_onehot: ``[..., M]``
        :param actions: ``[..., A]``
        :param detach_params: block gradients into the model's parameters
        :return: ``[...]``
        """
        return self.log_prob_projected(self.project(terminal_states), states, options_onehot, actions, detach_params)

    def log_prob_projected(
        self,
        targets: torch.Tensor,
        states: torch.Tensor,
        options_onehot: torch.Tensor,
        actions: torch.Tensor,
        detach_params: bool = False,
    ) -> torch.Tensor:
        """Like :meth:`log_prob` with already projected targets ``[..., d]``."""
        return self.distribution(states, options_onehot, actions, detach_params).log_prob(targets)

    def sample(
        self,
        states: torch.Tensor,
        options_onehot: torch.Tensor,
        actions: torch.Tensor,
        generator: torch.Generator | None = None,
        detach_params: bool = False,
    ) -> torch.Tensor:
        """Draw projected terminal states ``[..., d]``: the component is sampled, the Gaussian part reparameterised.

        Gradients flow through the chosen component's mean and standard deviation (and through them to the
        inputs), not through the choice of the component.
        """
        return self.sample_and_log_prob(states, options_onehot, actions, generator, detach_params)[0]

    def sample_and_log_prob(
        self,
        states: torch.Tensor,
        options_onehot: torch.Tensor,
        actions: torch.Tensor,
        generator: torch.Generator | None = None,
        detach_params: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`sample` plus the mixture log-density of the samples under the same network pass.

        :return: samples ``[..., d]`` and ``log p~T(sample | s, o, a)`` ``[...]`` (differentiable in both)
        """
        logits, means, sigmas = self._params(states, options_onehot, actions, detach_params)
        probs = torch.softmax(logits.detach(), dim=-1).reshape(-1, self.n_components)
        component = torch.multinomial(probs, 1, generator=generator).reshape(*logits.shape[:-1], 1, 1)
        component = component.expand(*logits.shape[:-1], 1, self.target_dim)
        mean_k = means.gather(-2, component).squeeze(-2)
        sigma_k = sigmas.gather(-2, component).squeeze(-2)
        noise = torch.randn(mean_k.shape, generator=generator, dtype=mean_k.dtype, device=mean_k.device)
        samples = mean_k + sigma_k * noise
        return samples, _mixture(logits, means, sigmas).log_prob(samples)

    def expected_log_prob(
        self,
        states: torch.Tensor,
        options_onehot: torch.Tensor,
        actions: torch.Tensor,
        generator: torch.Generator | None = None,
        detach_params: bool = False,
    ) -> torch.Tensor:
        """An unbiased, fully differentiable estimate of ``E_{s_f ~ p~T(. | s, o, a)}[log p~T(s_f | s, o, a)]``.

        The expectation over the mixture component is taken exactly, ``sum_k w_k(s, o, a) E_{N_k}[log p~T(s_f)]``,
        with one reparameterised draw from each component k. Sampling the component instead (as :meth:`sample` does)
        drops the gradient through the mixture weights ``w_k`` (the score-function term of the discrete choice), which
        biases O_pred's gradient whenever p~T has more than one component; this estimator keeps that term at the cost
        of K log-density evaluations per input.

        :param states: ``[..., D]`` option start states
        :param options_onehot: ``[..., M]``
        :param actions: ``[..., A]``
        :param generator: randomness of the K Gaussian draws
        :param detach_params: block gradients into the model's parameters (they still reach the inputs)
        :return: ``[...]``
        """
        logits, means, sigmas = self._params(states, options_onehot, actions, detach_params)
        noise = torch.randn(means.shape, generator=generator, dtype=means.dtype, device=means.device)
        draws = means + sigmas * noise  # [..., K, d]: one draw per component
        # log p~T of every component's draw j under the whole mixture, written out (one fused pass instead of
        # MixtureSameFamily's per-draw broadcasting): z[..., j, c, :] = (draw_j - mean_c) / sigma_c
        log_w = torch.log_softmax(logits, dim=-1)  # [..., K]
        z = (draws.unsqueeze(-2) - means.unsqueeze(-3)) / sigmas.unsqueeze(-3)  # [..., K draws, K components, d]
        log_normal = -0.5 * (z * z).sum(-1) - torch.log(sigmas).sum(-1).unsqueeze(-2)  # [..., K, K]
        log_normal = log_normal - 0.5 * self.target_dim * math.log(2 * math.pi)
        log_p = torch.logsumexp(log_w.unsqueeze(-2) + log_normal, dim=-1)  # [..., K draws]
        return (log_w.exp() * log_p).sum(-1)

    def config(self) -> dict[str, Any]:
        """The constructor arguments (without weights) as plain Python values."""
        return {
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "num_options": self.num_options,
            "net_arch": list(self.net_arch),
            "n_components": self.n_components,
            "target_dims": list(self.target_dims),
            "sigma_min": self.sigma_min,
            "normalize_states": self.normalizer.enabled,
        }

    @classmethod
    def from_config(cls, config: dict[str, Any], state_dict: dict[str, torch.Tensor]) -> TransitionModel:
        """Rebuild a model from :meth:`config` and a state dict."""
        config = dict(config)
        if config.pop("normalize_states", False):
            config["state_mean"] = state_dict["normalizer.mean"]
            config["state_std"] = state_dict["normalizer.std"]
        model = cls(**config)
        model.load_state_dict(state_dict)
        return model


def _mixture(logits: torch.Tensor, means: torch.Tensor, sigmas: torch.Tensor) -> MixtureSameFamily:
    """The diagonal Gaussian mixture of :meth:`TransitionModel._params`' outputs (validation off: a hot path)."""
    return MixtureSameFamily(
        Categorical(logits=logits, validate_args=False),
        Independent(Normal(means, sigmas, validate_args=False), 1, validate_args=False),
        validate_args=False,
    )
