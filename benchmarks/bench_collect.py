"""Collector throughput against bare env stepping, measured side by side in one run.

    python benchmarks/bench_collect.py [--steps 200000] [--repeats 3]

Prints steps/s of (a) `gym.make("PointMaze_Large-v3")` stepped with random actions (the bare env a user would make),
(b) the same env's core (`env.unwrapped`) with random actions, and (c) `collect_pointmaze_dataset` end to end
(controller, noise, goal handling and writing the Minari dataset), and the ratios (c)/(a) and (c)/(b).
Repeats are interleaved and the best of each is kept, since these machines are noisy.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def bare_env_rate(n_steps: int, unwrapped: bool) -> float:
    from sb3_mo2.envs.registration import make_maze_env

    env = make_maze_env("PointMaze_Large-v3")
    target = env.unwrapped if unwrapped else env
    target.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(n_steps, 2)).astype(np.float32)
    start = time.perf_counter()
    for i in range(n_steps):
        _, _, terminated, truncated, _ = target.step(actions[i])
        if terminated or truncated:
            target.reset()
    rate = n_steps / (time.perf_counter() - start)
    env.close()
    return rate


def collector_rate(n_steps: int, repeat: int) -> float:
    from sb3_mo2.data.collect import collect_pointmaze_dataset

    start = time.perf_counter()
    collect_pointmaze_dataset(f"bench/collect{repeat}-v0", n_steps=n_steps, seed=repeat, progress_bar=False)
    return n_steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp(prefix="bench_collect_")
    rates: dict[str, list[float]] = {"bare env (gym.make)": [], "bare env (unwrapped)": [], "collector (end to end)": []}
    for r in range(args.repeats):
        rates["bare env (gym.make)"].append(bare_env_rate(args.steps, unwrapped=False))
        rates["bare env (unwrapped)"].append(bare_env_rate(args.steps, unwrapped=True))
        rates["collector (end to end)"].append(collector_rate(args.steps, r))
    best = {k: max(v) for k, v in rates.items()}
    print(f"PointMaze_Large-v3, {args.steps} steps, best of {args.repeats} interleaved repeats")
    for name, rate in best.items():
        print(f"  {name:<24} {rate:>10,.0f} steps/s")
    collector = best["collector (end to end)"]
    print(f"  ratio collector / bare env (gym.make, random actions):  {collector / best['bare env (gym.make)']:.2f}x")
    print(f"  ratio collector / bare env (unwrapped, random actions): {collector / best['bare env (unwrapped)']:.2f}x")


if __name__ == "__main__":
    main()
