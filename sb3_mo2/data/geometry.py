"""The grid an env may offer to the geometry metrics (bottleneck lifts, exploration depth), by capability, not by id.

A metric that needs to know where the agent is in a grid of cells (which cells are bottlenecks, how far apart two cells
are) asks the env for a :class:`CellGeometry` through :func:`geometry_of`:

- an env whose ``unwrapped`` defines ``option_geometry()`` returns one itself (the project's four-rooms env does);
- a gymnasium-robotics maze (an ``unwrapped.maze`` of its ``Maze`` class: PointMaze, AntMaze and the transfer mazes)
  gets its :class:`~sb3_mo2.data.maze.MazeGraph`, whose bottlenecks are the junction cells;
- any other env has no geometry, and those metrics do not apply to it.

The metrics then read the agent's position from the option state through the observation spec's ``position_dims``
(:class:`~sb3_mo2.data.observation_spec.ObservationSpec`): options whose spec names no position get no geometry metric.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["CellGeometry", "geometry_of"]


@runtime_checkable
class CellGeometry(Protocol):
    """A grid of cells over positions (x, y), as the geometry metrics use it.

    ``bottleneck_name`` names the bottleneck cells in metric names (``"junction"`` gives ``junction_lift``,
    ``"doorway"`` gives ``doorway_lift``). An optional ``in_turn(xy)`` adds the ``turn_*`` metrics.
    """

    bottleneck_name: str

    def in_bottleneck(self, xy: np.ndarray) -> np.ndarray:
        """Boolean mask ``[...]``: whether each position ``[..., 2]`` lies in (or, as the geometry defines it, next
        to) a bottleneck cell."""
        ...

    def xy_to_cell(self, xy: Sequence[float]) -> tuple[int, int]:
        """The cell (row, col) of one position."""
        ...

    def is_free(self, cell: Sequence[int]) -> bool:
        """Whether a cell lies inside the grid and can be entered."""
        ...

    def distance(self, start: Sequence[int], goal: Sequence[int]) -> int:
        """Shortest-path cell distance between two free cells."""
        ...


def geometry_of(env: Any) -> CellGeometry | None:
    """The env's grid geometry (see the module docstring), or ``None`` when it offers none.

    :param env: an env, wrapped or not
    """
    unwrapped = getattr(env, "unwrapped", env)
    provider = getattr(unwrapped, "option_geometry", None)
    if callable(provider):
        return provider()
    maze = getattr(unwrapped, "maze", None)
    if maze is not None and all(hasattr(maze, a) for a in ("maze_map", "maze_size_scaling", "x_map_center", "y_map_center")):
        from sb3_mo2.data.maze import MazeGraph

        return MazeGraph.from_env(env)
    return None
