"""The Lagrange multipliers ("duals") of MPO-style trust regions, as MPO and HO2Online parameterise and train them.

A dual is kept positive as ``softplus(raw) + MPO_FLOAT_EPSILON`` of an unconstrained raw parameter (acme's
parameterisation), learnt by gradient descent on its own loss and clamped from below after every step, so that it
never collapses to 0. A KL bound ``KL <= epsilon`` with dual ``lambda`` enters the losses in two parts with
stop-gradients (as in acme): the networks get ``stop_grad(lambda) * KL`` and the dual gets
``lambda * (epsilon - stop_grad(KL))``, whose gradient in ``lambda`` is ``epsilon - KL``.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch as th
import torch.nn.functional as F

__all__ = [
    "MIN_LOG_DUAL",
    "MPO_FLOAT_EPSILON",
    "clamp_duals",
    "dual_value",
    "inverse_dual_value",
    "kl_penalty",
    "new_dual",
    "set_dual_grad",
]

#: Added to softplus(.) so that the duals never reach 0 (acme uses the same value).
MPO_FLOAT_EPSILON = 1e-8
#: Lower clip of the duals' raw (pre-softplus) parameters after each step: softplus(-18) ~ 1.5e-8.
MIN_LOG_DUAL = -18.0


def dual_value(raw: th.Tensor) -> th.Tensor:
    """softplus(raw) + MPO_FLOAT_EPSILON: the positive dual variable from its raw parameter.

    :param raw: the unconstrained parameter
    :return: the dual variable, > 0
    """
    return F.softplus(raw) + MPO_FLOAT_EPSILON


def inverse_dual_value(value: float) -> float:
    """The raw parameter whose ``dual_value`` is ``value`` (inverse softplus).

    :param value: the wanted dual value, > 0
    :return: raw parameter
    """
    if value <= MPO_FLOAT_EPSILON:
        raise ValueError(f"a dual variable must be > {MPO_FLOAT_EPSILON}, got {value}")
    x = th.tensor(float(value) - MPO_FLOAT_EPSILON, dtype=th.float64)
    return float(x + th.log(-th.expm1(-x)))


def new_dual(value: float, size: int = 1, device: th.device | str = "cpu") -> th.Tensor:
    """A raw dual parameter of ``size`` entries that starts at ``dual_value = value`` (a leaf with gradient).

    :param value: the initial dual value, > 0
    :param size: number of entries (e.g. one per action dimension)
    :param device: its device
    :return: the raw parameter, float32 ``[size]``
    """
    return th.full((size,), inverse_dual_value(value), device=device).requires_grad_(True)


def set_dual_grad(raw: th.Tensor, grad_value: th.Tensor) -> None:
    """Set the gradient of a raw dual from the gradient of its loss in the dual's value (a closed form), chained
    through softplus: ``d softplus(x) / dx = sigmoid(x)``.

    :param raw: the raw parameter
    :param grad_value: d loss / d dual_value(raw), broadcastable to ``raw``
    """
    raw.grad = grad_value * th.sigmoid(raw.detach())


def clamp_duals(raws: Iterable[th.Tensor]) -> None:
    """Clamp raw duals from below at :data:`MIN_LOG_DUAL` in place (after each optimiser step).

    :param raws: the raw parameters
    """
    with th.no_grad():
        for raw in raws:
            raw.clamp_(min=MIN_LOG_DUAL)


def kl_penalty(kl: th.Tensor, dual: th.Tensor, epsilon: float) -> tuple[th.Tensor, th.Tensor]:
    """The two stop-gradient parts of a trust region ``KL <= epsilon`` with multiplier ``dual``.

    :param kl: the KL (with gradient into the networks)
    :param dual: the multiplier (with gradient into its raw parameter)
    :param epsilon: the bound
    :return: the networks' penalty ``stop_grad(dual) * kl`` and the dual's loss ``dual * (epsilon - stop_grad(kl))``
    """
    return dual.detach() * kl, dual * (epsilon - kl.detach())
