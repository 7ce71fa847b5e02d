"""The AntMaze ant: a directional walking task, the trained walker, and the waypoint controller that drives it.

- :class:`AntDirectionEnv` (``walker_env``): the training task, on the same MuJoCo ant as AntMaze v5.
- :class:`AntWalker` (``walker``): the exported SAC actor, (proprioception, world direction) -> action, torch only.
- :class:`AntWaypointController` (``controller``): BFS cell waypoints through a maze, followed by the walker.
- :class:`FlipTermination` (``flip_termination``): end AntMaze episodes when the ant flips (it almost never gets up).
- the heading frame of the options' ``heading_frame`` torso (``frames``), registered by ``registration``.
- ``python -m sb3_mo2.ant.train_walker``: resumable SAC training and weight export.

The classes are imported on first access (``import sb3_mo2`` imports :mod:`sb3_mo2.ant.registration`, which needs no
torch).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_mo2.common.lazy import LazyExports

if TYPE_CHECKING:
    from sb3_mo2.ant.controller import AntWaypointController
    from sb3_mo2.ant.flip_termination import FlipTermination
    from sb3_mo2.ant.walker import AntWalker
    from sb3_mo2.ant.walker_env import AntDirectionEnv

__all__ = ["AntDirectionEnv", "AntWalker", "AntWaypointController", "FlipTermination"]

_LAZY_EXPORTS = {
    "AntDirectionEnv": "sb3_mo2.ant.walker_env",
    "AntWalker": "sb3_mo2.ant.walker",
    "AntWaypointController": "sb3_mo2.ant.controller",
    "FlipTermination": "sb3_mo2.ant.flip_termination",
}


_EXPORTS = LazyExports(globals(), _LAZY_EXPORTS)


def __getattr__(name: str) -> Any:
    return _EXPORTS.attribute(name)


def __dir__() -> list[str]:
    return _EXPORTS.names()
