"""HO2's policy improvement for option policies with Gaussian pi^L (Wulfmeier et al. 2021, section 3), as pure functions.

The option policy given a history is ``pi(a, o | h_t) = pi^H(o | h_t) pi^L(a | s_t, o)`` (the MO2 paper's eq. 3),
with ``pi^H`` from the forward recursion of eqs. 1-2 (:func:`sb3_mo2.options.inference.hindsight_option_posterior`).
MPO's two steps (Abdolmaleki et al. 2018) on that joint, as HO2 does:

- **E-step.** The non-parametric policy ``q(a, o | h) proportional to pi'(a, o | h) exp(Q(s, a, o) / eta)``, ``pi'``
  the target policy, with the temperature eta the Lagrange multiplier of ``KL(q || pi') <= epsilon``. The expectation
  over options is exact and the one over actions sampled: K actions ``a_{o,k} ~ pi^L'(. | s, o)`` per option, so the
  support of q is the M K pairs ``(a_{o,k}, o)`` with prior weights ``pi^H'(o | h) / K`` and
  ``q_{o,k} = softmax_{o,k}(log pi^H'(o | h) - log K + Q(s, a_{o,k}, o) / eta)`` (:func:`e_step`). eta minimises the
  dual ``g(eta) = eta epsilon + eta mean_h log sum_{o,k} (pi^H'(o | h) / K) exp(Q_{o,k} / eta)``.
- **M-step.** Weighted maximum likelihood of the joint, ``max sum_{o,k} q_{o,k} [log pi^H(o | h) + log pi^L(a_{o,k} |
  s, o)]``, under a trust region around ``pi'``. The joint's KL splits exactly by the chain rule,
  ``KL(pi'(., . | h) || pi(., . | h)) = KL(pi^H'(. | h) || pi^H(. | h)) + sum_o pi^H'(o | h) KL(pi^L'(. | s, o) ||
  pi^L(. | s, o))``, and the trust region bounds the parts separately (:func:`ho2_policy_loss`): the categorical
  ``pi^H`` by ``epsilon_options`` (it carries pi^C and beta, and through the recursion pi^L of the earlier steps), and
  the Gaussian pi^L with MPO's decoupled mean / covariance bounds (Abdolmaleki et al. 2018b, "Relative entropy
  regularized policy iteration"): the mean is fitted with the target's std and the std with the target's mean, each
  part with its own bound (``epsilon_mean``, ``epsilon_stddev``), per action dimension as in acme's ``MPO`` loss.

Each dual gets gradient only from its own loss and gives none to the networks (stop-gradients as in acme,
:func:`sb3_mo2.common.duals.kl_penalty`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_mo2.common.duals import kl_penalty

__all__ = [
    "HO2PolicyLoss",
    "categorical_kl",
    "decoupled_gaussian_kl",
    "e_step",
    "gaussian_log_prob",
    "ho2_policy_loss",
    "masked_mean",
    "next_option_log_prior",
    "sample_option_actions",
]


def masked_mean(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """The mean of ``values`` over the entries where ``mask`` is True (the leading dims of ``values``).

    :param values: ``[B, T, ...]``; trailing dims beyond the mask's are kept
    :param mask: bool ``[B, T]``
    :return: the mean, with the trailing dims of ``values``
    """
    weights = mask.to(values.dtype)
    while weights.ndim < values.ndim:
        weights = weights.unsqueeze(-1)
    return (values * weights).sum(dim=tuple(range(mask.ndim))) / weights.sum(dim=tuple(range(mask.ndim))).clamp(min=1.0)


def next_option_log_prior(
    log_prior: th.Tensor,
    log_pi_low: th.Tensor,
    next_termination_logits: th.Tensor,
    next_controller_logits: th.Tensor,
) -> th.Tensor:
    """One step of the recursion of eqs. 1-2: ``log pi^H(o_{t+1} | h_{t+1})`` from ``log pi^H(o_t | h_t)``.

    ``pi^H(o' | h_{t+1})`` is proportional to ``sum_o p(o' | s_{t+1}, o) pi^H(o | h_t) pi^L(a_t | s_t, o)`` with
    ``p(o' | s', o) = (1 - beta(s', o)) [o' = o] + beta(s', o) pi^C(o' | s')`` (eq. 1). Used for the state reached by
    every step of a snippet (also the last one, and the terminal state of an episode, which the snippet does not hold).

    :param log_prior: ``[..., M]`` ``log pi^H(o | h_t)``
    :param log_pi_low: ``[..., M]`` ``log pi^L(a_t | s_t, o)`` of the action taken
    :param next_termination_logits: ``[..., M]`` logits of ``beta(s_{t+1}, o)``
    :param next_controller_logits: ``[..., M]`` logits of ``pi^C(. | s_{t+1})``
    :return: ``[..., M]`` ``log pi^H(o_{t+1} | h_{t+1})`` (normalised)
    """
    joint = log_prior + log_pi_low
    log_norm = th.logsumexp(joint, dim=-1, keepdim=True)
    stay = joint + F.logsigmoid(-next_termination_logits)
    switch = th.logsumexp(joint + F.logsigmoid(next_termination_logits), dim=-1, keepdim=True)
    return th.logaddexp(stay, switch + F.log_softmax(next_controller_logits, dim=-1)) - log_norm


def sample_option_actions(mean: th.Tensor, log_std: th.Tensor, num_samples: int) -> th.Tensor:
    """K Gaussian actions per option: ``a_{o,k} = mean_o + std_o * noise`` (not clipped).

    :param mean: ``[..., M, A]``
    :param log_std: ``[..., M, A]``
    :param num_samples: K
    :return: ``[..., M, K, A]``
    """
    noise = th.randn(*mean.shape[:-1], num_samples, mean.shape[-1], dtype=mean.dtype, device=mean.device)
    return mean.unsqueeze(-2) + log_std.exp().unsqueeze(-2) * noise


def gaussian_log_prob(actions: th.Tensor, mean: th.Tensor, log_std: th.Tensor) -> th.Tensor:
    """Per-dimension log density of a diagonal Gaussian (not summed): ``actions``, ``mean``, ``log_std`` broadcast."""
    z = (actions - mean) * th.exp(-log_std)
    return -0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)


def e_step(
    q_values: th.Tensor,
    log_prior: th.Tensor,
    temperature: th.Tensor,
    epsilon: float,
    mask: th.Tensor,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """The E-step over the stratified samples: the weights ``q_{o,k}``, the temperature dual and the realised KL.

    :param q_values: ``[B, T, M, K]`` ``Q(s_t, a_{o,k}, o)`` of the target critic (constants)
    :param log_prior: ``[B, T, M]`` ``log pi^H'(o | h_t)`` of the target policy (constants)
    :param temperature: eta > 0, a scalar tensor (the only input that gets gradient, through the dual)
    :param epsilon: the bound on ``KL(q || pi')``
    :param mask: bool ``[B, T]``, the valid steps
    :return: the weights ``[B, T, M, K]`` (each step's sum to 1; no gradient), the dual loss
        ``eta epsilon + eta mean_h log sum_{o,k} (pi^H'(o) / K) exp(Q_{o,k} / eta)``, and the mean ``KL(q || pi')``
    """
    num_samples = q_values.shape[-1]
    log_base = (log_prior.detach() - math.log(num_samples)).unsqueeze(-1).expand_as(q_values)  # log(pi^H'(o) / K)
    scaled = q_values.detach() / temperature
    flat_logits = (log_base + scaled).flatten(-2)  # [B, T, M K]
    log_normaliser = th.logsumexp(flat_logits, dim=-1)  # log Z(h)
    loss_temperature = temperature * (epsilon + masked_mean(log_normaliser, mask))
    with th.no_grad():
        log_weights = flat_logits - log_normaliser.unsqueeze(-1)
        weights = log_weights.exp()
        kl_q = masked_mean((weights * (log_weights - log_base.flatten(-2))).sum(-1), mask)
    return weights.unflatten(-1, q_values.shape[-2:]), loss_temperature, kl_q


def categorical_kl(target_log_probs: th.Tensor, online_log_probs: th.Tensor) -> th.Tensor:
    """``KL(p' || p)`` of categorical distributions given as log-probabilities ``[..., M]`` -> ``[...]``."""
    return (target_log_probs.exp() * (target_log_probs - online_log_probs)).sum(-1)


def decoupled_gaussian_kl(
    target_mean: th.Tensor, target_log_std: th.Tensor, online_mean: th.Tensor, online_log_std: th.Tensor
) -> tuple[th.Tensor, th.Tensor]:
    """MPO's decoupled KLs of diagonal Gaussians, per dimension (not summed).

    ``KL_mean = KL(N(mu', sigma') || N(mu, sigma')) = (mu' - mu)^2 / (2 sigma'^2)`` (the mean part) and
    ``KL_std = KL(N(mu', sigma') || N(mu', sigma)) = log(sigma / sigma') + sigma'^2 / (2 sigma^2) - 1/2`` (the
    covariance part); primes are the target policy's.

    :return: ``(KL_mean, KL_std)``, each shaped like the inputs
    """
    kl_mean = 0.5 * ((target_mean - online_mean) * th.exp(-target_log_std)) ** 2
    kl_std = online_log_std - target_log_std + 0.5 * th.exp(2 * (target_log_std - online_log_std)) - 0.5
    return kl_mean, kl_std


class HO2PolicyLoss(NamedTuple):
    """The terms of :func:`ho2_policy_loss`."""

    loss: th.Tensor  #: cross-entropy plus the dual-weighted KL penalties (grad into the networks only)
    loss_duals: th.Tensor  #: the M-step duals' losses (grad into the duals only)
    cross_entropy: th.Tensor  #: the weighted maximum-likelihood term (detached, for logging)
    kl_options: th.Tensor  #: mean KL(pi^H' || pi^H) (detached)
    kl_mean: th.Tensor  #: [A] the mean part of the pi^L KL, weighted by pi^H' (detached)
    kl_stddev: th.Tensor  #: [A] its covariance part (detached)


def ho2_policy_loss(
    log_prior: th.Tensor,
    mean: th.Tensor,
    log_std: th.Tensor,
    target_log_prior: th.Tensor,
    target_mean: th.Tensor,
    target_log_std: th.Tensor,
    sampled_actions: th.Tensor,
    weights: th.Tensor,
    mask: th.Tensor,
    alpha_options: th.Tensor,
    alpha_mean: th.Tensor,
    alpha_stddev: th.Tensor,
    epsilon_options: float,
    epsilon_mean: float,
    epsilon_stddev: float,
) -> HO2PolicyLoss:
    """HO2's M-step: weighted maximum likelihood of ``pi(a, o | h)`` under the split, decoupled trust region.

    ``loss = -mean_h sum_{o,k} q_{o,k} [log pi^H(o | h) + log N(a_{o,k}; mu_o, sigma'_o) + log N(a_{o,k}; mu'_o,
    sigma_o)] + alpha_H KL_H + sum_d (alpha_mu,d KL_mu,d + alpha_sigma,d KL_sigma,d)`` with ``KL_H =
    mean_h KL(pi^H'(. | h) || pi^H(. | h))``, ``KL_mu,d = mean_h sum_o pi^H'(o | h) KL_mean(o, d)`` and likewise
    ``KL_sigma,d`` (:func:`decoupled_gaussian_kl`); the duals follow ``alpha (epsilon - KL)`` (stop-gradient on KL).

    :param log_prior: ``[B, T, M]`` online ``log pi^H(o | h_t)`` (with gradient, from the posterior)
    :param mean: ``[B, T, M, A]`` online pi^L means
    :param log_std: ``[B, T, M, A]`` online pi^L log-stds
    :param target_log_prior: ``[B, T, M]`` the target policy's ``log pi^H'``
    :param target_mean: ``[B, T, M, A]``
    :param target_log_std: ``[B, T, M, A]``
    :param sampled_actions: ``[B, T, M, K, A]`` the E-step's actions (drawn from the target pi^L)
    :param weights: ``[B, T, M, K]`` the E-step's ``q_{o,k}``
    :param mask: bool ``[B, T]``
    :param alpha_options: dual of the pi^H bound (scalar tensor with gradient)
    :param alpha_mean: ``[A]`` (or ``[1]``) duals of the mean bounds
    :param alpha_stddev: ``[A]`` (or ``[1]``) duals of the covariance bounds
    :param epsilon_options: bound on ``KL(pi^H' || pi^H)``
    :param epsilon_mean: bound per action dimension on the mean part of pi^L's KL
    :param epsilon_stddev: bound per action dimension on its covariance part
    """
    weights = weights.detach()
    target_mean, target_log_std = target_mean.detach(), target_log_std.detach()
    target_log_prior = target_log_prior.detach()
    actions = sampled_actions.detach()
    # [B, T, M, K, A]: the mean fitted with the target's std, the std with the target's mean
    log_prob_mean = gaussian_log_prob(actions, mean.unsqueeze(-2), target_log_std.unsqueeze(-2)).sum(-1)
    log_prob_std = gaussian_log_prob(actions, target_mean.unsqueeze(-2), log_std.unsqueeze(-2)).sum(-1)
    option_weights = weights.sum(-1)  # q(o | h) = sum_k q_{o,k}
    per_step = -(option_weights * log_prior).sum(-1) - (weights * (log_prob_mean + log_prob_std)).sum((-2, -1))
    cross_entropy = masked_mean(per_step, mask)

    kl_options = masked_mean(categorical_kl(target_log_prior, log_prior), mask)
    kl_mean_all, kl_std_all = decoupled_gaussian_kl(target_mean, target_log_std, mean, log_std)  # [B, T, M, A]
    target_probs = target_log_prior.exp().unsqueeze(-1)
    kl_mean = masked_mean((target_probs * kl_mean_all).sum(-2), mask)  # [A]
    kl_stddev = masked_mean((target_probs * kl_std_all).sum(-2), mask)
    if alpha_mean.numel() == 1:  # one bound over all dimensions
        kl_mean, kl_stddev = kl_mean.sum(-1, keepdim=True), kl_stddev.sum(-1, keepdim=True)

    penalty_options, loss_options = kl_penalty(kl_options, alpha_options, epsilon_options)
    penalty_mean, loss_mean = kl_penalty(kl_mean, alpha_mean, epsilon_mean)
    penalty_stddev, loss_stddev = kl_penalty(kl_stddev, alpha_stddev, epsilon_stddev)
    loss_kl = penalty_options + penalty_mean.sum() + penalty_stddev.sum()
    loss_duals = loss_options + loss_mean.sum() + loss_stddev.sum()
    return HO2PolicyLoss(
        loss=cross_entropy + loss_kl,
        loss_duals=loss_duals.sum(),
        cross_entropy=cross_entropy.detach(),
        kl_options=kl_options.detach(),
        kl_mean=kl_mean.detach(),
        kl_stddev=kl_stddev.detach(),
    )
