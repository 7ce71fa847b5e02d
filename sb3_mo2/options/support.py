"""Position support: where the dataset's agent went, as an initiation set for options with a heading (beyond the paper).

Learnt AntMaze options in the heading frame (``low_level_torso="heading_frame"``) walk a compass direction and never
see x, y, so run long enough they walk into a wall, and a wall is what flips the ant: the data's walker never touches
one (benchmarks/RESULTS.md, "AntMaze: options that walk, hold a heading and stay off the walls"). The data say where
walking is safe,
though: the x, y the dataset visited. :class:`PositionSupport` is a 2-D visit-count grid of the training data's
positions, and the ``"support"`` availability rule (:func:`heading_support`) makes option k available at s only where
the point ``lookahead`` ahead of the agent along k's heading lies in a cell the data visited at least ``min_share``
times as often as its average visited cell. With ``OptionEnv(terminate_unavailable=True)`` an execution also ends
where that stops holding, i.e. before the wall, and the controller chooses again. No map and no privileged
information enter: only the positions of the offline data, which the paper's transfer task shares with its source
(the same large maze, another goal).

The grid is computed by the offline trainer and saved in the options file for heading-frame options
(``OptionPolicy.position_support``); :meth:`PositionSupport.from_positions` builds one from any ``[N, 2]`` positions
(e.g. to add one to an older options file: ``policy.position_support = PositionSupport.from_positions(xy)``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_SUPPORT_BINS",
    "DEFAULT_SUPPORT_LOOKAHEAD",
    "DEFAULT_SUPPORT_MIN_SHARE",
    "PositionSupport",
    "heading_support",
    "option_headings",
]

#: cells along the longer side of the data's x, y extent (AntMaze large: ~0.26 m cells)
DEFAULT_SUPPORT_BINS = 160
#: how far ahead along an option's heading the support is checked, in the env's position units (AntMaze: metres;
#: an AntMaze cell is 4 m wide)
DEFAULT_SUPPORT_LOOKAHEAD = 1.5
#: a grid cell is in the support when its count is at least this share of the mean count of the visited cells
DEFAULT_SUPPORT_MIN_SHARE = 0.05


@dataclass(frozen=True)
class PositionSupport:
    """Visit counts of a dataset's x, y on a regular grid.

    :param origin: x, y of the grid's lower-left corner
    :param resolution: the side of a (square) cell
    :param counts: ``[nx, ny]`` visit counts (cell ``(i, j)`` covers ``origin + resolution * [i, i + 1) x [j, j + 1)``)
    """

    origin: tuple[float, float]
    resolution: float
    counts: np.ndarray

    def __post_init__(self) -> None:
        counts = np.asarray(self.counts)
        if counts.ndim != 2 or min(counts.shape) < 1:
            raise ValueError(f"position support counts must be a non-empty 2-D grid, got shape {counts.shape}")
        if not np.isfinite(counts).all() or (counts < 0).any():
            raise ValueError("position support counts must be finite and >= 0")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"position support resolution must be a positive number, got {self.resolution!r}")
        if len(self.origin) != 2 or not np.isfinite(self.origin).all():
            raise ValueError(f"position support origin must be two finite numbers, got {self.origin!r}")
        object.__setattr__(self, "counts", counts.astype(np.int64))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "resolution", float(self.resolution))

    @classmethod
    def from_positions(
        cls, xy: np.ndarray, resolution: float | None = None, bins: int = DEFAULT_SUPPORT_BINS, margin: int = 2
    ) -> PositionSupport:
        """Count the positions ``xy`` ``[N, 2]`` on a grid that covers them with ``margin`` empty cells around.

        :param xy: positions (e.g. state dims 0, 1 of a dataset's steps)
        :param resolution: cell side (``None``: the longer side of the positions' extent over ``bins``)
        :param bins: the number of cells along the longer side when ``resolution`` is ``None``
        :param margin: empty cells added on every side
        """
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
            raise ValueError(f"positions must have shape [N, 2] with N >= 1, got {xy.shape}")
        if not np.isfinite(xy).all():
            raise ValueError("positions hold NaN or inf values")
        low, high = xy.min(axis=0), xy.max(axis=0)
        if resolution is None:
            if bins < 1:
                raise ValueError(f"bins must be >= 1, got {bins}")
            extent = float((high - low).max())
            if extent <= 0:
                raise ValueError("the positions do not move (zero extent): no support grid can be built from them")
            resolution = extent / bins
        origin = low - margin * resolution
        shape = np.floor((high - origin) / resolution).astype(np.int64) + 1 + margin
        index = np.floor((xy - origin) / resolution).astype(np.int64)
        counts = np.zeros(tuple(shape), dtype=np.int64)
        np.add.at(counts, (index[:, 0], index[:, 1]), 1)
        return cls((float(origin[0]), float(origin[1])), float(resolution), counts)

    @classmethod
    def from_training_split(cls, dataset: Any) -> PositionSupport:
        """The grid of the x, y (state dims 0, 1) of every step of a dataset's training split, as the offline trainer
        saves it (one definition for the trainer and for adding a grid to an older options file).

        :param dataset: a :class:`~sb3_mo2.data.sequences.SequenceDataset` (``train_state_sample``, ``total_steps``)
        """
        xy = dataset.train_state_sample(dataset.total_steps)[:, :2]  # every training row: no sampling
        return cls.from_positions(xy.double().numpy())

    @property
    def mean_visited_count(self) -> float:
        """The mean count over the cells the data visited at least once."""
        visited = self.counts[self.counts > 0]
        return float(visited.mean()) if visited.size else 0.0

    def count_at(self, xy: np.ndarray) -> np.ndarray:
        """Visit counts of the cells holding ``xy`` ``[..., 2]`` (0 outside the grid)."""
        xy = np.asarray(xy, dtype=np.float64)
        index = np.floor((xy - np.asarray(self.origin)) / self.resolution).astype(np.int64)
        inside = (index >= 0).all(axis=-1) & (index < np.asarray(self.counts.shape)).all(axis=-1)
        clipped = np.clip(index, 0, np.asarray(self.counts.shape) - 1)
        return np.where(inside, self.counts[clipped[..., 0], clipped[..., 1]], 0)

    def share_at(self, xy: np.ndarray) -> np.ndarray:
        """:meth:`count_at` relative to :attr:`mean_visited_count` (1: an average visited cell)."""
        return self.count_at(xy) / max(self.mean_visited_count, 1e-12)

    def to_dict(self) -> dict[str, Any]:
        """Plain values and one int64 array, as saved in an options file (``torch.load(weights_only=True)``-safe)."""
        import torch

        return {
            "origin": list(self.origin),
            "resolution": self.resolution,
            "counts": torch.from_numpy(self.counts.astype(np.int32)),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PositionSupport:
        """Inverse of :meth:`to_dict`."""
        try:
            counts = data["counts"]
            counts = counts.numpy() if hasattr(counts, "numpy") else np.asarray(counts)
            return cls(tuple(data["origin"]), float(data["resolution"]), counts)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed position support in options file: {exc}") from None


def option_headings(options: Any) -> np.ndarray | None:
    """The world-frame heading (radians, 0 = +x, pi / 2 = +y) each option walks, or ``None`` when the options do not
    declare one (the optional ``option_headings`` attribute of the options protocol)."""
    headings = getattr(options, "option_headings", None)
    return None if headings is None else np.asarray(headings, dtype=np.float64).reshape(int(options.num_options))


def heading_support(
    options: Any, lookahead: float = DEFAULT_SUPPORT_LOOKAHEAD, min_share: float = DEFAULT_SUPPORT_MIN_SHARE
) -> Callable[[np.ndarray], np.ndarray]:
    """The ``"support"`` availability rule: option k may run at s while ``s.xy + lookahead * (cos h_k, sin h_k)`` lies
    in a cell whose data count is at least ``min_share`` of the mean visited cell's (``h_k``: option k's heading).
    Where no option qualifies, the one whose look-ahead cell the data visited most is available.

    :param options: options with ``option_headings`` and ``position_support`` (heading-frame options trained by
        sb3-mo2 have both) and states whose dims 0, 1 are x, y
    :param lookahead: the look-ahead distance, in the env's position units (> 0)
    :param min_share: the count threshold relative to the mean visited cell (>= 0)
    """
    if not (np.isfinite(lookahead) and lookahead > 0):
        raise ValueError(f"the 'support' availability rule needs a look-ahead > 0, got {lookahead}")
    if not (np.isfinite(min_share) and min_share >= 0):
        raise ValueError(f"the 'support' availability rule needs min_share >= 0, got {min_share}")
    headings = option_headings(options)
    if headings is None:
        raise ValueError(
            "the 'support' availability rule needs options that walk a heading (option_headings): options trained "
            "with low_level_torso='heading_frame' have them"
        )
    support = getattr(options, "position_support", None)
    if not isinstance(support, PositionSupport):
        raise ValueError(
            "the 'support' availability rule needs the options' position_support (the data's x, y visit counts), "
            "which this options file lacks: set policy.position_support = PositionSupport.from_positions(xy) from the "
            "training data's x, y and save the options again"
        )
    offsets = float(lookahead) * np.stack([np.cos(headings), np.sin(headings)], axis=-1)  # [M, 2]
    threshold = float(min_share) * support.mean_visited_count

    def available(state: np.ndarray) -> np.ndarray:
        counts = support.count_at(np.asarray(state, dtype=np.float64)[:2] + offsets)
        mask = counts >= threshold
        if not mask.any():
            mask[int(np.argmax(counts))] = True
        return mask

    return available
