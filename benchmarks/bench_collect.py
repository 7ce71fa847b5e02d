"""Collector throughput against bare env stepping, measured side by side in one run.

    python benchmarks/bench_collect.py [--steps 200000] [--repeats 3]
    python benchmarks/bench_collect.py --env antmaze-large-diverse --steps 20000

Prints steps/s of (a) `gym.make(env id)` stepped with random actions (the bare env a user would make), (b) the same
env's core (`env.unwrapped`) with random actions, and (c) the collector end to end (`collect_pointmaze_dataset`:
PD controller; `collect_antmaze_dataset`: the ant walker and waypoint controller; noise, goal handling and writing
the Minari dataset), and the ratios (c)/(a) and (c)/(b).
Repeats are interleaved and the best of each is kept, since these machines are noisy.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

ENV_IDS = {"pointmaze-large": "PointMaze_Large-v3", "antmaze-large-diverse": "AntMaze_Large_Diverse_GR-v5"}


def bare_env_rate(env_id: str, n_steps: int, unwrapped: bool) -> float:
    from sb3_mo2.envs.registration import make_maze_env

    env = make_maze_env(env_id)
    target = env.unwrapped if unwrapped else env
    target.reset(seed=0)
    low, high = env.action_space.low, env.action_space.high
    actions = np.random.default_rng(0).uniform(low, high, size=(n_steps, len(low))).astype(np.float32)
    start = time.perf_counter()
    for i in range(n_steps):
        _, _, terminated, truncated, _ = target.step(actions[i])
        if terminated or truncated:
            target.reset()
    rate = n_steps / (time.perf_counter() - start)
    env.close()
    return rate


def collector_rate(name: str, n_steps: int, repeat: int) -> float:
    from sb3_mo2.data.collect import collect

    start = time.perf_counter()
    collect(name, dataset_id=f"bench/collect{repeat}-v0", n_steps=n_steps, seed=repeat, progress_bar=False)
    return n_steps / (time.perf_counter() - start)


def main() -> None:
    import torch

    torch.set_num_threads(1)  # the ant walker runs one observation at a time
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=sorted(ENV_IDS), default="pointmaze-large")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp(prefix="bench_collect_")
    rates: dict[str, list[float]] = {"bare env (gym.make)": [], "bare env (unwrapped)": [], "collector (end to end)": []}
    for r in range(args.repeats):
        rates["bare env (gym.make)"].append(bare_env_rate(ENV_IDS[args.env], args.steps, unwrapped=False))
        rates["bare env (unwrapped)"].append(bare_env_rate(ENV_IDS[args.env], args.steps, unwrapped=True))
        rates["collector (end to end)"].append(collector_rate(args.env, args.steps, r))
    best = {k: max(v) for k, v in rates.items()}
    print(f"{ENV_IDS[args.env]}, {args.steps} steps, best of {args.repeats} interleaved repeats")
    for name, rate in best.items():
        print(f"  {name:<24} {rate:>10,.0f} steps/s")
    collector = best["collector (end to end)"]
    print(f"  ratio collector / bare env (gym.make, random actions):  {collector / best['bare env (gym.make)']:.2f}x")
    print(f"  ratio collector / bare env (unwrapped, random actions): {collector / best['bare env (unwrapped)']:.2f}x")


if __name__ == "__main__":
    main()
