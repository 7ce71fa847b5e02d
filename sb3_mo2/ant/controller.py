"""The AntMaze waypoint controller: shortest-path cell waypoints, followed by the trained ant walker.

As D4RL generated AntMaze data: a planner gives waypoints through the maze cells along a shortest path to the goal
and a goal-directed ant policy walks from one waypoint to the next. Here the waypoints are the centres of the cells on
:meth:`MazeGraph.shortest_path` (BFS) from the ant's cell to the goal's cell, then the goal's own xy, and the walker is
commanded the world-frame direction from the ant to the current waypoint.

Waypoint switching: while the ant is in path cell i it heads for the centre of cell i until it is within
``switch_radius`` of it, then for the centre of cell i + 1 (the target index never moves back); in the goal's cell it
heads for the goal's xy. Passing near each cell centre keeps the ant from cutting the inner corner of a turn into the
wall. When the ant is in a cell that is not on the remaining path (pushed off by noise or a collision, or back behind
the cell it left) the path is re-planned from there.

Gait: the walker was trained to walk as fast as it can, and at its own pace it flips over on some turns, which in a
maze it never recovers from. ``action_scale`` shrinks its actions towards the middle of the action range (lower joint
torques). With the packaged 250k-step walker (``benchmarks/eval_ant_walker.py --action-scale 0.5,1.0``): on the open
floor, 2.12 m/s along the command with flip rate 0.60 at scale 1.0 against 1.77 m/s and 0.20 at scale 0.5; on 50
random goals of ``AntMaze_Large_Diverse_GR-v5``, success 0.56 (flip rate 0.48) at scale 1.0 against 0.98 (0.02) at
0.5. A sweep on the 220k-step checkpoint (30 goals): 1.0 -> 0.60, 0.8 -> 0.77, 0.7 -> 0.83, 0.6 -> 0.90, 0.5 -> 1.00.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_mo2.ant.walker import AntWalker, check_action_scale
from sb3_mo2.data.maze import Cell, MazeGraph

#: Default shrink of the walker's actions (see the module docstring for the measurement behind it).
DEFAULT_ACTION_SCALE = 0.5


class AntWaypointController:
    """Drives the AntMaze ant to a goal along shortest-path waypoints.

    :param maze: the maze graph (:meth:`MazeGraph.from_env`)
    :param walker: the trained walker (default: :meth:`AntWalker.load` of the newest packaged weights, on first use)
    :param switch_radius: a waypoint (cell centre) is reached within this distance in metres, inside its cell
    :param noise_std: standard deviation of Gaussian noise added to the walker's actions (then clipped), D4RL style
    :param action_scale: the walker's actions are shrunk to ``mid + action_scale * (a - mid)`` of the action range
        before the noise (see the module docstring: 1.0 is the walker's own, flip-prone, top-speed gait)
    :param deterministic: use the walker's deterministic (mean) action; else sample its Gaussian policy
    :param seed: seed of the noise / sampling generator
    """

    def __init__(
        self,
        maze: MazeGraph,
        walker: AntWalker | None = None,
        switch_radius: float = 1.5,
        noise_std: float = 0.0,
        deterministic: bool = True,
        seed: int | None = None,
        action_scale: float = DEFAULT_ACTION_SCALE,
    ) -> None:
        if switch_radius <= 0:
            raise ValueError(f"switch_radius must be positive, got {switch_radius}")
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        self.maze = maze
        self._walker = walker
        self.switch_radius = float(switch_radius)
        self.noise_std = float(noise_std)
        self.action_scale = check_action_scale(action_scale)
        self.deterministic = bool(deterministic)
        self.rng = np.random.default_rng(seed)
        self.goal_xy = np.zeros(2)
        self.goal_cell: Cell | None = None
        self.path: list[Cell] = []
        self._target = 0  # index into self.path of the cell the ant heads for
        self.replans = 0

    @property
    def walker(self) -> AntWalker:
        """The walker (the newest packaged weights are loaded on first use when none was given)."""
        if self._walker is None:
            self._walker = AntWalker.load()
        return self._walker

    # ------------------------------------------------------------------------------------------------ planning
    def set_goal(self, goal_xy: np.ndarray, current_xy: np.ndarray) -> None:
        """Plan a shortest cell path from the ant's cell to the goal's cell.

        :param goal_xy: the goal position (AntMaze ``desired_goal``)
        :param current_xy: the ant's position (AntMaze ``achieved_goal``)
        """
        self.goal_xy = np.asarray(goal_xy, dtype=np.float64).reshape(2).copy()
        goal_cell = self.maze.xy_to_cell(self.goal_xy)
        if not self.maze.is_free(goal_cell):
            raise ValueError(f"goal {self.goal_xy} lies in wall cell {goal_cell}")
        self.goal_cell = goal_cell
        self.replans = 0
        self._plan(self.maze.xy_to_cell(current_xy))

    def _plan(self, start: Cell) -> None:
        assert self.goal_cell is not None
        self.path = self.maze.shortest_path(start, self.goal_cell)
        self._target = 0

    def waypoints(self) -> list[np.ndarray]:
        """The remaining waypoints: the centres of the path cells still ahead, then the goal xy."""
        return [self.maze.cell_to_xy(c) for c in self.path[self._target : -1]] + [self.goal_xy.copy()]

    def waypoint(self, xy: np.ndarray) -> np.ndarray:
        """Update the target for the ant at ``xy`` and return the point it should walk to."""
        if self.goal_cell is None:
            raise RuntimeError("call set_goal() before asking for waypoints or actions")
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        cell = self.maze.xy_to_cell(xy)
        i = self.path.index(cell) if cell in self.path else -1  # a shortest path visits each cell once
        if i < 0 or i < self._target - 1:  # off the path, or back behind the cell it left
            if not self.maze.is_free(cell):  # torso numerically over a wall edge: keep the current target
                return self._target_xy()
            self.replans += 1
            self._plan(cell)
            i = 0
        last = len(self.path) - 1
        near = bool(np.linalg.norm(self.maze.cell_to_xy(self.path[i]) - xy) <= self.switch_radius)
        self._target = min(max(self._target, i + 1 if near else i), last)
        return self._target_xy()

    def _target_xy(self) -> np.ndarray:
        if self._target >= len(self.path) - 1:
            return self.goal_xy.copy()
        return self.maze.cell_to_xy(self.path[self._target])

    # ------------------------------------------------------------------------------------------------- acting
    def direction(self, xy: np.ndarray) -> np.ndarray:
        """Unit world-frame direction from the ant at ``xy`` to its current waypoint."""
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        delta = self.waypoint(xy) - xy
        norm = float(np.linalg.norm(delta))
        if norm < 1e-6:  # on the waypoint: keep walking towards the goal
            delta = self.goal_xy - xy
            norm = float(np.linalg.norm(delta))
            if norm < 1e-6:
                return np.array([1.0, 0.0])
        return delta / norm

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The action for an AntMaze observation dict (``observation``, ``achieved_goal``).

        :param obs: the env observation
        :return: float64 action [8], within the walker's action bounds
        """
        xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
        walker = self.walker
        direction = self.direction(xy)
        action = walker.act(
            obs["observation"], direction, deterministic=self.deterministic, rng=self.rng, action_scale=self.action_scale
        )
        if self.noise_std > 0:
            action = action + self.rng.normal(0.0, self.noise_std, size=action.shape)
        return np.clip(action, self.walker.action_low, self.walker.action_high)


class AntCorridorWalker:
    """The ant's entry in the walkers of :mod:`sb3_mo2.common.walkers` (what the scripted corridor options of the ant
    maze command): :class:`~sb3_mo2.ant.walker.AntWalker` with the waypoint controller's default gait scale."""

    default_action_scale = DEFAULT_ACTION_SCALE
    check_action_scale = staticmethod(check_action_scale)

    @staticmethod
    def load() -> AntWalker:
        """The walker with the newest packaged weights."""
        return AntWalker.load()


#: the ant's walker entry (registered by :func:`sb3_mo2.ant.registration.register_ant`)
ANT_CORRIDOR_WALKER = AntCorridorWalker()

__all__ = ["ANT_CORRIDOR_WALKER", "DEFAULT_ACTION_SCALE", "AntCorridorWalker", "AntWaypointController"]
