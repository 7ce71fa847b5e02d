"""Reference implementations of the options' fast paths, for the tests and ``benchmarks/bench_offline.py --baseline``.

The library computes p~T's network pass with its first layer split by input (:meth:`TransitionModel._params
<sb3_mo2.options.transition_model.TransitionModel._params>`) and O_pred's expectation written out
(:meth:`~sb3_mo2.options.transition_model.TransitionModel.expected_log_prob`). The functions here compute the same
functions the plain way, as the offline step did until 2026-12-21: one first layer on the concatenated ``[s, o, a]``,
and ``MixtureSameFamily``. :class:`ReferenceTransitionModel` is a p~T whose step runs them, so a benchmark times the
earlier step without patching the library's class; the posterior's earlier loops are
``sb3_mo2.options.inference.posterior_loops("torch")``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from sb3_mo2.options.transition_model import TransitionModel, _mixture

__all__ = ["ReferenceTransitionModel", "reference_expected_log_prob", "reference_params"]


def reference_params(
    model: TransitionModel,
    states: torch.Tensor,
    options_onehot: torch.Tensor,
    actions: torch.Tensor,
    detach_params: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``model._params`` the plain way: one first layer on the concatenated ``[s, o, a]``, the inputs broadcast to a
    common shape first. The same function (mixture logits, means, standard deviations) of the same arguments, the model
    first."""
    shape = torch.broadcast_shapes(states.shape[:-1], options_onehot.shape[:-1], actions.shape[:-1])
    x = torch.cat(
        [
            model.normalizer(states).expand(*shape, -1),
            options_onehot.to(states.dtype).expand(*shape, -1),
            actions.expand(*shape, -1),
        ],
        dim=-1,
    )
    for module in model.net:
        if isinstance(module, nn.Linear):
            weight, bias = module.weight, module.bias
            x = F.linear(x, weight.detach(), bias.detach()) if detach_params else F.linear(x, weight, bias)
        else:
            x = module(x)
    return model._mixture_params(x, states)


def reference_expected_log_prob(
    model: TransitionModel,
    states: torch.Tensor,
    options_onehot: torch.Tensor,
    actions: torch.Tensor,
    generator: torch.Generator | None = None,
    detach_params: bool = False,
) -> torch.Tensor:
    """``model.expected_log_prob`` through :func:`reference_params` and ``MixtureSameFamily``: the same estimate from the
    same random draws, of the same arguments, the model first."""
    logits, means, sigmas = reference_params(model, states, options_onehot, actions, detach_params)
    noise = torch.randn(means.shape, generator=generator, dtype=means.dtype, device=means.device)
    draws = means + sigmas * noise
    log_p = _mixture(logits, means, sigmas).log_prob(draws.movedim(-2, 0)).movedim(0, -1)  # [..., K]
    return (torch.softmax(logits, dim=-1) * log_p).sum(-1)


class ReferenceTransitionModel(TransitionModel):
    """A p~T whose network pass and O_pred expectation are the reference functions (same parameters, same function)."""

    _params = reference_params
    expected_log_prob = reference_expected_log_prob
