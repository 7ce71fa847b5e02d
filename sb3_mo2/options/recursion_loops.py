"""The sequential loops of the HO2 recursions (:mod:`sb3_mo2.options.inference`) as compiled CPU kernels.

The posterior's forward recursion (eq. 2) and its adjoint are the only sequential parts of an offline step: T - 1
steps, each a few operations on ``[B, M]`` values. In torch (or numpy) every one of those operations is a call with
microseconds of overhead, so on a CPU the loops cost milliseconds although their arithmetic is tiny (B T M = 12,800
values for the ant CPU setting). Here they are written element by element and compiled by numba (``@njit``, cached on
disk after the first call), which removes the per-call overhead. Hand-written because neither torch nor numpy has a
scan for this recurrence; ``torch.compile`` of the loop still pays one kernel launch per step.

Every kernel has a numpy (or torch) twin in :mod:`sb3_mo2.options.inference` that the tests compare it with; where
numba is not installed (:data:`HAVE_NUMBA` False) or its kernels are switched off, the recursions fall back to those
twins; a call chooses with ``hindsight_option_posterior(..., loops=...)`` or a
:func:`~sb3_mo2.options.inference.posterior_loops` block, and :data:`USE_NUMBA` switches the default. Results agree
with the twins to rounding (not bitwise: the compiled exp / log differ in the last bits), and each kernel is
deterministic.

Arrays are batch-major float32 or float64, any strides (``[B, T, M]`` and ``[B, T - 1, M]``), as the recursions hold
them; outputs are new C-contiguous arrays.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

import numpy as np

__all__ = [
    "HAVE_NUMBA",
    "USE_NUMBA",
    "capped_adjoint",
    "capped_forward",
    "enabled",
    "unlimited_adjoint",
    "unlimited_forward",
]

numba: Any
try:
    numba = importlib.import_module("numba")
except ImportError:  # pragma: no cover - numba is a dependency; the fallback keeps a broken install usable
    numba = None

#: numba is importable
HAVE_NUMBA = numba is not None
#: the default's switch: use the compiled kernels where numba is importable (False: the numpy / torch loops). Prefer a
#: call's ``loops=`` or :func:`~sb3_mo2.options.inference.posterior_loops`, which leave this module's state alone.
USE_NUMBA = True


def enabled() -> bool:
    """Whether the recursions run these kernels by default (numba importable and :data:`USE_NUMBA`)."""
    return HAVE_NUMBA and USE_NUMBA


def _njit(fn: Any) -> Any:
    if numba is None:  # pragma: no cover
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)


@_njit
def _logaddexp(a: float, b: float) -> float:
    high = max(a, b)
    if high == -math.inf:
        return high
    return high + math.log1p(math.exp(min(a, b) - high))


@_njit
def _unlimited_forward(lp_prev, stay, leave, log_pi_c, out):  # pragma: no cover - compiled
    batch, steps, num_options = stay.shape
    for b in range(batch):
        for o in range(num_options):
            out[b, 0, o] = log_pi_c[b, 0, o]
        for t in range(steps):
            # log normaliser LSE_o(P + lp) and log switch mass LSE_o(P + leave) of step t
            peak_joint = -math.inf
            peak_switch = -math.inf
            for o in range(num_options):
                peak_joint = max(peak_joint, out[b, t, o] + lp_prev[b, t, o])
                peak_switch = max(peak_switch, out[b, t, o] + leave[b, t, o])
            sum_joint = 0.0
            sum_switch = 0.0
            for o in range(num_options):
                sum_joint += math.exp(out[b, t, o] + lp_prev[b, t, o] - peak_joint)
                sum_switch += math.exp(out[b, t, o] + leave[b, t, o] - peak_switch)
            log_norm = peak_joint + math.log(sum_joint)
            log_switch = peak_switch + math.log(sum_switch)
            for o in range(num_options):
                both = _logaddexp(out[b, t, o] + stay[b, t, o], log_switch + log_pi_c[b, t + 1, o])
                out[b, t + 1, o] = both - log_norm


@_njit
def _unlimited_adjoint(grad_prior, r_stay, r_switch, s_leave, s_joint, total):  # pragma: no cover - compiled
    batch, steps, num_options = r_stay.shape
    for b in range(batch):
        for o in range(num_options):
            total[b, steps, o] = grad_prior[b, steps, o]
        for t in range(steps - 1, -1, -1):
            # K G = r_stay * G + s_leave (r_switch . G) - s_joint sum(G), with G the adjoint of P_{t+1}
            through_switch = 0.0
            summed = 0.0
            for o in range(num_options):
                through_switch += r_switch[b, t, o] * total[b, t + 1, o]
                summed += total[b, t + 1, o]
            for o in range(num_options):
                total[b, t, o] = (
                    grad_prior[b, t, o]
                    + r_stay[b, t, o] * total[b, t + 1, o]
                    + s_leave[b, t, o] * through_switch
                    - s_joint[b, t, o] * summed
                )


@_njit
def _capped_forward(lp_prev, stay, leave, log_pi_c, unreachable, out):  # pragma: no cover - compiled
    batch, steps, num_options = stay.shape
    counts = out.shape[3]
    cap = counts - 1
    switch = np.empty(counts)
    for b in range(batch):
        for o in range(num_options):
            out[b, 0, o, 0] = log_pi_c[b, 0, o]
            for c in range(1, counts):
                out[b, 0, o, c] = unreachable
        for t in range(steps):
            peak = -math.inf
            for o in range(num_options):
                for c in range(counts):
                    peak = max(peak, out[b, t, o, c] + lp_prev[b, t, o])
            total = 0.0
            for o in range(num_options):
                for c in range(counts):
                    total += math.exp(out[b, t, o, c] + lp_prev[b, t, o] - peak)
            log_norm = peak + math.log(total)
            for c in range(cap):  # the switch mass leaving count c (beta is 0 at the cap)
                high = -math.inf
                for o in range(num_options):
                    high = max(high, out[b, t, o, c] + leave[b, t, o])
                mass = 0.0
                for o in range(num_options):
                    mass += math.exp(out[b, t, o, c] + leave[b, t, o] - high)
                switch[c] = high + math.log(mass)
            for o in range(num_options):
                out[b, t + 1, o, 0] = out[b, t, o, 0] + (stay[b, t, o] if cap > 0 else lp_prev[b, t, o]) - log_norm
                for c in range(1, counts):
                    kept = out[b, t, o, c] + (stay[b, t, o] if c < cap else lp_prev[b, t, o])
                    out[b, t + 1, o, c] = _logaddexp(kept, switch[c - 1] + log_pi_c[b, t + 1, o]) - log_norm


@_njit
def _capped_adjoint(grad_alpha, r_stay, r_arrive, s_leave, s_joint, total):  # pragma: no cover - compiled
    batch, steps, num_options, counts = r_stay.shape
    cap = counts - 1
    gw = np.empty(max(cap, 1))
    for b in range(batch):
        for o in range(num_options):
            for c in range(counts):
                total[b, steps, o, c] = grad_alpha[b, steps, o, c]
        for t in range(steps - 1, -1, -1):
            summed = 0.0
            for o in range(num_options):
                for c in range(counts):
                    summed += total[b, t + 1, o, c]
            for c in range(cap):
                acc = 0.0
                for o in range(num_options):
                    acc += total[b, t + 1, o, c + 1] * r_arrive[b, t, o, c]
                gw[c] = acc
            for o in range(num_options):
                for c in range(counts):
                    value = grad_alpha[b, t, o, c] + total[b, t + 1, o, c] * r_stay[b, t, o, c]
                    if c < cap:
                        value += s_leave[b, t, o, c] * gw[c]
                    total[b, t, o, c] = value - s_joint[b, t, o, c] * summed


def unlimited_forward(lp_prev: np.ndarray, stay: np.ndarray, leave: np.ndarray, log_pi_c: np.ndarray) -> np.ndarray:
    """The normalised log-priors ``P_t`` of the HO2 recursion (eq. 2) for all t.

    ``P_0 = log pi^C_0``; ``P_{t+1} = logaddexp(P_t + stay_t, LSE(P_t + leave_t) + log pi^C_{t+1}) - LSE(P_t + lp_t)``.

    :param lp_prev: ``[B, T-1, M]`` ``log pi^L(a_t | s_t, o)``
    :param stay: ``[B, T-1, M]`` ``lp_t + log(1 - beta(s_{t+1}, o))``
    :param leave: ``[B, T-1, M]`` ``lp_t + log beta(s_{t+1}, o)``
    :param log_pi_c: ``[B, T, M]`` ``log pi^C(o | s_t)``
    :return: ``[B, T, M]``
    """
    batch, steps, num_options = stay.shape
    out = np.empty((batch, steps + 1, num_options), dtype=stay.dtype)
    _unlimited_forward(lp_prev, stay, leave, log_pi_c, out)
    return out


def unlimited_adjoint(
    grad_prior: np.ndarray, r_stay: np.ndarray, r_switch: np.ndarray, s_leave: np.ndarray, s_joint: np.ndarray
) -> np.ndarray:
    """The adjoint of :func:`unlimited_forward`: ``G_t = g_t + K_t G_{t+1}`` with ``K_t[i, j] = r_stay[i] [i = j] +
    s_leave[i] r_switch[j] - s_joint[i]`` (never formed: ``K_t G`` costs O(M)).

    :param grad_prior: ``[B, T, M]`` the incoming gradient ``g`` of every ``P_t``
    :param r_stay: ``[B, T-1, M]`` the stay branch's share of ``P_{t+1}``
    :param r_switch: ``[B, T-1, M]`` the switch branch's share of ``P_{t+1}``
    :param s_leave: ``[B, T-1, M]`` the softmax inside the switch mass of step t
    :param s_joint: ``[B, T-1, M]`` the softmax inside the normaliser of step t
    :return: ``[B, T, M]`` the total gradient of every ``P_t`` (all paths)
    """
    total = np.empty(grad_prior.shape, dtype=grad_prior.dtype)
    _unlimited_adjoint(grad_prior, r_stay, r_switch, s_leave, s_joint, total)
    return total


def capped_forward(
    lp_prev: np.ndarray, stay: np.ndarray, leave: np.ndarray, log_pi_c: np.ndarray, max_switches: int, unreachable: float
) -> np.ndarray:
    """HO2-lim's recursion over (option, switch count): ``alpha_t[o, c]`` for all t (see ``_CappedHO2Recursion``).

    :param lp_prev: ``[B, T-1, M]``
    :param stay: ``[B, T-1, M]``
    :param leave: ``[B, T-1, M]``
    :param log_pi_c: ``[B, T, M]``
    :param max_switches: N, the cap
    :param unreachable: the log-weight of counts not reached yet
    :return: ``[B, T, M, N + 1]``
    """
    batch, steps, num_options = stay.shape
    out = np.empty((batch, steps + 1, num_options, int(max_switches) + 1), dtype=stay.dtype)
    _capped_forward(lp_prev, stay, leave, log_pi_c, float(unreachable), out)
    return out


def capped_adjoint(
    grad_alpha: np.ndarray, r_stay: np.ndarray, r_arrive: np.ndarray, s_leave: np.ndarray, s_joint: np.ndarray
) -> np.ndarray:
    """The adjoint of :func:`capped_forward` (``G_{t-1} = g_{t-1} + rA G_t + sL (sum_o rB G_t)_{c+1} - sJ sum(G_t)``).

    :param grad_alpha: ``[B, T, M, C]`` the incoming gradient
    :param r_stay: ``[B, T-1, M, C]``
    :param r_arrive: ``[B, T-1, M, N]`` (N = C - 1; any array with N = 0)
    :param s_leave: ``[B, T-1, M, N]``
    :param s_joint: ``[B, T-1, M, C]``
    :return: ``[B, T, M, C]``
    """
    total = np.empty(grad_alpha.shape, dtype=grad_alpha.dtype)
    _capped_adjoint(grad_alpha, r_stay, r_arrive, s_leave, s_joint, total)
    return total
