"""The D4RL Maze2D waypoint controller: cell-centre waypoints along a shortest path, followed with a PD law.

``a = clip(p_gain (wp - xy) - d_gain vel + noise, -1, 1)`` with ``p_gain = 10`` and ``d_gain = 1`` as D4RL's
``WaypointController``; the noise is Gaussian (D4RL's noisy datasets use sigma = 0.5) and is added before the clip so that
actions stay within the env's bounds. Unlike Minari's generation scripts (depth-first search, not shortest), the path comes
from :class:`~sb3_mo2.data.maze.MazeGraph`'s breadth-first search, so goal-to-goal trips follow shortest cell paths.
"""

from __future__ import annotations

import math

import numpy as np

from sb3_mo2.data.maze import Cell, MazeGraph


class WaypointController:
    """Follows shortest-path waypoints (cell centres, then the goal itself) through a maze.

    The controller re-plans from the agent's current cell whenever the agent leaves the planned path (which action
    noise can cause), so it always heads along a shortest path from where it is.

    :param maze: the maze graph (from :meth:`MazeGraph.from_env`)
    :param p_gain: proportional gain on the waypoint error
    :param d_gain: damping gain on the velocity
    :param noise_std: standard deviation of Gaussian action noise (0 for none)
    :param waypoint_radius: a waypoint counts as reached within this distance, in cells (D4RL: 0.1)
    :param seed: seed of the noise generator
    :param action_low: lower action bound
    :param action_high: upper action bound
    """

    def __init__(
        self,
        maze: MazeGraph,
        p_gain: float = 10.0,
        d_gain: float = 1.0,
        noise_std: float = 0.5,
        waypoint_radius: float = 0.1,
        seed: int | None = None,
        action_low: float = -1.0,
        action_high: float = 1.0,
    ) -> None:
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        self.maze = maze
        self.p_gain = float(p_gain)
        self.d_gain = float(d_gain)
        self.noise_std = float(noise_std)
        self.radius = float(waypoint_radius) * maze.cell_size
        self.action_low = float(action_low)
        self.action_high = float(action_high)
        self.rng = np.random.default_rng(seed)
        self._noise = np.empty((0, 2))
        self._noise_pos = 0
        self.goal_xy = np.zeros(2)
        self.goal_cell: Cell | None = None
        self.waypoints: list[tuple[float, float]] = []
        self.path: list[Cell] = []
        self._wp_index = 0
        self._last_cell: Cell | None = None

    def set_goal(self, goal_xy: np.ndarray, current_xy: np.ndarray) -> None:
        """Plan a shortest path from the agent's cell to the cell of ``goal_xy``.

        :param goal_xy: the goal position
        :param current_xy: the agent's position
        """
        self.goal_xy = np.asarray(goal_xy, dtype=np.float64).copy()
        self.goal_cell = self.maze.xy_to_cell(self.goal_xy)
        if not self.maze.is_free(self.goal_cell):
            raise ValueError(f"goal {self.goal_xy} lies in a wall cell {self.goal_cell}")
        self._plan(self.maze.xy_to_cell(current_xy))

    def _plan(self, start: Cell) -> None:
        assert self.goal_cell is not None
        self.path = self.maze.shortest_path(start, self.goal_cell)
        # Skip the current cell's centre: head for the next cell (or the goal when already in its cell).
        points = [self.maze.cell_to_xy(c) for c in self.path[1:-1]] + [self.goal_xy]
        self.waypoints = [(float(p[0]), float(p[1])) for p in points]
        self._wp_index = 0
        self._last_cell = start

    def _next_noise(self) -> tuple[float, float]:
        if self._noise_pos >= len(self._noise):
            self._noise = self.rng.normal(0.0, self.noise_std, size=(4096, 2))
            self._noise_pos = 0
        n = self._noise[self._noise_pos]
        self._noise_pos += 1
        return float(n[0]), float(n[1])

    def act(self, xy: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """The action for position ``xy`` and velocity ``vel`` (call :meth:`set_goal` first).

        :param xy: the agent's position (x, y)
        :param vel: the agent's velocity (vx, vy)
        :return: a float32 action of shape (2,)
        """
        if self.goal_cell is None:
            raise RuntimeError("call set_goal() before act()")
        x, y = float(xy[0]), float(xy[1])
        cell = self.maze.xy_to_cell((x, y))
        if cell != self._last_cell:
            self._last_cell = cell
            remaining = self.path[self._wp_index :]
            if cell not in remaining and self.maze.is_free(cell):
                self._plan(cell)
        wx, wy = self.waypoints[self._wp_index]
        dx, dy = wx - x, wy - y
        if self._wp_index < len(self.waypoints) - 1 and math.hypot(dx, dy) < self.radius:
            self._wp_index += 1
            wx, wy = self.waypoints[self._wp_index]
            dx, dy = wx - x, wy - y
        ax = self.p_gain * dx - self.d_gain * float(vel[0])
        ay = self.p_gain * dy - self.d_gain * float(vel[1])
        if self.noise_std > 0:
            nx, ny = self._next_noise()
            ax += nx
            ay += ny
        lo, hi = self.action_low, self.action_high
        return np.array([min(max(ax, lo), hi), min(max(ay, lo), hi)], dtype=np.float32)
