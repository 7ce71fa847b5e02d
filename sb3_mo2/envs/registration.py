"""The earlier home of :mod:`sb3_mo2.common.registration` (the transfer mazes' registration), kept as a re-export."""

from sb3_mo2.common.registration import (
    ANT_MAZE_TRANSFER_ID,
    POINT_MAZE_TRANSFER_ID,
    TRANSFER_ENV_IDS,
    ensure_robotics_registered,
    make_maze_env,
    register_envs,
)

__all__ = [
    "ANT_MAZE_TRANSFER_ID",
    "POINT_MAZE_TRANSFER_ID",
    "TRANSFER_ENV_IDS",
    "ensure_robotics_registered",
    "make_maze_env",
    "register_envs",
]
