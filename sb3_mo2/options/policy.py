"""OptionPolicy: the learnt options (pi^C, pi^L, beta) with save / load and the numpy options protocol of OptionEnv."""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from sb3_mo2.options.inference import PosteriorOutput, hindsight_option_posterior
from sb3_mo2.options.networks import (
    DEFAULT_FIXED_STD,
    ControllerNetwork,
    LowLevelNetwork,
    StateNormalizer,
    TerminationNetwork,
)
from sb3_mo2.options.pretrained import resolve_options_path
from sb3_mo2.options.support import PositionSupport
from sb3_mo2.version import __version__

__all__ = ["OPTIONS_FORMAT", "OptionOutputs", "OptionPolicy", "load_torch_file", "to_safe_metadata"]

OPTIONS_FORMAT = "sb3_mo2.options"
OPTIONS_FORMAT_VERSION = 3
# version 2 added pi^L's ``likelihood`` and ``mean_range``; version 3 pi^L's torso, inputs and std mode and
# ``execute_mean``. A file is written with the lowest version that holds its settings (the paper's Gaussian model is
# version 1, without those keys), so that older sb3-mo2 releases keep loading what they can represent
# trainer checkpoints hold an options payload under "options"; OptionPolicy.load accepts them too
CHECKPOINT_FORMAT = "sb3_mo2.offline_checkpoint"


class OptionOutputs(NamedTuple):
    """All network outputs for a batch of states and dataset actions.

    :param log_pi_low: ``[..., M]`` ``log pi^L(a | s, o)`` of the given actions
    :param controller_logits: ``[..., M]`` logits of ``pi^C(o | s)``
    :param termination_logits: ``[..., M]`` logits of ``beta(s, o)``
    :param action_mean: ``[..., M, A]`` mean of each option's Gaussian
    :param action_log_std: ``[..., M, A]`` its log standard deviation
    """

    log_pi_low: torch.Tensor
    controller_logits: torch.Tensor
    termination_logits: torch.Tensor
    action_mean: torch.Tensor
    action_log_std: torch.Tensor


