"""End AntMaze episodes when the ant flips over: a flipped ant almost never gets up, so its value is about 0.

gymnasium-robotics' AntMaze never terminates on a fall: a flipped ant (torso up axis pointing down) keeps its
episode until the time limit, although it almost never gets up again. Measured with the packaged learnt ant options
run alone for 3000 steps (``benchmarks/ant_option_flips.py``, ``benchmarks/results/ant_option_flips.json``): 3 of
88 flipped ants showed an upright torso at some later step, in ~186k steps after the flips. The project's dataset
collector already truncates its episodes at the first flip, so the data never holds a flipped state. At transfer
the ant flips in two thirds of 1000-step random-controller episodes over the learnt options and in every 5000-step
one (docs/metrics.md, ``exploration_flip_fraction``), so most of a 5000-step training episode is spent on its back,
and the controller learns nothing from that time.

:class:`FlipTermination` ends the episode with ``terminated=True`` (and ``info["flipped"] = True``) at the first
flipped observation, so a critic bootstraps nothing from it: it treats the flipped state as absorbing with zero
reward, which it is up to those rare recoveries. Success is unaffected unless a recovered ant would have gone on to
reach the goal. It is an addition to the paper's task; use it for training envs
(``benchmarks/transfer_experiment.py --flip-termination``), and report it with the results.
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
