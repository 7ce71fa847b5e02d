"""MPO and OptionEnv benchmarks, each measured side by side in one run.

    python benchmarks/bench_mpo.py            # full: CartPole 3 seeds x 50k steps (~20-30 min on a shared CPU)
    python benchmarks/bench_mpo.py --quick    # 1 seed x 10k steps and shorter timings (~3 min)
    python benchmarks/bench_mpo.py --only speed,option_env --options my_options.pt

1. ``returns``: CartPole-v1 mean deterministic return vs env steps, MPO with the CartPole-v1 entry of
   ``zoo_configs/mpo.yml`` and SB3's DQN with rl-zoo3's tuned ``hyperparams/dqn.yml`` entry, same seeds.
2. ``speed``: gradient updates per second of MPO and DQN with the same network (hidden sizes and activation) and
   batch, on the same filled replay buffer; rounds are interleaved and the ratio is the median of paired rounds.
3. ``option_env``: primitive env steps per second of ``OptionEnv`` driven by an ``OptionPolicy`` (paper size:
   4 options, (256, 256) torsos, 128-unit controller components; a trained file with ``--options``) against the bare
   env stepped with random actions, both on ``sb3_mo2/PointMazeTransfer-v0`` (and the ant maze in the full run).

Run with one torch thread (set here) so that the numbers compare like for like.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_mo2.common.configs import config_file
from sb3_mo2.common.hyperparams import load_zoo_entry

# ---------------------------------------------------------------------------------------------------- configs


def _zoo_entry(path: Path, env_id: str) -> dict[str, Any]:
    """An rl-zoo3 YAML entry as constructor keyword arguments plus ``n_timesteps`` and ``policy``
    (``sb3_mo2.common.hyperparams``: the policy_kwargs string evaluated, ``lin_`` as rl-zoo3's linear schedule)."""
    entry = load_zoo_entry(env_id, path)
    return {"n_timesteps": entry.n_timesteps, "policy": entry.policy, **entry.kwargs()}


def mpo_cartpole_config() -> dict[str, Any]:
    return _zoo_entry(config_file("mpo"), "CartPole-v1")


def dqn_cartpole_config() -> dict[str, Any]:
    import rl_zoo3

    return _zoo_entry(Path(rl_zoo3.__file__).parent / "hyperparams" / "dqn.yml", "CartPole-v1")


# ---------------------------------------------------------------------------------------------------- 1. returns


def evaluate(model: Any, n_episodes: int, seed: int) -> float:
    env = gym.make("CartPole-v1")
    returns = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def returns_curve(algo: str, seed: int, n_steps: int, eval_every: int, n_episodes: int) -> tuple[list[float], float]:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_mo2.mpo import MPO

    config = mpo_cartpole_config() if algo == "mpo" else dqn_cartpole_config()
    config.pop("n_timesteps")
    policy = config.pop("policy")
    cls = MPO if algo == "mpo" else DQN
    model = cls(policy, "CartPole-v1", seed=seed, verbose=0, **config)
    curve: list[float] = []
    train_time = [0.0]

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every == 0:
                start = time.perf_counter()
                curve.append(evaluate(self.model, n_episodes, seed=10_000 + 100 * seed))
                train_time[0] -= time.perf_counter() - start
            return True

    start = time.perf_counter()
    model.learn(n_steps, callback=Evaluate())
    return curve, train_time[0] + time.perf_counter() - start


def bench_returns(seeds: list[int], n_steps: int, eval_every: int, n_episodes: int) -> None:
    print(f"\n## CartPole-v1: mean deterministic return ({n_episodes} episodes) vs env steps, seeds {seeds}\n")
    results: dict[str, list[list[float]]] = {"mpo": [], "dqn": []}
    times: dict[str, list[float]] = {"mpo": [], "dqn": []}
    for seed in seeds:
        for algo in ("mpo", "dqn"):
            curve, seconds = returns_curve(algo, seed, n_steps, eval_every, n_episodes)
            results[algo].append(curve)
            times[algo].append(seconds)
            print(f"  {algo} seed {seed}: final {curve[-1]:.1f}, train time {seconds:.0f} s", flush=True)
    steps = [eval_every * (i + 1) for i in range(len(results["mpo"][0]))]
    print("\n| env steps | MPO mean (per seed) | DQN mean (per seed) |\n|---|---|---|")
    for i, step in enumerate(steps):
        cells = []
        for algo in ("mpo", "dqn"):
            values = [curve[i] for curve in results[algo]]
            cells.append(f"{np.mean(values):.1f} ({', '.join(f'{v:.0f}' for v in values)})")
        print(f"| {step} | {cells[0]} | {cells[1]} |")
    print(
        f"\ntrain wall time per seed (s, without evaluation): MPO {np.mean(times['mpo']):.0f}, DQN {np.mean(times['dqn']):.0f}"
    )


# ---------------------------------------------------------------------------------------------------- 2. speed


def bench_speed(net_arch: list[int], batch_size: int, rounds: int, steps_per_round: int) -> float:
    from stable_baselines3 import DQN
    from torch import nn

    from sb3_mo2.mpo import MPO

    kwargs = {"learning_starts": 10**9, "batch_size": batch_size, "seed": 0}
    models = {
        "dqn": DQN("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": net_arch}, **kwargs),
        "mpo": MPO("MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": net_arch, "activation_fn": nn.ReLU}, **kwargs),
        "mpo (ELU, paper)": MPO(
            "MlpPolicy", "CartPole-v1", policy_kwargs={"net_arch": net_arch, "activation_fn": nn.ELU}, **kwargs
        ),
    }
    for model in models.values():
        model.learn(2000)  # fills the buffer; no training before learning_starts
        model.train(20, batch_size)  # warm-up
    times: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            start = time.perf_counter()
            model.train(steps_per_round, batch_size)
            times[name].append(time.perf_counter() - start)
    ratio = statistics.median(d / m for d, m in zip(times["dqn"], times["mpo"], strict=True))
    ratio_elu = statistics.median(d / m for d, m in zip(times["dqn"], times["mpo (ELU, paper)"], strict=True))
    rates = {name: steps_per_round / min(values) for name, values in times.items()}
    print(
        f"| {net_arch} | {batch_size} | {rates['dqn']:.0f} | {rates['mpo']:.0f} | **{ratio:.2f}** | "
        f"{rates['mpo (ELU, paper)']:.0f} | {ratio_elu:.2f} |",
        flush=True,
    )
    return ratio


