"""The offline objectives of HO2 / HO2-lim / MO2 (paper eqs. 5, 7 and 9), as decided in docs/design.md "Objectives".

- ``O_bc`` = mean over (b, t) of ``log pi(a_t | h_t)`` (the posterior's ``log_likelihood``). Its gradient is the
  hindsight-posterior expectation of ``grad log pi(a_t, o | h_t)``.
- ``O_pred`` (eq. 9) = ``alpha`` * mean over (b, t >= 1, and t = 0 only at true episode starts) of
  ``init_prob[b, t] * sum_o pi^H(o | h_t) * (log p~T(s_f | s_t, o, a) - m)`` with ``a = clip(a~)``,
  ``a~ ~ pi^L(. | s_t, o)`` reparameterised and clipped to the action bounds like the env (and the dataset p~T was
  trained on) clips it, and ``s_f ~ p~T(. | s_t, o, a)``: the expectation over p~T's mixture component is exact and
  each component's Gaussian draw is reparameterised (``TransitionModel.expected_log_prob``), so the gradient through
  the mixture weights is kept. The sum over o is exact. p~T's parameters get no gradient from it; the options get it
  through init_prob, pi^H and a.
  With Discrete actions (a categorical pi^L) the action cannot be reparameterised; the expectation over it is taken
  exactly instead, ``sum_a pi^L(a | s_t, o) E_{s_f}[log p~T(s_f | s_t, o, a) - m]`` over the n one-hot actions, so the
  options get the gradient through pi^L's probabilities (n p~T evaluations per (b, t, o)).
  At t = 0 of a snippet that starts mid-episode, init_prob = 1 is an artefact of cutting the snippet, so it is
  left out.
- ``O_tran`` (eq. 7) trains p~T only: ``o ~ pi^H(o_t | h_t)`` (sampled, no gradient), the termination time ``k > t``
  is the first success of Bernoulli(beta(s_k, o)) along the rest of the snippet, ``s_f = s_k``, and
  ``log p~T(s_f | s_t, o, a_t)`` is maximised with the dataset action ``a_t``.

Beyond the paper, an optional label term ``heading_weight * mean log pi^L(a_t | s_t, o = label_t)`` with hindsight
heading labels (:mod:`sb3_mo2.offline.heading`) joins the options loss, and a warm start trains on it alone.

Censored targets (no termination fires before the snippet ends): ``censored="drop"`` (default) leaves them out of
O_tran. Using the snippet's last state instead (``censored="last"``) labels a state that the option merely passed
as its terminal state; those blurred targets widen p~T around every start state, which makes every termination
look costly under O_pred (the project's CPU calibration runs). Dropping them conditions p~T on "the option ended inside
the snippet", which shortens its predicted horizon slightly but keeps the targets real termination states. The
fraction dropped is reported as ``censored_frac``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

from sb3_mo2.offline.heading import (
    heading_controller_log_likelihood,
    heading_label_log_likelihood,
    heading_termination_log_likelihood,
)
from sb3_mo2.options.inference import PosteriorOutput
from sb3_mo2.options.policy import OptionOutputs, OptionPolicy
from sb3_mo2.options.transition_model import TransitionModel

__all__ = [
    "CENSORED_MODES",
    "LossOutput",
    "bc_objective",
    "compute_losses",
    "pred_mask",
    "pred_objective",
    "sample_termination_times",
    "switch_rate",
    "tran_objective",
]

CENSORED_MODES = ("drop", "last")


class LossOutput(NamedTuple):
    """One training step's losses and diagnostics.

    :param options_loss: ``-(O_bc + O_pred)``, to minimise over pi^C, pi^L, beta
    :param transition_loss: ``-O_tran``, to minimise over p~T
    :param stats: detached scalars for logging (``bc``, ``pred``, ``tran_log_prob``, ``switch_rate``, ``censored_frac``)
    """

    options_loss: torch.Tensor
    transition_loss: torch.Tensor
    stats: dict[str, float]


def bc_objective(posterior: PosteriorOutput) -> torch.Tensor:
    """O_bc: mean over (b, t) of ``log pi(a_t | h_t)``."""
    return posterior.log_likelihood.mean()


def switch_rate(posterior: PosteriorOutput) -> torch.Tensor:
    """Mean ``init_prob`` over t >= 1 (the inverse expected option duration); 0 for snippets of length 1."""
    if posterior.init_prob.shape[1] < 2:
        return posterior.init_prob.new_zeros(())
    return posterior.init_prob[:, 1:].mean()


def pred_mask(episode_start: torch.Tensor, seq_len: int) -> torch.Tensor:
    """``[B, T]`` float mask of the (b, t) counted in O_pred: every t >= 1, and t = 0 where the snippet starts an episode."""
    mask = torch.ones(episode_start.shape[0], seq_len, device=episode_start.device)
    mask[:, 0] = episode_start.to(mask.dtype)
    return mask


def pred_objective(
    posterior: PosteriorOutput,
    outputs: OptionOutputs,
    states: torch.Tensor,
    episode_start: torch.Tensor,
    transition_model: TransitionModel,
    alpha: float,
    m: float,
    generator: torch.Generator | None = None,
    action_low: torch.Tensor | None = None,
    action_high: torch.Tensor | None = None,
    fraction: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """O_pred of eq. 9 (with ``alpha`` applied) and the unweighted per-step predictability for logging.

    :param posterior: the posterior of the snippets (its ``init_prob`` and ``log_prior`` carry gradients)
    :param outputs: the option networks' outputs on the same snippets (``action_mean`` / ``action_log_std``)
    :param states: ``[B, T, D]``
    :param episode_start: ``[B]`` bool, snippet starts at an episode's first step
    :param transition_model: p~T (used with detached parameters)
    :param alpha: predictability weight
    :param m: the log-density offset (``transition_model.max_log_prob`` makes ``log p~T - m <= 0``)
    :param generator: randomness for the reparameterised action and terminal-state samples
    :param action_low: lower action bounds ``[A]``: the sampled actions are clipped to them (``None``: not clipped)
    :param action_high: upper action bounds ``[A]``
    :param fraction: evaluate O_pred on this share of the counted (b, t), drawn uniformly without replacement (at
        least one): an unbiased estimate of the mean over all of them at ``fraction`` of the cost of p~T's pass over
        ``[B, T, M]`` inputs (1: all, the exact mean)
    :return: ``(O_pred, mean over counted (b, t) of sum_o pi^H (log p~T - m))``
    """
    _batch, seq_len, num_options = posterior.log_prior.shape
    mean, log_std = outputs.action_mean, outputs.action_log_std
    action_log_probs = outputs.action_log_probs  # Discrete actions: [B, T, M, n]
    log_prior, init_prob = posterior.log_prior, posterior.init_prob
    mask = pred_mask(episode_start, seq_len).to(mean.dtype)
    if fraction < 1.0 and bool(mask.any()):  # (nothing counted: the exact path below gives 0)
        counted = mask.flatten().nonzero().squeeze(-1)
        keep = max(1, math.ceil(fraction * counted.numel()))
        rows = counted[torch.randperm(counted.numel(), generator=generator, device=counted.device)[:keep]]
        b_idx, t_idx = rows // seq_len, rows % seq_len
        # the chosen (b, t) as a [1, keep] "snippet": every row below is counted
        mean, log_std = mean[b_idx, t_idx].unsqueeze(0), log_std[b_idx, t_idx].unsqueeze(0)
        if action_log_probs is not None:
            action_log_probs = action_log_probs[b_idx, t_idx].unsqueeze(0)
        states = states[b_idx, t_idx].unsqueeze(0)
        log_prior, init_prob = log_prior[b_idx, t_idx].unsqueeze(0), init_prob[b_idx, t_idx].unsqueeze(0)
        mask = mask.new_ones(1, keep)
    onehot = torch.eye(num_options, dtype=states.dtype, device=states.device)  # broadcast against [B, T, M, .]
    if action_log_probs is None:
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        actions = mean + torch.exp(log_std) * noise  # a~ ~ pi^L(. | s_t, o), [B, T, M, A]
        if action_low is not None and action_high is not None:
            actions = torch.maximum(torch.minimum(actions, action_high), action_low)  # what the env executes
        # [B, T, 1, D]: p~T evaluates the state part of its first layer once per (b, t) for all M options
        log_p = transition_model.expected_log_prob(
            states.unsqueeze(-2), onehot, actions, generator=generator, detach_params=True
        )
    else:
        n_actions = action_log_probs.shape[-1]
        every_action = torch.eye(n_actions, dtype=states.dtype, device=states.device)  # [n, n]
        # states [B, T, 1, 1, D], options [M, 1, M], actions [n, n]: p~T over [B, T, M, n]
        log_p_each = transition_model.expected_log_prob(
            states[..., None, None, :], onehot.unsqueeze(-2), every_action, generator=generator, detach_params=True
        )
        log_p = (action_log_probs.exp() * log_p_each).sum(-1)  # E_{a ~ pi^L(. | s, o)} exactly
    predictability = (log_prior.exp() * (log_p - m)).sum(-1)  # [B, T]
    count = mask.sum().clamp(min=1.0)
    o_pred = alpha * (init_prob * predictability * mask).sum() / count
    return o_pred, ((predictability * mask).sum() / count).detach()


def sample_termination_times(
    termination_logits: torch.Tensor, options: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """For each (b, t), the first k > t at which option ``options[b, t]`` terminates: Bernoulli(beta(s_k, o)) draws.

    One uniform draw per (b, k, o) is shared by all start times t, so each t sees independent Bernoulli trials
    at k = t+1, t+2, ... (the marginal law of its first success is exact).

    :param termination_logits: ``[B, T, M]`` (no gradient is taken)
    :param options: ``[B, T]`` long, the option executing at each t
    :return: ``[B, T]`` long termination times; ``T`` where no termination fires before the snippet ends
    """
    _batch, seq_len, _ = termination_logits.shape
    with torch.no_grad():
        uniform = torch.rand(termination_logits.shape, generator=generator, device=termination_logits.device)
        fired = uniform < torch.sigmoid(termination_logits.float())
        steps = torch.arange(seq_len, device=termination_logits.device).view(1, seq_len, 1)
        fire_time = torch.where(fired, steps, torch.full_like(steps, seq_len))
        # next_fire[:, t] = min over k >= t of fire_time[:, k] (reverse cumulative minimum)
        next_fire = torch.flip(torch.cummin(torch.flip(fire_time, dims=[1]), dim=1).values, dims=[1])
        after = torch.cat([next_fire[:, 1:], torch.full_like(next_fire[:, :1], seq_len)], dim=1)  # strictly after t
        return after.gather(-1, options.unsqueeze(-1)).squeeze(-1)


def tran_objective(
    posterior: PosteriorOutput,
    outputs: OptionOutputs,
    states: torch.Tensor,
    actions: torch.Tensor,
    transition_model: TransitionModel,
    censored: str = "drop",
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """O_tran (eq. 7): mean ``log p~T(s_f | s_t, o, a_t)`` over the (b, t) with a target; options get no gradient.

    :param posterior: the snippets' posterior (``log_prior`` is used detached to sample o)
    :param outputs: option network outputs (``termination_logits`` are used detached to sample k)
    :param states: ``[B, T, D]``
    :param actions: ``[B, T, A]`` dataset actions
    :param transition_model: p~T
    :param censored: ``"drop"`` or ``"last"`` (see the module docstring)
    :param generator: randomness for o and k
    :return: ``(O_tran, fraction of (b, t) whose option did not terminate inside the snippet)``
    """
    if censored not in CENSORED_MODES:
        raise ValueError(f"censored must be one of {CENSORED_MODES}, got {censored!r}")
    batch, seq_len, num_options = posterior.log_prior.shape
    with torch.no_grad():
        probs = posterior.log_prior.detach().exp().reshape(-1, num_options)
        options = torch.multinomial(probs, 1, generator=generator).reshape(batch, seq_len)
        term_time = sample_termination_times(outputs.termination_logits.detach(), options, generator)
        fired = term_time < seq_len
        if censored == "drop":
            valid = fired
        else:
            valid = torch.ones_like(fired)
            valid[:, -1] = False  # no state after the last one to end in
        index = term_time.clamp(max=seq_len - 1)
        targets = transition_model.project(states).gather(1, index.unsqueeze(-1).expand(-1, -1, transition_model.target_dim))
        onehot = F.one_hot(options, num_options).to(states.dtype)
        weight = valid.to(states.dtype)
        censored_frac = 1.0 - fired[:, :-1].float().mean() if seq_len > 1 else torch.ones(())
    log_p = transition_model.log_prob_projected(targets, states, onehot, actions)
    o_tran = (log_p * weight).sum() / weight.sum().clamp(min=1.0)
    return o_tran, censored_frac


def compute_losses(
    options: OptionPolicy,
    transition_model: TransitionModel,
    states: torch.Tensor,
    actions: torch.Tensor,
    episode_start: torch.Tensor,
    *,
    alpha: float,
    m: float,
    max_switches: int | None = None,
    censored: str = "drop",
    generator: torch.Generator | None = None,
    heading_labels: torch.Tensor | None = None,
    heading_weight: float = 0.0,
    warm_start: bool = False,
    pred_fraction: float = 1.0,
    heading_controller_weight: float = 0.0,
    heading_termination_weight: float = 0.0,
) -> LossOutput:
    """All losses of one gradient step on a batch of snippets (one forward pass of the option networks).

    :param options: the options being trained
    :param transition_model: p~T
    :param states: ``[B, T, D]``
    :param actions: ``[B, T, A]``
    :param episode_start: ``[B]`` bool
    :param alpha: O_pred weight (0 for HO2 / HO2-lim: O_pred is then skipped entirely)
    :param m: O_pred's log-density offset
    :param max_switches: None (HO2, MO2) or N (HO2-lim), used for O_bc and O_pred's posterior
    :param censored: how O_tran treats options that do not terminate inside the snippet
    :param generator: all sampling randomness of the step
    :param heading_labels: long ``[B, T]`` hindsight heading labels (:func:`sb3_mo2.offline.heading.heading_labels`,
        -1 where none), for the label term ``L_head = mean log pi^L(a_t | s_t, o = label_t)``; ``None``: no label term
    :param heading_weight: the label terms' weight in the options loss after the warm start,
        ``-(O_bc + O_pred + heading_weight (L_head + w_C L_C + w_beta L_beta))``
    :param warm_start: train the options on the label terms alone, ``-(L_head + w_C L_C + w_beta L_beta)`` (the warm
        start; p~T as usual)
    :param heading_controller_weight: ``w_C``, weight of ``L_C = mean log pi^C(label_t | s_t)`` (0: off)
    :param heading_termination_weight: ``w_beta``, weight of ``L_beta``, the log-likelihood of the label changes under
        beta (:func:`sb3_mo2.offline.heading.heading_termination_log_likelihood`; 0: off)
    :param pred_fraction: the share of (b, t) on which O_pred is estimated (:func:`pred_objective`'s ``fraction``)
    """
    posterior, outputs = options.posterior(states, actions, max_switches=max_switches)
    o_bc = bc_objective(posterior)
    stats: dict[str, float] = {"bc": o_bc.item(), "switch_rate": switch_rate(posterior).item()}
    if warm_start and heading_labels is None:
        raise ValueError("warm_start=True needs heading_labels")
    o_head = o_bc.new_zeros(())
    if heading_labels is not None:
        o_head = heading_label_log_likelihood(outputs.log_pi_low, heading_labels)
        stats["heading_bc"] = o_head.item()
        if heading_controller_weight:
            o_ctrl = heading_controller_log_likelihood(outputs.controller_logits, heading_labels)
            stats["heading_controller"] = o_ctrl.item()
            o_head = o_head + heading_controller_weight * o_ctrl
        if heading_termination_weight:
            o_term = heading_termination_log_likelihood(outputs.termination_logits, heading_labels)
            stats["heading_termination"] = o_term.item()
            o_head = o_head + heading_termination_weight * o_term
    if alpha != 0.0 and not warm_start:
        o_pred, predictability = pred_objective(
            posterior,
            outputs,
            states,
            episode_start,
            transition_model,
            alpha,
            m,
            generator,
            action_low=getattr(options.low_level, "action_low", None),
            action_high=getattr(options.low_level, "action_high", None),
            fraction=pred_fraction,
        )
        stats["pred"] = o_pred.item()
        stats["predictability"] = predictability.item()
    else:
        o_pred = o_bc.new_zeros(())
    o_tran, censored_frac = tran_objective(posterior, outputs, states, actions, transition_model, censored, generator)
    stats["tran_log_prob"] = o_tran.item()
    stats["transition_loss"] = -stats["tran_log_prob"]
    stats["censored_frac"] = float(censored_frac)
    # o_head holds L_head + w_C L_C + w_beta L_beta; heading_weight scales all of it after the warm start
    options_loss = -o_head if warm_start else -(o_bc + o_pred + heading_weight * o_head)
    stats["options_loss"] = options_loss.item()
    return LossOutput(options_loss, -o_tran, stats)
