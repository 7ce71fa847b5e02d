"""A replay buffer of primitive transitions that also serves trajectory snippets (length T) for online HO2.

HO2 trains on snippets of consecutive steps of the acting policy's trajectories (Wulfmeier et al. 2021, section 3:
the option posterior pi^H(o_t | h_t) needs the history h_t of states and actions before t). The buffer stores what
SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` stores (observation, next observation, action, reward,
done, time-limit flag), plus per step:

- ``options``: the option that was executing when the action was taken (call-and-return acting);
- ``episode_starts``: whether the step is the first of its episode (set from the previous step's ``done``, and
  for every env at the start of ``learn`` after an env reset, see :meth:`SnippetReplayBuffer.start_new_episodes`).

A snippet starts at any stored step (uniformly over all stored steps of all envs) and runs for T steps of the same
env; the steps from the next episode start on, and those beyond the newest stored step, are masked out
(``mask = False``). The posterior's prior at a step depends only on the steps before it, so the masked tail does not
change anything at the valid steps. Everything is plain numpy state: SB3's ``save_replay_buffer`` /
``load_replay_buffer`` (a pickle) keep it, episode-start flags and options included.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

__all__ = ["SnippetReplayBuffer", "SnippetSamples"]


class SnippetSamples(NamedTuple):
    """A batch of B snippets of T steps (torch tensors on the buffer's device).

    :param observations: ``[B, T, D]`` states s_t
    :param actions: ``[B, T, A]`` the actions taken (as sampled, before the env clipped them)
    :param next_observations: ``[B, T, D]`` the states reached, s_{t+1} (the terminal observation at an episode's end)
    :param rewards: ``[B, T]`` r_t
    :param dones: ``[B, T]`` 1 where the step ended its episode by termination (not by a time limit), else 0
    :param options: ``[B, T]`` (long) the option executing at t
    :param episode_starts: ``[B, T]`` (bool) s_t is the first state of its episode
    :param mask: ``[B, T]`` (bool) the step belongs to the snippet's episode and was stored (a prefix of each row)
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    rewards: th.Tensor
    dones: th.Tensor
    options: th.Tensor
    episode_starts: th.Tensor
    mask: th.Tensor


class SnippetReplayBuffer(ReplayBuffer):
    """SB3's replay buffer with the executing option and an episode-start flag per step, and snippet sampling.

    The algorithm hands over the executing options before each ``add`` (:meth:`set_pending_options`), as
    ``HO2Online`` does before each stored transition; ``sample`` (single transitions, SB3's interface) still works.

    :param buffer_size: capacity in steps (over all envs, as SB3 counts it)
    :param observation_space: a Box of states
    :param action_space: a Box of actions
    :param kwargs: SB3's ``ReplayBuffer`` arguments: ``device``, ``n_envs``, ``handle_timeout_termination`` (a
        time-limit truncation is not a termination, SB3's default, kept); ``optimize_memory_usage`` is not supported
        (the snippets need every next observation) and must be False
    """

    options: np.ndarray
    episode_starts: np.ndarray

    def __init__(self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space, **kwargs: Any) -> None:
        if kwargs.get("optimize_memory_usage"):
            raise ValueError("SnippetReplayBuffer: optimize_memory_usage is not supported (snippets need next observations)")
        if not isinstance(observation_space, spaces.Box) or not isinstance(action_space, spaces.Box):
            raise ValueError(
                "SnippetReplayBuffer needs Box observation and action spaces, got "
                f"{type(observation_space).__name__} and {type(action_space).__name__}"
            )
        super().__init__(buffer_size, observation_space, action_space, **kwargs)
        self.options = np.zeros((self.buffer_size, self.n_envs), dtype=np.int64)
        self.episode_starts = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        self._next_is_start = np.ones(self.n_envs, dtype=bool)
        self._pending_options: np.ndarray | None = None

    def set_pending_options(self, options: np.ndarray) -> None:
        """The options executing at the steps the next :meth:`add` stores, one per env.

        :param options: int [n_envs], in [0, M)
        """
        self._pending_options = np.asarray(options, dtype=np.int64).reshape(self.n_envs).copy()

    def start_new_episodes(self) -> None:
        """Mark the next stored step of every env as an episode start (the env was reset outside an episode end)."""
        self._next_is_start[:] = True

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        pos = self.pos
        if self._pending_options is None:
            raise RuntimeError("SnippetReplayBuffer.add: call set_pending_options first (the options executing at this step)")
        self.options[pos] = self._pending_options
        self.episode_starts[pos] = self._next_is_start
        self._pending_options = None
        super().add(obs, next_obs, action, reward, done, infos)
        # the step after a finished episode (terminated or truncated) is the first of the next one
        self._next_is_start = np.asarray(done, dtype=bool).reshape(self.n_envs).copy()

    def num_stored(self) -> int:
        """Stored steps per env."""
        return self.buffer_size if self.full else self.pos

    def snippet_indices(self, batch_size: int, length: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Draw B snippet starts uniformly over the stored steps: (row indices [B, T], env indices [B], mask [B, T]).

        :param batch_size: B
        :param length: T
        """
        stored = self.num_stored()
        if stored == 0:
            raise ValueError("SnippetReplayBuffer: nothing stored yet")
        if length < 1:
            raise ValueError(f"the snippet length must be >= 1, got {length}")
        # oldest stored row and the chronological offset of each start from it
        oldest = self.pos if self.full else 0
        offsets = np.random.randint(0, stored, size=batch_size)
        env_indices = np.random.randint(0, self.n_envs, size=batch_size)
        steps = np.arange(length)
        chrono = offsets[:, None] + steps[None, :]  # [B, T] chronological positions
        rows = (oldest + chrono) % self.buffer_size
        stored_mask = chrono < stored
        starts = self.episode_starts[rows, env_indices[:, None]]
        starts[:, 0] = False  # a snippet may begin at an episode start; a later start ends it
        mask = stored_mask & (np.cumsum(starts, axis=1) == 0)
        return rows, env_indices, mask

    def sample_snippets(self, batch_size: int, length: int, env: VecNormalize | None = None) -> SnippetSamples:
        """B snippets of T steps (see the module docstring for the mask).

        :param batch_size: B
        :param length: T
        :param env: a VecNormalize env whose statistics normalise observations and rewards (as SB3's ``sample``)
        :return: the snippets, as tensors on the buffer's device
        """
        rows, env_indices, mask = self.snippet_indices(batch_size, length)
        envs = env_indices[:, None]
        obs = self._normalize_obs(self.observations[rows, envs], env)
        next_obs = self._normalize_obs(self.next_observations[rows, envs], env)
        rewards = self._normalize_reward(self.rewards[rows, envs], env)
        dones = self.dones[rows, envs] * (1 - self.timeouts[rows, envs])
        as_float = lambda array: th.as_tensor(np.asarray(array, dtype=np.float32), device=self.device)  # noqa: E731
        return SnippetSamples(
            observations=as_float(obs),
            actions=as_float(self.actions[rows, envs]),
            next_observations=as_float(next_obs),
            rewards=as_float(rewards),
            dones=as_float(dones),
            options=th.as_tensor(self.options[rows, envs], device=self.device),
            episode_starts=th.as_tensor(self.episode_starts[rows, envs], device=self.device),
            mask=th.as_tensor(mask, device=self.device),
        )
