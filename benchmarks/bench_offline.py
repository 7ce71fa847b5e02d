"""Gradient steps per second of the offline trainer's step, against the floor of its networks, and the posterior's share.

For each setting (``paper``: 256 x 100 snippets, (256, 256) networks; ``cpu``: 32 x 100, (128, 128)), on synthetic
point-maze tensors (state 4, action 2, 4 options):

- ``step``: one full training step as the trainer runs it (``compute_losses`` + backward + both Adam updates);
- ``floor``: forward + backward of the same networks on the same inputs with a trivial loss (the sum of their
  outputs), with the same gradient requirements: the option networks on [B, T]; p~T on [B, T] (O_tran) and, for
  MO2, on [B, T, M] (O_pred's inputs, gradients to the inputs only as in the step); no optimiser update;
- ``posterior``: forward + backward of ``hindsight_option_posterior`` alone on [B, T, M] inputs.

Usage::

    python benchmarks/bench_offline.py                 # both settings, MO2 and HO2, 1 thread
    python benchmarks/bench_offline.py --settings cpu --methods mo2 --repeats 20
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch

from sb3_mo2.offline.objectives import compute_losses
from sb3_mo2.options.inference import hindsight_option_posterior
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.transition_model import TransitionModel

SETTINGS = {
    "paper": {"batch": 256, "seq_len": 100, "net_arch": (256, 256), "component": 128},
    "cpu": {"batch": 32, "seq_len": 100, "net_arch": (128, 128), "component": 64},
}
STATE_DIM, ACTION_DIM, NUM_OPTIONS = 4, 2, 4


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


def make_options(setting: str) -> OptionPolicy:
    """Seeded options with the networks of a setting, point-maze dims, identity normalisation."""
    cfg = SETTINGS[setting]
    torch.manual_seed(0)
    return OptionPolicy(
        STATE_DIM,
        ACTION_DIM,
        [-1.0] * ACTION_DIM,
        [1.0] * ACTION_DIM,
        num_options=NUM_OPTIONS,
        net_arch=cfg["net_arch"],
        controller_component_size=cfg["component"],
        state_mean=[0.0] * STATE_DIM,
        state_std=[1.0] * STATE_DIM,
    )


def bench(setting: str, method: str, repeats: int, max_switches: int | None = None) -> dict[str, float]:
    cfg = SETTINGS[setting]
    options = make_options(setting)
    model = TransitionModel(
        STATE_DIM, ACTION_DIM, NUM_OPTIONS, net_arch=cfg["net_arch"], state_mean=[0.0] * STATE_DIM, state_std=[1.0] * STATE_DIM
    )
    opt_o = torch.optim.Adam(options.parameters(), lr=3e-4)
    opt_t = torch.optim.Adam(model.parameters(), lr=3e-4)
    batch, seq_len = cfg["batch"], cfg["seq_len"]
    states = torch.randn(batch, seq_len, STATE_DIM) * 2
    actions = torch.rand(batch, seq_len, ACTION_DIM) * 2 - 1
    episode_start = torch.rand(batch) < 0.1
    alpha = 1.0 if method == "mo2" else 0.0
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
        loss = loss + sum(x.sum() for x in model._params(states, onehot_bt, actions))  # O_tran's pass
        if alpha:
            # O_pred's pass: [B, T, M] inputs, gradients to the sampled actions only (p~T's parameters detached)
            sampled = out.action_mean + out.action_log_std.exp()
            loss = loss + sum(x.sum() for x in model._params(states_o, onehot_o, sampled, detach_params=True))
        loss.backward()

    post_inputs = [torch.randn(batch, seq_len, NUM_OPTIONS, requires_grad=True) for _ in range(3)]

    def posterior() -> None:
        out = hindsight_option_posterior(*post_inputs, max_switches=max_switches)
        (out.log_likelihood.sum() + out.init_prob.sum() + out.log_prior.sum()).backward()

    medians = timed({"step": step, "floor": floor, "posterior": posterior}, repeats)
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
    parser.add_argument("--settings", nargs="+", default=["paper", "cpu"], choices=sorted(SETTINGS))
    parser.add_argument("--methods", nargs="+", default=["mo2", "ho2", "ho2-lim"], choices=["mo2", "ho2", "ho2-lim"])
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats (default: 5 paper, 20 cpu)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--skip-policy", action="store_true", help="skip the OptionPolicy calls/s measurement")
    parser.add_argument(
        "--keep-denormals", action="store_true", help="do not flush denormals (the trainer flushes them on CPU)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    flushed = (not args.keep_denormals) and torch.set_flush_denormal(True)
    print(f"torch {torch.__version__}, {args.threads} thread(s), denormals flushed: {flushed}; median of the timed repeats")
    header = ["setting", "method", "steps/s", "step ms", "floor ms", "ratio", "post ms", "post %"]
    print(f"{header[0]:8s} {header[1]:8s} " + " ".join(f"{h:>9s}" for h in header[2:]))
    for setting in args.settings:
        for method in args.methods:
            repeats = args.repeats or (5 if setting == "paper" else 20)
            r = bench(setting, "ho2" if method == "ho2-lim" else method, repeats, 1 if method == "ho2-lim" else None)
            print(
                f"{setting:8s} {method:8s} {r['steps_per_s']:9.2f} {1e3 * r['step_s']:9.1f} {1e3 * r['floor_s']:9.1f} "
                f"{r['ratio']:9.2f} {1e3 * r['posterior_s']:9.1f} {100 * r['posterior_share']:8.1f}%",
                flush=True,
            )

    if not args.skip_policy:
        calls = bench_policy_calls()
        print(
            "OptionPolicy numpy protocol, (256, 256) networks: " + ", ".join(f"{k} {v:,.0f} calls/s" for k, v in calls.items())
        )


if __name__ == "__main__":
    main()
