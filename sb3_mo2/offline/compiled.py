"""``torch.compile`` of the option networks for the offline step, with an eager fallback.

The offline step is its networks' forward and backward (``benchmarks/bench_offline.py``: the step within 10% of that
floor), and on the CPU most of the rest of their time is elementwise work between the matmuls: ELU and its
backward, the heading-frame torso's broadcast add of the direction part, tanh / sigmoid heads and the Gaussian
log-likelihood over ``[B, T, M, A]``. Inductor fuses those into a few loops. What is compiled is pi^L, pi^C and beta
(``nn.Module.compile``, which leaves their parameters, ``state_dict`` and saved files untouched) and, when the trainer
passes it, p~T's network pass (:meth:`~sb3_mo2.options.transition_model.TransitionModel._params`: the first layer
split by input, the MLP, the mixture heads' softplus), compiled with dynamic shapes because O_pred's pass sees a
different number of rows at each step (``pred_fraction`` of the counted (b, t)). The posterior's recursion (a custom
autograd function whose loops are numba kernels, :mod:`sb3_mo2.options.recursion_loops`), p~T's mixture log-density
and the losses stay eager. Measured on the ant CPU
settings (benchmarks/RESULTS_HISTORY.md, 2026-12-22, "AntMaze: a cheaper step, what is left"): the heading setting's
step 1.12-1.15x
faster, 2-50 s to compile on a 2-core machine.

Compiled and eager outputs agree to float32 rounding (tests: losses and gradients to 1e-5), not bit for bit, so a
compiled run is reproducible with ``torch_compile=True`` (and resumes exactly) but is not the eager run's bits.
The compiler needs a C++ toolchain; where compiling fails the trainer warns once and trains eagerly
(:meth:`~sb3_mo2.offline.trainer.OfflineOptionTrainer.train_step`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

__all__ = ["COMPILED_NETWORKS", "COMPILED_TRANSITION_METHOD", "compile_option_networks", "uncompile"]

#: the :class:`~sb3_mo2.options.policy.OptionPolicy` networks that ``torch_compile=True`` compiles
COMPILED_NETWORKS = ("low_level", "controller", "termination")
#: the :class:`~sb3_mo2.options.transition_model.TransitionModel` method that ``torch_compile=True`` compiles
COMPILED_TRANSITION_METHOD = "_params"


def compile_option_networks(options: Any, transition_model: nn.Module | None = None) -> list[nn.Module]:
    """Compile pi^L, pi^C and beta of ``options`` in place (``nn.Module.compile``; the next forward compiles), and
    p~T's network pass when ``transition_model`` is given.

    p~T has no ``forward`` (its methods share one network pass), so its pass is compiled as a method: an instance
    attribute that shadows :meth:`~sb3_mo2.options.transition_model.TransitionModel._params` (not in its
    ``state_dict``; :func:`uncompile` removes it).

    :param options: an :class:`~sb3_mo2.options.policy.OptionPolicy`
    :param transition_model: a :class:`~sb3_mo2.options.transition_model.TransitionModel` (``None``: left eager)
    :return: the compiled modules (hand them to :func:`uncompile` to go back to eager)
    """
    modules = [getattr(options, name) for name in COMPILED_NETWORKS]
    for module in modules:
        module.compile()
    if transition_model is not None:
        # dynamic: O_pred's rows vary from step to step, and one graph should serve them all
        method = getattr(transition_model, COMPILED_TRANSITION_METHOD)
        setattr(transition_model, COMPILED_TRANSITION_METHOD, torch.compile(method, dynamic=True))
        modules.append(transition_model)
    return modules


def uncompile(modules: list[nn.Module]) -> None:
    """Run these modules eagerly again (undo ``nn.Module.compile`` and the compiled p~T pass)."""
    for module in modules:
        # nn.Module.compile stores the compiled call here; __call__ uses it when it is set
        module._compiled_call_impl = None  # type: ignore[assignment]
        module.__dict__.pop(COMPILED_TRANSITION_METHOD, None)  # the class's eager method shows through again
