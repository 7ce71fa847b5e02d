"""Mazes, the D4RL waypoint controller, dataset collection and snippet sampling."""

from sb3_mo2.data.collect import DEFAULT_POINTMAZE_DATASET_ID, SUPPORTED_COLLECTORS, collect, collect_pointmaze_dataset
from sb3_mo2.data.controllers import WaypointController
from sb3_mo2.data.datasets import DatasetNotFoundError, load_minari_dataset
from sb3_mo2.data.maze import MazeGraph
from sb3_mo2.data.sequences import SequenceDataset, SnippetBatch
from sb3_mo2.data.states import STATE_LAYOUTS, layout_for_env_id, state_from_obs

__all__ = [
    "DEFAULT_POINTMAZE_DATASET_ID",
    "STATE_LAYOUTS",
    "SUPPORTED_COLLECTORS",
    "DatasetNotFoundError",
    "MazeGraph",
    "SequenceDataset",
    "SnippetBatch",
    "WaypointController",
    "collect",
    "collect_pointmaze_dataset",
    "layout_for_env_id",
    "load_minari_dataset",
    "state_from_obs",
]
