"""Maze utilities for the gymnasium-robotics mazes: cell <-> xy, the free-cell graph, junctions and turn cells,
shortest paths.

Everything is read from the environment's own :class:`gymnasium_robotics.envs.maze.maze_v4.Maze` (its map,
``maze_size_scaling`` and map centre), so the same code serves PointMaze (1 m cells) and AntMaze (4 m cells).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

Cell = tuple[int, int]

# 4-connected moves (row, col): the maze agents move through cell faces, never diagonally through corners.
_MOVES: tuple[Cell, ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))


def _is_free(entry: Any) -> bool:
    # gymnasium-robotics maps hold 0 (free), 1 (wall) or the strings "g", "r", "c" (free cells with a role).
    return not (isinstance(entry, (int, np.integer)) and int(entry) == 1)


def _is_turn(cell: Cell, neighbours: Sequence[Cell]) -> bool:
    # A junction (3 or 4 free neighbours) or a corner (2 free neighbours that are not opposite each other).
    if len(neighbours) >= 3:
        return True
    if len(neighbours) != 2:
        return False
    (r0, c0), (r1, c1) = neighbours
    return (r0 + r1, c0 + c1) != (2 * cell[0], 2 * cell[1])


class MazeGraph:
    """The free cells of a maze as a graph, with the env's own cell <-> xy conversion.

    :param maze_map: the maze as a list of rows; ``1`` is a wall, anything else (``0``, ``"g"``, ``"r"``, ``"c"``) is free
    :param cell_size: edge length of one cell in metres (the env's ``maze_size_scaling``)
    :param x_map_center: x offset of the map centre (the env's ``maze.x_map_center``); defaults to ``width * cell_size / 2``
    :param y_map_center: y offset of the map centre (the env's ``maze.y_map_center``); defaults to ``height * cell_size / 2``
    """

    def __init__(
        self,
        maze_map: Sequence[Sequence[Any]],
        cell_size: float = 1.0,
        x_map_center: float | None = None,
        y_map_center: float | None = None,
    ) -> None:
        rows = [list(row) for row in maze_map]
        if not rows or any(len(row) != len(rows[0]) for row in rows):
            raise ValueError("maze_map must be a non-empty rectangular list of rows")
        if cell_size <= 0:
            raise ValueError(f"cell_size must be positive, got {cell_size}")
        self.maze_map = rows
        self.height = len(rows)
        self.width = len(rows[0])
        self.cell_size = float(cell_size)
        self.x_map_center = float(x_map_center) if x_map_center is not None else self.width * self.cell_size / 2
        self.y_map_center = float(y_map_center) if y_map_center is not None else self.height * self.cell_size / 2

        self.free_mask = np.array([[_is_free(v) for v in row] for row in rows], dtype=bool)
        self.free_cells: list[Cell] = [(int(r), int(c)) for r, c in zip(*np.nonzero(self.free_mask))]
        self._index = {cell: i for i, cell in enumerate(self.free_cells)}
        self._neighbours = {cell: self._free_neighbours(cell) for cell in self.free_cells}
        self.junction_cells: frozenset[Cell] = frozenset(c for c, nb in self._neighbours.items() if len(nb) >= 3)
        self._junction_mask = np.zeros_like(self.free_mask)
        for r, c in self.junction_cells:
            self._junction_mask[r, c] = True
        self.turn_cells: frozenset[Cell] = frozenset(c for c, nb in self._neighbours.items() if _is_turn(c, nb))
        self._turn_mask = np.zeros_like(self.free_mask)
        for r, c in self.turn_cells:
            self._turn_mask[r, c] = True
        self._dist, self._next_hop = self._all_pairs_bfs()

    # ----------------------------------------------------------------------------------------- construction
    @classmethod
    def from_env(cls, env: Any) -> MazeGraph:
        """Build the graph from a gymnasium-robotics maze env (wrapped or not).

        :param env: an env whose ``unwrapped`` has a ``maze`` attribute (PointMaze, AntMaze and the transfer envs)
        """
        maze = getattr(getattr(env, "unwrapped", env), "maze", None)
        if maze is None:
            raise TypeError(f"{type(env).__name__} is not a gymnasium-robotics maze env (no `unwrapped.maze` attribute)")
        return cls(maze.maze_map, maze.maze_size_scaling, maze.x_map_center, maze.y_map_center)

    @classmethod
    def from_env_id(cls, env_id: str, **make_kwargs: Any) -> MazeGraph:
        """Build the graph of a registered maze env id (the env is created and closed again)."""
        from sb3_mo2.common.registration import make_maze_env

        env = make_maze_env(env_id, **make_kwargs)
        try:
            return cls.from_env(env)
        finally:
            env.close()

    # ------------------------------------------------------------------------------------------- geometry
    def cell_to_xy(self, cell: Sequence[int]) -> np.ndarray:
        """Centre of a cell (row, col) in the env's continuous coordinates (same formula as ``Maze.cell_rowcol_to_xy``)."""
        row, col = int(cell[0]), int(cell[1])
        return np.array(
            [(col + 0.5) * self.cell_size - self.x_map_center, self.y_map_center - (row + 0.5) * self.cell_size],
            dtype=np.float64,
        )

    def xy_to_cell(self, xy: Sequence[float] | np.ndarray) -> Cell:
        """Cell (row, col) containing a point (same formula as ``Maze.cell_xy_to_rowcol``)."""
        row = math.floor((self.y_map_center - float(xy[1])) / self.cell_size)
        col = math.floor((float(xy[0]) + self.x_map_center) / self.cell_size)
        return row, col

    def xy_to_cells(self, xy: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`xy_to_cell`: ``[..., 2]`` points to ``[..., 2]`` integer (row, col), clipped to the map."""
        xy = np.asarray(xy, dtype=np.float64)
        rows = np.floor((self.y_map_center - xy[..., 1]) / self.cell_size).astype(np.int64)
        cols = np.floor((xy[..., 0] + self.x_map_center) / self.cell_size).astype(np.int64)
        return np.stack([np.clip(rows, 0, self.height - 1), np.clip(cols, 0, self.width - 1)], axis=-1)

    def in_junction(self, xy: np.ndarray) -> np.ndarray:
        """Boolean mask ``[...]``: whether each point ``[..., 2]`` lies in a junction cell."""
        cells = self.xy_to_cells(xy)
        return self._junction_mask[cells[..., 0], cells[..., 1]]

    #: the bottleneck cells of a maze are its junctions (:class:`~sb3_mo2.data.geometry.CellGeometry`)
    bottleneck_name = "junction"

    def in_bottleneck(self, xy: np.ndarray) -> np.ndarray:
        """The geometry protocol's bottleneck mask (:class:`~sb3_mo2.data.geometry.CellGeometry`): :meth:`in_junction`."""
        return self.in_junction(xy)

    def in_turn(self, xy: np.ndarray) -> np.ndarray:
        """Boolean mask ``[...]``: whether each point ``[..., 2]`` lies in a turn cell (see :meth:`is_turn`)."""
        cells = self.xy_to_cells(xy)
        return self._turn_mask[cells[..., 0], cells[..., 1]]

    # ---------------------------------------------------------------------------------------------- graph
    def is_free(self, cell: Sequence[int]) -> bool:
        """Whether (row, col) is inside the map and not a wall."""
        r, c = int(cell[0]), int(cell[1])
        return 0 <= r < self.height and 0 <= c < self.width and bool(self.free_mask[r, c])

    def is_junction(self, cell: Sequence[int]) -> bool:
        """Whether a cell is a junction: a free cell with three or more free neighbours."""
        return (int(cell[0]), int(cell[1])) in self.junction_cells

    def is_turn(self, cell: Sequence[int]) -> bool:
        """Whether a cell is a turn cell, where shortest paths through it turn or branch: a free cell that is a
        junction (three or more free neighbours) or a corner (exactly two free neighbours, not opposite each other).
        Straight corridor cells and dead ends are not turn cells."""
        return (int(cell[0]), int(cell[1])) in self.turn_cells

    def neighbours(self, cell: Sequence[int]) -> list[Cell]:
        """The free 4-neighbours of a free cell."""
        key = (int(cell[0]), int(cell[1]))
        if key not in self._neighbours:
            raise ValueError(f"cell {key} is not a free cell of this maze")
        return list(self._neighbours[key])

    def _free_neighbours(self, cell: Cell) -> list[Cell]:
        return [(cell[0] + dr, cell[1] + dc) for dr, dc in _MOVES if self.is_free((cell[0] + dr, cell[1] + dc))]

    def _all_pairs_bfs(self) -> tuple[np.ndarray, np.ndarray]:
        """Breadth-first search from every goal: distances and, for each (goal, cell), the next cell towards the goal."""
        n = len(self.free_cells)
        dist = np.full((n, n), -1, dtype=np.int64)
        next_hop = np.full((n, n), -1, dtype=np.int64)
        for g, goal in enumerate(self.free_cells):
            dist[g, g] = 0
            next_hop[g, g] = g
            queue = deque([goal])
            while queue:
                cell = queue.popleft()
                i = self._index[cell]
                for nb in self._neighbours[cell]:
                    j = self._index[nb]
                    if dist[g, j] < 0:
                        dist[g, j] = dist[g, i] + 1
                        next_hop[g, j] = i  # from nb, step to `cell`, which is one closer to the goal
                        queue.append(nb)
        return dist, next_hop

    def cell_index(self, cell: Sequence[int]) -> int:
        """Index of a free cell in :attr:`free_cells`."""
        key = (int(cell[0]), int(cell[1]))
        if key not in self._index:
            raise ValueError(f"cell {key} is not a free cell of this maze")
        return self._index[key]

    def distance(self, start: Sequence[int], goal: Sequence[int]) -> int:
        """Shortest-path length in cell moves; -1 when the goal cannot be reached."""
        return int(self._dist[self.cell_index(goal), self.cell_index(start)])

    def next_cell(self, cell: Sequence[int], goal: Sequence[int]) -> Cell:
        """The next cell on a shortest path from ``cell`` to ``goal`` (``goal`` itself when already there)."""
        hop = int(self._next_hop[self.cell_index(goal), self.cell_index(cell)])
        if hop < 0:
            raise ValueError(f"goal {tuple(goal)} cannot be reached from {tuple(cell)}")
        return self.free_cells[hop]

    def shortest_path(self, start: Sequence[int], goal: Sequence[int]) -> list[Cell]:
        """A shortest path of cells from ``start`` to ``goal``, both included (BFS, so optimal in cell moves)."""
        cell = (int(start[0]), int(start[1]))
        goal_key = (int(goal[0]), int(goal[1]))
        path = [cell]
        while cell != goal_key:
            cell = self.next_cell(cell, goal_key)
            path.append(cell)
        return path

    def __repr__(self) -> str:
        return (
            f"MazeGraph({self.height}x{self.width}, cell_size={self.cell_size}, free={len(self.free_cells)}, "
            f"junctions={len(self.junction_cells)})"
        )
