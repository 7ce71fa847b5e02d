"""Scripted corridor options: targets at junctions / walls, availability, the start hook, and the transfer task solved."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import sb3_mo2  # noqa: F401  (registers the transfer ids)
from sb3_mo2.data.maze import MazeGraph
from sb3_mo2.envs.option_env import OptionEnv
from sb3_mo2.envs.transfer import POINT_MAZE_TRANSFER_MAP
from sb3_mo2.options.corridor import DIRECTION_NAMES, CorridorOptions, corridor_target

N, E, S, W = range(4)
#: The shortest option sequence R -> G on PointMazeTransfer (10 decisions through the junctions; DESIGN measurement).
OPTIMAL_POINT_SEQUENCE = "E N W N E E S E S E"


@pytest.fixture(scope="module")
def point_maze() -> MazeGraph:
    return MazeGraph(POINT_MAZE_TRANSFER_MAP)


def brute_force_target(maze: MazeGraph, cell, direction):
    """Step cell by cell and stop at the first junction or before a wall (an independent re-statement)."""
    dr, dc = [(-1, 0), (0, 1), (1, 0), (0, -1)][direction]
    path = [tuple(cell)]
    while maze.is_free((path[-1][0] + dr, path[-1][1] + dc)):
        path.append((path[-1][0] + dr, path[-1][1] + dc))
        if len(maze.neighbours(path[-1])) >= 3:
            break
    return path[-1]


def test_targets_stop_at_junctions_turns_and_dead_ends(point_maze):
    assert corridor_target(point_maze, (7, 1), E) == (7, 2)  # the spawn R: a turn one cell east
    assert corridor_target(point_maze, (7, 1), N) == (7, 1)  # wall ahead: unavailable, stays
    assert corridor_target(point_maze, (3, 1), E) == (3, 4)  # the next junction east of (3, 1), not the corridor's end
    assert corridor_target(point_maze, (3, 4), E) == (3, 6)
    assert corridor_target(point_maze, (7, 8), E) == (7, 10)  # the goal G is a dead end
    for cell in point_maze.free_cells:
        for direction in range(4):
            assert corridor_target(point_maze, cell, direction) == brute_force_target(point_maze, cell, direction)


def test_availability_is_a_free_neighbour_in_the_option_direction(point_maze):
    options = CorridorOptions(point_maze)
    for cell in point_maze.free_cells:
        xy = point_maze.cell_to_xy(cell)
        state = np.array([xy[0] + 0.2, xy[1] - 0.2, 0.0, 0.0], dtype=np.float32)
        expected = [point_maze.is_free((cell[0] + dr, cell[1] + dc)) for dr, dc in [(-1, 0), (0, 1), (1, 0), (0, -1)]]
        np.testing.assert_array_equal(options.available(state), expected)
        # an available option moves at least one cell; an unavailable one targets the cell it starts in
        for k in range(4):
            assert (corridor_target(point_maze, cell, k) != cell) == expected[k]


def test_optimal_sequence_solves_the_point_transfer_task_within_its_time_limit():
    env = OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "scripted:corridor", gamma=0.99)
    options = env.options
    assert isinstance(options, CorridorOptions) and options.layout == "point"
    state, info = env.reset(seed=0)
    assert options.cell(state) == (7, 1)
    np.testing.assert_array_equal(info["action_mask"], [False, True, False, False])
    steps = 0
    for name in OPTIMAL_POINT_SEQUENCE.split():
        option = DIRECTION_NAMES.index(name)
        assert env.action_masks()[option], f"{name} is not available at {options.cell(state)}"
        target = corridor_target(options.maze, options.cell(state), option)
        state, reward, terminated, truncated, info = env.step(option)
        steps += info["option_duration"]
        assert options.cell(state) == target  # each execution ends in its target cell
        assert info["option_terminated"] or terminated
        np.testing.assert_array_equal(info["action_mask"], options.available(state))
    assert terminated and not truncated and reward > 0
    assert steps < 545  # the waypoint controller needs ~510, the time limit is 800


def test_start_hook_fixes_the_target_where_the_execution_starts(point_maze):
    options = CorridorOptions(point_maze)
    start = point_maze.cell_to_xy((3, 1))
    state = np.array([*start, 0.0, 0.0], dtype=np.float32)
    options.start(state, E)
    assert options.target(E) == (3, 4)
    # half way there the target stays (3, 4): it was fixed at the start, not re-derived from the current cell
    midway = np.array([*point_maze.cell_to_xy((3, 3)), 1.0, 0.0], dtype=np.float32)
    assert options.termination_prob(midway, E) == 0.0
    assert options.target(E) == (3, 4)
    at_target = np.array([*point_maze.cell_to_xy((3, 4)), 0.0, 0.0], dtype=np.float32)
    assert options.termination_prob(at_target, E) == 1.0
    # a new execution from (3, 4) gets a new target
    options.start(at_target, E)
    assert options.target(E) == (3, 6)


def test_scripted_options_pass_the_env_checker():
    env = OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "scripted:corridor")
    gym_check_env(env, skip_render_check=True)


def test_unknown_scripted_name_and_bad_arguments(point_maze):
    with pytest.raises(ValueError, match="no scripted options named 'nope'; available: corridor"):
        OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "scripted:nope")
    with pytest.raises(ValueError, match="termination_radius"):
        CorridorOptions(point_maze, termination_radius=0.7)
    with pytest.raises(ValueError, match="layout"):
        CorridorOptions(point_maze, layout="car")
    with pytest.raises(ValueError, match="out of range"):
        CorridorOptions(point_maze).start(np.zeros(4, dtype=np.float32), 4)


def test_ant_corridor_option_walks_to_its_target_cell():
    env = OptionEnv(gym.make("sb3_mo2/AntMazeTransfer-v0"), "scripted:corridor", gamma=0.99, max_option_steps=400)
    options = env.options
    assert options.layout == "ant" and env.observation_space.shape == (29,)
    state, info = env.reset(seed=0)
    assert options.cell(state) == (1, 1)
    np.testing.assert_array_equal(info["action_mask"], [False, True, True, False])  # E along row 1, S down column 1
    state, _, terminated, truncated, info = env.step(E)
    assert info["option_terminated"] and not (terminated or truncated)
    assert options.cell(state) == (1, 4)  # three 4 m cells east, where the wall ahead ends the corridor
    assert info["option_duration"] < 300


def test_random_controller_depth_over_corridor_options():
    from sb3_mo2.envs.exploration import random_controller_depth

    env = OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "scripted:corridor")
    result = random_controller_depth(env, n_episodes=4, seed=0)
    # masked corridor options never stand still and carry a random controller several cells from the spawn
    assert result["short_execution_fraction"] == 0.0
    assert 3 <= result["depth_mean"] <= result["depth_max"] <= 19
    assert 1 <= result["available_mean"] <= 3  # no cell of this maze has four free neighbours
    assert result["decisions_mean"] > 1 and result["steps_mean"] <= 800  # the registered time limit
    with pytest.raises(ValueError, match="n_episodes must be >= 1"):
        random_controller_depth(env, n_episodes=0)
