"""Route statistics of finished option runs on a maze (``sb3-mo2 transfer routes``).

The periodic evaluations say whether a controller reaches the goal within the task's limit; these say how far from
that limit its routes are, and which maze cells eat the primitive steps. They need a maze (a gymnasium-robotics maze
env: its cells), so an env without one is refused in one line.
"""

from __future__ import annotations

import json
import os
import shlex
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mo2.experiments.transfer.evaluation import eval_seed, monitor_outcome
from sb3_mo2.experiments.transfer.settings import TransferError

__all__ = ["route_statistics", "run_routes"]


def route_statistics(
    model: Any,
    env: Any,
    maze: Any,
    n_episodes: int,
    first_seed: int,
    stall_distance: float = 0.3,
    success: str = "auto",
) -> dict[str, Any]:
    """Greedy episodes of a trained controller: how long its routes take, and where the primitive steps go.

    :param model: a trained ``MPO`` (loaded with ``env``, so that predict masks unavailable options)
    :param env: ``OptionEnv`` over ``Monitor`` (the time limit of the inner env bounds each episode)
    :param maze: the maze's ``MazeGraph`` (cells of the xy at each decision)
    :param n_episodes: episodes; episode i is reset with seed ``first_seed + i``
    :param first_seed: the first reset seed
    :param stall_distance: an execution that ends within this xy distance of where it started counts as not moving
    :param success: the success rule (:func:`~sb3_mo2.experiments.transfer.evaluation.episode_success`)
    :return: ``success`` (rate), ``lengths`` (primitive steps of each episode), ``median_length``,
        ``success_within`` (the share of episodes that reached G within 800 / 1000 / 2000 primitive steps), and
        ``cells``: per maze cell (row, col) where decisions were taken, the share of all primitive steps spent in
        executions started there and the share spent in executions that did not move (sorted, largest first)
    """
    lengths, successes = [], []
    steps_by_cell: dict[tuple[int, int], int] = defaultdict(int)
    still_by_cell: dict[tuple[int, int], int] = defaultdict(int)
    for i in range(n_episodes):
        obs, _ = env.reset(seed=first_seed + i)
        while True:
            row, col = maze.xy_to_cell(obs[:2])
            cell = (int(row), int(col))
            start = np.asarray(obs[:2], dtype=float).copy()
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            k = int(info["option_duration"])
            steps_by_cell[cell] += k
            if float(np.linalg.norm(np.asarray(obs[:2], dtype=float) - start)) < stall_distance:
                still_by_cell[cell] += k
            if terminated or truncated:
                _, length, succeeded = monitor_outcome(info, terminated, "route_statistics", success)
                if succeeded is None:
                    raise TransferError("route_statistics: the env reports no success (use success='positive_return')")
                lengths.append(length)
                successes.append(succeeded)
                break
    total = max(1, sum(steps_by_cell.values()))
    cells = sorted(steps_by_cell, key=lambda c: -steps_by_cell[c])
    lengths_arr, success_arr = np.asarray(lengths), np.asarray(successes)
    return {
        "episodes": n_episodes,
        "success": float(success_arr.mean()),
        "lengths": lengths,
        "median_length": float(np.median(lengths_arr)),
        "success_within": {str(t): float(np.mean(success_arr & (lengths_arr <= t))) for t in (800, 1000, 2000)},
        "cells": [
            {"cell": list(c), "step_share": steps_by_cell[c] / total, "still_share": still_by_cell[c] / total} for c in cells
        ],
    }


def run_routes(
    runs: Sequence[str | os.PathLike[str]],
    episodes: int = 20,
    time_limit: int = 5000,
    seed: int = 0,
    threads: int = 1,
    command: Sequence[str] | None = None,
    verbose: int = 1,
) -> dict[str, dict[str, Any]]:
    """Greedy route statistics of finished option runs at a long time limit; writes ``<run>/routes.json`` for each.

    :param runs: run folders (``<out>/<name>_seed<S>``) holding ``summary.json`` and ``model.zip``
    :param episodes: greedy episodes per run
    :param time_limit: primitive steps per episode
    :param seed: the reset seeds are the evaluation seeds of this seed
    :param threads: torch threads
    :param command: the command line recorded in ``routes.json`` (program and arguments)
    :param verbose: 1 prints a line per run
    :return: run name -> its statistics
    :raises TransferError: a flat run, or a run on an env that is no maze
    """
    import torch

    from sb3_mo2 import MPO, OptionEnv
    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.experiments.transfer.run import make_env

    torch.set_num_threads(threads)
    results = {}
    for run_dir in map(Path, runs):
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("kind") != "transfer":
            raise TransferError(
                f"{run_dir}: routes needs an option run (summary kind 'transfer'), not {summary.get('kind')!r}"
            )
        env = OptionEnv(make_env(summary["env_id"], time_limit), **summary["config"]["option_env"])
        try:
            maze = MazeGraph.from_env(env)
        except TypeError:
            raise TransferError(
                f"{run_dir}: routes counts steps by maze cell, and {summary['env_id']} is no maze env"
            ) from None
        model = MPO.load(run_dir / "model.zip", env=env, device="cpu")
        rule = summary["config"].get("success", "auto")
        stats = route_statistics(model, env, maze, episodes, eval_seed(seed), success=rule)
        stats.update(run=run_dir.name, time_limit=time_limit, command=shlex.join(command) if command else None)
        (run_dir / "routes.json").write_text(json.dumps(stats, indent=2))
        if verbose:
            top = ", ".join(f"{tuple(c['cell'])} {c['step_share']:.0%}" for c in stats["cells"][:3])
            print(
                f"{run_dir.name}: success {stats['success']:.2f} at {time_limit} steps, median route "
                f"{stats['median_length']:.0f} steps, within 800: {stats['success_within']['800']:.2f}; most steps at {top}"
            )
        results[run_dir.name] = stats
    return results
