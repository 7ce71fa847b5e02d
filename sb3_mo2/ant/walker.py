"""The trained ant walker at inference: (ant proprioception, commanded world direction) -> action.

Loads the small weights file written by ``python -m sb3_mo2.ant.train_walker --export`` (the SAC actor's state dict
plus metadata); needs only torch and numpy.

Example::

    walker = AntWalker.load()                        # the newest file in sb3_mo2/ant/weights/
    action = walker.act(obs["observation"], direction=goal_xy - obs["achieved_goal"])
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_mo2.ant.frames import PROPRIO_DIM, WALKER_OBS_DIM, heading_frame_observation

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
_FORMAT = "sb3_mo2.ant_walker"
_OBS_LAYOUT = "heading_frame_v1"
# SB3's SAC actor clamps log std to this range (stable_baselines3.sac.policies.LOG_STD_MIN / MAX)
_LOG_STD_MIN, _LOG_STD_MAX = -20.0, 2.0
_ACTIVATIONS: dict[str, type[nn.Module]] = {"ReLU": nn.ReLU, "Tanh": nn.Tanh, "ELU": nn.ELU, "LeakyReLU": nn.LeakyReLU}
_NP_ACTIVATIONS: dict[str, Any] = {
    "ReLU": lambda x: np.maximum(x, 0.0),
    "Tanh": np.tanh,
    "ELU": lambda x: np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0))),
    "LeakyReLU": lambda x: np.where(x > 0.0, x, 0.01 * x),  # nn.LeakyReLU's default negative slope
}


def default_weights_path() -> Path:
    """The packaged weights file with the most training steps (``sb3_mo2/ant/weights/walker_step{N}.pt``)."""
    found = []
    for p in WEIGHTS_DIR.glob("walker_step*.pt"):
        m = re.fullmatch(r"walker_step(\d+)\.pt", p.name)
        if m:
            found.append((int(m.group(1)), p))
    if not found:
        raise FileNotFoundError(
            f"no walker weights in {WEIGHTS_DIR}; train and export one with "
            "`python -m sb3_mo2.ant.train_walker --config zoo_configs/ant_walker.yml --run-dir ant_walker_run` "
            "then `python -m sb3_mo2.ant.train_walker --run-dir ant_walker_run --export`"
        )
    return max(found)[1]


def check_action_scale(action_scale: float) -> float:
    """Validate a gait scale (see :meth:`AntWalker.act_from_observation`): a float in (0, 1]."""
    if not 0.0 < action_scale <= 1.0:
        raise ValueError(f"action_scale must be in (0, 1], got {action_scale}")
    return float(action_scale)


class _Actor(nn.Module):
    """SB3's SAC actor layout: ``latent_pi`` MLP, then ``mu`` and ``log_std`` heads; actions are ``tanh(mu)``."""

    def __init__(self, obs_dim: int, action_dim: int, net_arch: list[int], activation: type[nn.Module]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        last = obs_dim
        for width in net_arch:
            layers += [nn.Linear(last, width), activation()]
            last = width
        self.latent_pi = nn.Sequential(*layers)
        self.mu = nn.Linear(last, action_dim)
        self.log_std = nn.Linear(last, action_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        latent = self.latent_pi(obs)
        return self.mu(latent), self.log_std(latent).clamp(_LOG_STD_MIN, _LOG_STD_MAX)


class AntWalker:
    """A goal-direction-conditioned ant walking policy.

    :param weights: a weights dict as written by ``train_walker --export`` (see :meth:`load` for files)
    """

    def __init__(self, weights: dict[str, Any]) -> None:
        if weights.get("format") != _FORMAT:
            raise ValueError(f"not an ant walker weights file (format {weights.get('format')!r}, expected {_FORMAT!r})")
        if weights.get("obs_layout") != _OBS_LAYOUT:
            raise ValueError(f"unsupported walker observation layout {weights.get('obs_layout')!r} (expected {_OBS_LAYOUT!r})")
        if int(weights["obs_dim"]) != WALKER_OBS_DIM:
            raise ValueError(f"walker obs_dim {weights['obs_dim']} != {WALKER_OBS_DIM}")
        activation = weights.get("activation", "ReLU")
        if activation not in _ACTIVATIONS:
            raise ValueError(f"unsupported activation {activation!r}; known: {sorted(_ACTIVATIONS)}")
        self.num_timesteps = int(weights.get("num_timesteps", -1))
        self.final = bool(weights.get("final", False))
        self.env_config: dict[str, Any] = dict(weights.get("env_config", {}))
        self.action_dim = int(weights["action_dim"])
        self.action_low = np.asarray(weights["action_low"], dtype=np.float64)
        self.action_high = np.asarray(weights["action_high"], dtype=np.float64)
        self.actor = _Actor(WALKER_OBS_DIM, self.action_dim, [int(w) for w in weights["net_arch"]], _ACTIVATIONS[activation])
        self.actor.load_state_dict(weights["state_dict"])
        self.actor.eval()
        self.actor.requires_grad_(False)
        # A numpy copy for one observation at a time (the collector's and controller's case), where torch's
        # per-call overhead costs more than the arithmetic; batches go through torch.
        self._np_activation = _NP_ACTIVATIONS[activation]
        self._np_latent = [
            (m.weight.numpy().copy(), m.bias.numpy().copy()) for m in self.actor.latent_pi if isinstance(m, nn.Linear)
        ]
        self._np_mu = (self.actor.mu.weight.numpy().copy(), self.actor.mu.bias.numpy().copy())
        self._np_log_std = (self.actor.log_std.weight.numpy().copy(), self.actor.log_std.bias.numpy().copy())

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> AntWalker:
        """Load a weights file (default: :func:`default_weights_path`).

        :param path: a ``.pt`` file written by ``train_walker --export``
        """
        path = Path(path) if path is not None else default_weights_path()
        return cls(torch.load(path, map_location="cpu", weights_only=True))

    def observation(self, proprio: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """The policy input for ant proprioception [..., 27] and world-frame directions [..., 2]."""
        return heading_frame_observation(proprio, direction)

    def act_from_observation(
        self,
        walker_obs: np.ndarray,
        deterministic: bool = True,
        rng: np.random.Generator | None = None,
        action_scale: float = 1.0,
    ) -> np.ndarray:
        """Action(s) for walker observations [..., 29] (see :meth:`observation`).

        :param walker_obs: heading-frame observations
        :param deterministic: tanh of the Gaussian mean (SB3's deterministic action); else a squashed Gaussian sample
        :param rng: generator for the stochastic sample
        :param action_scale: gait scale in (0, 1]: the actions are shrunk to ``mid + action_scale * (a - mid)`` of the
            action range (1.0: the trained policy's own actions; see :class:`~sb3_mo2.ant.controller.AntWaypointController`)
        :return: float64 actions [..., action_dim] within the action bounds
        """
        check_action_scale(action_scale)
        obs = np.asarray(walker_obs, dtype=np.float32)
        if obs.shape[-1] != WALKER_OBS_DIM:
            raise ValueError(f"walker observations need {WALKER_OBS_DIM} dims in the last axis, got {obs.shape}")
        if obs.ndim == 1:
            mean, log_std = self._forward_np(obs)
        else:
            with torch.inference_mode():
                mean_t, log_std_t = self.actor(torch.from_numpy(obs))
            mean, log_std = mean_t.numpy(), log_std_t.numpy()
        pre = mean.astype(np.float64)
        if not deterministic:
            rng = rng if rng is not None else np.random.default_rng()
            pre = pre + np.exp(log_std.astype(np.float64)) * rng.standard_normal(pre.shape)
        squashed = np.tanh(pre)
        # SB3 rescales the tanh output from [-1, 1] to the action space bounds
        action = self.action_low + 0.5 * (squashed + 1.0) * (self.action_high - self.action_low)
        if action_scale != 1.0:
            mid = 0.5 * (self.action_low + self.action_high)
            action = mid + action_scale * (action - mid)
        return action

    def _forward_np(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = obs
        for weight, bias in self._np_latent:
            h = self._np_activation(np.dot(weight, h) + bias)
        mean = np.dot(self._np_mu[0], h) + self._np_mu[1]
        log_std = np.clip(np.dot(self._np_log_std[0], h) + self._np_log_std[1], _LOG_STD_MIN, _LOG_STD_MAX)
        return mean, log_std

    def act(
        self,
        proprio: np.ndarray,
        direction: np.ndarray,
        deterministic: bool = True,
        rng: np.random.Generator | None = None,
        action_scale: float = 1.0,
    ) -> np.ndarray:
        """Action(s) that walk along ``direction``.

        :param proprio: the ant's proprioceptive observation (AntMaze ``obs["observation"]``), [27] or [N, 27]
        :param direction: walking direction in world xy (any non-zero length), [2] or [N, 2]
        :param deterministic: see :meth:`act_from_observation`
        :param rng: generator for the stochastic sample
        :param action_scale: gait scale, see :meth:`act_from_observation`
        :return: actions [8] or [N, 8]
        """
        proprio = np.asarray(proprio)
        if proprio.shape[-1] != PROPRIO_DIM:
            raise ValueError(f"proprio must be the ant's {PROPRIO_DIM}-dim obs['observation'], got shape {proprio.shape}")
        walker_obs = self.observation(proprio, direction)
        return self.act_from_observation(walker_obs, deterministic=deterministic, rng=rng, action_scale=action_scale)

    def __repr__(self) -> str:
        return f"AntWalker(num_timesteps={self.num_timesteps}, final={self.final})"


__all__ = ["WEIGHTS_DIR", "AntWalker", "check_action_scale", "default_weights_path"]
