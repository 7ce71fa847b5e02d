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

Speed: the sequential core runs as a custom autograd Function. Its forward pass builds no graph (a handful of
fused ops per step) and its backward pass is the hand-derived adjoint recursion, which is linear in the incoming
gradient (one batched matrix-vector product per step); everything that is not sequential (normalisers, switch
masses, likelihoods) is vectorised over time with ordinary autograd. The adjoints are checked against brute force
and ``torch.autograd.gradcheck`` in the tests. Double backward is not supported. On CPU tensors the two sequential
loops run as compiled kernels (:mod:`sb3_mo2.options.recursion_loops`, numba) where numba is installed; otherwise, and
on other devices, as numpy (CPU) or torch loops.

Which loops run (:data:`LOOP_BACKENDS`) is a call's ``loops`` argument, else the innermost :func:`posterior_loops`
block's (a context manager, for code that calls the posterior through others, e.g. a whole training step), else the
default: the compiled kernels where numba is installed and :data:`recursion_loops.USE_NUMBA
<sb3_mo2.options.recursion_loops.USE_NUMBA>` is on, then the numpy loops while :data:`NUMPY_LOOPS` is on, then torch's
(the two module flags stay as the default's switches for code that sets them). Off the CPU the torch loops run always.
The backward pass runs the loops of its forward pass.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from sb3_mo2.options import recursion_loops

__all__ = ["LOOP_BACKENDS", "PosteriorOutput", "hindsight_option_posterior", "posterior_loops"]

# Log-weight of (option, count) states that cannot be reached yet. Finite on purpose: logaddexp/logsumexp of
# all -inf entries have NaN gradients, whereas exp(_UNREACHABLE - finite) is exactly 0 in float32 and float64.
_UNREACHABLE = -1e30
#: the implementations of the recursions' sequential loops: numba kernels (CPU), numpy (CPU; HO2-lim's recursion has
#: no numpy loop and runs torch's), torch (any device)
LOOP_BACKENDS = ("compiled", "numpy", "torch")
#: the default's switch (see the module docstring): with the compiled kernels off, the unlimited recursion's loops run
#: in numpy on CPU tensors (False: in torch, as on a GPU). Prefer ``loops=`` or :func:`posterior_loops`.
NUMPY_LOOPS = True
_LOOPS: contextvars.ContextVar[str | None] = contextvars.ContextVar("sb3_mo2_posterior_loops", default=None)


def _check_loops(loops: str) -> str:
    if loops not in LOOP_BACKENDS:
        raise ValueError(f"loops must be one of {LOOP_BACKENDS}, got {loops!r}")
    if loops == "compiled" and not recursion_loops.HAVE_NUMBA:
        raise ValueError("loops='compiled' needs numba, which is not installed; use 'numpy' or 'torch'")
    return loops


@contextlib.contextmanager
def posterior_loops(loops: str) -> Iterator[None]:
    """Inside the block, :func:`hindsight_option_posterior` runs its sequential loops with ``loops`` (one of
    :data:`LOOP_BACKENDS`) unless a call names its own; blocks nest, and each thread (context) has its own.

    :param loops: ``"compiled"`` (numba), ``"numpy"`` or ``"torch"``
    :raises ValueError: an unknown backend, or ``"compiled"`` without numba
    """
    token = _LOOPS.set(_check_loops(loops))
    try:
        yield
    finally:
        _LOOPS.reset(token)


def _resolve_loops(loops: str | None, tensor: torch.Tensor) -> str:
    """The loops a call runs on ``tensor``'s device (see the module docstring)."""
    chosen = _LOOPS.get() if loops is None else _check_loops(loops)
    if tensor.device.type != "cpu":
        return "torch"
    if chosen is None:  # the default, switched by the module flags
        return "compiled" if recursion_loops.enabled() else "numpy" if NUMPY_LOOPS else "torch"
    return chosen


def _as_array(tensor: torch.Tensor) -> np.ndarray:
    """A C-contiguous numpy view (or copy) of a CPU tensor, for the compiled kernels."""
    return np.ascontiguousarray(tensor.detach().numpy())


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
    if max_switches is not None and (isinstance(max_switches, bool) or not isinstance(max_switches, int) or max_switches < 0):
        raise ValueError(f"max_switches must be None or an int >= 0, got {max_switches!r}")


def hindsight_option_posterior(
    log_pi_low: torch.Tensor,
    controller_logits: torch.Tensor,
    termination_logits: torch.Tensor,
    *,
    max_switches: int | None = None,
    loops: str | None = None,
) -> PosteriorOutput:
    """Marginalise over all option / termination sequences of a batch of snippets (HO2 inference, eqs. 1-2).

    Pure, batched and differentiable; computed in log space with one Python loop over time (forward and
    backward), O(T M) per snippet (O(T M N) with ``max_switches=N``).

    :param log_pi_low: ``[B, T, M]`` ``log pi^L(a_t | s_t, o)`` of the dataset actions
    :param controller_logits: ``[B, T, M]`` unnormalised logits of ``pi^C(o | s_t)``
    :param termination_logits: ``[B, T, M]`` logit of ``beta(s_t, o)``, the probability that option ``o``, active at
        ``t - 1``, terminates on reaching ``s_t`` (the value at ``t = 0`` is unused)
    :param max_switches: ``None`` for HO2; an int ``N >= 0`` to allow at most N switches per snippet (HO2-lim)
    :param loops: the sequential loops' implementation, one of :data:`LOOP_BACKENDS` (``None``: the enclosing
        :func:`posterior_loops` block's, else the default; see the module docstring). The results agree to rounding
    :return: a :class:`PosteriorOutput` (``log_prior`` [B,T,M], ``log_likelihood`` [B,T], ``init_prob`` [B,T])
    """
    _validate(log_pi_low, controller_logits, termination_logits, max_switches)
    backend = _resolve_loops(loops, log_pi_low)
    if max_switches is None:
        return _posterior_unlimited(log_pi_low, controller_logits, termination_logits, backend)
    return _posterior_limited(log_pi_low, controller_logits, termination_logits, max_switches, backend)


def _posterior_unlimited(
    lp: torch.Tensor, controller_logits: torch.Tensor, termination_logits: torch.Tensor, loops: str
) -> PosteriorOutput:
    batch, seq_len, _ = lp.shape
    log_pi_c = F.log_softmax(controller_logits, dim=-1)
    if seq_len == 1:
        log_prior = log_pi_c
        return PosteriorOutput(log_prior, torch.logsumexp(log_prior + lp, dim=-1), lp.new_ones(batch, 1))
    # Everything that does not depend on the running posterior is computed for all t at once:
    # stay[t-1] = log pi^L(a_{t-1}|o) + log(1 - beta(s_t, o)), leave[t-1] = log pi^L(a_{t-1}|o) + log beta(s_t, o).
    lp_prev = lp[:, :-1]
    stay = lp_prev + F.logsigmoid(-termination_logits[:, 1:])
    leave = lp_prev + F.logsigmoid(termination_logits[:, 1:])
    log_prior = _HO2Recursion.apply(lp_prev, stay, leave, log_pi_c, loops)
    # With the priors known, the normaliser and the switch mass of every step are one vectorised expression.
    prev = log_prior[:, :-1]
    log_norm = torch.logsumexp(prev + lp_prev, dim=-1)  # log pi(a_{t-1} | h_{t-1})
    log_switch = torch.logsumexp(prev + leave, dim=-1)
    # clamp: the switch mass is part of the normaliser, so the ratio can exceed 1 only by rounding
    init = torch.exp(torch.clamp(log_switch - log_norm, max=0.0))
    log_likelihood = torch.logsumexp(log_prior + lp, dim=-1)
    return PosteriorOutput(log_prior, log_likelihood, torch.cat([lp.new_ones(batch, 1), init], dim=1))


class _HO2Recursion(torch.autograd.Function):
    """The sequential core of eqs. 1-2: the normalised log-priors ``log pi^H(o_t | h_t)`` for all t.

    Forward (no autograd graph, a few fused ops per step):
    ``P_t = logaddexp(P_{t-1} + stay_{t-1}, LSE(P_{t-1} + leave_{t-1}) + log pi^C_t) - LSE(P_{t-1} + lp_{t-1})``.

    Backward: the adjoint of that step is linear, ``G_{t-1} = g_{t-1} + K_t G_t`` with
    ``K_t[i, j] = rA_t[i] [i = j] + sL_t[i] rB_t[j] - sJ_t[i]``, where rA / rB are the shares of the stay / switch
    branch in P_t, and sL / sJ the softmaxes inside the switch mass / the normaliser. All K_t are built in one
    vectorised pass; the loop is one batched matrix-vector product per step.
    """

    @staticmethod
    def forward(ctx, lp_prev, stay, leave, log_pi_c, loops):  # type: ignore[override]
        batch, steps, num_options = stay.shape
        ctx.loops = loops
        if loops == "compiled":
            arrays = [_as_array(x) for x in (lp_prev, stay, leave, log_pi_c)]
            log_prior = torch.from_numpy(recursion_loops.unlimited_forward(*arrays))
            ctx.save_for_backward(lp_prev, stay, leave, log_pi_c, log_prior)
            return log_prior
        # time-major, contiguous: each step reads one [B, 3, M] block
        terms = torch.stack([lp_prev, leave, stay], dim=2).transpose(0, 1).contiguous()  # [T-1, B, 3, M]
        pi_c = log_pi_c.detach().transpose(0, 1).contiguous()  # [T, B, M]
        if loops == "numpy":
            out = torch.from_numpy(_forward_loop_numpy(terms.numpy(), pi_c.numpy()))
        else:
            out = torch.empty(steps + 1, batch, num_options, dtype=stay.dtype, device=stay.device)
            prior = pi_c[0]
            out[0] = prior
            for t in range(steps):
                z = terms[t] + prior.unsqueeze(1)  # [B, 3, M]: joint, switch, stay
                norm_switch = torch.logsumexp(z[:, :2], dim=-1)  # [B, 2]
                prior = torch.logaddexp(z[:, 2], norm_switch[:, 1:] + pi_c[t + 1]) - norm_switch[:, :1]
                out[t + 1] = prior
        log_prior = out.transpose(0, 1)
        ctx.save_for_backward(lp_prev, stay, leave, log_pi_c, log_prior)
        return log_prior

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_prior):  # type: ignore[override]
        lp_prev, stay, leave, log_pi_c, log_prior = ctx.saved_tensors
        prev = log_prior[:, :-1]
        joint = prev + lp_prev
        s_joint = torch.softmax(joint, dim=-1)
        switch_terms = prev + leave
        log_switch = torch.logsumexp(switch_terms, dim=-1, keepdim=True)
        s_leave = torch.exp(switch_terms - log_switch)
        stay_branch = prev + stay
        switch_branch = log_switch + log_pi_c[:, 1:]
        both = torch.logaddexp(stay_branch, switch_branch)
        r_stay = torch.exp(stay_branch - both)
        r_switch = torch.exp(switch_branch - both)
        if ctx.loops == "compiled":
            arrays = [_as_array(x) for x in (grad_prior, r_stay, r_switch, s_leave, s_joint)]
            total = torch.from_numpy(recursion_loops.unlimited_adjoint(*arrays))  # [B, T, M]
            return (*_HO2Recursion._input_grads(total, r_stay, r_switch, s_leave, s_joint), None)
        # K[b, t, i, j], time-major for the loop
        kernel = torch.diag_embed(r_stay) + s_leave.unsqueeze(-1) * r_switch.unsqueeze(-2) - s_joint.unsqueeze(-1)
        kernel = kernel.transpose(0, 1).contiguous()  # [T-1, B, M, M]
        grad_out = grad_prior.transpose(0, 1).unsqueeze(-1).contiguous()  # [T, B, M, 1]
        steps = kernel.shape[0]
        if ctx.loops == "numpy":
            total = torch.from_numpy(_backward_loop_numpy(kernel.numpy(), grad_out.numpy()))
        else:
            total = torch.empty_like(grad_out)
            g = grad_out[steps]
            total[steps] = g
            for t in range(steps - 1, -1, -1):
                g = torch.baddbmm(grad_out[t], kernel[t], g)
                total[t] = g
        total = total.squeeze(-1).transpose(0, 1)  # [B, T, M]: d loss / d P_t, all paths
        return (*_HO2Recursion._input_grads(total, r_stay, r_switch, s_leave, s_joint), None)

    @staticmethod
    def _input_grads(
        total: torch.Tensor, r_stay: torch.Tensor, r_switch: torch.Tensor, s_leave: torch.Tensor, s_joint: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The gradients of (lp_prev, stay, leave, log_pi_c) from the total gradient of every ``P_t``."""
        g_next = total[:, 1:]
        grad_stay = g_next * r_stay
        grad_switch_branch = g_next * r_switch
        grad_leave = grad_switch_branch.sum(-1, keepdim=True) * s_leave
        grad_lp_prev = -g_next.sum(-1, keepdim=True) * s_joint
        grad_pi_c = torch.cat([total[:, :1], grad_switch_branch], dim=1)
        return grad_lp_prev, grad_stay, grad_leave, grad_pi_c


def _forward_loop_numpy(terms: np.ndarray, pi_c: np.ndarray) -> np.ndarray:
    """:class:`_HO2Recursion`'s forward loop on CPU arrays (``[T-1, B, 3, M]`` terms, ``[T, B, M]`` log pi^C).

    The same arithmetic as the torch loop; numpy's per-call overhead on these small [B, 3, M] blocks is a fraction of
    torch's, and the loop is the posterior's sequential part (benchmarks/bench_offline.py).
    """
    steps = terms.shape[0]
    out = np.empty((steps + 1, *pi_c.shape[1:]), dtype=terms.dtype)
    prior = out[0] = pi_c[0]
    for t in range(steps):
        z = terms[t] + prior[:, None, :]  # [B, 3, M]: joint, switch, stay
        head = z[:, :2]
        peak = head.max(axis=-1, keepdims=True)
        norm_switch = peak[..., 0] + np.log(np.exp(head - peak).sum(axis=-1))  # logsumexp, [B, 2]
        prior = out[t + 1] = np.logaddexp(z[:, 2], norm_switch[:, 1:] + pi_c[t + 1]) - norm_switch[:, :1]
    return out


def _backward_loop_numpy(kernel: np.ndarray, grad_out: np.ndarray) -> np.ndarray:
    """:class:`_HO2Recursion`'s adjoint loop on CPU arrays: ``G_t = g_t + K_{t+1} G_{t+1}`` (``[T-1, B, M, M]`` kernels,
    ``[T, B, M, 1]`` incoming gradients)."""
    steps = kernel.shape[0]
    total = np.empty_like(grad_out)
    g = total[steps] = grad_out[steps]
    for t in range(steps - 1, -1, -1):
        g = total[t] = grad_out[t] + np.matmul(kernel[t], g)
    return total


def _posterior_limited(
    lp: torch.Tensor, controller_logits: torch.Tensor, termination_logits: torch.Tensor, max_switches: int, loops: str
) -> PosteriorOutput:
    batch, seq_len, _ = lp.shape
    log_pi_c = F.log_softmax(controller_logits, dim=-1)
    if seq_len == 1:
        log_prior = log_pi_c
        return PosteriorOutput(log_prior, torch.logsumexp(log_prior + lp, dim=-1), lp.new_ones(batch, 1))
    lp_prev = lp[:, :-1]
    stay = lp_prev + F.logsigmoid(-termination_logits[:, 1:])
    leave = lp_prev + F.logsigmoid(termination_logits[:, 1:])
    # alpha[b, t, o, c] = log p(o_t = o, c_t = c | h_t), c = switches so far (unreachable counts: _UNREACHABLE)
    alpha = _CappedHO2Recursion.apply(lp_prev, stay, leave, log_pi_c, max_switches, loops)
    log_prior = torch.logsumexp(alpha, dim=-1)
    log_likelihood = torch.logsumexp(log_prior + lp, dim=-1)
    ones = lp.new_ones(batch, 1)
    if max_switches == 0:
        return PosteriorOutput(log_prior, log_likelihood, torch.cat([ones, lp.new_zeros(batch, seq_len - 1)], dim=1))
    prev = alpha[:, :-1]
    log_norm = torch.logsumexp((prev + lp_prev.unsqueeze(-1)).flatten(-2), dim=-1)
    # beta is 0 at the cap: only counts below max_switches can switch
    log_switch = torch.logsumexp((prev[..., :-1] + leave.unsqueeze(-1)).flatten(-2), dim=-1)
    init = torch.exp(torch.clamp(log_switch - log_norm, max=0.0))
    return PosteriorOutput(log_prior, log_likelihood, torch.cat([ones, init], dim=1))


class _CappedHO2Recursion(torch.autograd.Function):
    """HO2-lim's recursion over (option, switch count): ``alpha_t[o, c]`` for all t (normalised log-probabilities).

    One step: ``y = alpha + lp``; ``n = LSE_{o,c} y``; switch mass per count ``w_c = LSE_o(alpha[:, c] + leave)`` for
    c < N; ``alpha'[o, 0] = alpha[o, 0] + stay - n``; ``alpha'[o, c] = logaddexp(alpha[o, c] + stay_c, w_{c-1} +
    log pi^C(o)) - n`` with ``stay_N = lp`` (beta = 0 at the cap). The backward pass runs the linear adjoint
    ``G_{t-1} = g_{t-1} + rA G_t + sL (sum_o rB G_t)_{c+1} - sJ sum(G_t)`` in O(M N) per step.
    """

    @staticmethod
    def forward(ctx, lp_prev, stay, leave, log_pi_c, max_switches, loops):  # type: ignore[override]
        batch, steps, num_options = stay.shape
        cap = int(max_switches)
        counts = cap + 1
        ctx.cap = cap
        ctx.loops = loops
        if loops == "compiled":
            arrays = [_as_array(x) for x in (lp_prev, stay, leave, log_pi_c)]
            alphas = torch.from_numpy(recursion_loops.capped_forward(*arrays, cap, _UNREACHABLE))
            ctx.save_for_backward(lp_prev, stay, leave, log_pi_c, alphas)
            return alphas
        lp_t = lp_prev.transpose(0, 1).contiguous()  # [T-1, B, M]
        leave_t = leave.transpose(0, 1).contiguous()
        pi_c = log_pi_c.transpose(0, 1).contiguous()  # [T, B, M]
        # stay term per count: log(1 - beta) below the cap, nothing (beta = 0) at the cap
        stay_k = torch.cat([stay.unsqueeze(-1).expand(-1, -1, -1, cap), lp_prev.unsqueeze(-1)], dim=-1)
        stay_k = stay_k.transpose(0, 1).contiguous()  # [T-1, B, M, C]
        out = torch.full((steps + 1, batch, num_options, counts), _UNREACHABLE, dtype=stay.dtype, device=stay.device)
        out[0, :, :, 0] = pi_c[0]
        alpha = out[0]
        for t in range(steps):
            norm = torch.logsumexp((alpha + lp_t[t].unsqueeze(-1)).flatten(1), dim=-1).view(batch, 1, 1)
            new = alpha + stay_k[t]
            if cap > 0:
                switch = torch.logsumexp(alpha[:, :, :cap] + leave_t[t].unsqueeze(-1), dim=1)  # [B, N]
                new[:, :, 1:] = torch.logaddexp(new[:, :, 1:], switch.unsqueeze(1) + pi_c[t + 1].unsqueeze(-1))
            alpha = new - norm
            out[t + 1] = alpha
        alphas = out.transpose(0, 1)
        ctx.save_for_backward(lp_prev, stay, leave, log_pi_c, alphas)
        return alphas

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_alpha):  # type: ignore[override]
        lp_prev, stay, leave, log_pi_c, alphas = ctx.saved_tensors
        cap = ctx.cap
        _batch, steps, _num_options = stay.shape
        prev = alphas[:, :-1]  # [B, T-1, M, C]
        joint = (prev + lp_prev.unsqueeze(-1)).flatten(-2)
        s_joint = torch.softmax(joint, dim=-1).view_as(prev)
        stay_k = torch.cat([stay.unsqueeze(-1).expand(-1, -1, -1, cap), lp_prev.unsqueeze(-1)], dim=-1)
        stay_branch = prev + stay_k
        r_stay = torch.ones_like(prev)
        r_arrive = s_leave = None
        if cap > 0:
            switch_terms = prev[..., :cap] + leave.unsqueeze(-1)  # [B, T-1, M, N]
            log_switch = torch.logsumexp(switch_terms, dim=-2, keepdim=True)
            s_leave = torch.exp(switch_terms - log_switch)
            arrive = log_switch + log_pi_c[:, 1:].unsqueeze(-1)  # [B, T-1, M, N]
            both = torch.logaddexp(stay_branch[..., 1:], arrive)
            r_stay[..., 1:] = torch.exp(stay_branch[..., 1:] - both)
            r_arrive = torch.exp(arrive - both)
        if ctx.loops == "compiled":
            if cap == 0:
                r_arrive = s_leave = prev.new_empty((*prev.shape[:-1], 0))
            arrays = [_as_array(x) for x in (grad_alpha, r_stay, r_arrive, s_leave, s_joint)]
            total = torch.from_numpy(recursion_loops.capped_adjoint(*arrays))  # [B, T, M, C]
        else:
            total = _CappedHO2Recursion._torch_adjoint(grad_alpha, r_stay, r_arrive, s_leave, s_joint, cap, steps)
        g_next = total[:, 1:]
        grad_stay_k = g_next * r_stay
        grad_stay = grad_stay_k[..., :cap].sum(-1)
        grad_lp_prev = grad_stay_k[..., cap] - g_next.sum((-1, -2)).unsqueeze(-1) * s_joint.sum(-1)
        grad_pi_c = torch.zeros_like(log_pi_c)
        grad_pi_c[:, 0] = total[:, 0, :, 0]
        if cap > 0:
            grad_arrive = g_next[..., 1:] * r_arrive
            grad_pi_c[:, 1:] = grad_arrive.sum(-1)
            grad_leave = (grad_arrive.sum(-2, keepdim=True) * s_leave).sum(-1)
        else:
            grad_leave = torch.zeros_like(leave)
        return grad_lp_prev, grad_stay, grad_leave, grad_pi_c, None, None

    @staticmethod
    def _torch_adjoint(
        grad_alpha: torch.Tensor,
        r_stay: torch.Tensor,
        r_arrive: torch.Tensor | None,
        s_leave: torch.Tensor | None,
        s_joint: torch.Tensor,
        cap: int,
        steps: int,
    ) -> torch.Tensor:
        """The adjoint loop in torch (devices other than the CPU, or numba off): ``[B, T, M, C]`` total gradients."""
        if cap > 0:
            assert s_leave is not None and r_arrive is not None  # the switch terms exist below the cap
            s_leave_t = s_leave.transpose(0, 1).contiguous()
            r_arrive_t = r_arrive.transpose(0, 1).contiguous()
        r_stay_t = r_stay.transpose(0, 1).contiguous()
        s_joint_t = s_joint.transpose(0, 1).contiguous()
        grad_out = grad_alpha.transpose(0, 1).contiguous()  # [T, B, M, C]
        total = torch.empty_like(grad_out)
        g = grad_out[steps]
        total[steps] = g
        for t in range(steps - 1, -1, -1):
            x = g * r_stay_t[t]
            if cap > 0:
                gw = (g[:, :, 1:] * r_arrive_t[t]).sum(1, keepdim=True)  # [B, 1, N]
                x[:, :, :cap] += s_leave_t[t] * gw
            g = grad_out[t] + x - s_joint_t[t] * g.sum((1, 2), keepdim=True)
            total[t] = g
        return total.transpose(0, 1)  # [B, T, M, C]
