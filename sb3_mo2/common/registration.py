"""Gymnasium registration of the transfer mazes (paper appendix C) and lazy access to gymnasium-robotics.

On the ground floor of the package (it imports gymnasium only), so that every layer may use it; the envs themselves are
built by :mod:`sb3_mo2.envs.transfer` (named by entry-point string, imported by gymnasium on ``gym.make``).
``sb3_mo2.envs.registration`` re-exports this module under its earlier name.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import tempfile
from typing import Any

import gymnasium as gym

POINT_MAZE_TRANSFER_ID = "sb3_mo2/PointMazeTransfer-v0"
ANT_MAZE_TRANSFER_ID = "sb3_mo2/AntMazeTransfer-v0"
FOUR_ROOMS_ID = "sb3_mo2/FourRooms-v0"
FOUR_ROOMS_TRANSFER_ID = "sb3_mo2/FourRoomsTransfer-v0"
#: The transfer tasks by short name, the names of their observation presets (the ``--env`` aliases of the transfer and
#: exploration commands).
TRANSFER_ENV_IDS = {"point": POINT_MAZE_TRANSFER_ID, "ant": ANT_MAZE_TRANSFER_ID, "fourrooms": FOUR_ROOMS_TRANSFER_ID}

__all__ = [
    "ANT_MAZE_TRANSFER_ID",
    "FOUR_ROOMS_ID",
    "FOUR_ROOMS_TRANSFER_ID",
    "POINT_MAZE_TRANSFER_ID",
    "TRANSFER_ENV_IDS",
    "ensure_robotics_registered",
    "make_env",
    "make_maze_env",
    "register_envs",
    "remove_maze_xml",
]

_ROBOTICS_REGISTERED = False


def ensure_robotics_registered() -> None:
    """Import gymnasium-robotics once so that its ids (``PointMaze_Large-v3``, ``AntMaze_Large_Diverse_GR-v5``, ...) exist.

    gymnasium-robotics prints a notice about its Adroit envs to stderr on import; it is silenced here.
    """
    global _ROBOTICS_REGISTERED
    if _ROBOTICS_REGISTERED:
        return
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    _ROBOTICS_REGISTERED = True


def register_envs() -> None:
    """Register ``sb3_mo2/PointMazeTransfer-v0``, ``sb3_mo2/AntMazeTransfer-v0``, ``sb3_mo2/FourRooms-v0`` and
    ``sb3_mo2/FourRoomsTransfer-v0``; idempotent, run by ``import sb3_mo2``."""
    if POINT_MAZE_TRANSFER_ID not in gym.registry:
        gym.register(
            id=POINT_MAZE_TRANSFER_ID,
            entry_point="sb3_mo2.envs.transfer:make_point_maze_transfer",
            max_episode_steps=800,
        )
    if ANT_MAZE_TRANSFER_ID not in gym.registry:
        gym.register(
            id=ANT_MAZE_TRANSFER_ID,
            entry_point="sb3_mo2.envs.transfer:make_ant_maze_transfer",
            max_episode_steps=1000,
        )
    if FOUR_ROOMS_ID not in gym.registry:  # the four rooms' own time limit (minigrid's max_steps) truncates episodes
        gym.register(id=FOUR_ROOMS_ID, entry_point="sb3_mo2.fourrooms.env:FourRoomsEnv", kwargs={"max_steps": 1000})
    if FOUR_ROOMS_TRANSFER_ID not in gym.registry:
        gym.register(
            id=FOUR_ROOMS_TRANSFER_ID,
            entry_point="sb3_mo2.fourrooms.env:FourRoomsEnv",
            kwargs={"start": (1, 1, 0), "goal": (11, 11), "max_steps": 200},
        )


def make_env(env_id: str | gym.envs.registration.EnvSpec, **kwargs: Any) -> gym.Env:
    """``gym.make`` with gymnasium-robotics' ids and the transfer envs registered first, and a maze's temporary model
    file removed once loaded.

    :param env_id: an env id, or an ``EnvSpec`` (e.g. a Minari dataset's ``env_spec``, whose kwargs are kept)
    :param kwargs: keyword arguments of ``gym.make`` (over the spec's own)
    """
    ensure_robotics_registered()
    register_envs()
    env = gym.make(env_id, **kwargs)
    remove_maze_xml(env)
    return env


def make_maze_env(env_id: str | gym.envs.registration.EnvSpec, **kwargs: Any) -> gym.Env:
    """:func:`make_env` for the mazes of docs/design.md: an env that takes ``include_cfrc_ext_in_observation`` (the
    AntMaze v5 ant) gets ``False`` unless the caller says otherwise, so that its ``obs["observation"]`` is the 27-dim
    proprioception of the D4RL layout, which the ant walker and ``FlipTermination`` read. Other envs are made as they
    are. (Options do not need it: the ``"ant"`` observation preset slices the 27 dims off either observation.)
    """
    if "include_cfrc_ext_in_observation" not in kwargs:
        try:
            return make_env(env_id, include_cfrc_ext_in_observation=False, **kwargs)
        except TypeError:  # an env without that argument (a point maze, any other env)
            pass
    return make_env(env_id, **kwargs)


#: the per-env model file gymnasium-robotics' ``maze_v4.Maze.make_maze`` writes (``ant_maze<time.time()>.xml``)
_MAZE_XML = re.compile(r"ant_maze\d+(\.\d+)?\.xml")


def remove_maze_xml(env: gym.Env) -> None:
    """Delete the temporary model file gymnasium-robotics wrote for this maze env, once MuJoCo has loaded it.

    Every AntMaze env (v4 maze code, also under the v5 ant) writes its own ``<tmp>/ant_maze<time>.xml`` and never
    deletes it: thousands of files accumulate over tests, collection and transfer runs. Only such per-env files in
    the temporary directory are removed; the shared ``ant_maze.xml`` of the newer maze code is left alone, since
    another process may be about to load it.

    :param env: a maze env (wrapped or not); envs without such a file are left as they are
    """
    path = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if not isinstance(path, str) or os.path.dirname(os.path.abspath(path)) != os.path.abspath(tempfile.gettempdir()):
        return
    if _MAZE_XML.fullmatch(os.path.basename(path)):
        with contextlib.suppress(FileNotFoundError):
            os.remove(path)