def to_safe_metadata(value: Any) -> Any:
    """Turn a value into plain Python types that ``torch.load(weights_only=True)`` accepts (numpy -> lists/floats)."""
    if isinstance(value, Mapping):
        return {str(k): to_safe_metadata(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_safe_metadata(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().tolist()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def load_torch_file(path: str | os.PathLike, device: str | torch.device = "cpu") -> dict[str, Any]:
    """``torch.load`` with ``weights_only=True`` (nothing in the file is executed); a file that cannot be an sb3-mo2
    file gets one line that names it and says what is wrong with it (empty, text, truncated, not a torch file, ...).

    :param path: the file
    :param device: where to map the tensors
    :return: the loaded dict
    :raises FileNotFoundError: when there is no such file
    :raises ValueError: ``'<path>' is not an sb3-mo2 file: <what is wrong>``
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path!r}")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except OSError:  # unreadable (permissions, I/O): the OS's one-line message names the file
        raise
    except Exception as exc:  # pickle, zip and unsupported-global errors, whose torch messages span many lines
        import re

        size = os.path.getsize(path)
        with open(path, "rb") as handle:
            head = handle.read(64)
        text = None
        for cut in range(4):  # the 64 bytes may end inside a multi-byte character
            try:
                text = head[: len(head) - cut].decode("utf-8")
                break
            except UnicodeDecodeError:
                continue
        unsafe = re.search(r"GLOBAL ([\w.]+)", str(exc))
        if size == 0:
            problem = "the file is empty (0 bytes)"
        elif unsafe:
            problem = (
                f"it holds a Python object of type {unsafe.group(1)}, which sb3-mo2 files never do "
                "(not loaded: unpickling it could run arbitrary code)"
            )
        elif head.startswith(b"PK\x03\x04"):
            problem = f"it is a torch file (zip archive) that is truncated or corrupted ({size} bytes): copy or write it again"
        elif text is not None and all(c.isprintable() or c in "\t\r\n" for c in text):
            problem = f"it is a text file, not a torch file (it starts with {text.strip()[:30]!r})"
        else:
            problem = f"it is not a torch file ({size} bytes that are neither a torch zip archive nor text)"
        raise ValueError(f"{path!r} is not an sb3-mo2 file: {problem}") from None
    if not isinstance(payload, dict):
        raise ValueError(f"{path!r} is not an sb3-mo2 file: it holds a {type(payload).__name__}, not a dict")
    return payload


class OptionPolicy(nn.Module):
    """Options for call-and-return control: controller pi^C, low-level policies pi^L and terminations beta.

    The networks follow the paper's appendix A (see :mod:`sb3_mo2.options.networks`). Torch methods
    (:meth:`evaluate`, :meth:`posterior`) serve training; numpy methods (:meth:`state`, :meth:`act`,
    :meth:`termination_prob`, :meth:`controller_probs`) implement the options protocol used by ``OptionEnv``.

    :param state_dim: D, the option state dimension (4 for the point maze, 29 for the ant maze)
    :param action_dim: A
    :param action_low: lower action bounds (length A)
    :param action_high: upper action bounds (length A)
    :param num_options: M
    :param net_arch: hidden layers of every torso (paper: (256, 256))
    :param controller_component_size: width of pi^C's per-option component layer (paper: 128)
    :param std_min: floor of pi^L's standard deviation
    :param std_max: ceiling of pi^L's standard deviation
    :param likelihood: pi^L's likelihood of dataset actions, ``"gaussian"`` (the paper's) or ``"censored"`` (for data
        whose actions were clipped at the bounds; :func:`sb3_mo2.options.networks.censored_gaussian_log_prob`).
        Acting is the same for both: the Gaussian sample, clipped to the bounds
    :param mean_range: pi^L's mean lies within ``mean_range`` half-widths of the bounds' centre (default: 1 for
        ``"gaussian"``, 5 for ``"censored"``)
    :param low_level_net_arch: pi^L's hidden layers, when they differ from ``net_arch`` (e.g. a wide gait network
        beside a small controller and termination network; ``None``: ``net_arch``)
    :param low_level_torso: ``"separate"`` (the paper's: one torso per option) or ``"shared"`` (one torso, a head per
        option); see :class:`~sb3_mo2.options.networks.LowLevelNetwork`
    :param low_level_inputs: the state dimensions pi^L sees (``None``: all; pi^C and beta always see the full state)
    :param low_level_std: pi^L's std: ``"learned"`` (the paper's), ``"state_independent"`` or ``"fixed"``
    :param low_level_fixed_std: the std of ``low_level_std="fixed"``
    :param execute_mean: the options act with pi^L's mean when executed (``OptionEnv`` reads this as the default of
        its ``deterministic_actions``); training is unchanged
    :param state_mean: per-dimension state mean for input normalisation (``None``: no normalisation)
    :param state_std: per-dimension state std for input normalisation
    :param state_layout: ``"point"`` or ``"ant"``: how :meth:`state` turns an env observation into an option state
    :param env_id: the source env id the options were trained on (e.g. ``"PointMaze_Large-v3"``)
    :param metadata: free-form information saved with the weights (method, hyperparameters, ...)
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        action_low: Sequence[float] | np.ndarray,
        action_high: Sequence[float] | np.ndarray,
        num_options: int = 4,
        net_arch: Sequence[int] = (256, 256),
        controller_component_size: int = 128,
        std_min: float = 0.01,
        std_max: float = 2.0,
        likelihood: str = "gaussian",
        mean_range: float | None = None,
        low_level_net_arch: Sequence[int] | None = None,
        low_level_torso: str = "separate",
        low_level_inputs: Sequence[int] | None = None,
        low_level_std: str = "learned",
        low_level_fixed_std: float = DEFAULT_FIXED_STD,
        execute_mean: bool = False,
        state_mean: Sequence[float] | np.ndarray | None = None,
        state_std: Sequence[float] | np.ndarray | None = None,
        state_layout: str = "point",
        env_id: str | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if num_options < 1:
            raise ValueError(f"num_options must be >= 1, got {num_options}")
        if state_dim < 1 or action_dim < 1:
            raise ValueError(f"state_dim and action_dim must be >= 1, got {state_dim} and {action_dim}")
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self._num_options = int(num_options)
        self.net_arch = [int(w) for w in net_arch]
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"net_arch must list at least one hidden layer width >= 1, got {list(net_arch)}")
        self.controller_component_size = int(controller_component_size)
        self.low_level_net_arch = None if low_level_net_arch is None else [int(w) for w in low_level_net_arch]
        if self.low_level_net_arch is not None and (not self.low_level_net_arch or min(self.low_level_net_arch) < 1):
            raise ValueError(f"low_level_net_arch must list at least one hidden layer width >= 1, got {low_level_net_arch}")
        self.std_min = float(std_min)
        self.std_max = float(std_max)
        self.state_layout = state_layout
        self.env_id = env_id
        self.metadata: dict[str, Any] = to_safe_metadata(dict(metadata or {}))
        self.action_low = np.asarray(action_low, dtype=np.float32).reshape(self.action_dim)
        self.action_high = np.asarray(action_high, dtype=np.float32).reshape(self.action_dim)

        mean = None if state_mean is None else torch.as_tensor(np.asarray(state_mean, dtype=np.float32))
        std = None if state_std is None else torch.as_tensor(np.asarray(state_std, dtype=np.float32))
        self.normalizer = StateNormalizer(self.state_dim, mean, std)
        self.controller = ControllerNetwork(self.state_dim, self._num_options, self.net_arch, self.controller_component_size)
        self.low_level = LowLevelNetwork(
            self.state_dim,
            self.action_dim,
            self._num_options,
            self.net_arch if self.low_level_net_arch is None else self.low_level_net_arch,
            self.action_low,
            self.action_high,
            std_min,
            std_max,
            likelihood=likelihood,
            mean_range=mean_range,
            torso=low_level_torso,
            input_dims=low_level_inputs,
            std_mode=low_level_std,
            fixed_std=low_level_fixed_std,
        )
        self.execute_mean = bool(execute_mean)
        #: where the training data's x, y went (:mod:`sb3_mo2.options.support`; saved with heading-frame options)
        self.position_support: PositionSupport | None = None
        self.likelihood = self.low_level.likelihood
        self.mean_range = self.low_level.mean_range
        self.termination = TerminationNetwork(self.state_dim, self._num_options, self.net_arch)

        self._observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.state_dim,), dtype=np.float32)
        self._rng = np.random.default_rng()
        self._np_cache: dict[str, Any] | None = None
        self._np_cache_key: list[int] | None = None
        self._cached_tensors: list[torch.Tensor] | None = None

    # ------------------------------------------------------------------------------------------ protocol
    @property
    def num_options(self) -> int:
        """M, the number of options."""
        return self._num_options

    @property
    def observation_space(self) -> gym.spaces.Box:
        """The Box of option states (what ``OptionEnv`` exposes as its observation space)."""
        return self._observation_space

    def seed(self, seed: int | None = None) -> None:
        """Seed the generator used by :meth:`act` for its Gaussian noise."""
        self._rng = np.random.default_rng(seed)

    def state(self, obs: Any) -> np.ndarray:
        """The option state of an env observation (the goal is dropped), via ``sb3_mo2.data.states.state_from_obs``.

        :param obs: a maze observation dict (single or batched) or an already extracted state array
        """
        if isinstance(obs, Mapping):
            from sb3_mo2.data.states import state_from_obs

            return state_from_obs(obs, self.state_layout)
        state = np.asarray(obs, dtype=np.float32)
        if state.shape[-1] != self.state_dim:
            raise ValueError(f"expected an observation dict or a state with {self.state_dim} dims, got shape {state.shape}")
        return state

    def act(
        self, state: np.ndarray, option: int, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """A primitive action of option ``option`` at ``state`` (a ~ pi^L(. | s, o), clipped to the action bounds).

        :param state: option state ``[D]``
        :param option: option index in ``[0, M)``
        :param deterministic: return the Gaussian's mean instead of a sample
        :param rng: generator for the noise (default: the policy's own, see :meth:`seed`)
        """
        option = self._check_option(option)
        cache = self._numpy_weights()
        weight, bias = cache["low"][option][0]
        inputs = self._check_state_np(state)
        if cache["frame"] is not None:
            inputs = self._frame_inputs(inputs, option, cache)
        hidden = _elu_(np.dot(weight, inputs) + bias)
        return self._action_from_hidden(hidden, option, deterministic, rng, cache)

    @staticmethod
    def _frame_inputs(state: np.ndarray, option: int, cache: dict[str, Any]) -> np.ndarray:
        from sb3_mo2.ant.frames import heading_frame_observation

        mean, std, directions = cache["frame"]
        features = heading_frame_observation(state[2:], directions[option])
        features[:-2] = (features[:-2] - mean) / std
        return features

    def termination_prob(self, state: np.ndarray, option: int) -> float:
        """beta(state, option): the probability that ``option`` terminates on reaching ``state``."""
        option = self._check_option(option)
        cache = self._numpy_weights()
        weight, bias = cache["termination"][0]
        hidden = _elu_(np.dot(weight, self._check_state_np(state)) + bias)
        return self._termination_from_hidden(hidden, option, cache)

    def termination_prob_and_act(
        self,
        state: np.ndarray,
        option: int,
        deterministic: bool = False,
        draw: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> tuple[float, np.ndarray | None]:
        """``beta = termination_prob(state, option)`` and, unless the termination fires, ``act(state, option, ...)``.

        The optional one-call method of ``OptionEnv``'s protocol, for the state an option reaches at every step: one
        check of the arguments and of the weight cache instead of two, and beta's and pi^L's first layers as one
        matrix product. The termination fires when ``draw < beta``;
        then no action is computed (and no noise drawn, so the generator's stream is that of the two separate calls).

        :param state: option state ``[D]``
        :param option: option index in ``[0, M)``
        :param deterministic: return the Gaussian's mean instead of a sample
        :param draw: a uniform number in ``[0, 1)`` for the termination draw (``None``: always return an action)
        :param rng: generator for the action noise (default: the policy's own, see :meth:`seed`)
        :return: ``(beta, action)``, with ``action = None`` if the termination fired
        """
        option = self._check_option(option)
        cache = self._numpy_weights()
        if cache["frame"] is not None:  # pi^L's first layer reads other inputs than beta's: two calls
            beta = self.termination_prob(state, option)
            if draw is not None and draw < beta:
                return beta, None
            return beta, self.act(state, option, deterministic, rng)
        weight, bias, split = cache["first_layers"][option]  # beta's and pi^L(., o)'s first layers, stacked
        hidden = _elu_(np.dot(weight, self._check_state_np(state)) + bias)
        beta = self._termination_from_hidden(hidden[:split], option, cache)
        if draw is not None and draw < beta:
            return beta, None
        return beta, self._action_from_hidden(hidden[split:], option, deterministic, rng, cache)

    def _action_from_hidden(
        self, h: np.ndarray, option: int, deterministic: bool, rng: np.random.Generator | None, cache: dict[str, Any]
    ) -> np.ndarray:
        layers = cache["low"][option]
        for weight, bias in layers[1:-1]:
            h = _elu_(np.dot(weight, h) + bias)
        out_w, out_b = layers[-1]
        out = np.dot(out_w, h) + out_b
        a_dim = self.action_dim
        mean = np.tanh(out[:a_dim]) * cache["mean_scale"] + cache["action_bias"]
        if deterministic:
            action = mean
        else:
            constant = cache["constant_log_std"]
            if constant is None:
                log_std = cache["log_std_min"] + cache["log_std_range"] / (1.0 + np.exp(-out[a_dim:]))
            else:
                log_std = constant[option]
            noise = (rng if rng is not None else self._rng).standard_normal(a_dim, dtype=np.float32)
            action = mean + np.exp(log_std) * noise
        return np.minimum(np.maximum(action, self.action_low), self.action_high)

    @staticmethod
    def _termination_from_hidden(h: np.ndarray, option: int, cache: dict[str, Any]) -> float:
        for weight, bias in cache["termination"][1:]:
            h = _elu_(np.dot(weight, h) + bias)
        out_w, out_b = cache["termination_out"]
        logit = float(np.dot(out_w[option], h)) + out_b[option]  # only the row of this option
        if logit >= 0.0:
            return 1.0 / (1.0 + math.exp(-logit))
        odds = math.exp(logit)
        return odds / (1.0 + odds)

    def controller_probs(self, state: np.ndarray) -> np.ndarray:
        """pi^C(. | state) as a probability vector ``[M]``."""
        cache = self._numpy_weights()
        h = self._check_state_np(state)
        for weight, bias in cache["controller_torso"]:
            h = _elu_(np.dot(weight, h) + bias)
        comp_w, comp_b = cache["controller_components"]
        h = _elu_(np.dot(comp_w, h) + comp_b).reshape(self.num_options, self.controller_component_size)
        logits = ((h * cache["controller_head_w"]).sum(-1) + cache["controller_head_b"]).astype(np.float64)
        probs = np.exp(logits - logits.max())
        return probs / probs.sum()

    def sample_option(self, state: np.ndarray, rng: np.random.Generator | None = None) -> int:
        """An option drawn from pi^C(. | state)."""
        cumulative = np.cumsum(self.controller_probs(state))
        draw = (rng if rng is not None else self._rng).random() * cumulative[-1]
        return min(int(np.searchsorted(cumulative, draw, side="right")), self.num_options - 1)

    def check_env(self, env: gym.Env, strict_env_id: bool = False) -> None:
        """Raise a clear error if these options cannot drive ``env`` (state dim, action dim / bounds, maze family).

        The transfer envs (``sb3_mo2/PointMazeTransfer-v0``) differ in id from the source env the options were trained
        on, so by default ids only need to name the same maze family (point / ant); ``strict_env_id=True`` demands
        the same id.

        :param env: a (possibly wrapped) maze env
        :param strict_env_id: require ``env.spec.id == self.env_id``
        """
        from sb3_mo2.data.states import layout_for_env_id

        spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", env), "spec", None)
        env_id = getattr(spec, "id", None)
        if env_id is not None:
            if strict_env_id and self.env_id is not None and env_id != self.env_id:
                raise ValueError(f"options were trained on {self.env_id!r} but the env is {env_id!r}")
            try:
                env_layout = layout_for_env_id(env_id)
            except ValueError:
                env_layout = None
            if env_layout is not None and env_layout != self.state_layout:
                raise ValueError(
                    f"options use the {self.state_layout!r} state layout (trained on {self.env_id!r}) "
                    f"but env {env_id!r} is a {env_layout!r} maze"
                )
        action_space = env.action_space
        if not isinstance(action_space, gym.spaces.Box) or action_space.shape != (self.action_dim,):
            raise ValueError(f"options produce {self.action_dim}-dim Box actions, the env's action space is {action_space}")
        if not (np.allclose(action_space.low, self.action_low) and np.allclose(action_space.high, self.action_high)):
            raise ValueError(
                f"options were trained with action bounds [{self.action_low.tolist()}, {self.action_high.tolist()}], "
                f"the env's are [{action_space.low.tolist()}, {action_space.high.tolist()}]"
            )
        obs_space = env.observation_space
        try:
            state = self.state(obs_space.sample())
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"the env's observations do not give a {self.state_layout!r} option state: {exc}") from exc
        if state.shape[-1] != self.state_dim:
            raise ValueError(f"options expect {self.state_dim}-dim states, the env gives {state.shape[-1]}-dim ones")

    # ------------------------------------------------------------------------------------------- torch side
    def evaluate(self, states: torch.Tensor, actions: torch.Tensor) -> OptionOutputs:
        """All network outputs for states ``[..., D]`` and dataset actions ``[..., A]`` in one batched pass."""
        if states.shape[-1] != self.state_dim:
            raise ValueError(f"states must have {self.state_dim} dims in the last axis, got shape {tuple(states.shape)}")
        if actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must have {self.action_dim} dims in the last axis, got shape {tuple(actions.shape)}")
        x = self.normalizer(states)
        mean, log_std = self.low_level(states if self.low_level.sees_raw_states else x)
        log_pi_low = self.low_level.log_prob_from_params(actions.unsqueeze(-2), mean, log_std)
        return OptionOutputs(log_pi_low, self.controller(x), self.termination(x), mean, log_std)

    def posterior(
        self, states: torch.Tensor, actions: torch.Tensor, max_switches: int | None = None
    ) -> tuple[PosteriorOutput, OptionOutputs]:
        """HO2 inference on snippets ``[B, T, D]`` / ``[B, T, A]``: the posterior and the network outputs."""
        outputs = self.evaluate(states, actions)
        post = hindsight_option_posterior(
            outputs.log_pi_low, outputs.controller_logits, outputs.termination_logits, max_switches=max_switches
        )
        return post, outputs

    # -------------------------------------------------------------------------------------------- save / load
    def config(self) -> dict[str, Any]:
        """The constructor arguments (without weights) as plain Python values."""
        config = {
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "action_low": self.action_low.tolist(),
            "action_high": self.action_high.tolist(),
            "num_options": self.num_options,
            "net_arch": list(self.net_arch),
            "controller_component_size": self.controller_component_size,
            "std_min": self.std_min,
            "std_max": self.std_max,
            "normalize_states": self.normalizer.enabled,
            "state_layout": self.state_layout,
            "env_id": self.env_id,
        }
        if self._format_version() >= 2:
            config.update(likelihood=self.likelihood, mean_range=self.mean_range)
        if self.low_level_net_arch is not None:
            config["low_level_net_arch"] = list(self.low_level_net_arch)
        config.update(self.low_level.config())
        if self.execute_mean:
            config["execute_mean"] = True
        return config

    def low_level_summary(self) -> str:
        """pi^L's settings in one line, e.g. ``"pi^L: separate torsos (256, 256), all 29 state dims, learned std"``."""
        low = self.low_level
        widths = tuple(self.net_arch if self.low_level_net_arch is None else self.low_level_net_arch)
        torso = {"shared": "one shared torso", "separate": "separate torsos"}.get(
            low.torso, "one network in each option's heading frame"
        )
        torso = f"{torso} {widths}"
        if low.torso == "heading_frame":
            inputs = "yaw-free proprioception and the option's heading (not x, y)"
        elif low.input_dims is None:
            inputs = f"all {self.state_dim} state dims"
        else:
            hidden = sorted(set(range(self.state_dim)) - set(low.input_dims))
            inputs = f"{len(low.input_dims)} of {self.state_dim} state dims (not {hidden})"
        std = {"learned": "learned std", "state_independent": "state-independent std"}.get(
            low.std_mode, f"fixed std {low.fixed_std:g}"
        )
        executed = "executed with the mean action" if self.execute_mean else "executed with sampled actions"
        return f"pi^L: {torso}, {inputs}, {std}, {self.likelihood} likelihood; {executed}"

    def _format_version(self) -> int:
        """The lowest options format version that holds these settings."""
        if self.low_level.config() or self.execute_mean or self.low_level_net_arch is not None:
            return 3
        return 1 if (self.likelihood == "gaussian" and self.mean_range == 1.0) else 2

    @property
    def option_headings(self) -> np.ndarray | None:
        """Heading-frame options (``low_level_torso="heading_frame"``): the world-frame compass heading each option
        walks, ``2 pi k / M`` radians (0 = +x, pi / 2 = +y); ``None`` for other pi^L (an optional part of OptionEnv's
        options protocol, read by the ``"support"`` availability rule)."""
        if self.low_level.torso != "heading_frame":
            return None
        return 2 * np.pi * np.arange(self.num_options) / self.num_options

    def to_payload(self) -> dict[str, Any]:
        """What :meth:`save` writes: format tag, package version, config, metadata, CPU weights and, when set, the
        position support (an extra key that earlier readers of the same format version ignore)."""
        payload = {
            "format": OPTIONS_FORMAT,
            "format_version": self._format_version(),
            "sb3_mo2_version": __version__,
            "config": self.config(),
            "metadata": dict(self.metadata),
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.state_dict().items()},
        }
        if self.position_support is not None:
            payload["position_support"] = self.position_support.to_dict()
        return payload

    def save(self, path: str | os.PathLike) -> None:
        """Write the options to ONE file (a dict saved with ``torch.save``), atomically: a failed write (disk full,
        read-only directory) leaves any earlier file at ``path`` intact and no temporary file behind.

        :param path: destination, conventionally ``*.pt``
        :raises sb3_mo2.common.outputs.OutputError: one line naming the file and the reason
        """
        from sb3_mo2.common.outputs import atomic_torch_save

        atomic_torch_save(self.to_payload(), path, what="options file")

    @classmethod
    def from_payload(
        cls, payload: Mapping[str, Any], device: str | torch.device = "cpu", source: str = "payload"
    ) -> OptionPolicy:
        """Rebuild options from :meth:`to_payload`'s dict (also accepts a trainer checkpoint's dict)."""
        if payload.get("format") == CHECKPOINT_FORMAT and isinstance(payload.get("options"), Mapping):
            payload = payload["options"]
        if payload.get("format") != OPTIONS_FORMAT:
            raise ValueError(
                f"{source} is not an sb3-mo2 options file (format tag {payload.get('format')!r}, expected {OPTIONS_FORMAT!r})"
            )
        if int(payload.get("format_version", 0)) > OPTIONS_FORMAT_VERSION:
            raise ValueError(
                f"{source} uses options format version {payload['format_version']}, newer than this sb3-mo2 "
                f"({__version__}) supports ({OPTIONS_FORMAT_VERSION}); upgrade sb3-mo2"
            )
        config = dict(payload["config"])
        normalize = config.pop("normalize_states", False)
        state_dict = payload["state_dict"]
        if normalize:
            config["state_mean"] = state_dict["normalizer.mean"].cpu().numpy()
            config["state_std"] = state_dict["normalizer.std"].cpu().numpy()
        policy = cls(**config, metadata=payload.get("metadata"))
        policy.load_state_dict(state_dict)
        if payload.get("position_support") is not None:
            policy.position_support = PositionSupport.from_dict(payload["position_support"])
        return policy.to(device)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> OptionPolicy:
        """Load options saved with :meth:`save` (or from a trainer checkpoint).

        :param path: the file, or ``"pretrained:<name>"`` for options shipped with the package
            (:func:`sb3_mo2.options.pretrained.list_pretrained`)
        :param device: where to put the weights
        """
        path = resolve_options_path(path)
        payload = load_torch_file(path, device="cpu")
        saved_version = payload.get("sb3_mo2_version")
        if saved_version is not None and saved_version != __version__:
            warnings.warn(f"{os.fspath(path)!r} was saved by sb3-mo2 {saved_version}, this is {__version__}", stacklevel=2)
        policy = cls.from_payload(payload, device=device, source=repr(os.fspath(path)))
        policy.eval()
        return policy

    # --------------------------------------------------------------------------------------- numpy internals
    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> OptionPolicy:
        # .to() / .cpu() / .double() may swap tensors without bumping their versions: drop the numpy cache.
        self._np_cache = None
        self._cached_tensors = None
        return super()._apply(fn, *args, **kwargs)

    def _check_option(self, option: Any) -> int:
        index = int(option)
        if index != option or not 0 <= index < self.num_options:
            raise ValueError(f"option must be an integer in [0, {self.num_options}), got {option!r}")
        return index

    def _check_state_np(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=np.float32)
        if x.shape != (self.state_dim,):
            raise ValueError(f"expected a single option state of shape ({self.state_dim},), got {x.shape}")
        return x

    def _numpy_weights(self) -> dict[str, Any]:
        # Cached float32 numpy copies of the weights, laid out for one state at a time: per layer a C-contiguous
        # [out, in] matrix (for matrix-vector products) and a bias; the input normalisation is folded into every
        # first layer, W ((x - mu) / sigma) + b = (W / sigma) x + (b - (W / sigma) mu), so no call normalises.
        # Rebuilt whenever a parameter or buffer changes in place (optimiser steps and load_state_dict bump the
        # tensors' version counters).
        tensors = self._cached_tensors
        if tensors is None:
            tensors = self._cached_tensors = [*self.parameters(), *self.buffers()]
        key = [t._version for t in tensors]
        if self._np_cache is not None and key == self._np_cache_key:
            return self._np_cache

        def arr(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().double().numpy()

        if self.normalizer.enabled:
            mean, inv_std = arr(self.normalizer.mean), 1.0 / arr(self.normalizer.std)
        else:
            mean, inv_std = np.zeros(self.state_dim), np.ones(self.state_dim)

        def layer(weight: np.ndarray, bias: np.ndarray, first: bool = False) -> tuple[np.ndarray, np.ndarray]:
            if first:
                weight = weight * inv_std
                bias = bias - weight @ mean
            return np.ascontiguousarray(weight, dtype=np.float32), np.ascontiguousarray(bias, dtype=np.float32)

        def linears(seq: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
            modules = [m for m in seq if isinstance(m, nn.Linear)]
            return [layer(arr(m.weight), arr(m.bias), first=i == 0) for i, m in enumerate(modules)]

        low = self.low_level

        def full_width(weight: np.ndarray) -> np.ndarray:
            # a first layer over pi^L's input dims [out, len(dims)] as one over the whole state [out, D] (zero columns)
            if low.input_dims is None:
                return weight
            full = np.zeros((weight.shape[0], self.state_dim))
            full[:, low.input_dims] = weight
            return full

        low_layers = []
        frame = None
        if low.torso == "heading_frame":
            trunk = [m for m in low.trunk if isinstance(m, nn.Linear)]
            chain = [layer(arr(m.weight), arr(m.bias)) for m in trunk] + [layer(arr(low.heads.weight), arr(low.heads.bias))]
            low_layers = [chain] * self.num_options
            angles = arr(low.option_angles)
            frame = (
                arr(low.frame_mean).astype(np.float32),
                arr(low.frame_std).astype(np.float32),
                np.stack([np.cos(angles), np.sin(angles)], axis=-1),
            )
        elif low.torso == "separate":
            width = low._first_width
            first_w = arr(low.first.weight).reshape(self.num_options, width, low.input_dim)
            first_b = arr(low.first.bias).reshape(self.num_options, width)
            for o in range(self.num_options):
                # _BatchedLinear stores [M, in, out]: transpose to [out, in]
                chain = [layer(full_width(first_w[o]), first_b[o], first=True)]
                chain += [layer(arr(m.weight)[o].T, arr(m.bias)[o, 0]) for m in [*low.hidden, low.out]]
                low_layers.append(chain)
        else:
            trunk = [m for m in low.trunk if isinstance(m, nn.Linear)]
            trunk_layers = [layer(full_width(arr(trunk[0].weight)), arr(trunk[0].bias), first=True)]
            trunk_layers += [layer(arr(m.weight), arr(m.bias)) for m in trunk[1:]]
            head_w = arr(low.heads.weight).reshape(self.num_options, low._head_dim, -1)
            head_b = arr(low.heads.bias).reshape(self.num_options, low._head_dim)
            low_layers = [[*trunk_layers, layer(head_w[o], head_b[o])] for o in range(self.num_options)]
        if low.std_mode == "learned":
            constant_log_std = None
        else:
            with torch.no_grad():  # [M, A]: the same at every state
                probe = torch.zeros(1, self.state_dim, device=low.action_scale.device)
                constant_log_std = low(probe)[1][0].cpu().numpy().astype(np.float32)
        termination = linears(self.termination.net)
        controller_torso = linears(self.controller.torso)
        components = layer(arr(self.controller.components.weight), arr(self.controller.components.bias))
        termination_out, termination = termination[-1], termination[:-1]
        first_layers = (
            [
                (
                    np.concatenate([termination[0][0], chain[0][0]]),
                    np.concatenate([termination[0][1], chain[0][1]]),
                    termination[0][0].shape[0],
                )
                for chain in low_layers
            ]
            if frame is None
            else []
        )
        cache = {
            "low": low_layers,
            "mean_scale": (low.mean_range * arr(low.action_scale)).astype(np.float32),
            "action_bias": arr(low.action_bias).astype(np.float32),
            "log_std_min": np.float32(low.log_std_min),
            "log_std_range": np.float32(low.log_std_max - low.log_std_min),
            "constant_log_std": constant_log_std,
            "frame": frame,
            "termination": termination,
            "first_layers": first_layers,
            "termination_out": (termination_out[0], [float(b) for b in termination_out[1]]),
            "controller_torso": controller_torso,
            "controller_components": components,
            "controller_head_w": arr(self.controller.head_weight).astype(np.float32),
            "controller_head_b": arr(self.controller.head_bias).astype(np.float32),
        }
        self._np_cache, self._np_cache_key = cache, key
        return cache


def _elu_(x: np.ndarray) -> np.ndarray:
    """ELU computed in place on a fresh array (one state at a time, so allocation dominates the arithmetic)."""
    negative = np.minimum(x, 0.0)
    np.expm1(negative, out=negative)
    np.maximum(x, 0.0, out=x)
    x += negative
    return x
