"""hindsight_option_posterior against an independent brute-force enumeration, plus stability and gradient checks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from sb3_mo2.options import inference, recursion_loops
from sb3_mo2.options.inference import PosteriorOutput, hindsight_option_posterior

#: the recursions' sequential loops on the CPU: compiled kernels (numba, the default), numpy, torch (as on a GPU)
LOOPS = ("compiled", "numpy", "torch")


@pytest.fixture(params=LOOPS)
def loops(request):
    """Run the test with each implementation of the sequential loops."""
    if request.param == "compiled" and not recursion_loops.HAVE_NUMBA:
        pytest.skip("numba is not installed")
    with inference.posterior_loops(request.param):
        yield request.param


def _brute_force(log_pi_low, controller_logits, termination_logits, max_switches=None):
    """Brute force over prefixes: for each t enumerate all (o_{0:t}, z_{1:t}) explicitly (no sharing between t)."""
    seq_len, num_options = log_pi_low.shape
    pi_c = np.exp(controller_logits - controller_logits.max(-1, keepdims=True))
    pi_c /= pi_c.sum(-1, keepdims=True)
    beta = 1.0 / (1.0 + np.exp(-termination_logits))
    pi_l = np.exp(log_pi_low)

    def joint(options, z):
        """p(o_{0:t}, z_{1:t}, a_{0:t-1}) for a prefix of length t + 1, and whether a switch cap was respected."""
        weight = pi_c[0, options[0]]
        count = 0
        for k in range(1, len(options)):
            can_switch = max_switches is None or count < max_switches
            b = beta[k, options[k - 1]] if can_switch else 0.0
            if z[k - 1]:
                weight *= b * pi_c[k, options[k]]
                count += 1
            elif options[k] == options[k - 1]:
                weight *= 1.0 - b
            else:
                return 0.0
        for k in range(len(options) - 1):
            weight *= pi_l[k, options[k]]
        return weight

    log_prior = np.zeros((seq_len, num_options))
    log_lik = np.zeros(seq_len)
    init = np.ones(seq_len)
    for t in range(seq_len):
        mass = np.zeros(num_options)
        switched = 0.0
        for options in itertools.product(range(num_options), repeat=t + 1):
            for z in itertools.product((0, 1), repeat=t):
                w = joint(options, z)
                mass[options[t]] += w
                if t > 0 and z[t - 1]:
                    switched += w
        total = mass.sum()  # p(a_{0:t-1})
        log_prior[t] = np.log(mass / total)
        log_lik[t] = np.log((mass / total * pi_l[t]).sum())
        if t > 0:
            init[t] = switched / total
    return log_prior, log_lik, init


def _random_inputs(rng: np.random.Generator, batch: int, seq_len: int, num_options: int, scale: float = 2.0):
    return tuple(rng.normal(scale=scale, size=(batch, seq_len, num_options)) for _ in range(3))


@pytest.mark.parametrize("max_switches", [None, 0, 1, 2])
@pytest.mark.parametrize(("seq_len", "num_options"), [(1, 3), (4, 2), (5, 3)])
def test_matches_brute_force_enumeration(loops, max_switches, seq_len, num_options):
    rng = np.random.default_rng(seq_len * 10 + num_options + (max_switches or 7))
    lp, cl, tl = _random_inputs(rng, 2, seq_len, num_options)
    out = hindsight_option_posterior(torch.tensor(lp), torch.tensor(cl), torch.tensor(tl), max_switches=max_switches)
    assert isinstance(out, PosteriorOutput)
    assert out.log_prior.shape == (2, seq_len, num_options)
    assert out.log_likelihood.shape == (2, seq_len)
    assert out.init_prob.shape == (2, seq_len)
    for b in range(2):
        ref_prior, ref_lik, ref_init = _brute_force(lp[b], cl[b], tl[b], max_switches)
        np.testing.assert_allclose(out.log_prior[b].numpy(), ref_prior, atol=1e-9, rtol=0)
        np.testing.assert_allclose(out.log_likelihood[b].numpy(), ref_lik, atol=1e-9, rtol=0)
        np.testing.assert_allclose(out.init_prob[b].numpy(), ref_init, atol=1e-9, rtol=0)


def test_switch_counts_reselection_of_same_option():
    # One option: every "switch" re-picks it, so the prior is trivially 1, yet init_prob must equal beta.
    tl = torch.tensor([[[0.0], [1.5], [-2.0]]], dtype=torch.float64)
    out = hindsight_option_posterior(torch.zeros_like(tl), torch.zeros_like(tl), tl)
    np.testing.assert_allclose(
        out.init_prob[0].numpy(), [1.0, torch.sigmoid(tl[0, 1, 0]).item(), torch.sigmoid(tl[0, 2, 0]).item()]
    )
    np.testing.assert_allclose(out.log_prior.numpy(), 0.0, atol=1e-12)


def test_limit_larger_than_snippet_equals_unlimited(loops):
    rng = np.random.default_rng(3)
    args = [torch.tensor(x) for x in _random_inputs(rng, 3, 6, 4)]
    free = hindsight_option_posterior(*args)
    capped = hindsight_option_posterior(*args, max_switches=5)  # T - 1 = 5 switches at most anyway
    for a, b in zip(free, capped):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)


@pytest.mark.parametrize("max_switches", [None, 1])
def test_stable_long_snippets_with_extreme_logits(loops, max_switches):
    gen = torch.Generator().manual_seed(0)
    shape = (2, 1000, 4)
    inputs = [
        (50.0 * torch.sign(torch.randn(shape, generator=gen))).requires_grad_(True),
        (50.0 * torch.sign(torch.randn(shape, generator=gen))).requires_grad_(True),
        (50.0 * torch.sign(torch.randn(shape, generator=gen))).requires_grad_(True),
    ]
    # the log-likelihood of the actions can be far lower than the logits: include a very unlikely stretch
    with torch.no_grad():
        inputs[0][:, 100:200] -= 500.0
    out = hindsight_option_posterior(*inputs, max_switches=max_switches)
    for tensor in out:
        assert tensor.dtype == torch.float32
        assert torch.isfinite(tensor).all()
    assert ((out.init_prob >= 0) & (out.init_prob <= 1)).all()
    torch.testing.assert_close(out.log_prior.exp().sum(-1), torch.ones(2, 1000), atol=1e-4, rtol=0)
    loss = out.log_likelihood.sum() + out.init_prob.sum() + out.log_prior.clamp(min=-1e4).sum()
    loss.backward()
    for tensor in inputs:
        assert torch.isfinite(tensor.grad).all()


@pytest.mark.parametrize(("max_switches", "seq_len"), [(None, 5), (None, 12), (0, 5), (1, 5), (2, 5), (3, 12)])
def test_gradcheck(loops, max_switches, seq_len):
    gen = torch.Generator().manual_seed(1)
    inputs = tuple(torch.randn(2, seq_len, 3, dtype=torch.float64, generator=gen, requires_grad=True) for _ in range(3))

    def fn(lp, cl, tl):
        out = hindsight_option_posterior(lp, cl, tl, max_switches=max_switches)
        return out.log_prior, out.log_likelihood, out.init_prob

    assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-7)


def test_gradient_of_likelihood_is_posterior_expectation(loops):
    # d/d log_pi_low[t, o] of sum_t log pi(a_t | h_t) = p(o_t = o | a_{0:T-1}), the smoothing posterior:
    # non-negative and summing to 1 over o.
    gen = torch.Generator().manual_seed(2)
    lp = torch.randn(3, 7, 4, dtype=torch.float64, generator=gen, requires_grad=True)
    cl, tl = torch.randn(2, 3, 7, 4, dtype=torch.float64, generator=gen)
    out = hindsight_option_posterior(lp, cl, tl)
    out.log_likelihood.sum().backward()
    torch.testing.assert_close(lp.grad.sum(-1), torch.ones(3, 7, dtype=torch.float64))
    assert (lp.grad >= -1e-12).all()


def _values_and_gradients(base, weights, max_switches, dtype):
    inputs = [x.detach().to(dtype).clone().requires_grad_(True) for x in base]
    out = hindsight_option_posterior(*inputs, max_switches=max_switches)
    loss = (out.log_prior * weights[0].to(dtype)).sum() + (out.log_likelihood * weights[1].to(dtype)).sum()
    (loss + out.init_prob.sum()).backward()
    return [out.log_prior, out.log_likelihood, out.init_prob, *(x.grad for x in inputs)]


@pytest.mark.parametrize("max_switches", [None, 0, 2])
def test_the_loop_implementations_agree_on_values_and_gradients(max_switches):
    gen = torch.Generator().manual_seed(4)
    base = [torch.randn(8, 100, 4, generator=gen, dtype=torch.float64) * 3 for _ in range(3)]
    weights = [torch.randn(8, 100, 4, generator=gen, dtype=torch.float64), torch.randn(8, 100, generator=gen)]
    results = {}
    for name in LOOPS:
        if name == "compiled" and not recursion_loops.HAVE_NUMBA:
            continue
        with inference.posterior_loops(name):
            results[name] = {
                dtype: _values_and_gradients(base, weights, max_switches, dtype) for dtype in (torch.float32, torch.float64)
            }
    truth = results["torch"][torch.float64]
    for name, by_dtype in results.items():
        for got, want in zip(by_dtype[torch.float64], truth):  # float64: the same to rounding
            torch.testing.assert_close(got, want, atol=1e-11, rtol=1e-11, msg=lambda m, n=name: f"{n}: {m}")
        for index, (got, want) in enumerate(zip(by_dtype[torch.float32], truth)):
            # float32: as accurate as the torch loops, to rounding (100 steps of float32 rounding on values of ~1e2)
            assert got.dtype == torch.float32
            error = (got.double() - want).abs().max().item()
            torch_error = (results["torch"][torch.float32][index].double() - want).abs().max().item()
            assert error <= max(4 * torch_error, 1e-5), (name, index, error, torch_error)


def test_the_compiled_loops_are_deterministic():
    if not recursion_loops.HAVE_NUMBA:
        pytest.skip("numba is not installed")
    gen = torch.Generator().manual_seed(5)
    inputs = [torch.randn(4, 50, 3, generator=gen) for _ in range(3)]
    runs = []
    for _ in range(2):
        leaves = [x.clone().requires_grad_(True) for x in inputs]
        out = hindsight_option_posterior(*leaves, max_switches=None)
        out.log_likelihood.sum().backward()
        runs.append([out.log_prior, *(x.grad for x in leaves)])
    for a, b in zip(*runs):
        assert torch.equal(a, b)


def test_input_validation():
    x = torch.zeros(2, 3, 4)
    with pytest.raises(ValueError, match="same shape"):
        hindsight_option_posterior(x, x, torch.zeros(2, 3, 5))
    with pytest.raises(ValueError, match=r"\[B, T, M\]"):
        hindsight_option_posterior(torch.zeros(3, 4), x, x)
    with pytest.raises(TypeError, match="floating"):
        hindsight_option_posterior(x.long(), x.long(), x.long())
    with pytest.raises(ValueError, match="at least 1"):
        hindsight_option_posterior(torch.zeros(2, 0, 4), torch.zeros(2, 0, 4), torch.zeros(2, 0, 4))
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="max_switches"):
            hindsight_option_posterior(x, x, x, max_switches=bad)
    with pytest.raises(TypeError, match=r"torch\.Tensor"):
        hindsight_option_posterior(np.zeros((2, 3, 4)), x, x)
    with pytest.raises(TypeError, match="dtype"):
        hindsight_option_posterior(x.double(), x, x)


def test_the_loops_are_chosen_by_argument_then_block_then_the_module_flags(monkeypatch):
    """``loops=`` first, then the innermost ``posterior_loops`` block, then the default the two module flags switch;
    the backward pass runs its forward pass's loops."""
    ran = []
    monkeypatch.setattr(inference, "_forward_loop_numpy", _spy(inference._forward_loop_numpy, ran, "numpy"))
    monkeypatch.setattr(recursion_loops, "unlimited_forward", _spy(recursion_loops.unlimited_forward, ran, "compiled"))
    inputs = [torch.randn(2, 6, 3) for _ in range(3)]

    def used(**kwargs):
        ran.clear()
        hindsight_option_posterior(*inputs, **kwargs)
        return ran[0] if ran else "torch"

    default = "compiled" if recursion_loops.HAVE_NUMBA else "numpy"
    assert used() == default
    assert used(loops="torch") == "torch" and used(loops="numpy") == "numpy"
    with inference.posterior_loops("torch"):
        assert used() == "torch"
        assert used(loops="numpy") == "numpy"
        with inference.posterior_loops("numpy"):
            assert used() == "numpy"
        assert used() == "torch"
    assert used() == default
    monkeypatch.setattr(recursion_loops, "USE_NUMBA", False)
    assert used() == "numpy"
    monkeypatch.setattr(inference, "NUMPY_LOOPS", False)
    assert used() == "torch"
    with pytest.raises(ValueError, match="loops must be one of"):
        hindsight_option_posterior(*inputs, loops="fortran")
    # the gradient of a block's forward pass comes from the same loops, wherever backward runs
    leaves = [x.clone().requires_grad_() for x in inputs]
    with inference.posterior_loops("numpy"):
        out = hindsight_option_posterior(*leaves)
    out.log_likelihood.sum().backward()
    reference = [x.clone().requires_grad_() for x in inputs]
    hindsight_option_posterior(*reference, loops="numpy").log_likelihood.sum().backward()
    for a, b in zip(leaves, reference):
        torch.testing.assert_close(a.grad, b.grad, rtol=0, atol=0)


def _spy(fn, calls, name):
    def wrapped(*args, **kwargs):
        calls.append(name)
        return fn(*args, **kwargs)

    return wrapped
