"""Hindsight option inference: the HO2 forward recursion (paper eqs. 1-2) in log space.

Call-and-return semantics, per snippet of length T with M options:

- ``pi^H(o_0 | h_0) = pi^C(o_0 | s_0)``;
- ``p(o_t | s_t, o_{t-1}) = (1 - beta(s_t, o_{t-1})) [o_t = o_{t-1}] + beta(s_t, o_{t-1}) pi^C(o_t | s_t)`` (eq. 1);
- ``pi^H(o_t | h_t)`` is proportional to ``sum_{o'} p(o_t | s_t, o') pi^H(o' | h_{t-1}) pi^L(a_{t-1} | s_{t-1}, o')`` (eq. 2).

A *switch* is a termination event (the beta branch), even when pi^C picks the same option again. With
``max_switches=N`` (HO2-lim) the latent is (option, switches so far); at N switches beta is treated as 0 and the
outputs are marginalised over the count.

Because the termination branch is shared by all next options, one step costs O(M) (O(M N) with the counter)
instead of the generic O(M^2) of an HMM: ``sum_{o'} beta(o') q(o') pi^C(o)`` factorises into a scalar times pi^C.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

__all__ = ["PosteriorOutput", "hindsight_option_posterior"]

# Log-weight of (option, count) states that cannot be reached yet. Finite on purpose: logaddexp/logsumexp of
# all -inf entries have NaN gradients, whereas exp(_UNREACHABLE - finite) is exactly 0 in float32 and float64.
_UNREACHABLE = -1e30


class PosteriorOutput(NamedTuple):
    """Result of :func:`hindsight_option_posterior`.

    :param log_prior: ``[B, T, M]`` ``log pi^H(o_t | h_t)``, the option distribution given the history before ``a_t``
    :param log_likelihood: ``[B, T]`` ``log pi(a_t | h_t) = logsumexp_o(log_prior + log_pi_low)``
    :param init_prob: ``[B, T]`` ``beta(s_t | h_t)``, the probability that a switch happens on reaching ``s_t``
        (1 at ``t = 0``)
    """

    log_prior: torch.Tensor
    log_likelihood: torch.Tensor
    init_prob: torch.Tensor


def _validate(
    log_pi_low: torch.Tensor, controller_logits: torch.Tensor, termination_logits: torch.Tensor, max_switches: int | None
) -> None:
    named = {"log_pi_low": log_pi_low, "controller_logits": controller_logits, "termination_logits": termination_logits}
    for name, value in named.items():
        if not isinstance(value, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
        if value.ndim != 3:
            raise ValueError(f"{name} must have shape [B, T, M], got {tuple(value.shape)}")
        if not value.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got dtype {value.dtype}")
    shapes = {name: tuple(value.shape) for name, value in named.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"log_pi_low, controller_logits and termination_logits must have the same shape, got {shapes}")
    dtypes = {value.dtype for value in named.values()}
    if len(dtypes) != 1:
        raise TypeError(f"all inputs must have the same dtype, got {sorted(str(d) for d in dtypes)}")
    _, seq_len, num_options = log_pi_low.shape
    if seq_len < 1:
        raise ValueError("the snippet length T must be at least 1")
    if num_options < 1:
        raise ValueError("the number of options M must be at least 1")
    if max_switches is not None and (
        isinstance(max_switches, bool) or not isinstance(max_switches, int) or max_switches < 0
    ):
        raise ValueError(f"max_switches must be None or an int >= 0, got {max_switches!r}")


def hindsight_option_posterior(
    log_pi_low: torch.Tensor,
    controller_logits: torch.Tensor,
    termination_logits: torch.Tensor,
    *,
    max_switches: int | None = None,
) -> PosteriorOutput:
    """Marginalise over all option / termination sequences of a batch of snippets (HO2 inference, eqs. 1-2).

    Pure, batched and differentiable; computed in log space with one Python loop over time,
    O(T M) per snippet (O(T M N) with ``max_switches=N``).

    :param log_pi_low: ``[B, T, M]`` ``log pi^L(a_t | s_t, o)`` of the dataset actions
    :param controller_logits: ``[B, T, M]`` unnormalised logits of ``pi^C(o | s_t)``
    :param termination_logits: ``[B, T, M]`` logit of ``beta(s_t, o)``, the probability that option ``o``, active at
        ``t - 1``, terminates on reaching ``s_t`` (the value at ``t = 0`` is unused)
    :param max_switches: ``None`` for HO2; an int ``N >= 0`` to allow at most N switches per snippet (HO2-lim)
    :return: a :class:`PosteriorOutput` (``log_prior`` [B,T,M], ``log_likelihood`` [B,T], ``init_prob`` [B,T])
    """
    _validate(log_pi_low, controller_logits, termination_logits, max_switches)
    if max_switches is None:
        return _posterior_unlimited(log_pi_low, controller_logits, termination_logits)
    return _posterior_limited(log_pi_low, controller_logits, termination_logits, max_switches)


def _posterior_unlimited(lp: torch.Tensor, controller_logits: torch.Tensor, termination_logits: torch.Tensor) -> PosteriorOutput:
    batch, seq_len, _ = lp.shape
    log_pi_c = F.log_softmax(controller_logits, dim=-1)
    # Everything that does not depend on the running posterior is computed for all t at once:
    # stay[t] = log pi^L(a_{t-1}|o) + log(1 - beta(s_t, o)), leave[t] = log pi^L(a_{t-1}|o) + log beta(s_t, o).
    stay = lp[:, :-1] + F.logsigmoid(-termination_logits[:, 1:])
    leave = lp[:, :-1] + F.logsigmoid(termination_logits[:, 1:])

    prior = log_pi_c[:, 0]
    priors = [prior]
    log_norms = []  # log pi(a_{t-1} | h_{t-1})
    log_switch = []  # log of the unnormalised switch mass at t
    for t in range(1, seq_len):
        log_norm = torch.logsumexp(prior + lp[:, t - 1], dim=-1, keepdim=True)
        switch = torch.logsumexp(prior + leave[:, t - 1], dim=-1, keepdim=True)
        prior = torch.logaddexp(prior + stay[:, t - 1], switch + log_pi_c[:, t]) - log_norm
        priors.append(prior)
        log_norms.append(log_norm)
        log_switch.append(switch)

    log_prior = torch.stack(priors, dim=1)
    log_likelihood = torch.logsumexp(log_prior + lp, dim=-1)
    ones = lp.new_ones(batch, 1)
    if seq_len == 1:
        return PosteriorOutput(log_prior, log_likelihood, ones)
    # clamp: the switch mass is part of the normaliser, so the ratio can exceed 1 only by rounding
    init = torch.exp(torch.clamp(torch.cat(log_switch, dim=1) - torch.cat(log_norms, dim=1), max=0.0))
    return PosteriorOutput(log_prior, log_likelihood, torch.cat([ones, init], dim=1))


def _posterior_limited(
    lp: torch.Tensor, controller_logits: torch.Tensor, termination_logits: torch.Tensor, max_switches: int
) -> PosteriorOutput:
    batch, seq_len, num_options = lp.shape
    n_counts = max_switches + 1
    log_pi_c = F.log_softmax(controller_logits, dim=-1)
    log_beta = F.logsigmoid(termination_logits)
    log_keep = F.logsigmoid(-termination_logits)

    # alpha[b, o, c] = log p(o_t = o, c_t = c | h_t); counts above t are unreachable.
    alpha = lp.new_full((batch, num_options, n_counts), _UNREACHABLE)
    alpha = torch.cat([log_pi_c[:, 0, :, None], alpha[:, :, 1:]], dim=-1)
    priors = [torch.logsumexp(alpha, dim=-1)]
    log_inits = []
    zero_col = lp.new_zeros(batch, num_options, 1)
    for t in range(1, seq_len):
        joint = alpha + lp[:, t - 1, :, None]
        q = joint - torch.logsumexp(joint, dim=(1, 2), keepdim=True)  # posterior of (o_{t-1}, c) after a_{t-1}
        if max_switches == 0:
            alpha = q
            priors.append(torch.logsumexp(alpha, dim=-1))
            continue
        # beta is 0 at the cap: the last count column keeps all of its mass.
        keep = torch.cat([log_keep[:, t, :, None].expand(-1, -1, max_switches), zero_col], dim=-1)
        leave = torch.logsumexp(q[:, :, :-1] + log_beta[:, t, :, None], dim=1)  # [B, N]: switch mass from count c
        stay = q + keep
        arrive = leave[:, None, :] + log_pi_c[:, t, :, None]  # [B, M, N]: mass entering count c + 1
        alpha = torch.cat([stay[:, :, :1], torch.logaddexp(stay[:, :, 1:], arrive)], dim=-1)
        priors.append(torch.logsumexp(alpha, dim=-1))
        log_inits.append(torch.logsumexp(leave, dim=-1, keepdim=True))

    log_prior = torch.stack(priors, dim=1)
    log_likelihood = torch.logsumexp(log_prior + lp, dim=-1)
    ones = lp.new_ones(batch, 1)
    if seq_len == 1:
        return PosteriorOutput(log_prior, log_likelihood, ones)
    if max_switches == 0:
        return PosteriorOutput(log_prior, log_likelihood, torch.cat([ones, lp.new_zeros(batch, seq_len - 1)], dim=1))
    init = torch.exp(torch.clamp(torch.cat(log_inits, dim=1), max=0.0))
    return PosteriorOutput(log_prior, log_likelihood, torch.cat([ones, init], dim=1))