# ---------------------------------------------------------------------------------------------------- 3. OptionEnv


def paper_size_options(env_id: str) -> Any:
    from sb3_mo2.options.policy import OptionPolicy

    th.manual_seed(0)
    if "Ant" in env_id:
        return OptionPolicy(
            state_dim=29,
            action_dim=8,
            action_low=[-1] * 8,
            action_high=[1] * 8,
            state_layout="ant",
            env_id="AntMaze_Large_Diverse_GR-v5",
        )
    return OptionPolicy(
        state_dim=4, action_dim=2, action_low=[-1, -1], action_high=[1, 1], state_layout="point", env_id="PointMaze_Large-v3"
    )


class FreeOptions:
    """Options that cost nothing (fixed action, constant beta): isolates OptionEnv's own per-step overhead."""

    def __init__(self, reference: Any) -> None:
        self.num_options = reference.num_options
        self.observation_space = reference.observation_space
        self._state = reference.state
        self._action = np.zeros(reference.action_dim, dtype=np.float32)

    def state(self, obs: Any) -> np.ndarray:
        return self._state(obs)

    def act(self, state: np.ndarray, option: int, deterministic: bool = False) -> np.ndarray:
        return self._action

    def termination_prob(self, state: np.ndarray, option: int) -> float:
        return 0.05


