"""Mazes, the D4RL waypoint controller, dataset collection and snippet sampling.

The names below are imported on first use (like the package's own), so ``import sb3_mo2.data`` (and the command
line's parser) imports neither torch nor Minari; :mod:`.sequences` and :mod:`.datasets` bring those when used.
"""

from __future__ import annotations

from typing import Any

from sb3_mo2.common.lazy import LazyExports

# public name -> module that defines it
_LAZY_EXPORTS: dict[str, str] = {
    "DEFAULT_POINTMAZE_DATASET_ID": "sb3_mo2.data.collect",
    "SUPPORTED_COLLECTORS": "sb3_mo2.data.collect",
    "collect": "sb3_mo2.data.collect",
    "collect_pointmaze_dataset": "sb3_mo2.data.collect",
    "WaypointController": "sb3_mo2.data.controllers",
    "DatasetNotFoundError": "sb3_mo2.data.datasets",
    "load_minari_dataset": "sb3_mo2.data.datasets",
    "GOAL_KEYS": "sb3_mo2.data.observation_spec",
    "ObservationSpec": "sb3_mo2.data.observation_spec",
    "observation_presets": "sb3_mo2.data.observation_spec",
    "register_observation_preset": "sb3_mo2.data.observation_spec",
    "MazeGraph": "sb3_mo2.data.maze",
    "SequenceDataset": "sb3_mo2.data.sequences",
    "SnippetBatch": "sb3_mo2.data.sequences",
    "STATE_LAYOUTS": "sb3_mo2.data.states",
    "state_from_obs": "sb3_mo2.data.states",
}

__all__ = sorted(_LAZY_EXPORTS)


_EXPORTS = LazyExports(globals(), _LAZY_EXPORTS)


def __getattr__(name: str) -> Any:
    return _EXPORTS.attribute(name)


def __dir__() -> list[str]:
    return _EXPORTS.names()
