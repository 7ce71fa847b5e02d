"""Replay buffers that store per-sample discounts (semi-MDP) or per-timestep option transitions (MDP).

``value_learning="smdp"``: one row per option execution (s_t, o_t, G_t, s_{t+k}) with discount gamma^k read from
``OptionEnv``'s ``info["discount"]`` (``gamma`` when the info has none, so plain environments work too).

``value_learning="mdp"``: one row per primitive timestep (s_t, o_t, r_t, s_{t+1}) of each option execution,
read from ``info["primitive_transitions"]``, with discount gamma and the termination probability
beta(s_{t+1}, o_t) needed by the intra-option target
r_t + gamma [(1 - beta) Q(s_{t+1}, o_t) + beta V(s_{t+1})] (paper appendix B.2, "MDP learning").

Samples carry ``discounts`` (like SB3's n-step buffer) and ``betas``; ``betas = 1`` turns the intra-option
target into the plain TD(0) target r + discount V(s').

With ``action_masks=True`` the buffers also store which actions (options) were available at s and at s'
(``action_masks`` / ``next_action_masks``, bool [n_actions]): ``MPO`` masks its E-step at s and its bootstrap
value at s' with them. The masks of an ``"smdp"`` row are handed over with :meth:`OptionReplayBuffer.set_action_masks`
before each ``add``; ``"mdp"`` rows take them from ``info["primitive_transitions"]["action_masks"]``.

``n_steps=n > 1`` (``"smdp"`` only; the earlier keyword ``n_step`` still works and warns) samples n-step targets
over option executions: a row sampled at decision t
carries the reward G_t + d_t G_{t+1} + ... + (d_t ... d_{t+m-2}) G_{t+m-1}, the bootstrap discount d_t ... d_{t+m-1}
(d = gamma^k of each execution) and the next observation (and mask) of decision t+m-1, where m <= n stops at the
first episode end (termination or time-limit truncation) and at the newest stored decision. As in SB3's
``NStepReplayBuffer`` and acme's n-step adders, the later decisions are the behaviour policy's (no off-policy
correction). SB3's buffer is not used because it discounts by a constant gamma^n and knows nothing of the
per-row discounts gamma^k or of the masks at s'.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize

from sb3_mo2.common.checks import check_int
from sb3_mo2.common.defaults import DEFAULT_GAMMA
from sb3_mo2.common.off_policy import RenamedAttribute

VALUE_LEARNING_MODES = ("smdp", "mdp")


class OptionReplayBufferSamples(NamedTuple):
    """``ReplayBufferSamples`` plus ``betas`` (the field order of SB3's first six fields is kept)."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor
    betas: th.Tensor
    action_masks: th.Tensor | None = None  #: bool [B, n_actions] at s, or None without masks
    next_action_masks: th.Tensor | None = None  #: bool [B, n_actions] at s', or None without masks


class OptionDictReplayBufferSamples(NamedTuple):
    """``DictReplayBufferSamples`` plus ``betas`` and the optional action masks."""

    observations: TensorDict
    actions: th.Tensor
    next_observations: TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor
    betas: th.Tensor
    action_masks: th.Tensor | None = None
    next_action_masks: th.Tensor | None = None


def _check_n_steps(n_steps: int, value_learning: str, n_step: int | None) -> int:
    if n_step is not None:  # the earlier keyword
        check_int("n_step", n_step, minimum=1)
        warnings.warn("n_step is deprecated, use n_steps (Stable-Baselines3's name)", FutureWarning, stacklevel=3)
        n_steps = n_step
    n_steps = int(check_int("n_steps", n_steps, minimum=1))  # type: ignore[arg-type]
    if n_steps > 1 and value_learning != "smdp":
        raise ValueError(
            f"n_steps={n_steps} needs value_learning='smdp': the MDP mode's intra-option target bootstraps through the "
            "executing option's termination at every primitive step, which an uncorrected n-step return would skip"
        )
    return n_steps


def n_step_rows(
    batch_inds: np.ndarray,
    env_indices: np.ndarray,
    rewards: np.ndarray,
    discounts: np.ndarray,
    dones: np.ndarray,
    newest: int,
    n_steps: int,
    reward_fn: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The n-step return of each sampled row, its bootstrap discount and the row whose next observation it uses.

    Rows are consecutive decisions of one env column of a circular buffer; the walk from a sampled row stops at the
    first row with ``dones`` set (a termination or a truncation: the next row starts a new episode) and at the
    newest row ``newest`` (the row after it is older data, or empty).

    :param batch_inds: sampled row indices, [B]
    :param env_indices: sampled env columns, [B]
    :param rewards: per-row rewards (option returns G), [buffer_size, n_envs], as stored
    :param discounts: per-row discounts gamma^k, [buffer_size, n_envs]
    :param dones: per-row episode ends (terminated or truncated), [buffer_size, n_envs]
    :param newest: index of the newest stored row
    :param n_steps: most rows per return
    :param reward_fn: applied to the gathered rewards [B, n] (e.g. VecNormalize's reward normalisation)
    :return: returns [B], bootstrap discounts [B] and the index of the last row used [B]
    """
    buffer_size = rewards.shape[0]
    steps = np.arange(n_steps)
    rows = (batch_inds[:, None] + steps[None, :]) % buffer_size  # [B, n]
    columns = env_indices[:, None]
    stop = dones[rows, columns].astype(bool) | (rows == newest)
    stop[:, -1] = True
    last = stop.argmax(axis=1)  # the first stop
    used = steps[None, :] <= last[:, None]
    row_discounts = np.where(used, discounts[rows, columns], 1.0).astype(np.float64)
    cumulative = np.cumprod(row_discounts, axis=1)
    before = np.concatenate([np.ones((len(rows), 1)), cumulative[:, :-1]], axis=1)
    step_rewards = rewards[rows, columns] if reward_fn is None else reward_fn(rewards[rows, columns])
    returns = (np.where(used, step_rewards, 0.0) * before).sum(axis=1)
    chosen = np.arange(len(rows))
    return returns.astype(np.float32), cumulative[chosen, last].astype(np.float32), rows[chosen, last]


def _info_discounts(infos: list[dict[str, Any]], gamma: float) -> np.ndarray:
    return np.array([info.get("discount", gamma) for info in infos], dtype=np.float32)


class _OptionBufferMixin:
    """What the two option replay buffers share, mixed in before SB3's ``ReplayBuffer`` / ``DictReplayBuffer``: the
    constructor (see :class:`OptionReplayBuffer` for its parameters), the per-row discounts, the optional action-mask
    arrays, ``add`` and the n-step sampling."""

    buffer_size: int
    n_envs: int
    device: th.device
    pos: int
    rewards: np.ndarray
    dones: np.ndarray
    action_masks: np.ndarray | None
    next_action_masks: np.ndarray | None
    _normalize_reward: Callable[..., np.ndarray]
    n_step = RenamedAttribute("n_steps")

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        gamma: float = DEFAULT_GAMMA,
        value_learning: str = "smdp",
        action_masks: bool = False,
        n_steps: int = 1,
        n_step: int | None = None,
    ) -> None:
        self.value_learning = self._check_mode(value_learning)
        if optimize_memory_usage:
            raise ValueError(f"{type(self).__name__} does not support optimize_memory_usage=True")
        self.n_steps = _check_n_steps(n_steps, self.value_learning, n_step)
        self.gamma = float(gamma)
        self.num_source_envs = n_envs
        # In "mdp" mode each option step adds a variable number of rows per env, so rows are stored flat.
        super().__init__(  # type: ignore[call-arg]
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=1 if self.value_learning == "mdp" else n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.discounts = np.full((self.buffer_size, self.n_envs), self.gamma, dtype=np.float32)
        self.betas = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)
        self._init_masks(action_space, action_masks)

    @staticmethod
    def _check_mode(value_learning: str) -> str:
        if value_learning not in VALUE_LEARNING_MODES:
            raise ValueError(f"value_learning must be one of {VALUE_LEARNING_MODES}, got {value_learning!r}")
        return value_learning

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a buffer pickled (save_replay_buffer) before n_steps had SB3's name, or a dict buffer from before it kept betas
        if "n_step" in state:
            state["n_steps"] = state.pop("n_step")
        if "betas" not in state:
            state["betas"] = np.ones_like(state["discounts"])
        self.__dict__.update(state)

    def add(
        self,
        obs: Any,
        next_obs: Any,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one (vectorised) env step: one row per env (``"smdp"``) or one row per primitive step (``"mdp"``).

        :param obs: the observations (an array, or a dict of arrays for the dict buffer)
        :param next_obs: the next observations (the terminal ones at episode ends)
        :param action: the actions (options)
        :param reward: the rewards (option returns G)
        :param done: the episode ends (terminated or truncated)
        :param infos: the step's infos (``discount``, ``primitive_transitions``, ``TimeLimit.truncated``)
        """
        if self.value_learning == "mdp":
            self._add_primitive(action, done, infos)
            return
        pos = self.pos
        super().add(obs, next_obs, action, reward, done, infos)  # type: ignore[misc]
        self.discounts[pos] = _info_discounts(infos, self.gamma)
        self.betas[pos] = 1.0
        self._store_pending_masks(pos)

    def _add_primitive(self, action: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        raise NotImplementedError

    def _init_masks(self, action_space: spaces.Space, enabled: bool) -> None:
        self.use_action_masks = bool(enabled)
        self._pending_masks: tuple[np.ndarray, np.ndarray] | None = None
        if not self.use_action_masks:
            self.action_masks = self.next_action_masks = None
            return
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"action masks need a Discrete action space, got {action_space}")
        self.num_actions = int(action_space.n)
        self.action_masks = np.ones((self.buffer_size, self.n_envs, self.num_actions), dtype=bool)
        self.next_action_masks = np.ones((self.buffer_size, self.n_envs, self.num_actions), dtype=bool)

    def set_action_masks(self, action_masks: np.ndarray, next_action_masks: np.ndarray) -> None:
        """The masks of the next ``add``: the actions available at s and at s', each bool [n_envs, n_actions].

        :param action_masks: availability at the observations of the transitions
        :param next_action_masks: availability at the next observations (the terminal ones at episode ends)
        """
        self._pending_masks = (np.asarray(action_masks, dtype=bool), np.asarray(next_action_masks, dtype=bool))

    def _store_pending_masks(self, pos: int) -> None:
        if not self.use_action_masks:
            return
        if self._pending_masks is None:
            raise RuntimeError("this replay buffer stores action masks: call set_action_masks() before each add()")
        assert self.action_masks is not None and self.next_action_masks is not None
        masks, next_masks = self._pending_masks
        self.action_masks[pos] = masks.reshape(self.n_envs, self.num_actions)
        self.next_action_masks[pos] = next_masks.reshape(self.n_envs, self.num_actions)
        self._pending_masks = None

    def _sampled_masks(
        self, batch_inds: np.ndarray, env_indices: np.ndarray, last_inds: np.ndarray
    ) -> tuple[th.Tensor | None, th.Tensor | None]:
        """The masks at s (rows ``batch_inds``) and at s' (the next-state masks of rows ``last_inds``), as tensors."""
        if not self.use_action_masks:
            return None, None
        assert self.action_masks is not None and self.next_action_masks is not None
        return (
            th.as_tensor(self.action_masks[batch_inds, env_indices], device=self.device),
            th.as_tensor(self.next_action_masks[last_inds, env_indices], device=self.device),
        )

    def _sampled_returns(
        self, batch_inds: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rewards [B, 1], bootstrap discounts [B, 1] and the row whose next state each sample bootstraps from [B]:
        the stored row itself (``n_steps=1``) or the n-step walk of :func:`n_step_rows`."""
        if self.n_steps == 1:
            rewards = self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)
            return rewards, self.discounts[batch_inds, env_indices].reshape(-1, 1), batch_inds
        returns, discounts, last = n_step_rows(
            batch_inds,
            env_indices,
            self.rewards,
            self.discounts,
            self.dones,
            (self.pos - 1) % self.buffer_size,
            self.n_steps,
            reward_fn=lambda rewards: self._normalize_reward(rewards, env),
        )
        return returns.reshape(-1, 1), discounts.reshape(-1, 1), last


class OptionReplayBuffer(_OptionBufferMixin, ReplayBuffer):
    """Replay buffer for Box observations with per-sample discounts and termination probabilities.

    :param buffer_size: max number of stored transitions (primitive transitions in ``"mdp"`` mode)
    :param observation_space: observation space
    :param action_space: action space
    :param device: PyTorch device
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: not supported (must be False)
    :param handle_timeout_termination: bootstrap through time-limit truncations
    :param gamma: per-step discount; used when an info has no ``"discount"`` and for primitive transitions
    :param value_learning: ``"smdp"`` (one row per option step) or ``"mdp"`` (one row per primitive step)
    :param action_masks: also store the actions available at s and s' (see the module docstring)
    :param n_steps: decisions per sampled return (``"smdp"`` only; 1: one-step TD, see the module docstring)
    :param n_step: deprecated name of ``n_steps``; warns
    """

    def _add_primitive(self, action: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        self._pending_masks = None  # per-timestep rows take their masks from the recorded transitions
        action = np.asarray(action).reshape((self.num_source_envs, self.action_dim))
        for env_idx, info in enumerate(infos):
            transitions = info.get("primitive_transitions")
            if transitions is None:
                raise KeyError(
                    "value_learning='mdp' needs info['primitive_transitions'] from OptionEnv(record_transitions=True)"
                )
            states = transitions["states"]
            k = len(transitions["rewards"])
            if states.shape[1:] != self.obs_shape:
                raise ValueError(
                    f"primitive_transitions states have shape {states.shape[1:]} but the observations have shape "
                    f"{self.obs_shape}: MDP value learning needs the agent to observe OptionEnv's option states unchanged"
                )
            rows = (self.pos + np.arange(k)) % self.buffer_size
            self.observations[rows, 0] = states[:-1]
            self.next_observations[rows, 0] = states[1:]
            self.actions[rows, 0] = action[env_idx]
            self.rewards[rows, 0] = transitions["rewards"]
            self.discounts[rows, 0] = self.gamma
            self.betas[rows, 0] = transitions["betas"]
            if self.use_action_masks:
                masks = transitions.get("action_masks")
                if masks is None:
                    raise KeyError(
                        "this replay buffer stores action masks: info['primitive_transitions'] needs 'action_masks' "
                        "(OptionEnv records them when the options define available(state))"
                    )
                assert self.action_masks is not None and self.next_action_masks is not None
                self.action_masks[rows, 0] = masks[:-1]
                self.next_action_masks[rows, 0] = masks[1:]
            self.dones[rows, 0] = 0.0
            self.timeouts[rows, 0] = 0.0
            self.dones[rows[-1], 0] = float(done[env_idx])
            if self.handle_timeout_termination:
                self.timeouts[rows[-1], 0] = float(info.get("TimeLimit.truncated", False))
            if self.pos + k >= self.buffer_size:
                self.full = True
            self.pos = int((self.pos + k) % self.buffer_size)

    # ignored override: SB3 annotates _get_samples with its own sample NamedTuples, which a NamedTuple cannot subclass
    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> OptionReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        rewards, discounts, last = self._sampled_returns(batch_inds, env_indices, env)
        obs = self._normalize_obs(self.observations[batch_inds, env_indices, :], env)
        next_obs = self._normalize_obs(self.next_observations[last, env_indices, :], env)
        assert isinstance(obs, np.ndarray) and isinstance(next_obs, np.ndarray)
        dones = self.dones[last, env_indices] * (1 - self.timeouts[last, env_indices])
        masks, next_masks = self._sampled_masks(batch_inds, env_indices, last)
        return OptionReplayBufferSamples(
            observations=self.to_torch(obs),
            actions=self.to_torch(self.actions[batch_inds, env_indices, :]),
            next_observations=self.to_torch(next_obs),
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(rewards),
            discounts=self.to_torch(discounts),
            # betas: 1 in "smdp" mode, the only one with n_steps > 1
            betas=self.to_torch(self.betas[last, env_indices].reshape(-1, 1)),
            action_masks=masks,
            next_action_masks=next_masks,
        )


class OptionDictReplayBuffer(_OptionBufferMixin, DictReplayBuffer):
    """Dict-observation replay buffer with per-sample discounts (``"smdp"`` only: OptionEnv states are Boxes).

    :param buffer_size: max number of stored transitions
    :param observation_space: Dict observation space
    :param action_space: action space
    :param device: PyTorch device
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: not supported (must be False)
    :param handle_timeout_termination: bootstrap through time-limit truncations
    :param gamma: discount used when an info has no ``"discount"``
    :param value_learning: must be ``"smdp"``
    :param action_masks: also store the actions available at s and s'
    :param n_steps: decisions per sampled return (1: one-step TD, see the module docstring)
    :param n_step: deprecated name of ``n_steps``; warns
    """

    @staticmethod
    def _check_mode(value_learning: str) -> str:
        if _OptionBufferMixin._check_mode(value_learning) == "mdp":
            raise ValueError(
                "value_learning='mdp' needs the agent to observe OptionEnv's option states (a Box), not a Dict observation"
            )
        return value_learning

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> OptionDictReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        rewards, discounts, last = self._sampled_returns(batch_inds, env_indices, env)
        obs = self._normalize_obs({key: obs[batch_inds, env_indices, :] for key, obs in self.observations.items()}, env)
        next_obs = self._normalize_obs({key: obs[last, env_indices, :] for key, obs in self.next_observations.items()}, env)
        assert isinstance(obs, dict) and isinstance(next_obs, dict)
        dones = self.dones[last, env_indices] * (1 - self.timeouts[last, env_indices])
        masks, next_masks = self._sampled_masks(batch_inds, env_indices, last)
        return OptionDictReplayBufferSamples(
            observations={key: self.to_torch(value) for key, value in obs.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={key: self.to_torch(value) for key, value in next_obs.items()},
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(rewards),
            discounts=self.to_torch(discounts),
            betas=self.to_torch(self.betas[last, env_indices].reshape(-1, 1)),
            action_masks=masks,
            next_action_masks=next_masks,
        )
