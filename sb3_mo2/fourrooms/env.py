"""The four-rooms gridworld on minigrid: a fixed layout, three actions, an observation options can read.

``FourRoomsEnv`` subclasses minigrid's ``MiniGridEnv`` (so ``env.unwrapped.grid``, ``agent_pos`` and ``agent_dir`` are
minigrid's, and minigrid renders it), with

- the fixed layout of :mod:`sb3_mo2.fourrooms.layout` (minigrid's own ``MiniGrid-FourRooms-v0`` redraws its doorways at
  every reset, so its bottlenecks move);
- three actions, ``Discrete(3)``: turn left, turn right, forward (minigrid's first three);
- a Dict observation: ``position`` (x, y), ``direction`` (``Discrete(4)``, minigrid's: 0 east, 1 south, 2 west,
  3 north) and ``desired_goal`` (the goal's x, y). The options' state is the default spec of that space, every key but
  the goal (the ``"fourrooms"`` observation preset: x, y and the direction one-hot, 6 dims, position dims 0 and 1);
- reward 1 on stepping onto the goal (0 otherwise); the episode terminates there, or with ``continuing_task`` a new
  goal is drawn (how the data's trips are chained, goal after goal, as D4RL does);
- ``option_geometry()``: the grid for the doorway lift and the exploration depth (:mod:`sb3_mo2.data.geometry`).

Registered on ``import sb3_mo2``: ``sb3_mo2/FourRooms-v0`` (random start cell and direction, random goal in another
cell; the data's source, 1000 steps) and ``sb3_mo2/FourRoomsTransfer-v0`` (start at the top-left room's corner (1, 1)
facing east, goal in the diagonally opposite room's corner (11, 11), reward on reaching it only, 200 steps).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Goal, Wall
from minigrid.minigrid_env import MiniGridEnv

from sb3_mo2.fourrooms.layout import FOUR_ROOMS, FourRoomsGeometry

__all__ = ["TRANSFER_GOAL", "TRANSFER_START", "FourRoomsEnv"]

#: the transfer task's start (x, y, direction) and goal (x, y): opposite corners of the diagonally opposite rooms
TRANSFER_START = (1, 1, 0)
TRANSFER_GOAL = (11, 11)


class FourRoomsEnv(MiniGridEnv):
    """Four rooms with a fixed layout, three actions and a Dict observation (see the module docstring).

    :param start: ``(x, y, direction)`` of the start, or ``None`` for a random free cell and direction at each reset
    :param goal: ``(x, y)`` of the goal, or ``None`` for a random free cell other than the start at each reset
    :param continuing_task: on reaching the goal, draw a new goal instead of terminating (a reward of 1 each time)
    :param max_steps: the episode's time limit (truncation)
    :param render_mode: minigrid's (``"rgb_array"``, ``"human"``)
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        start: tuple[int, int, int] | None = None,
        goal: tuple[int, int] | None = None,
        continuing_task: bool = False,
        max_steps: int = 1000,
        render_mode: str | None = None,
    ) -> None:
        self.layout_geometry = FourRoomsGeometry()
        size = self.layout_geometry.width
        for name, cell in (("start", start), ("goal", goal)):
            if cell is not None and not self.layout_geometry.is_free((cell[1], cell[0])):
                raise ValueError(f"FourRoomsEnv: {name} {cell} is not a free cell of the four rooms")
        if start is not None and not 0 <= int(start[2]) < 4:
            raise ValueError(f"FourRoomsEnv: the start's direction must be 0-3, got {start[2]}")
        self.fixed_start = None if start is None else (int(start[0]), int(start[1]), int(start[2]))
        self.fixed_goal = None if goal is None else (int(goal[0]), int(goal[1]))
        self.continuing_task = bool(continuing_task)
        self.goal_pos = (0, 0)
        super().__init__(
            mission_space=MissionSpace(mission_func=lambda: "reach the goal"),
            grid_size=size,
            max_steps=int(max_steps),
            see_through_walls=True,
            render_mode=render_mode,
        )
        self.action_space = gym.spaces.Discrete(3)  # left, right, forward
        cell = gym.spaces.Box(0.0, float(size - 1), (2,), np.float32)
        self.observation_space = gym.spaces.Dict({"position": cell, "direction": gym.spaces.Discrete(4), "desired_goal": cell})

    # ------------------------------------------------------------------------------------------- minigrid
    def _gen_grid(self, width: int, height: int) -> None:
        self.grid = Grid(width, height)
        for y, row in enumerate(FOUR_ROOMS):
            for x, char in enumerate(row):
                if char == "#":
                    self.grid.set(x, y, Wall())
        cells = self.layout_geometry.free_cells
        if self.fixed_start is not None:
            x, y, direction = self.fixed_start
        else:
            x, y = cells[int(self.np_random.integers(len(cells)))]
            direction = int(self.np_random.integers(4))
        self.agent_pos = (x, y)
        self.agent_dir = direction
        self._place_goal(self.fixed_goal)

    def _place_goal(self, goal: tuple[int, int] | None) -> None:
        if goal is None:
            cells = [c for c in self.layout_geometry.free_cells if c != tuple(self.agent_pos)]
            goal = cells[int(self.np_random.integers(len(cells)))]
        self.goal_pos = (int(goal[0]), int(goal[1]))
        self.put_obj(Goal(), *self.goal_pos)

    def _reward(self) -> float:
        return 1.0

    def gen_obs(self) -> dict[str, Any]:
        return {
            "position": np.asarray(self.agent_pos, dtype=np.float32),
            "direction": int(self.agent_dir),
            "desired_goal": np.asarray(self.goal_pos, dtype=np.float32),
        }

    def step(self, action: Any) -> tuple[dict[str, Any], SupportsFloat, bool, bool, dict[str, Any]]:
        action = int(action)
        if not 0 <= action < 3:
            raise ValueError(f"FourRoomsEnv: actions are 0 (left), 1 (right), 2 (forward), got {action}")
        obs, reward, terminated, truncated, info = super().step(action)
        info["is_success"] = bool(terminated)
        if terminated and self.continuing_task:
            self.grid.set(*self.goal_pos, None)
            self._place_goal(None)  # the agent stands on the old goal; the new one is elsewhere
            obs = self.gen_obs()
            terminated = False
        return obs, reward, terminated, truncated, info

    # ---------------------------------------------------------------------------------------------- extras
    def option_geometry(self) -> FourRoomsGeometry:
        """The grid of the geometry metrics (:mod:`sb3_mo2.data.geometry`): doorways are the bottlenecks."""
        return self.layout_geometry

    def set_goal(self, goal: tuple[int, int]) -> None:
        """Move the goal to another free cell (a collector's new trip)."""
        if not self.layout_geometry.is_free((goal[1], goal[0])) or tuple(goal) == tuple(self.agent_pos):
            raise ValueError(f"FourRoomsEnv: the goal must be a free cell other than the agent's, got {goal}")
        self.grid.set(*self.goal_pos, None)
        self._place_goal((int(goal[0]), int(goal[1])))
