"""The four-rooms layout (Sutton, Precup & Singh 1999, Figure 2) and its grid geometry: free cells, doorways, BFS.

A 13 x 13 grid with walls around it: four rooms of 5 x 5, 6 x 5 (top right: rows 1-6), 4 x 5 (bottom right: rows 8-11)
and 5 x 5 cells joined by four one-cell doorways, the textbook bottlenecks: every shortest path between cells of
different rooms crosses one. Cells are ``(x, y)`` as minigrid has them (x the column, y the row, y growing down).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

__all__ = ["DOORWAYS", "FOUR_ROOMS", "ROOM_OF", "FourRoomsGeometry", "room_of"]

#: the map, one string per row (y); "#" is a wall, "." a free cell
FOUR_ROOMS: tuple[str, ...] = (
    "#############",
    "#.....#.....#",
    "#.....#.....#",
    "#...........#",
    "#.....#.....#",
    "#.....#.....#",
    "##.####.....#",
    "#.....###.###",
    "#.....#.....#",
    "#.....#.....#",
    "#...........#",
    "#.....#.....#",
    "#############",
)
#: the doorway cells (x, y): west-east top, north-south left, north-south right, west-east bottom
DOORWAYS: tuple[tuple[int, int], ...] = ((6, 3), (2, 6), (9, 7), (6, 10))
#: the four rooms as (x range, y range), inclusive: 0 top left, 1 top right, 2 bottom left, 3 bottom right
ROOM_OF: tuple[tuple[tuple[int, int], tuple[int, int]], ...] = (
    ((1, 5), (1, 5)),
    ((7, 11), (1, 6)),
    ((1, 5), (7, 11)),
    ((7, 11), (8, 11)),
)
#: minigrid's directions: 0 east (+x), 1 south (+y), 2 west, 3 north
DIRECTION_VECTORS: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))


def room_of(cell: Sequence[int]) -> int:
    """The room (0-3) of a free cell, ``-1`` for a doorway (or a wall)."""
    x, y = int(cell[0]), int(cell[1])
    for index, ((x0, x1), (y0, y1)) in enumerate(ROOM_OF):
        if x0 <= x <= x1 and y0 <= y <= y1 and FOUR_ROOMS[y][x] == ".":
            return index
    return -1


class FourRoomsGeometry:
    """The grid geometry of the four rooms (:class:`sb3_mo2.data.geometry.CellGeometry`): positions are (x, y)
    cell coordinates, cells are (row, col) = (y, x), the bottlenecks are the doorway cells and the cells next to
    them (``in_bottleneck``, the doorway lift's zone).

    :param layout: the map (rows of ``"#"`` and ``"."``)
    :param doorways: the doorway cells (x, y)
    :param radius: cells within this many steps (4-connected) of a doorway count as "at the doorway"
    """

    bottleneck_name = "doorway"

    def __init__(
        self, layout: Sequence[str] = FOUR_ROOMS, doorways: Sequence[tuple[int, int]] = DOORWAYS, radius: int = 1
    ) -> None:
        self.layout = tuple(layout)
        self.height, self.width = len(self.layout), len(self.layout[0])
        self.free_mask = np.array([[c == "." for c in row] for row in self.layout], dtype=bool)  # [y, x]
        self.doorways = tuple((int(x), int(y)) for x, y in doorways)
        self.radius = int(radius)
        self.free_cells = [(x, y) for y in range(self.height) for x in range(self.width) if self.free_mask[y, x]]
        self._index = {cell: i for i, cell in enumerate(self.free_cells)}
        self._distances = self._all_pairs()
        zone = np.zeros_like(self.free_mask)
        for x, y in self.free_cells:
            zone[y, x] = min(self.cell_distance((x, y), d) for d in self.doorways) <= self.radius
        self.doorway_zone = zone

    # ------------------------------------------------------------------------------------------ the protocol
    def xy_to_cell(self, xy: Sequence[float]) -> tuple[int, int]:
        """The cell (row, col) = (y, x) of a position (x, y)."""
        return round(float(xy[1])), round(float(xy[0]))

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=np.float64)
        x = np.clip(np.rint(xy[..., 0]).astype(np.int64), 0, self.width - 1)
        y = np.clip(np.rint(xy[..., 1]).astype(np.int64), 0, self.height - 1)
        return x, y

    def in_bottleneck(self, xy: np.ndarray) -> np.ndarray:
        """Boolean mask ``[...]``: positions ``[..., 2]`` in a doorway cell or within ``radius`` steps of one."""
        x, y = self._cells(xy)
        return self.doorway_zone[y, x]

    def in_doorway(self, xy: np.ndarray) -> np.ndarray:
        """Boolean mask ``[...]``: positions ``[..., 2]`` in a doorway cell itself."""
        x, y = self._cells(xy)
        return np.isin(x * 100 + y, [dx * 100 + dy for dx, dy in self.doorways])

    def is_free(self, cell: Sequence[int]) -> bool:
        """Whether a (row, col) cell lies in the grid and is not a wall."""
        row, col = int(cell[0]), int(cell[1])
        return 0 <= row < self.height and 0 <= col < self.width and bool(self.free_mask[row, col])

    def distance(self, start: Sequence[int], goal: Sequence[int]) -> int:
        """Shortest 4-connected path length between two free (row, col) cells."""
        return self.cell_distance((int(start[1]), int(start[0])), (int(goal[1]), int(goal[0])))

    # --------------------------------------------------------------------------------------------- helpers
    def cell_distance(self, a: Sequence[int], b: Sequence[int]) -> int:
        """Shortest 4-connected path length between two free cells given as (x, y)."""
        return int(self._distances[self._index[(int(a[0]), int(a[1]))], self._index[(int(b[0]), int(b[1]))]])

    def _all_pairs(self) -> np.ndarray:
        n = len(self.free_cells)
        dist = np.full((n, n), -1, dtype=np.int64)
        for i, start in enumerate(self.free_cells):
            dist[i, i] = 0
            queue = deque([start])
            while queue:
                x, y = queue.popleft()
                for dx, dy in DIRECTION_VECTORS:
                    nxt = (x + dx, y + dy)
                    j = self._index.get(nxt)
                    if j is not None and dist[i, j] < 0:
                        dist[i, j] = dist[i, self._index[(x, y)]] + 1
                        queue.append(nxt)
        return dist

    def __repr__(self) -> str:
        return f"FourRoomsGeometry({self.width}x{self.height}, {len(self.free_cells)} free cells, doorways {self.doorways})"
