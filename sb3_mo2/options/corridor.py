"""Scripted corridor options for the gymnasium-robotics mazes: the reference upper bound of ideal bottleneck options.

Option k (0 = north, 1 = east, 2 = south, 3 = west) moves the agent from the cell it starts in, along compass direction
k, to the first cell that is a junction (three or more free neighbours) or has a wall ahead in direction k (a turn or
a dead end), and terminates there. These are the options MO2 is meant to discover from shortest-path data: they
switch at the maze's decision points and nowhere else.

They are also the worked example of the two optional parts of the options protocol that ``OptionEnv`` uses when an
options object has them (see :class:`sb3_mo2.envs.option_env.OptionSet`):

- ``start(state, option)``: called by ``OptionEnv`` at the start of every option execution. The corridor target
  depends on where the execution started, so it is fixed there, not inferred from the order of calls.
- ``available(state) -> bool[num_options]``: the options framework's initiation sets. Option k is available where the
  neighbouring cell in direction k is free: elsewhere it cannot move and would end after a step or two, which is what
  an MPO controller collapses onto without the mask (benchmarks/RESULTS.md, "What makes MPO learn on
  the transfer mazes").

Point mazes (``state = obs["observation"] = (x, y, vx, vy)``): the D4RL waypoint PD law
``a = clip(p_gain (target - xy) - d_gain v, -1, 1)`` towards the target cell's centre. Ant mazes (``state =
concat(achieved_goal, observation)``, 29 dims): the packaged ant walker (:class:`sb3_mo2.ant.walker.AntWalker`) is
commanded towards a point ``lookahead`` metres ahead on the corridor's centre line (pure pursuit), capped at the target.

An options object keeps the target of the execution in progress for each option, so one instance must serve one
environment (``OptionEnv(env, "scripted:corridor")`` builds its own for each env).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mo2.common.walkers import walker as registered_walker
from sb3_mo2.data.maze import Cell, MazeGraph
from sb3_mo2.data.states import STATE_LAYOUTS, state_from_obs

#: Compass directions as (row, col) steps in the maze grid (row 0 is the top, i.e. the largest y).
DIRECTIONS: tuple[Cell, ...] = ((-1, 0), (0, 1), (1, 0), (0, -1))
DIRECTION_NAMES: tuple[str, ...] = ("N", "E", "S", "W")


def corridor_target(maze: MazeGraph, cell: Cell, direction: int) -> Cell:
    """The cell where corridor option ``direction`` started in ``cell`` terminates.

    Walks from ``cell`` in ``direction`` until the first cell that is a junction or has a wall ahead. Where the
    neighbour in ``direction`` is a wall the option is unavailable and the target is ``cell`` itself.

    :param maze: the maze graph
    :param cell: the (free) cell where the execution starts
    :param direction: 0 = N, 1 = E, 2 = S, 3 = W
    :return: the target cell
    """
    dr, dc = DIRECTIONS[direction]
    current = (int(cell[0]), int(cell[1]))
    while True:
        ahead = (current[0] + dr, current[1] + dc)
        if not maze.is_free(ahead):
            return current
        current = ahead
        if maze.is_junction(current) or not maze.is_free((current[0] + dr, current[1] + dc)):
            return current


class CorridorOptions:
    """Four scripted corridor options (N, E, S, W) for a point or ant maze; see the module docstring.

    :param maze: the maze graph (:meth:`MazeGraph.from_env`)
    :param layout: ``"point"`` (PointMaze) or ``"ant"`` (AntMaze): the option state and the low-level controller
    :param termination_radius: the option terminates once the agent is this close to the target cell's centre, in
        cells (default 0.1, D4RL's waypoint radius: 0.1 m for the point, 0.4 m in the ant maze's 4 m cells)
    :param p_gain: point mazes: proportional gain of the PD law (D4RL: 10)
    :param d_gain: point mazes: velocity damping of the PD law (D4RL: 1)
    :param walker: ant mazes: the walker (default: the newest packaged weights, loaded on first use)
    :param action_scale: ant mazes: the walker's gait scale (default: the waypoint controller's, 0.5)
    :param lookahead: ant mazes: pure-pursuit look-ahead along the corridor, in cells
    :param walker_deterministic: ant mazes: always use the walker's mean action, whatever ``act``'s ``deterministic``
        says (``OptionEnv`` asks for stochastic actions by default; the walker's Gaussian samples make the ant flip more)
    """

    num_options = len(DIRECTIONS)

    def __init__(
        self,
        maze: MazeGraph,
        layout: str = "point",
        termination_radius: float | None = None,
        p_gain: float = 10.0,
        d_gain: float = 1.0,
        walker: Any | None = None,
        action_scale: float | None = None,
        lookahead: float = 0.5,
        walker_deterministic: bool = True,
    ) -> None:
        if layout not in STATE_LAYOUTS:
            raise ValueError(f"CorridorOptions: layout must be one of {sorted(STATE_LAYOUTS)}, got {layout!r}")
        if termination_radius is None:
            termination_radius = 0.1
        if not 0.0 < termination_radius < 0.5:
            raise ValueError(f"CorridorOptions: termination_radius must be in (0, 0.5) cells, got {termination_radius}")
        if lookahead <= 0:
            raise ValueError(f"CorridorOptions: lookahead must be > 0, got {lookahead}")
        self.maze = maze
        self.layout = layout
        self.termination_radius = float(termination_radius)
        self.p_gain, self.d_gain = float(p_gain), float(d_gain)
        self.lookahead = float(lookahead) * maze.cell_size
        self._walker = walker
        self.walker_deterministic = bool(walker_deterministic)
        self._rng = np.random.default_rng()
        if layout == "ant":  # the ant's walker (sb3_mo2.common.walkers, registered by sb3_mo2.ant)
            entry = registered_walker(layout)
            self.action_scale = entry.check_action_scale(entry.default_action_scale if action_scale is None else action_scale)
        else:
            self.action_scale = 1.0
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(STATE_LAYOUTS[layout],), dtype=np.float32)
        self._radius_m = self.termination_radius * maze.cell_size
        # The execution in progress of each option: (start cell, target cell, target xy).
        self._targets: list[tuple[Cell, Cell, np.ndarray] | None] = [None] * self.num_options
        # Availability depends on the cell only: one row per free cell, computed once.
        self._available = {
            cell: np.array([maze.is_free((cell[0] + dr, cell[1] + dc)) for dr, dc in DIRECTIONS], dtype=bool)
            for cell in maze.free_cells
        }

    @classmethod
    def from_env(cls, env: gym.Env, **kwargs: Any) -> CorridorOptions:
        """Corridor options for a gymnasium-robotics maze env (point or ant, told apart by the env's class).

        :param env: a PointMaze / AntMaze env or a wrapper of one (the transfer mazes included)
        :param kwargs: passed to the constructor
        """
        maze = MazeGraph.from_env(env)
        unwrapped = getattr(env, "unwrapped", env)
        layout = "ant" if hasattr(unwrapped, "ant_env") else "point"
        return cls(maze, layout=layout, **kwargs)

    # ------------------------------------------------------------------ the options protocol

    @property
    def walker(self) -> Any:
        """Ant mazes: the walker (the newest packaged weights are loaded on first use when none was given)."""
        if self._walker is None:
            self._walker = registered_walker(self.layout).load()
        return self._walker

    def seed(self, seed: int | None = None) -> None:
        """Seed the generator of stochastic actions (the ant walker's Gaussian when ``deterministic=False``)."""
        self._rng = np.random.default_rng(seed)

    def state(self, obs: Any) -> np.ndarray:
        """The option state of an env observation (the goal is dropped)."""
        return state_from_obs(obs, self.layout)

    def cell(self, state: np.ndarray) -> Cell:
        """The free cell the agent is in (the nearest free cell when the position lies numerically over a wall edge)."""
        xy = np.asarray(state, dtype=np.float64)[:2]
        cell = self.maze.xy_to_cell(xy)
        if self.maze.is_free(cell):
            return cell
        candidates = [(cell[0] + dr, cell[1] + dc) for dr, dc in (*DIRECTIONS, (-1, -1), (-1, 1), (1, -1), (1, 1))]
        free = [c for c in candidates if self.maze.is_free(c)]
        if not free:
            raise ValueError(f"CorridorOptions: position {xy} is not in or next to a free cell of the maze")
        return min(free, key=lambda c: float(np.linalg.norm(self.maze.cell_to_xy(c) - xy)))

    def available(self, state: np.ndarray) -> np.ndarray:
        """Which options can move from ``state``: option k where the neighbouring cell in direction k is free.

        :param state: an option state
        :return: bool array [num_options]
        """
        return self._available[self.cell(state)].copy()

    def start(self, state: np.ndarray, option: int) -> None:
        """Fix the target of a new execution of ``option`` started at ``state`` (OptionEnv calls this).

        :param state: the option state where the execution starts
        :param option: the option index
        """
        option = self._check_option(option)
        start = self.cell(state)
        target = corridor_target(self.maze, start, option)
        self._targets[option] = (start, target, self.maze.cell_to_xy(target))

    def target(self, option: int) -> Cell | None:
        """The target cell of the execution of ``option`` in progress (None before its first ``start``)."""
        entry = self._targets[self._check_option(option)]
        return None if entry is None else entry[1]

    def _target_xy(self, state: np.ndarray, option: int) -> np.ndarray:
        entry = self._targets[option]
        if entry is None:  # used outside OptionEnv without a start(): the execution starts here
            self.start(state, option)
            entry = self._targets[option]
            assert entry is not None
        return entry[2]

    def termination_prob(self, state: np.ndarray, option: int) -> float:
        """1 once the agent is within ``termination_radius`` of the target cell's centre, else 0.

        :param state: the option state reached
        :param option: the executing option
        """
        option = self._check_option(option)
        xy = np.asarray(state, dtype=np.float64)[:2]
        return float(np.hypot(*(self._target_xy(state, option) - xy)) <= self._radius_m)

    def act(self, state: np.ndarray, option: int, deterministic: bool = False) -> np.ndarray:
        """The primitive action of ``option`` at ``state`` (towards the target of the execution in progress).

        :param state: the option state
        :param option: the executing option
        :param deterministic: ant mazes: the walker's mean action (else a sample of its Gaussian, unless
            ``walker_deterministic``); point mazes: unused (the PD law is deterministic)
        :return: the action (float32 [2] for the point, float64 [8] for the ant)
        """
        option = self._check_option(option)
        state = np.asarray(state, dtype=np.float64)
        target_xy = self._target_xy(state, option)
        xy = state[:2]
        if self.layout == "point":
            action = self.p_gain * (target_xy - xy) - self.d_gain * state[2:4]
            return np.clip(action, -1.0, 1.0).astype(np.float32)
        walker = self.walker
        action = walker.act(
            state[2:],
            self._pursuit_direction(xy, target_xy, option),
            deterministic=deterministic or self.walker_deterministic,
            rng=self._rng,
            action_scale=self.action_scale,
        )
        return np.clip(action, walker.action_low, walker.action_high)

    def _pursuit_direction(self, xy: np.ndarray, target_xy: np.ndarray, option: int) -> np.ndarray:
        # The corridor's centre line runs through the target along the option's direction; aim `lookahead` ahead of
        # the agent's projection onto it, never past the target.
        dr, dc = DIRECTIONS[option]
        axis = np.array([dc, -dr], dtype=np.float64)  # (x, y): a row step of -1 is +y
        to_target = float(np.dot(target_xy - xy, axis))
        aim = target_xy - axis * max(to_target - self.lookahead, 0.0)
        delta = aim - xy
        norm = float(np.linalg.norm(delta))
        return axis if norm < 1e-6 else delta / norm

    def _check_option(self, option: int) -> int:
        option = int(option)
        if not 0 <= option < self.num_options:
            raise ValueError(f"CorridorOptions: option {option} is out of range [0, {self.num_options})")
        return option

    def __repr__(self) -> str:
        return f"CorridorOptions(layout={self.layout!r}, {self.maze!r}, termination_radius={self.termination_radius})"


#: The names of scripted option sets accepted as ``"scripted:<name>"`` wherever options are accepted.
SCRIPTED_OPTIONS = ("corridor",)
SCRIPTED_PREFIX = "scripted:"


def make_scripted_options(spec: str, env: gym.Env) -> CorridorOptions:
    """The scripted option set named by ``spec`` (``"scripted:corridor"``) for ``env``.

    :param spec: ``"scripted:<name>"`` with a name from ``SCRIPTED_OPTIONS``
    :param env: the maze env the options will run in
    """
    name = spec[len(SCRIPTED_PREFIX) :] if spec.startswith(SCRIPTED_PREFIX) else spec
    if name != "corridor":
        raise ValueError(f"no scripted options named {name!r}; available: {', '.join(SCRIPTED_OPTIONS)}")
    return CorridorOptions.from_env(env)


__all__ = [
    "DIRECTIONS",
    "DIRECTION_NAMES",
    "SCRIPTED_OPTIONS",
    "SCRIPTED_PREFIX",
    "CorridorOptions",
    "corridor_target",
    "make_scripted_options",
]
