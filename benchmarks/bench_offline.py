"""Gradient steps per second of the offline trainer's step, against the floor of its networks, and the posterior's share.

For each setting (``paper``: 256 x 100 snippets, (256, 256) networks; ``cpu``: 32 x 100, (128, 128); both read from
``zoo_configs/options_pointmaze_paper.yml`` / ``options_pointmaze_cpu.yml`` by name), on synthetic
tensors shaped like the point maze's (``--dims point``: state 4, action 2) or the ant maze's (``--dims ant``: state 29,
action 8), 4 options:

- ``step``: one full training step as the trainer runs it (``compute_losses`` + backward + both Adam updates);
- ``floor``: forward + backward of the same networks on the same inputs with a trivial loss (the sum of their
  outputs), with the same gradient requirements: the option networks on [B, T]; p~T on [B, T] (O_tran) and, for
  MO2, on [B, T, M] (O_pred's inputs, gradients to the inputs only as in the step); no optimiser update;
- ``posterior``: forward + backward of ``hindsight_option_posterior`` alone on [B, T, M] inputs.

``--configs NAME ...`` adds the network settings of option-training configs (``zoo_configs/*.yml``, by name: batch,
snippet length, widths, pi^L's torso / inputs / std, ``pred_fraction``) as further settings, and ``--baseline`` adds,
before each setting, the same setting run with the step as it was until 2026-12-21 (p~T's first layer on
the concatenated input, ``MixtureSameFamily`` as in :func:`sb3_mo2.options.reference.reference_expected_log_prob`, the
posterior's torch loops): with the paper's pi^L and ``pred_fraction`` 1 that is the earlier code's step. All steps of
one run are timed interleaved, so the machine's load falls on them alike, and ``x base`` is each step's speed-up over the
first row. ``--compile`` adds each setting once more with its networks compiled as the trainer's ``torch_compile=True``
compiles them (:mod:`sb3_mo2.offline.compiled`: pi^L, pi^C, beta and p~T's network pass) and prints the compile time;
``--numpy-loops`` adds each setting (compiled, with ``--compile``) with the posterior's sequential loops in numpy instead
of the numba kernels of :mod:`sb3_mo2.options.recursion_loops` (the step as it was on 2026-12-22)::

    python benchmarks/bench_offline.py                 # both settings, MO2 and HO2, 1 thread
    python benchmarks/bench_offline.py --settings cpu --methods mo2 --repeats 20
    python benchmarks/bench_offline.py --dims ant --settings --configs options_antmaze_cpu options_antmaze_cpu_heading \
        --methods mo2 --baseline --skip-policy   # the AntMaze CPU step: the earlier release vs now vs the heading setting
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from sb3_mo2.offline.compiled import compile_option_networks
from sb3_mo2.offline.objectives import compute_losses
from sb3_mo2.options.inference import hindsight_option_posterior, posterior_loops
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.reference import ReferenceTransitionModel, reference_params
from sb3_mo2.options.transition_model import TransitionModel

#: ``--settings`` names -> the option-training config whose step-shaping settings they are (read by name below)
SETTING_CONFIGS = {"paper": "options_pointmaze_paper", "cpu": "options_pointmaze_cpu"}
DIMS = {"point": (4, 2), "ant": (29, 8)}
NUM_OPTIONS = 4
STATE_DIM, ACTION_DIM = DIMS["point"]  # the dims of bench_policy_calls
#: the option-training settings that shape a step (everything else in a config changes what is learnt, not its cost)
_POLICY_KEYS = ("low_level_net_arch", "low_level_torso", "low_level_std")


def setting_from_config(name: str) -> dict[str, Any]:
    """The step-shaping settings of an option-training config (a ``zoo_configs/*.yml`` file or its name)."""
    from sb3_mo2.offline.config import load_trainer_config

    config = load_trainer_config(name)
    net_arch = tuple(config.get("net_arch", (256, 256)))
    setting = {
        "batch": config.get("batch_size", 256),
        "seq_len": config.get("seq_len", 100),
        "net_arch": net_arch,
        "component": config.get("controller_component_size", 128),
        "transition_net_arch": tuple(config.get("transition_net_arch") or net_arch),
        "pred_fraction": config.get("pred_fraction", 1.0),
        "alpha": config.get("alpha"),
        "policy": {key: config[key] for key in _POLICY_KEYS if config.get(key) is not None},
    }
    if config.get("low_level_inputs") == "no_xy":
        setting["policy"]["low_level_inputs"] = "no_xy"
    return setting


#: the named settings: batch, seq_len, net_arch, component, ... of ``SETTING_CONFIGS`` (no second copy of the YAML)
SETTINGS: dict[str, dict[str, Any]] = {name: setting_from_config(config) for name, config in SETTING_CONFIGS.items()}


def timed(fns: dict[str, Callable[[], None]], repeats: int, warmup: int = 2) -> dict[str, float]:
    """Median wall time (seconds) of each function; the functions run interleaved so that load from other
    processes affects them alike."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def make_options(setting: str | dict[str, Any], dims: str = "point") -> OptionPolicy:
    """Seeded options with the networks of a setting, the dims of a maze, identity normalisation."""
    cfg = SETTINGS[setting] if isinstance(setting, str) else setting
    state_dim, action_dim = DIMS[dims]
    policy_kwargs = dict(cfg.get("policy", {}))
    if policy_kwargs.get("low_level_inputs") == "no_xy":
        policy_kwargs["low_level_inputs"] = list(range(2, state_dim))
    torch.manual_seed(0)
    return OptionPolicy(
        state_dim,
        action_dim,
        [-1.0] * action_dim,
        [1.0] * action_dim,
        num_options=NUM_OPTIONS,
        net_arch=cfg["net_arch"],
        controller_component_size=cfg["component"],
        state_mean=[0.0] * state_dim,
        state_std=[1.0] * state_dim,
        **policy_kwargs,
    )


def with_loops(fn: Callable[[], None], loops: str) -> Callable[[], None]:
    """``fn`` with the posterior's sequential loops of ``loops`` (:func:`sb3_mo2.options.inference.posterior_loops`):
    ``"numpy"`` as before the numba kernels, ``"torch"`` as until 2026-12-21."""

    def wrapped() -> None:
        with posterior_loops(loops):
            fn()

    return wrapped


def without_compiled_loops(fn: Callable[[], None]) -> Callable[[], None]:
    """``fn`` with the posterior's sequential loops in numpy, as before the numba kernels."""
    return with_loops(fn, "numpy")


def make_step_functions(
    setting: str | dict[str, Any],
    method: str,
    dims: str = "point",
    max_switches: int | None = None,
    baseline: bool = False,
    compile_networks: bool = False,
) -> dict[str, Callable[[], None]]:
    """The ``step``, ``floor`` and ``posterior`` functions of one setting (see the module docstring); with
    ``compile_networks`` the option networks are compiled as ``torch_compile=True`` compiles them."""
    cfg = SETTINGS[setting] if isinstance(setting, str) else setting
    state_dim, action_dim = DIMS[dims]
    options = make_options(setting, dims)
    # the baseline's p~T: the same network (same initialisation) through the reference functions
    model = (ReferenceTransitionModel if baseline else TransitionModel)(
        state_dim,
        action_dim,
        NUM_OPTIONS,
        net_arch=cfg.get("transition_net_arch", cfg["net_arch"]),
        state_mean=[0.0] * state_dim,
        state_std=[1.0] * state_dim,
    )
    if compile_networks:
        compile_option_networks(options, model)
    opt_o = torch.optim.Adam(options.parameters(), lr=3e-4)
    opt_t = torch.optim.Adam(model.parameters(), lr=3e-4)
    batch, seq_len = cfg["batch"], cfg["seq_len"]
    states = torch.randn(batch, seq_len, state_dim) * 2
    actions = torch.rand(batch, seq_len, action_dim) * 2 - 1
    episode_start = torch.rand(batch) < 0.1
    alpha = (cfg.get("alpha") or 1.0) if method == "mo2" else 0.0
    pred_fraction = 1.0 if baseline else cfg.get("pred_fraction", 1.0)
    gen = torch.Generator().manual_seed(0)

    def step() -> None:
        losses = compute_losses(
            options,
            model,
            states,
            actions,
            episode_start,
            alpha=alpha,
            m=model.max_log_prob,
            max_switches=max_switches,
            generator=gen,
            pred_fraction=pred_fraction,
        )
        opt_o.zero_grad(set_to_none=True)
        opt_t.zero_grad(set_to_none=True)
        (losses.options_loss + losses.transition_loss).backward()
        opt_o.step()
        opt_t.step()

    eye = torch.eye(NUM_OPTIONS)
    onehot_bt = eye[torch.randint(0, NUM_OPTIONS, (batch, seq_len))]
    states_o = states.unsqueeze(-2).expand(-1, -1, NUM_OPTIONS, -1)
    onehot_o = eye.expand(batch, seq_len, -1, -1)

    def floor() -> None:
        options.zero_grad(set_to_none=True)
        model.zero_grad(set_to_none=True)
        out = options.evaluate(states, actions)
        loss = out.log_pi_low.sum() + out.controller_logits.sum() + out.termination_logits.sum()
        loss = loss + out.action_mean.sum() + out.action_log_std.sum()
        loss = loss + sum(x.sum() for x in reference_params(model, states, onehot_bt, actions))  # O_tran's pass
        if alpha:
            # O_pred's pass: [B, T, M] inputs, gradients to the sampled actions only (p~T's parameters detached)
            sampled = out.action_mean + out.action_log_std.exp()
            loss = loss + sum(x.sum() for x in reference_params(model, states_o, onehot_o, sampled, detach_params=True))
        loss.backward()

    post_inputs = [torch.randn(batch, seq_len, NUM_OPTIONS, requires_grad=True) for _ in range(3)]

    def posterior() -> None:
        out = hindsight_option_posterior(*post_inputs, max_switches=max_switches)
        (out.log_likelihood.sum() + out.init_prob.sum() + out.log_prior.sum()).backward()

    if baseline:  # the posterior's torch loops, as until 2026-12-21
        return {"step": with_loops(step, "torch"), "floor": floor, "posterior": with_loops(posterior, "torch")}
    return {"step": step, "floor": floor, "posterior": posterior}


def bench(
    setting: str | dict[str, Any], method: str, repeats: int, max_switches: int | None = None, dims: str = "point"
) -> dict[str, float]:
    """Time one setting's step, floor and posterior (see the module docstring)."""
    medians = timed(make_step_functions(setting, method, dims, max_switches), repeats)
    return _row(medians)


def _row(medians: dict[str, float]) -> dict[str, float]:
    t_step, t_floor, t_post = medians["step"], medians["floor"], medians["posterior"]
    return {
        "step_s": t_step,
        "steps_per_s": 1 / t_step,
        "floor_s": t_floor,
        "ratio": t_step / t_floor,
        "posterior_s": t_post,
        "posterior_share": t_post / t_step,
    }


def bench_policy_calls(n_calls: int = 20000) -> dict[str, float]:
    """Calls per second of the numpy options protocol (what OptionEnv calls every env step), paper-sized networks."""
    import numpy as np

    options = make_options("paper")
    state = np.array([0.5, -1.0, 0.1, 0.2], dtype=np.float32)
    result = {}
    for name, fn in (
        ("act", lambda i: options.act(state, i % NUM_OPTIONS)),
        ("termination_prob", lambda i: options.termination_prob(state, i % NUM_OPTIONS)),
        ("controller_probs", lambda i: options.controller_probs(state)),
    ):
        fn(0)
        start = time.perf_counter()
        for i in range(n_calls):
            fn(i)
        result[name] = n_calls / (time.perf_counter() - start)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--settings", nargs="*", default=["paper", "cpu"], choices=sorted(SETTINGS))
    parser.add_argument("--configs", nargs="*", default=[], help="option-training configs whose step settings to add")
    parser.add_argument("--dims", default="point", choices=sorted(DIMS), help="tensor shapes: the point or the ant maze's")
    parser.add_argument("--methods", nargs="+", default=["mo2", "ho2", "ho2-lim"], choices=["mo2", "ho2", "ho2-lim"])
    parser.add_argument("--baseline", action="store_true", help="also time each setting with the step used until 2026-12-21")
    parser.add_argument(
        "--low-level-widths",
        nargs="*",
        type=int,
        default=[],
        help="also time each --configs setting with pi^L's hidden layers at (W, W) for each W",
    )
    parser.add_argument("--compile", action="store_true", help="also time each setting with its option networks compiled")
    parser.add_argument(
        "--numpy-loops",
        action="store_true",
        help="also time each setting (compiled with --compile) with the posterior's loops in numpy (as before 2026-12-24)",
    )
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats (default: 5 paper, 20 otherwise)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--skip-policy", action="store_true", help="skip the OptionPolicy calls/s measurement")
    parser.add_argument(
        "--keep-denormals", action="store_true", help="do not flush denormals (the trainer flushes them on CPU)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    flushed = (not args.keep_denormals) and torch.set_flush_denormal(True)
    print(
        f"torch {torch.__version__}, {args.threads} thread(s), denormals flushed: {flushed}, {args.dims} dims; "
        "median of the timed repeats, all steps of a method interleaved"
    )
    settings: list[tuple[str, str | dict[str, Any]]] = [(name, name) for name in args.settings]
    for name in args.configs:
        settings.append((name, setting_from_config(name)))
        for width in args.low_level_widths:
            variant = setting_from_config(name)
            variant["policy"] = {**variant["policy"], "low_level_net_arch": (width, width)}
            settings.append((f"{name} pi^L ({width}, {width})", variant))
    header = ["setting", "method", "steps/s", "step ms", "x base", "floor ms", "ratio", "post ms", "post %"]
    width = max([len(name) for name, _ in settings] + [8]) + (11 if args.baseline or args.compile else 0)
    print(f"{header[0]:{width}s} {header[1]:8s} " + " ".join(f"{h:>9s}" for h in header[2:]))
    for method in args.methods:
        functions: dict[str, dict[str, Callable[[], None]]] = {}
        repeats = args.repeats or (5 if "paper" in args.settings else 20)
        max_switches = 1 if method == "ho2-lim" else None
        core = "ho2" if method == "ho2-lim" else method
        for name, setting in settings:
            if args.baseline:
                functions[f"{name} (before)"] = make_step_functions(setting, core, args.dims, max_switches, baseline=True)
            functions[name] = make_step_functions(setting, core, args.dims, max_switches)
            if args.compile:
                compiled = make_step_functions(setting, core, args.dims, max_switches, compile_networks=True)
                start = time.perf_counter()
                compiled["step"]()  # the first call compiles
                print(f"{name}: the first compiled step took {time.perf_counter() - start:.1f} s", flush=True)
                functions[f"{name} (compiled)"] = compiled
            if args.numpy_loops:
                label = f"{name} (compiled, numpy loops)" if args.compile else f"{name} (numpy loops)"
                source = functions[f"{name} (compiled)"] if args.compile else functions[name]
                functions[label] = {part: without_compiled_loops(fn) for part, fn in source.items()}
        flat = {f"{row}|{part}": fn for row, parts in functions.items() for part, fn in parts.items()}
        medians = timed(flat, repeats)
        base = None
        for row in functions:
            r = _row({part: medians[f"{row}|{part}"] for part in ("step", "floor", "posterior")})
            base = base or r["step_s"]
            print(
                f"{row:{width}s} {method:8s} {r['steps_per_s']:9.2f} {1e3 * r['step_s']:9.1f} {base / r['step_s']:9.2f} "
                f"{1e3 * r['floor_s']:9.1f} {r['ratio']:9.2f} {1e3 * r['posterior_s']:9.1f} "
                f"{100 * r['posterior_share']:8.1f}%",
                flush=True,
            )

    if not args.skip_policy:
        calls = bench_policy_calls()
        print(
            "OptionPolicy numpy protocol, (256, 256) networks: " + ", ".join(f"{k} {v:,.0f} calls/s" for k, v in calls.items())
        )


if __name__ == "__main__":
    main()
