"""sb3-mo2: MO2 (Model-Based Offline Options) and HO2 option inference for Stable-Baselines3.

The public API is re-exported here. Heavy submodules (torch networks, MPO) are imported lazily on first
attribute access so that ``import sb3_mo2`` stays cheap; importing the package registers the transfer
environments ``sb3_mo2/PointMazeTransfer-v0`` and ``sb3_mo2/AntMazeTransfer-v0`` with gymnasium, and
gymnasium-robotics' own ids (``PointMaze_Large-v3``, ``AntMaze_Large-v5``, ...), as ``gym.register_envs`` would, and
the ant's heading frame and walker with the options (:mod:`sb3_mo2.ant.registration`).
"""

from __future__ import annotations

from typing import Any

from sb3_mo2.ant.registration import register_ant
from sb3_mo2.common.lazy import LazyExports
from sb3_mo2.common.registration import ensure_robotics_registered, register_envs
from sb3_mo2.version import __version__

register_envs()
ensure_robotics_registered()
register_ant()  # the ant's heading frame (options' pi^L) and walker (corridor options), by entry point

# public name -> module that defines it
_LAZY_EXPORTS: dict[str, str] = {
    # data
    "MazeGraph": "sb3_mo2.data.maze",
    "WaypointController": "sb3_mo2.data.controllers",
    "collect_pointmaze_dataset": "sb3_mo2.data.collect",
    "collect_antmaze_dataset": "sb3_mo2.ant.collect",
    "goal_segments": "sb3_mo2.ant.collect",
    "SequenceDataset": "sb3_mo2.data.sequences",
    "SnippetBatch": "sb3_mo2.data.sequences",
    # options
    "hindsight_option_posterior": "sb3_mo2.options.inference",
    "PosteriorOutput": "sb3_mo2.options.inference",
    "OptionPolicy": "sb3_mo2.options.policy",
    "TransitionModel": "sb3_mo2.options.transition_model",
    "CorridorOptions": "sb3_mo2.options.corridor",
    "with_availability": "sb3_mo2.options.availability",
    # offline training
    "OfflineOptionTrainer": "sb3_mo2.offline.trainer",
    "MO2": "sb3_mo2.offline.trainer",
    "HO2": "sb3_mo2.offline.trainer",
    "TrainerSettings": "sb3_mo2.offline.settings",
    "evaluate_options": "sb3_mo2.offline.metrics",
    "list_pretrained": "sb3_mo2.options.pretrained",
    # the ant walker and its waypoint controller
    "AntWalker": "sb3_mo2.ant.walker",
    "AntWaypointController": "sb3_mo2.ant.controller",
    "FlipTermination": "sb3_mo2.ant.flip_termination",
    # transfer
    "OptionEnv": "sb3_mo2.envs.option_env",
    "MPO": "sb3_mo2.mpo",
    # online HO2 from scratch (the paper's "HO2 scratch" baseline)
    "HO2Online": "sb3_mo2.ho2_online",
    # the transfer experiment (paper Figure 4) as a Python API
    "TransferSettings": "sb3_mo2.experiments.transfer.settings",
    "TransferResult": "sb3_mo2.experiments.transfer.run",
    "run_transfer": "sb3_mo2.experiments.transfer.run",
}

__all__ = ["__version__", "register_envs", *_LAZY_EXPORTS]


_EXPORTS = LazyExports(globals(), _LAZY_EXPORTS)


def __getattr__(name: str) -> Any:
    return _EXPORTS.attribute(name)


def __dir__() -> list[str]:
    return _EXPORTS.names()
