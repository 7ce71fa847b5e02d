"""The option state (docs/design.md, "Environments and states"): what the option networks see, never the goal.

- ``"point"`` (PointMaze / Maze2D): ``obs["observation"]`` = (x, y, vx, vy), 4 dims.
- ``"ant"`` (AntMaze): ``concat(obs["achieved_goal"], obs["observation"])`` = xy + 27 proprioceptive dims = 29 (D4RL layout).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

STATE_LAYOUTS: dict[str, int] = {"point": 4, "ant": 29}


def layout_for_env_id(env_id: str) -> str:
    """The state layout of a maze env id (``"PointMaze_Large-v3"`` -> ``"point"``, ``"AntMaze_..."`` -> ``"ant"``).

    :param env_id: a gymnasium-robotics maze id, a transfer id ``sb3_mo2/...``, or a D4RL/Minari env name
    """
    name = env_id.lower()
    if "ant" in name:
        return "ant"
    if "point" in name or "maze2d" in name:
        return "point"
    raise ValueError(f"cannot tell the state layout of env {env_id!r}: expected a PointMaze or AntMaze id")


def state_from_obs(obs: Mapping[str, Any], layout: str) -> np.ndarray:
    """The option state from a maze observation dict; works on single observations and on batches ``[..., dim]``.

    :param obs: a dict with ``"observation"`` and ``"achieved_goal"`` entries (``"desired_goal"`` is ignored)
    :param layout: ``"point"`` or ``"ant"``
    :return: float32 array ``[..., STATE_LAYOUTS[layout]]``
    """
    if not isinstance(obs, Mapping) or "observation" not in obs:
        raise TypeError(f"expected a maze observation dict with an 'observation' key, got {type(obs).__name__}")
    if layout == "point":
        state = np.asarray(obs["observation"], dtype=np.float32)
    elif layout == "ant":
        state = np.concatenate(
            [np.asarray(obs["achieved_goal"], dtype=np.float32), np.asarray(obs["observation"], dtype=np.float32)], axis=-1
        )
    else:
        raise ValueError(f"unknown state layout {layout!r}; known: {sorted(STATE_LAYOUTS)}")
    expected = STATE_LAYOUTS[layout]
    if state.shape[-1] != expected:
        hint = " (AntMaze v5 needs include_cfrc_ext_in_observation=False)" if layout == "ant" else ""
        raise ValueError(f"a {layout!r} state has {expected} dims, this observation gives {state.shape[-1]}{hint}")
    return state
