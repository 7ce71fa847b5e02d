"""Online HO2 (sb3_mo2.HO2Online): update rate against SB3's SAC, a profile of one update, and a learning benchmark.

Modes (one thread unless ``--threads``; results go to ``benchmarks/RESULTS.md``, "HO2 from scratch at SAC's speed"):

- ``sac``: HO2Online's gradient updates per second against SB3's ``SAC`` with the same network sizes ((256, 256) by
  default, HO2Online's ``net_arch``) on the same number of state rows per update: SAC's batch is HO2Online's batch B
  times its trajectory length T. Both train on a replay filled by acting in the env, and their updates are timed
  interleaved in one process (HO2, SAC, HO2, SAC, ...), so a machine shared with other jobs slows both alike and the
  ratio per round stays meaningful; the median ratio over the rounds is reported, with the median process CPU time
  per update of each (closer to a free core's time than the wall time on a loaded machine). Envs: ``pendulum`` (Pendulum-v1),
  ``ant`` and ``point`` (:class:`ShapedEnv`: the shapes of AntMaze's option state, 29 dims, and the ant's 8-dim
  actions, or PointMaze's 4 and 2, with cheap synthetic dynamics; an update's cost depends only on those shapes and
  on the replay's episode lengths, not on the physics, so no MuJoCo is needed).
- ``compile``: CPU time per update eagerly and with ``torch.compile`` of the update's networks (interleaved), and the
  compile time (HO2Online runs eagerly: this measures whether compiling would pay).
- ``profile``: ``torch.profiler`` over a few HO2Online updates: the time per phase of the update (the
  ``record_function`` ranges of ``HO2Online._update``) and the most expensive operators.
- ``pendulum``: ``HO2Online("MlpPolicy", "Pendulum-v1", seed=S).learn(steps)`` at the defaults (``--hyperparams`` to
  override), evaluating every ``--eval-freq`` steps with SB3's ``evaluate_policy`` (greedy and sampled); the result
  says whether the best greedy mean return exceeds ``--target`` and how long the run took (wall time, and the
  process's CPU time, which a machine shared with other jobs inflates less). A benchmark, not a test.

::

    python benchmarks/bench_ho2_online.py sac --envs pendulum ant --json benchmarks/results/ho2_online_sac_ratio.json
    python benchmarks/bench_ho2_online.py sac --envs pendulum ant --batch-size 256 --hyperparams action_samples=5
    python benchmarks/bench_ho2_online.py profile --env ant
    python benchmarks/bench_ho2_online.py pendulum --steps 20000 --seed 0 \\
        --json benchmarks/results/ho2_online_pendulum_defaults_seed0.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

#: the synthetic envs' (state, action) dims: AntMaze's option state (xy and the 27-dim proprioception) and the ant's
#: actions; PointMaze's option state (x, y, vx, vy) and the point's actions
SHAPES = {"ant": (29, 8), "point": (4, 2)}
ENVS = ("pendulum", *SHAPES)


class ShapedEnv(gym.Env):
    """A cheap env with a maze's shapes for update timing: Box states, Box actions in [-1, 1].

    Linear-Gaussian dynamics (``s' = 0.95 s + 0.1 W a + 0.05 noise``, W fixed), reward ``-|s_xy|``, episodes truncated
    at ``episode_steps`` (the ant's training episodes on AntMazeTransfer last ~90 steps before a flip ends them).

    :param state_dim: D
    :param action_dim: A
    :param episode_steps: time limit
    :param seed: seed of the fixed action-to-state matrix W
    """

    def __init__(self, state_dim: int, action_dim: int, episode_steps: int = 100, seed: int = 0) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (state_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
        self.episode_steps = episode_steps
        self._mixing = np.random.default_rng(seed).standard_normal((state_dim, action_dim)).astype(np.float32)
        self._state = np.zeros(state_dim, dtype=np.float32)
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._state = self.np_random.standard_normal(self._state.shape).astype(np.float32)
        self._t = 0
        return self._state.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        noise = self.np_random.standard_normal(self._state.shape).astype(np.float32)
        self._state = 0.95 * self._state + 0.1 * self._mixing @ np.asarray(action, dtype=np.float32) + 0.05 * noise
        self._t += 1
        reward = -float(np.linalg.norm(self._state[:2]))
        return self._state.copy(), reward, False, self._t >= self.episode_steps, {}


def make_env(name: str) -> gym.Env:
    """``pendulum``: Pendulum-v1; ``ant`` / ``point``: a :class:`ShapedEnv` with that maze's option state and actions."""
    if name == "pendulum":
        return gym.make("Pendulum-v1")
    if name in SHAPES:
        return ShapedEnv(*SHAPES[name])
    raise ValueError(f"unknown env {name!r} (one of {ENVS})")


def _threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)


def _machine() -> dict[str, Any]:
    import torch

    return {
        "torch": torch.__version__,
        "cpu": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def _hyperparams(pairs: list[str]) -> dict[str, Any]:
    from sb3_mo2.common.hyperparams import parse_value

    kwargs: dict[str, Any] = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        kwargs[key] = parse_value(value)
    return kwargs


def _ho2_model(env_name: str, args: argparse.Namespace, **overrides: Any) -> Any:
    from sb3_mo2 import HO2Online

    kwargs = {"batch_size": args.batch_size, "trajectory_length": args.trajectory_length}
    kwargs = {key: value for key, value in kwargs.items() if value is not None}
    kwargs.update(_hyperparams(args.hyperparams), **overrides)
    model = HO2Online("MlpPolicy", make_env(env_name), learning_starts=args.fill, seed=args.seed, **kwargs)
    model.learn(args.fill)  # fills the replay; no update yet
    return model


def sac_ratio(args: argparse.Namespace) -> dict[str, Any]:
    """HO2Online's and SAC's updates per second, interleaved, at the same rows per update (see the module docstring)."""
    from stable_baselines3 import SAC

    _threads(args.threads)
    results = []
    for env_name in args.envs:
        ho2 = _ho2_model(env_name, args)
        batch, steps = ho2.batch_size, ho2.trajectory_length
        net_arch = list(ho2.policy.net_arch)
        sac = SAC("MlpPolicy", make_env(env_name), batch_size=batch * steps, learning_starts=args.fill, seed=args.seed,
                  policy_kwargs={"net_arch": net_arch})  # fmt: skip
        sac.learn(args.fill)
        start = time.perf_counter()
        ho2.train(1, batch)
        first_update_s = time.perf_counter() - start
        ho2.train(2, batch)
        sac.train(3, batch * steps)
        ho2_rates, sac_rates, ho2_cpu, sac_cpu = [], [], [], []
        for _ in range(args.rounds):
            start, cpu = time.perf_counter(), time.process_time()
            ho2.train(args.updates, batch)
            ho2_rates.append(args.updates / (time.perf_counter() - start))
            ho2_cpu.append((time.process_time() - cpu) / args.updates)
            start, cpu = time.perf_counter(), time.process_time()
            sac.train(args.updates, batch * steps)
            sac_rates.append(args.updates / (time.perf_counter() - start))
            sac_cpu.append((time.process_time() - cpu) / args.updates)
        ratios = [h / s for h, s in zip(ho2_rates, sac_rates, strict=True)]
        row = {
            "env": env_name,
            "state_dim": int(ho2.observation_space.shape[0]),
            "action_dim": int(ho2.action_space.shape[0]),
            "ho2": {
                "batch_size": batch,
                "trajectory_length": steps,
                "action_samples": ho2.action_samples,
                "num_options": ho2.policy.num_options,
                "net_arch": net_arch,
                "first_update_s": round(first_update_s, 2),
                "updates_per_s": round(statistics.median(ho2_rates), 3),
                "cpu_ms_per_update": round(1e3 * statistics.median(ho2_cpu), 1),
            },
            "sac": {
                "batch_size": batch * steps,
                "net_arch": net_arch,
                "updates_per_s": round(statistics.median(sac_rates), 3),
                "cpu_ms_per_update": round(1e3 * statistics.median(sac_cpu), 1),
            },
            "ratio_median": round(statistics.median(ratios), 3),
            "ratio_min": round(min(ratios), 3),
            "ratio_max": round(max(ratios), 3),
            "rounds": args.rounds,
            "updates_per_round": args.updates,
        }
        results.append(row)
        print(
            f"{env_name}: HO2Online B={batch} T={steps} K={ho2.action_samples} {row['ho2']['updates_per_s']:.2f} updates/s, "
            f"SAC batch {batch * steps} {row['sac']['updates_per_s']:.2f} updates/s: ratio {row['ratio_median']:.3f} "
            f"(rounds {row['ratio_min']:.3f}-{row['ratio_max']:.3f}); CPU per update {row['ho2']['cpu_ms_per_update']:.0f} / "
            f"{row['sac']['cpu_ms_per_update']:.0f} ms",
            flush=True,
        )
    return {"benchmark": "ho2_online_sac_ratio", "threads": args.threads, "machine": _machine(), "results": results}


def profile(args: argparse.Namespace) -> dict[str, Any]:
    """Where one update's time goes: the update's phases and the top operators under ``torch.profiler``."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    _threads(args.threads)
    ho2 = _ho2_model(args.env, args)
    ho2.train(3, ho2.batch_size)  # warm-up
    with torch_profile(activities=[ProfilerActivity.CPU], record_shapes=args.shapes) as prof:
        ho2.train(args.updates, ho2.batch_size)
    events = prof.key_averages()
    total_ms = sum(e.self_cpu_time_total for e in events) / 1e3 / args.updates
    phases = {
        e.key.removeprefix("ho2/"): round(e.cpu_time_total / 1e3 / args.updates, 2) for e in events if e.key.startswith("ho2/")
    }
    operators = sorted((e for e in events if not e.key.startswith("ho2/")), key=lambda e: -e.self_cpu_time_total)
    top = [{"op": e.key, "ms": round(e.self_cpu_time_total / 1e3 / args.updates, 2), "calls": e.count // args.updates}
           for e in operators[: args.top]]  # fmt: skip
    print(f"{args.env}: B={ho2.batch_size} T={ho2.trajectory_length} K={ho2.action_samples}, {total_ms:.1f} ms per update")
    for name, ms in phases.items():
        print(f"  {name:<28} {ms:8.2f} ms  {100 * ms / total_ms:5.1f}%")
    table = prof.key_averages(group_by_input_shape=args.shapes)
    print(table.table(sort_by="self_cpu_time_total", row_limit=args.top, max_name_column_width=40, max_shapes_column_width=80))
    return {
        "benchmark": "ho2_online_profile",
        "env": args.env,
        "batch_size": ho2.batch_size,
        "trajectory_length": ho2.trajectory_length,
        "action_samples": ho2.action_samples,
        "ms_per_update": round(total_ms, 2),
        "phases_ms": phases,
        "top_operators": top,
        "threads": args.threads,
        "machine": _machine(),
    }


def compiled(args: argparse.Namespace) -> dict[str, Any]:
    """Eager against ``torch.compile`` of the update's networks (the batched option networks, the critic's forward and
    its pass over sampled actions), interleaved in one process; the first compiled update's time is the compile."""
    import torch

    from sb3_mo2.ho2_online import policies

    _threads(args.threads)
    ho2 = _ho2_model(args.env, args)
    ho2.train(2, ho2.batch_size)
    critics = (ho2.policy.critic, ho2.policy.critic_target)
    eager = {"heads": policies.paper_option_heads, **{id(c): (c.forward, c.option_values) for c in critics}}
    fast = {
        "heads": torch.compile(policies.paper_option_heads, dynamic=False),
        **{id(c): (torch.compile(c.forward, dynamic=False), torch.compile(c.option_values, dynamic=False)) for c in critics},
    }

    def use(functions: dict[Any, Any]) -> None:
        policies.paper_option_heads = functions["heads"]
        for critic in critics:
            critic.forward, critic.option_values = functions[id(critic)]

    use(fast)
    start = time.perf_counter()
    ho2.train(1, ho2.batch_size)
    compile_s = time.perf_counter() - start
    times: dict[str, list[float]] = {"eager": [], "compiled": []}
    for _ in range(args.rounds):
        for name, functions in (("eager", eager), ("compiled", fast)):
            use(functions)
            cpu = time.process_time()
            ho2.train(args.updates, ho2.batch_size)
            times[name].append(1e3 * (time.process_time() - cpu) / args.updates)
    use(eager)
    result = {
        "benchmark": "ho2_online_compile",
        "env": args.env,
        "batch_size": ho2.batch_size,
        "trajectory_length": ho2.trajectory_length,
        "action_samples": ho2.action_samples,
        "first_compiled_update_s": round(compile_s, 1),
        "cpu_ms_per_update": {name: round(statistics.median(v), 1) for name, v in times.items()},
        "speedup": round(statistics.median(times["eager"]) / statistics.median(times["compiled"]), 3),
        "rounds": args.rounds,
        "threads": args.threads,
        "machine": _machine(),
    }
    print(json.dumps(result))
    return result


def pendulum(args: argparse.Namespace) -> dict[str, Any]:
    """Train on Pendulum-v1 (defaults unless ``--hyperparams``) and evaluate periodically; wall time included."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    from sb3_mo2 import HO2Online

    _threads(args.threads)
    kwargs = _hyperparams(args.hyperparams)
    eval_env = Monitor(gym.make("Pendulum-v1"))
    curve: list[dict[str, Any]] = []
    eval_s = 0.0
    load_start = os.getloadavg()[0]
    start, cpu_start = time.perf_counter(), time.process_time()

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            nonlocal eval_s
            if self.num_timesteps % args.eval_freq == 0:
                eval_start = time.perf_counter()
                row: dict[str, Any] = {
                    "steps": int(self.num_timesteps),
                    "wall_s": round(eval_start - start, 1),
                    "cpu_s": round(time.process_time() - cpu_start, 1),
                }
                for mode, deterministic in (("greedy", True), ("stochastic", False)):
                    mean, std = evaluate_policy(
                        self.model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=deterministic
                    )
                    row[f"return_{mode}"], row[f"return_{mode}_std"] = round(float(mean), 1), round(float(std), 1)
                durations = self.model._option_durations  # the recent executions' lengths (primitive steps)
                row["option_duration_mean"] = round(float(np.mean(durations)), 2) if durations else None
                row["load_average_1min"] = round(os.getloadavg()[0], 2)
                curve.append(row)
                print(json.dumps(row), flush=True)
                eval_s += time.perf_counter() - eval_start
            return True

    model = HO2Online("MlpPolicy", "Pendulum-v1", seed=args.seed, verbose=0, **kwargs)
    eval_env.reset(seed=10_000 + args.seed)
    model.learn(args.steps, callback=Evaluate())
    wall_s, cpu_s = time.perf_counter() - start, time.process_time() - cpu_start
    best = max(row["return_greedy"] for row in curve)
    first = next((row["steps"] for row in curve if row["return_greedy"] > args.target), None)
    settings = {
        name: getattr(model, name)
        for name in ("batch_size", "trajectory_length", "train_freq", "gradient_steps", "action_samples", "learning_starts")
    }
    settings["train_freq"] = [settings["train_freq"].frequency, settings["train_freq"].unit.value]
    return {
        "benchmark": "ho2_online_pendulum",
        "seed": args.seed,
        "steps": args.steps,
        "hyperparams": kwargs,
        "settings": settings,
        "gradient_updates": int(model._n_updates),
        "target": args.target,
        "best_return_greedy": best,
        "last_return_greedy": curve[-1]["return_greedy"],
        "first_step_above_target": first,
        "reached": first is not None,
        "wall_s": round(wall_s, 1),
        "wall_s_without_evaluations": round(wall_s - eval_s, 1),
        # the process's CPU time: on a core shared with other jobs the wall time overstates what one core needs
        "cpu_s": round(cpu_s, 1),
        "load_average_1min_start": round(load_start, 2),
        "curve": curve,
        "threads": args.threads,
        "machine": _machine(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sac", help="HO2Online's update rate against SAC's at the same rows per update")
    s.add_argument("--envs", nargs="+", default=["pendulum", "ant"], choices=ENVS)
    s.add_argument("--rounds", type=int, default=7, help="interleaved timing rounds (the median ratio is reported)")
    s.add_argument("--updates", type=int, default=10, help="updates per round, each")
    c = sub.add_parser("compile", help="eager against torch.compile of the update's networks")
    c.add_argument("--env", default="ant", choices=ENVS)
    c.add_argument("--rounds", type=int, default=6)
    c.add_argument("--updates", type=int, default=5, help="updates per round, each")
    p = sub.add_parser("profile", help="torch.profiler over a few HO2Online updates")
    p.add_argument("--env", default="ant", choices=ENVS)
    p.add_argument("--updates", type=int, default=5)
    p.add_argument("--top", type=int, default=25, help="operators listed")
    p.add_argument("--shapes", action="store_true", help="list the operators by input shapes")
    for q in (s, c, p):
        q.add_argument("--batch-size", dest="batch_size", type=int, help="HO2Online's B (SAC: B T; default: HO2Online's)")
        q.add_argument("--trajectory-length", dest="trajectory_length", type=int, help="HO2Online's T (default: its)")
        q.add_argument("--fill", type=int, default=2000, help="env steps in the replay before the timed updates")
        q.add_argument("--seed", type=int, default=0)
    e = sub.add_parser("pendulum", help="learning benchmark on Pendulum-v1 at HO2Online's defaults")
    e.add_argument("--steps", type=int, default=20_000)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--eval-freq", dest="eval_freq", type=int, default=2000)
    e.add_argument("--eval-episodes", dest="eval_episodes", type=int, default=10)
    e.add_argument("--target", type=float, default=-400.0, help="greedy mean return to exceed")
    for q in (s, c, p, e):
        q.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="HO2Online keyword overrides")
        q.add_argument("--threads", type=int, default=1)
        q.add_argument("--json", help="write the result here")
    args = parser.parse_args(argv)
    result = {"sac": sac_ratio, "compile": compiled, "profile": profile, "pendulum": pendulum}[args.command](args)
    result["command"] = " ".join(["python", "benchmarks/bench_ho2_online.py", *sys.argv[1:]])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    if args.command == "pendulum":
        print(
            f"best greedy return {result['best_return_greedy']:.1f}; target {args.target} reached: {result['reached']}; "
            f"{result['wall_s']:.0f} s wall, {result['cpu_s']:.0f} s CPU"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
