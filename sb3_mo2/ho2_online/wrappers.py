"""The option state of an env as its observation, for online HO2 (the paper's "HO2 scratch" baseline).

:class:`OptionStateObservation` replaces an env's observation with the option state that ``OptionEnv`` gives the
MO2 / HO2 / HO2-lim controllers, through an observation spec (:class:`~sb3_mo2.data.observation_spec.ObservationSpec`):
on the transfer mazes the presets ``"point"`` ((x, y, vx, vy)) and ``"ant"`` (xy plus the 27-dim proprioception). The
transfer task's goal is fixed, so dropping it loses nothing the task needs, and HO2 from scratch sees what the
option-based runs see.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mo2.data.observation_spec import ObservationSpec

__all__ = ["OptionStateObservation"]


class OptionStateObservation(gym.ObservationWrapper):
    """An env whose observation is the option state (a float32 Box).

    :param env: the env (e.g. a PointMaze / AntMaze env with dict observations)
    :param observation: the observation spec: a preset name (``"point"``, ``"ant"``), a list of keys, a mapping
        ``{keys: [...], position_dims: [...]}`` or a spec; ``None``: the default spec of the env's observation space
        (a Dict: every key but the goal keys)
    """

    def __init__(self, env: gym.Env, observation: Any = None) -> None:
        super().__init__(env)
        try:
            self.spec_of_state = ObservationSpec.resolve(observation, env.observation_space)
        except ValueError as exc:
            raise ValueError(f"OptionStateObservation: {exc}") from None
        self.observation_space = self.spec_of_state.state_space

    @property
    def layout(self) -> str | None:
        """The observation preset's name (``"point"``, ``"ant"``), ``None`` for other specs."""
        return self.spec_of_state.name

    def observation(self, observation: Any) -> np.ndarray:
        return self.spec_of_state(observation)
