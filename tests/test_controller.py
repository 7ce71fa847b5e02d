"""The D4RL waypoint controller: it reaches goals along shortest cell paths, with actions inside the bounds."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.data.controllers import WaypointController
from sb3_mo2.data.maze import MazeGraph


def _drive(env, obs, controller, goal_cell, max_steps=800):
    core = env.unwrapped
    maze = controller.maze
    core.goal = maze.cell_to_xy(goal_cell)
    core.update_target_site_pos()
    controller.set_goal(core.goal, obs["achieved_goal"])
    cells = [maze.xy_to_cell(obs["achieved_goal"])]
    actions = []
    for _ in range(max_steps):
        action = controller.act(obs["observation"][:2], obs["observation"][2:])
        actions.append(action)
        obs, _, _, _, info = core.step(action)
        cell = maze.xy_to_cell(obs["achieved_goal"])
        if cell != cells[-1]:
            cells.append(cell)
        if info["success"]:
            return True, cells, np.array(actions), obs
    return False, cells, np.array(actions), obs


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_controller_reaches_goals_on_shortest_paths(noise):
    env = make_maze_env("PointMaze_Large-v3", continuing_task=True, reset_target=False)
    maze = MazeGraph.from_env(env)
    controller = WaypointController(maze, noise_std=noise, seed=1)
    rng = np.random.default_rng(0)
    obs, _ = env.unwrapped.reset(seed=0)
    ratios = []
    for _ in range(12):
        start = maze.xy_to_cell(obs["achieved_goal"])
        goal = maze.free_cells[int(rng.integers(len(maze.free_cells)))]
        if goal == start:
            continue
        reached, cells, actions, obs = _drive(env, obs, controller, goal)
        assert reached, f"did not reach {goal} from {start}"
        assert np.all(np.abs(actions) <= 1.0)
        ratios.append((len(cells) - 1) / maze.distance(start, goal))
    if noise == 0.0:
        assert max(ratios) == 1.0  # noise-free: exactly the BFS cell path
    else:
        assert np.mean(np.array(ratios) <= 1.3) >= 0.9


def test_controller_errors():
    maze = MazeGraph.from_env_id("PointMaze_Large-v3")
    controller = WaypointController(maze, noise_std=0.0)
    with pytest.raises(RuntimeError, match="set_goal"):
        controller.act(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="wall"):
        controller.set_goal(maze.cell_to_xy((0, 0)), maze.cell_to_xy((1, 1)))
    with pytest.raises(ValueError, match="noise_std"):
        WaypointController(maze, noise_std=-1.0)
