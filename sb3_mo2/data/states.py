"""The paper's two maze states as named observation presets (docs/design.md, "Environments and states").

- ``"point"`` (PointMaze / Maze2D): ``obs["observation"]`` = (x, y, vx, vy), 4 dims.
- ``"ant"`` (AntMaze): ``concat(obs["achieved_goal"], obs["observation"][:27])`` = xy + 27 proprioceptive dims = 29
  (the D4RL layout; AntMaze v5's contact forces, which follow the proprioception, are left out).

Any other dataset or env gets its option state from an :class:`~sb3_mo2.data.observation_spec.ObservationSpec` built
from its observation space; these presets are two such specs with names.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from sb3_mo2.data.observation_spec import ObservationSpec

__all__ = ["STATE_LAYOUTS", "state_from_obs"]

#: the option state dimension of each maze preset
STATE_LAYOUTS: dict[str, int] = {"point": 4, "ant": 29}


def state_from_obs(obs: Mapping[str, Any], layout: str) -> np.ndarray:
    """The option state of a maze observation dict under a preset; single observations and batches ``[..., dim]``.

    :param obs: a dict with ``"observation"`` and ``"achieved_goal"`` entries (``"desired_goal"`` is ignored)
    :param layout: ``"point"`` or ``"ant"`` (any registered observation preset)
    :return: float32 array ``[..., dim]``
    """
    if not isinstance(obs, Mapping) or "observation" not in obs:
        raise TypeError(f"expected a maze observation dict with an 'observation' key, got {type(obs).__name__}")
    return ObservationSpec.preset(layout)(obs)
