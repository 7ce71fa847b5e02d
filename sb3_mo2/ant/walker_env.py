"""The directional walking task the ant walker is trained on.

The ant is the one in gymnasium-robotics ``AntMaze_*-v5``: gymnasium's MuJoCo ``ant.xml`` (RK4, timestep 0.01,
8 motors with gear 150 and ctrlrange [-1, 1]), simulated by ``gymnasium.envs.mujoco.ant_v5.AntEnv`` with
``frame_skip=5`` (dt = 0.05 s) and ``include_cfrc_ext_in_observation=False``. AntMaze only adds wall boxes and a
visual target site to that model; here the floor is open (a MuJoCo plane collides everywhere, whatever its drawn
size), so the ant can walk in any direction for a whole episode.

Task: a commanded unit direction d in the world xy plane, resampled uniformly on the circle at reset and every
``direction_resample_steps`` steps. Per step

    reward = (xy_{t+1} - xy_t) / dt . d  +  healthy_reward  -  ctrl_cost_weight * |a|^2

where xy is the torso position (AntMaze's ``achieved_goal``). The first term is the velocity along the commanded
direction; the other two are gymnasium Ant's own shaping terms (same default weights as ``Ant-v5``). The episode
terminates when the ant falls: torso z outside ``healthy_z_range`` (Ant-v5's check) or the torso tilted past the
horizontal (body z axis pointing down, ``up_z < min_up_z``), which Ant-v5's height check misses because a flipped
ant's torso still rests above z = 0.2 and in a maze it can never get up again.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.ant_v5 import AntEnv

from sb3_mo2.ant.frames import PROPRIO_DIM, WALKER_OBS_DIM, heading_frame_observation, up_z_from_quat


def ant_xml_path() -> str:
    """Path of gymnasium's ``ant.xml``, the model gymnasium-robotics AntMaze v5 builds its maze around."""
    return os.path.join(os.path.dirname(sys.modules[AntEnv.__module__].__file__), "assets", "ant.xml")


class AntDirectionEnv(gym.Env):
    """Walk along a commanded xy direction (see the module docstring for the reward and termination).

    Observation (float32, 29): :func:`sb3_mo2.ant.frames.heading_frame_observation` of the ant's 27-dim
    proprioception and the commanded direction. ``info`` carries ``velocity_along_direction``, ``xy_velocity``,
    ``direction`` (world frame, the one the reward of this step used), ``xy`` and ``fell``.

    :param direction_resample_steps: steps between new random directions
    :param max_episode_steps: steps before truncation
    :param healthy_reward: reward per step while the ant has not fallen
    :param ctrl_cost_weight: weight of the squared-action cost
    :param healthy_z_range: the torso height range outside which the ant has fallen (Ant-v5's default)
    :param min_up_z: the ant has fallen when its torso's up axis has a world z component below this
    :param reset_noise_scale: Ant-v5's uniform/Gaussian reset noise on joint positions and velocities
    :param render_mode: passed to the MuJoCo env
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 20}

    def __init__(
        self,
        direction_resample_steps: int = 100,
        max_episode_steps: int = 1000,
        healthy_reward: float = 1.0,
        ctrl_cost_weight: float = 0.5,
        healthy_z_range: tuple[float, float] = (0.2, 1.0),
        min_up_z: float = 0.0,
        reset_noise_scale: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        if direction_resample_steps < 1 or max_episode_steps < 1:
            raise ValueError("direction_resample_steps and max_episode_steps must be >= 1")
        self.direction_resample_steps = int(direction_resample_steps)
        self.max_episode_steps = int(max_episode_steps)
        self.healthy_reward = float(healthy_reward)
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self.healthy_z_range = (float(healthy_z_range[0]), float(healthy_z_range[1]))
        self.min_up_z = float(min_up_z)
        self.render_mode = render_mode
        # The same construction as gymnasium_robotics.envs.maze.ant_maze_v5.AntMazeEnv, minus the walls.
        self.ant = AntEnv(
            xml_file=ant_xml_path(),
            exclude_current_positions_from_observation=False,
            include_cfrc_ext_in_observation=False,
            reset_noise_scale=reset_noise_scale,
            terminate_when_unhealthy=False,
            render_mode=render_mode,
        )
        self.dt = float(self.ant.dt)
        self.action_space = self.ant.action_space
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(WALKER_OBS_DIM,), dtype=np.float32)
        self._direction = np.array([1.0, 0.0])
        self._steps = 0

    @property
    def direction(self) -> np.ndarray:
        """The current commanded direction (world frame unit xy vector)."""
        return self._direction.copy()

    def set_direction(self, direction: np.ndarray) -> None:
        """Command a direction (normalised); it holds until the next resample."""
        direction = np.asarray(direction, dtype=np.float64).reshape(2)
        norm = np.linalg.norm(direction)
        if norm < 1e-8:
            raise ValueError("direction must be a non-zero xy vector")
        self._direction = direction / norm

    def _sample_direction(self) -> None:
        angle = self.np_random.uniform(-np.pi, np.pi)
        self._direction = np.array([np.cos(angle), np.sin(angle)])

    def _obs(self) -> np.ndarray:
        return heading_frame_observation(self.proprio(), self._direction)

    def proprio(self) -> np.ndarray:
        """The ant's 27-dim proprioceptive observation, as AntMaze's ``obs["observation"]``."""
        return np.concatenate([self.ant.data.qpos[2:], self.ant.data.qvel]).astype(np.float64)

    def xy(self) -> np.ndarray:
        """Torso xy position (AntMaze's ``achieved_goal``)."""
        return self.ant.data.qpos[:2].copy()

    def has_fallen(self) -> bool:
        """Whether the ant is outside the healthy height range or tilted past the horizontal."""
        z = float(self.ant.data.qpos[2])
        up_z = float(up_z_from_quat(self.ant.data.qpos[3:7]))
        low, high = self.healthy_z_range
        return not (low <= z <= high) or up_z < self.min_up_z

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        # derive the ant's reset-noise rng from ours, so one seed fixes the whole episode
        ant_seed = int(self.np_random.integers(2**31 - 1)) if seed is not None else None
        self.ant.reset(seed=ant_seed)
        self._steps = 0
        if options is not None and "direction" in options:
            self.set_direction(options["direction"])
        else:
            self._sample_direction()
        return self._obs(), {"direction": self.direction, "xy": self.xy()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = np.asarray(action, dtype=np.float64)
        xy_before = self.xy()
        self.ant.step(action)
        xy_after = self.xy()
        xy_velocity = (xy_after - xy_before) / self.dt
        direction = self._direction.copy()
        velocity_along = float(xy_velocity @ direction)
        fell = self.has_fallen()
        ctrl_cost = self.ctrl_cost_weight * float(np.sum(np.square(action)))
        reward = velocity_along + (0.0 if fell else self.healthy_reward) - ctrl_cost
        self._steps += 1
        truncated = self._steps >= self.max_episode_steps
        if self._steps % self.direction_resample_steps == 0:
            self._sample_direction()
        info = {
            "velocity_along_direction": velocity_along,
            "xy_velocity": xy_velocity,
            "direction": direction,
            "xy": xy_after,
            "ctrl_cost": ctrl_cost,
            "fell": fell,
        }
        return self._obs(), reward, fell, truncated and not fell, info

    def render(self) -> Any:
        return self.ant.render()

    def close(self) -> None:
        self.ant.close()


__all__ = ["PROPRIO_DIM", "WALKER_OBS_DIM", "AntDirectionEnv", "ant_xml_path"]
