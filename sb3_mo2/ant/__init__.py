"""The AntMaze ant: a directional walking task, the trained walker, and the waypoint controller that drives it.

- :class:`AntDirectionEnv` (``walker_env``): the training task, on the same MuJoCo ant as AntMaze v5.
- :class:`AntWalker` (``walker``): the exported SAC actor, (proprioception, world direction) -> action, torch only.
- :class:`AntWaypointController` (``controller``): BFS cell waypoints through a maze, followed by the walker.
- :class:`FlipTermination` (``flip_termination``): end AntMaze episodes when the ant flips (it almost never gets up).
- ``python -m sb3_mo2.ant.train_walker``: resumable SAC training and weight export.
"""

from sb3_mo2.ant.controller import AntWaypointController
from sb3_mo2.ant.flip_termination import FlipTermination
from sb3_mo2.ant.walker import AntWalker
from sb3_mo2.ant.walker_env import AntDirectionEnv

__all__ = ["AntDirectionEnv", "AntWalker", "AntWaypointController", "FlipTermination"]
