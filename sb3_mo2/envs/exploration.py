"""How far options carry a uniformly random controller through a maze: the exploration argument of the paper.

``random_controller_depth`` runs episodes of an ``OptionEnv`` over a gymnasium-robotics maze with a controller that
picks uniformly among the available options (all of them when the options define no ``available``) and measures, per
episode, the deepest shortest-path (BFS) cell distance from the spawn cell that the agent reached. Options that move
through corridors to the next decision point carry a random controller deep; options that stall at the spawn or undo
each other do not. On ``sb3_mo2/PointMazeTransfer-v0`` the goal is 19 cells from the spawn, on
``sb3_mo2/AntMazeTransfer-v0`` 11.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_mo2.data.maze import MazeGraph


def random_controller_depth(env: Any, n_episodes: int = 50, seed: int = 0) -> dict[str, float]:
    """Deepest BFS cell distance from the spawn reached by a uniformly random controller over the available options.

    :param env: an ``OptionEnv`` over a maze env (its option state starts with the agent's xy)
    :param n_episodes: episodes to run (reset seeds ``seed``, ``seed + 1``, ...)
    :param seed: seed of the reset sequence and of the controller's draws
    :return: ``depth_mean``, ``depth_max``, ``success_rate`` (episodes that terminated with a reward > 0),
        ``short_execution_fraction`` (executions under 2 primitive steps), ``available_mean`` (options available per
        decision), ``decisions_mean`` and ``steps_mean`` (primitive steps per episode)
    """
    if n_episodes < 1:
        raise ValueError(f"random_controller_depth: n_episodes must be >= 1, got {n_episodes}")
    maze = MazeGraph.from_env(env)
    rng = np.random.default_rng(seed)
    num_options = int(env.action_space.n)
    depths, successes, decisions, steps = [], [], [], []
    short = total = 0
    available: list[int] = []
    for episode in range(n_episodes):
        state, info = env.reset(seed=seed + episode)
        start = maze.xy_to_cell(state[:2])
        deepest, n_decisions, n_steps, success = 0, 0, 0, False
        while True:
            mask = np.asarray(info.get("action_mask", np.ones(num_options, dtype=bool)), dtype=bool)
            available.append(int(mask.sum()))
            state, reward, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(mask))))
            n_decisions += 1
            n_steps += int(info["option_duration"])
            short += int(info["option_duration"]) < 2
            total += 1
            cell = maze.xy_to_cell(state[:2])
            if maze.is_free(cell):
                deepest = max(deepest, maze.distance(start, cell))
            success = success or (terminated and float(reward) > 0)
            if terminated or truncated:
                break
        depths.append(deepest)
        successes.append(success)
        decisions.append(n_decisions)
        steps.append(n_steps)
    return {
        "depth_mean": float(np.mean(depths)),
        "depth_max": float(np.max(depths)),
        "success_rate": float(np.mean(successes)),
        "short_execution_fraction": short / max(1, total),
        "available_mean": float(np.mean(available)),
        "decisions_mean": float(np.mean(decisions)),
        "steps_mean": float(np.mean(steps)),
    }


__all__ = ["random_controller_depth"]
