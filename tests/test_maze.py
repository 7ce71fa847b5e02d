"""MazeGraph: cell conversions against the env's own Maze, junctions, and BFS optimality against a brute-force search."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.data.maze import MazeGraph


@pytest.fixture(scope="module", params=["PointMaze_Large-v3", "AntMaze_Large_Diverse_GR-v5"])
def env_and_graph(request):
    env = make_maze_env(request.param)
    yield env, MazeGraph.from_env(env)
    env.close()


def test_cell_conversions_match_env(env_and_graph):
    env, graph = env_and_graph
    maze = env.unwrapped.maze
    assert graph.cell_size == maze.maze_size_scaling
    for r, c in itertools.product(range(graph.height), range(graph.width)):
        np.testing.assert_allclose(graph.cell_to_xy((r, c)), maze.cell_rowcol_to_xy(np.array([r, c])))
    rng = np.random.default_rng(0)
    lo = np.array([-maze.x_map_center, -maze.y_map_center]) + 1e-6
    points = rng.uniform(lo, -lo, size=(500, 2))
    vectorised = graph.xy_to_cells(points)
    for p, v in zip(points, vectorised):
        expected = tuple(int(x) for x in maze.cell_xy_to_rowcol(p))
        assert graph.xy_to_cell(p) == expected
        assert tuple(v) == expected


def test_free_cells_and_junctions_of_large_maze(env_and_graph):
    env, graph = env_and_graph
    maze_map = env.unwrapped.maze.maze_map
    free = {(r, c) for r, row in enumerate(maze_map) for c, v in enumerate(row) if v != 1}
    assert set(graph.free_cells) == free
    assert len(free) == 46
    brute = {(r, c) for r, c in free if sum((r + dr, c + dc) in free for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))) >= 3}
    assert graph.junction_cells == brute
    assert graph.junction_cells == {(1, 8), (3, 1), (3, 4), (3, 6), (3, 10), (5, 6), (5, 8)}
    xy = np.array([graph.cell_to_xy(c) for c in graph.free_cells])
    np.testing.assert_array_equal(graph.in_junction(xy), [c in brute for c in graph.free_cells])


def _brute_force_distances(free: set[tuple[int, int]], start: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Independent reference: Bellman-Ford style relaxation until nothing changes (no queue, no shared code)."""
    dist = dict.fromkeys(free, np.inf)
    dist[start] = 0
    changed = True
    while changed:
        changed = False
        for r, c in free:
            for nb in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if nb in free and dist[nb] + 1 < dist[(r, c)]:
                    dist[(r, c)] = dist[nb] + 1
                    changed = True
    return dist


def test_planner_is_optimal_on_large_maze(env_and_graph):
    _, graph = env_and_graph
    free = set(graph.free_cells)
    for start in graph.free_cells:
        reference = _brute_force_distances(free, start)
        for goal in graph.free_cells:
            path = graph.shortest_path(start, goal)
            assert path[0] == start and path[-1] == goal
            assert len(path) - 1 == reference[goal] == graph.distance(start, goal)
            for a, b in itertools.pairwise(path):
                assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 and b in free


def test_unreachable_goal_and_bad_cells():
    graph = MazeGraph([[1, 1, 1, 1, 1], [1, 0, 1, 0, 1], [1, 1, 1, 1, 1]])
    assert graph.distance((1, 1), (1, 3)) == -1
    with pytest.raises(ValueError, match="cannot be reached"):
        graph.shortest_path((1, 1), (1, 3))
    with pytest.raises(ValueError, match="not a free cell"):
        graph.distance((0, 0), (1, 1))
    with pytest.raises(ValueError, match="rectangular"):
        MazeGraph([[1, 0], [1]])


def test_from_env_rejects_non_maze_env():
    import gymnasium as gym

    with pytest.raises(TypeError, match="not a gymnasium-robotics maze env"):
        MazeGraph.from_env(gym.make("CartPole-v1"))