def bench_option_env(env_id: str, options_path: str | None, rounds: int, steps_per_round: int, free: bool = False) -> float:
    from sb3_mo2.envs.option_env import OptionEnv
    from sb3_mo2.envs.registration import make_maze_env
    from sb3_mo2.options.policy import OptionPolicy

    bare = make_maze_env(env_id)
    options = OptionPolicy.load(options_path) if options_path else paper_size_options(env_id)
    wrapped = OptionEnv(make_maze_env(env_id), FreeOptions(options) if free else options)
    bare.reset(seed=0)
    wrapped.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = bare.action_space.low, bare.action_space.high

    def run_bare(n: int) -> float:
        start = time.perf_counter()
        for _ in range(n):
            _, _, terminated, truncated, _ = bare.step(rng.uniform(low, high).astype(np.float32))
            if terminated or truncated:
                bare.reset()
        return n / (time.perf_counter() - start)

    def run_options(n: int) -> float:
        done_steps = 0
        start = time.perf_counter()
        while done_steps < n:
            _, _, terminated, truncated, info = wrapped.step(int(rng.integers(wrapped.num_options)))
            done_steps += info["option_duration"]
            if terminated or truncated:
                wrapped.reset()
        return done_steps / (time.perf_counter() - start)

    run_bare(200)
    run_options(200)
    bare_rates, option_rates = [], []
    for _ in range(rounds):
        bare_rates.append(run_bare(steps_per_round))
        option_rates.append(run_options(steps_per_round))
    ratio = statistics.median(o / b for o, b in zip(option_rates, bare_rates, strict=True))
    source = options_path or "OptionPolicy, paper size, untrained weights"
    if free:
        source = "zero-cost options (OptionEnv overhead only)"
    print(f"| {env_id} | {source} | {max(bare_rates):.0f} | {max(option_rates):.0f} | **{ratio:.2f}** |", flush=True)
    return ratio


# ---------------------------------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="1 seed, 10k CartPole steps, short timings")
    parser.add_argument("--only", default="returns,speed,option_env", help="comma list of returns, speed, option_env")
    parser.add_argument("--seeds", default="0,1,2", help="CartPole seeds (full run)")
    parser.add_argument("--steps", type=int, default=None, help="CartPole env steps per run (default: the zoo's 50k)")
    parser.add_argument("--options", default=None, help="a trained options file for the OptionEnv benchmark")
    args = parser.parse_args()
    th.set_num_threads(1)
    parts = set(args.only.split(","))

    if "speed" in parts:
        rounds, per_round = (5, 100) if args.quick else (15, 200)
        print("\n## Gradient updates per second (same network and batch; ratio = median of paired rounds)\n")
        print("| hidden | batch | DQN upd/s | MPO upd/s (ReLU) | MPO/DQN | MPO upd/s (ELU) | MPO(ELU)/DQN |")
        print("|---|---|---|---|---|---|---|")
        bench_speed([256, 256], 64, rounds, per_round)  # rl-zoo3's DQN CartPole network and batch
        bench_speed([64, 64], 64, rounds, per_round)
        if not args.quick:
            bench_speed([256, 256], 256, rounds, per_round)  # the paper's transfer network and batch

    if "option_env" in parts:
        rounds, per_round = (3, 1000) if args.quick else (7, 3000)
        print("\n## OptionEnv primitive steps/s vs the bare env with random actions (ratio = median of paired rounds)\n")
        print("| env | options | bare env steps/s | OptionEnv primitive steps/s | ratio |\n|---|---|---|---|---|")
        bench_option_env("sb3_mo2/PointMazeTransfer-v0", args.options, rounds, per_round)
        bench_option_env("sb3_mo2/PointMazeTransfer-v0", args.options, rounds, per_round, free=True)
        if not args.quick and args.options is None:
            bench_option_env("sb3_mo2/AntMazeTransfer-v0", None, rounds, per_round // 3)

    if "returns" in parts:
        seeds = [0] if args.quick else [int(s) for s in args.seeds.split(",")]
        n_steps = args.steps or (10_000 if args.quick else mpo_cartpole_config()["n_timesteps"])
        bench_returns(seeds, n_steps, eval_every=5000 if not args.quick else 2500, n_episodes=10)


if __name__ == "__main__":
    main()
