"""Environments: the transfer mazes (registered on ``import sb3_mo2``) and the OptionEnv wrapper."""

from sb3_mo2.common.registration import ANT_MAZE_TRANSFER_ID, POINT_MAZE_TRANSFER_ID, make_maze_env, register_envs

__all__ = ["ANT_MAZE_TRANSFER_ID", "POINT_MAZE_TRANSFER_ID", "make_maze_env", "register_envs"]
