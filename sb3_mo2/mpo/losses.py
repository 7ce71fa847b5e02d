"""Categorical MPO losses (Abdolmaleki et al. 2018; discrete-action form as in acme's ``categorical_mpo.py``).

For a discrete action space the E-step needs no sampling: the non-parametric policy is computed exactly over
all actions,

    q(a|s) = pi_target(a|s) exp(Q(s,a) / eta) / Z(s),   Z(s) = sum_a pi_target(a|s) exp(Q(s,a) / eta),

and the temperature eta is the Lagrange multiplier of KL(q || pi_target) <= epsilon, learnt by minimising the
dual g(eta) = eta * epsilon + eta * mean_s log Z(s), whose derivative is epsilon - mean_s KL(q || pi_target).
The M-step fits pi to q by cross-entropy under the trust region KL(pi_target || pi) <= epsilon_kl with a
Lagrange multiplier kl_dual (the papers' alpha; named apart here from MO2's predictability weight); kl_dual minimises
kl_dual * (epsilon_kl - KL), so its gradient is epsilon_kl - KL.
Each dual only receives gradient from its own loss, and the dual losses give no gradient to any network.

``categorical_mpo_loss`` is the loss as written (autograd through every term). Training uses
``categorical_mpo_update``, which gives the same gradients with far fewer autograd nodes (the small networks of
MPO are overhead-bound on CPU): the policy terms fold into one soft-target cross-entropy, because
-sum_a q log pi + kl_dual sum_a pi' (log pi' - log pi) = -sum_a (q + kl_dual pi') log pi + const, and the duals'
gradients are the closed forms above, eps - KL(q || pi') and eps_kl - KL(pi' || pi). The duals' parameterisation
(softplus of a raw parameter) is :mod:`sb3_mo2.common.duals`, shared with HO2Online.

Action masks (option availability, the initiation sets of ``OptionEnv``'s options): with a boolean mask per state,
pi, pi', q and V(s') are the distributions restricted to the available actions, exactly: masked logits are -inf
(probability 0), and every product with a log-probability is taken over the available actions only, so that no
0 * (-inf) appears. With an all-True mask every function gives the unmasked result.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_mo2.common.duals import MIN_LOG_DUAL, MPO_FLOAT_EPSILON, dual_value, inverse_dual_value, kl_penalty

__all__ = [
    "MIN_LOG_DUAL",
    "MPO_FLOAT_EPSILON",
    "CategoricalMPOLoss",
    "CategoricalMPOUpdate",
    "categorical_mpo_loss",
    "categorical_mpo_update",
    "dual_value",
    "e_step",
    "intra_option_target",
    "inverse_dual_value",
    "masked_logits",
]


def _warn_renamed(owner: object, old: str, new: str) -> None:
    name = type(owner).__name__
    warnings.warn(f"{name}.{old} is deprecated, use {name}.{new}", FutureWarning, stacklevel=3)


class CategoricalMPOLoss(NamedTuple):
    """The terms of the categorical MPO loss (scalars) and diagnostics (detached)."""

    loss_policy: th.Tensor  #: M-step cross-entropy, mean_s sum_a -q(a|s) log pi(a|s) (grad into pi only)
    loss_kl: th.Tensor  #: stop_grad(kl_dual) * KL(pi_target || pi) (grad into pi only)
    loss_temperature: th.Tensor  #: temperature dual (grad into eta only)
    loss_kl_dual: th.Tensor  #: kl_dual * (epsilon_kl - stop_grad(KL)) (grad into kl_dual only)
    kl: th.Tensor  #: mean KL(pi_target || pi)
    kl_q: th.Tensor  #: mean KL(q || pi_target), the E-step's realised KL
    entropy_q: th.Tensor  #: mean entropy of q
    entropy_pi: th.Tensor  #: mean entropy of the online policy pi
    log_q: th.Tensor  #: log q(a|s), [B, A] (detached)

    @property
    def total(self) -> th.Tensor:
        """Sum of the four losses: one backward pass gives every parameter its own gradient."""
        return self.loss_policy + self.loss_kl + self.loss_temperature + self.loss_kl_dual

    @property
    def loss_alpha(self) -> th.Tensor:
        """Deprecated name of ``loss_kl_dual``; warns."""
        _warn_renamed(self, "loss_alpha", "loss_kl_dual")
        return self.loss_kl_dual


def masked_logits(logits: th.Tensor, action_masks: th.Tensor | None) -> th.Tensor:
    """Logits with the unavailable actions at -inf (probability exactly 0 after a softmax).

    :param logits: [B, A]
    :param action_masks: bool [B, A], True where the action is available (at least one per row), or None
    :return: the masked logits (``logits`` itself when ``action_masks`` is None)
    """
    if action_masks is None:
        return logits
    return logits.masked_fill(~action_masks, float("-inf"))


def _finite_where_masked(log_probs: th.Tensor, action_masks: th.Tensor | None) -> th.Tensor:
    # log-probabilities with the -inf of unavailable actions replaced by 0, for products with probabilities that are 0
    if action_masks is None:
        return log_probs
    return log_probs.masked_fill(~action_masks, 0.0)


def e_step(
    q_values: th.Tensor,
    target_log_probs: th.Tensor,
    temperature: th.Tensor,
    epsilon: float,
    action_masks: th.Tensor | None = None,
) -> tuple[th.Tensor, th.Tensor]:
    """Exact E-step over all actions and the temperature dual loss.

    :param q_values: Q(s, a) for every action, [B, A] (treated as constants)
    :param target_log_probs: log pi_target(a|s), [B, A] (treated as constants)
    :param temperature: eta > 0, a scalar tensor (the only input that gets gradient, from the dual loss)
    :param epsilon: bound on KL(q || pi_target)
    :param action_masks: bool [B, A], True where available, or None (q is 0 on unavailable actions)
    :return: log q(a|s) [B, A] (no gradient; -inf on unavailable actions) and the dual loss
        eta * (epsilon + mean_s log Z(s))
    """
    unnormalised = masked_logits(target_log_probs.detach() + q_values.detach() / temperature, action_masks)
    log_normaliser = th.logsumexp(unnormalised, dim=-1)  # log Z(s)
    loss_temperature = temperature * (epsilon + log_normaliser.mean())
    log_q = (unnormalised - log_normaliser.unsqueeze(-1)).detach()
    return log_q, loss_temperature


def categorical_mpo_loss(
    online_logits: th.Tensor,
    target_logits: th.Tensor,
    q_values: th.Tensor,
    temperature: th.Tensor,
    kl_dual: th.Tensor,
    epsilon: float,
    epsilon_kl: float,
    action_masks: th.Tensor | None = None,
) -> CategoricalMPOLoss:
    """The categorical MPO policy and dual losses.

    :param online_logits: logits of the online policy pi(.|s), [B, A]
    :param target_logits: logits of the target policy pi_target(.|s), [B, A] (constants)
    :param q_values: Q(s, .), [B, A] (constants; MPO uses the target critic)
    :param temperature: eta > 0 (scalar tensor with grad)
    :param kl_dual: the M-step KL multiplier > 0 (scalar tensor with grad; the papers' alpha)
    :param epsilon: E-step bound on KL(q || pi_target)
    :param epsilon_kl: M-step trust region bound on KL(pi_target || pi)
    :param action_masks: bool [B, A], True where the action is available, or None: pi, pi' and q are then the
        distributions over the available actions
    :return: the loss terms and diagnostics
    """
    target_log_probs = F.log_softmax(masked_logits(target_logits.detach(), action_masks), dim=-1)
    log_q, loss_temperature = e_step(q_values, target_log_probs, temperature, epsilon, action_masks)
    q_probs = log_q.exp()
    safe_log_q = _finite_where_masked(log_q, action_masks)

    online_log_probs = _finite_where_masked(F.log_softmax(masked_logits(online_logits, action_masks), dim=-1), action_masks)
    loss_policy = -(q_probs * online_log_probs).sum(-1).mean()

    target_probs = target_log_probs.exp()
    target_log_probs = _finite_where_masked(target_log_probs, action_masks)
    kl = (target_probs * (target_log_probs - online_log_probs)).sum(-1).mean()
    loss_kl, loss_kl_dual = kl_penalty(kl, kl_dual, epsilon_kl)

    with th.no_grad():
        kl_q = (q_probs * (safe_log_q - target_log_probs)).sum(-1).mean()
        entropy_q = -(q_probs * safe_log_q).sum(-1).mean()
        entropy_pi = -(online_log_probs.exp() * online_log_probs).sum(-1).mean()
    return CategoricalMPOLoss(
        loss_policy=loss_policy,
        loss_kl=loss_kl,
        loss_temperature=loss_temperature,
        loss_kl_dual=loss_kl_dual,
        kl=kl.detach(),
        kl_q=kl_q,
        entropy_q=entropy_q,
        entropy_pi=entropy_pi,
        log_q=log_q,
    )


class CategoricalMPOUpdate(NamedTuple):
    """What one MPO policy/dual update needs: a surrogate for the policy and the duals' exact gradients."""

    policy_surrogate: th.Tensor  #: has the gradient of loss_policy + loss_kl wrt the online logits
    grad_temperature: th.Tensor  #: d loss_temperature / d eta = epsilon - KL(q || pi_target)
    grad_kl_dual: th.Tensor  #: d loss_kl_dual / d kl_dual = epsilon_kl - KL(pi_target || pi)
    kl: th.Tensor  #: mean KL(pi_target || pi)
    kl_q: th.Tensor  #: mean KL(q || pi_target)
    diagnostics: dict[str, th.Tensor] | None  #: loss_policy, loss_temperature, loss_kl_dual, entropy_q, entropy_pi

    @property
    def grad_alpha(self) -> th.Tensor:
        """Deprecated name of ``grad_kl_dual``; warns."""
        _warn_renamed(self, "grad_alpha", "grad_kl_dual")
        return self.grad_kl_dual


def categorical_mpo_update(
    online_logits: th.Tensor,
    target_logits: th.Tensor,
    q_values: th.Tensor,
    temperature: th.Tensor,
    kl_dual: th.Tensor,
    epsilon: float,
    epsilon_kl: float,
    diagnostics: bool = True,
    action_masks: th.Tensor | None = None,
) -> CategoricalMPOUpdate:
    """The categorical MPO update with the same gradients as ``categorical_mpo_loss`` but fewer autograd nodes.

    :param online_logits: logits of pi(.|s), [B, A] (the only input with gradient)
    :param target_logits: logits of pi_target(.|s), [B, A]
    :param q_values: Q(s, .), [B, A]
    :param temperature: eta > 0, scalar (its value is used; its gradient is returned in closed form)
    :param kl_dual: the M-step KL multiplier > 0, scalar
    :param epsilon: E-step KL bound
    :param epsilon_kl: M-step trust region bound
    :param diagnostics: also compute the loss values and entropies (for logging)
    :param action_masks: bool [B, A], True where the action is available, or None (see ``categorical_mpo_loss``)
    :return: the policy surrogate, the duals' gradients, the two KLs and optional diagnostics
    """
    online_log_probs = _finite_where_masked(F.log_softmax(masked_logits(online_logits, action_masks), dim=-1), action_masks)
    with th.no_grad():
        eta, kl_dual_value = temperature.detach(), kl_dual.detach()
        target_log_probs = F.log_softmax(masked_logits(target_logits.detach(), action_masks), dim=-1)
        target_probs = target_log_probs.exp()
        target_log_probs = _finite_where_masked(target_log_probs, action_masks)
        scaled_q = q_values.detach() / eta
        unnormalised = masked_logits(target_log_probs + scaled_q, action_masks)
        log_normaliser = th.logsumexp(unnormalised, dim=-1, keepdim=True)  # log Z(s)
        log_q = unnormalised - log_normaliser
        q_probs = log_q.exp()
        log_q = _finite_where_masked(log_q, action_masks)
        # KL(q || pi') = E_q[Q] / eta - log Z (q is 0 on unavailable actions, whose Q is finite).
        kl_q = ((q_probs * scaled_q).sum(-1, keepdim=True) - log_normaliser).mean()
        online_log_probs_detached = online_log_probs.detach()
        kl = (target_probs * (target_log_probs - online_log_probs_detached)).sum(-1).mean()
        # -sum_a q log pi + kl_dual KL(pi' || pi) = -sum_a (q + kl_dual pi') log pi + const; the mean over s folds in.
        weights = (q_probs + kl_dual_value * target_probs) * (-1.0 / online_logits.shape[0])
    policy_surrogate = (weights * online_log_probs).sum()

    extra = None
    if diagnostics:
        with th.no_grad():
            extra = {
                "loss_policy": -(q_probs * online_log_probs_detached).sum(-1).mean(),
                "loss_temperature": eta * (epsilon + log_normaliser.mean()),
                "loss_kl_dual": kl_dual_value * (epsilon_kl - kl),
                "entropy_q": -(q_probs * log_q).sum(-1).mean(),
                "entropy_pi": -(online_log_probs_detached.exp() * online_log_probs_detached).sum(-1).mean(),
            }
    return CategoricalMPOUpdate(
        policy_surrogate=policy_surrogate,
        grad_temperature=epsilon - kl_q,
        grad_kl_dual=epsilon_kl - kl,
        kl=kl,
        kl_q=kl_q,
        diagnostics=extra,
    )


def intra_option_target(
    rewards: th.Tensor,
    dones: th.Tensor,
    discounts: th.Tensor | float,
    next_q_values: th.Tensor,
    next_target_logits: th.Tensor,
    actions: th.Tensor,
    betas: th.Tensor | None = None,
    next_action_masks: th.Tensor | None = None,
) -> th.Tensor:
    """TD(0) target with the exact bootstrap V(s') = sum_a pi_target(a|s') Q_target(s', a).

    Without ``betas``: y = r + (1 - done) * discount * V(s') (semi-MDP with discount gamma^k, or a plain MDP).
    With ``betas`` (MDP value learning over options, paper appendix B.2):
    y = r + (1 - done) * discount * [(1 - beta) Q_target(s', o) + beta V(s')], beta = beta(s', o).

    :param rewards: [B, 1]
    :param dones: [B, 1] (1 only for true terminations)
    :param discounts: [B, 1] per-sample discounts (gamma^k) or a float
    :param next_q_values: Q_target(s', .), [B, A]
    :param next_target_logits: logits of pi_target(.|s'), [B, A]
    :param actions: the executed option / action indices, [B, 1] (long)
    :param betas: termination probabilities of the executed option at s', [B, 1], or None
    :param next_action_masks: bool [B, A], the actions available at s' (V(s') is then the value of pi_target
        restricted to them), or None
    :return: the targets, [B, 1]
    """
    next_probs = F.softmax(masked_logits(next_target_logits, next_action_masks), dim=-1)
    next_v = (next_probs * next_q_values).sum(-1, keepdim=True)
    if betas is not None:  # the option continues with prob 1 - beta, else the controller picks again at s'
        next_v = next_v + (1.0 - betas) * (next_q_values.gather(1, actions) - next_v)
    return rewards + (1.0 - dones) * discounts * next_v
