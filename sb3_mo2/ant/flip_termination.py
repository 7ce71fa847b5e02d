"""End AntMaze episodes when the ant flips over: a flipped ant cannot reach the goal, so its value is exactly 0.

gymnasium-robotics' AntMaze never terminates on a fall: a flipped ant (torso up axis pointing down) keeps its
episode until the time limit, although it cannot get up again (measured: 0 recoveries in 4 episodes of 6000 steps
with the packaged learnt options, benchmarks/RESULTS.md, "The ant flips"). The project's dataset collector already
truncates its episodes at the first flip, so the data never holds a flipped state. At transfer the ant flips about
once every 1000 steps under a random controller over the learnt options, so most of a 5000-step training episode is
spent on its back, and the controller learns nothing from it.

:class:`FlipTermination` ends the episode with ``terminated=True`` (and ``info["flipped"] = True``) at the first
flipped observation. Because the flipped state is absorbing with zero reward, termination is the exact MDP value
(``V = 0``), not an approximation: what changes is that the time after the flip is no longer spent. Success is
unaffected (the goal is reached, or not, before the flip). It is an addition to the paper's task; use it for
training envs (``benchmarks/transfer_experiment.py --flip-termination``), and report it with the results.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from sb3_mo2.ant.frames import PROPRIO_DIM, is_flipped

__all__ = ["FlipTermination"]


class FlipTermination(gym.Wrapper):
    """Terminate an AntMaze episode at the first step whose observation shows the ant flipped (:func:`is_flipped`).

    :param env: an AntMaze env with dict observations whose ``"observation"`` is the 27-dim ant proprioception
        (``sb3_mo2/AntMazeTransfer-v0``, ``AntMaze_*-v5`` made with ``include_cfrc_ext_in_observation=False``)
    :raises ValueError: when the env's observations are not of that form (e.g. a point maze)
    """

    def __init__(self, env: gym.Env) -> None:
        space = env.observation_space
        inner = space.spaces.get("observation") if isinstance(space, gym.spaces.Dict) else None
        if not isinstance(inner, gym.spaces.Box) or inner.shape != (PROPRIO_DIM,):
            raise ValueError(
                "FlipTermination needs an AntMaze env whose observation dict holds the 27-dim ant proprioception under "
                f"'observation' (include_cfrc_ext_in_observation=False); got observation space {space}"
            )
        super().__init__(env)
        self.flips = 0  # episodes ended by a flip (a diagnostic)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env; ``terminated`` is also True, with ``info["flipped"]``, when the ant lies flipped afterwards."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if not terminated and is_flipped(np.asarray(obs["observation"])):
            terminated = True
            info = {**info, "flipped": True}
            self.flips += 1
        return obs, reward, terminated, truncated, info
