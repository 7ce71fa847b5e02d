"""OptionPolicy: the learnt options (pi^C, pi^L, beta), their torch side, env checks and save / load.

Split by concern: the numpy options protocol of OptionEnv is :mod:`sb3_mo2.options.numpy_forward` (mixed in), the
file format and safe loading :mod:`sb3_mo2.options.file_format` (re-exported here under the earlier names).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from sb3_mo2.data.observation_spec import ObservationSpec
from sb3_mo2.options.file_format import (
    CHECKPOINT_FORMAT,
    OPTIONS_FORMAT,
    OPTIONS_FORMAT_VERSION,
    load_torch_file,
    to_safe_metadata,
)
from sb3_mo2.options.inference import PosteriorOutput, hindsight_option_posterior
from sb3_mo2.options.networks import (
    ACTION_TYPES,
    DEFAULT_FIXED_STD,
    CategoricalLowLevelNetwork,
    ControllerNetwork,
    LowLevelNetwork,
    StateNormalizer,
    TerminationNetwork,
)
from sb3_mo2.options.numpy_forward import NumpyForward
from sb3_mo2.options.pretrained import resolve_options_path
from sb3_mo2.options.support import PositionSupport
from sb3_mo2.version import __version__

__all__ = [
    "CHECKPOINT_FORMAT",
    "OPTIONS_FORMAT",
    "OPTIONS_FORMAT_VERSION",
    "OptionOutputs",
    "OptionPolicy",
    "load_torch_file",
    "to_safe_metadata",
]


class OptionOutputs(NamedTuple):
    """All network outputs for a batch of states and dataset actions.

    :param log_pi_low: ``[..., M]`` ``log pi^L(a | s, o)`` of the given actions
    :param controller_logits: ``[..., M]`` logits of ``pi^C(o | s)``
    :param termination_logits: ``[..., M]`` logits of ``beta(s, o)``
    :param action_mean: ``[..., M, A]`` mean of each option's Gaussian (Discrete actions: the action probabilities,
        the mean of the one-hot action)
    :param action_log_std: ``[..., M, A]`` its log standard deviation (Discrete actions: zeros, unused)
    :param action_log_probs: Discrete actions: ``[..., M, n]`` each option's action log-probabilities (``None`` for Box)
    """

    log_pi_low: torch.Tensor
    controller_logits: torch.Tensor
    termination_logits: torch.Tensor
    action_mean: torch.Tensor
    action_log_std: torch.Tensor
    action_log_probs: torch.Tensor | None = None


class OptionPolicy(nn.Module, NumpyForward):
    """Options for call-and-return control: controller pi^C, low-level policies pi^L and terminations beta.

    The networks follow the paper's appendix A (see :mod:`sb3_mo2.options.networks`). Torch methods
    (:meth:`evaluate`, :meth:`posterior`) serve training; numpy methods (:meth:`state`, :meth:`act`,
    :meth:`termination_prob`, :meth:`controller_probs`) implement the options protocol used by ``OptionEnv``.

    :param state_dim: D, the option state dimension (4 for the point maze, 29 for the ant maze)
    :param action_dim: A (Discrete actions: n, the number of actions)
    :param action_low: lower action bounds (length A; ignored for Discrete actions)
    :param action_high: upper action bounds (length A; ignored for Discrete actions)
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
    :param low_level_headings: ``low_level_torso="heading_frame"``: ``"fixed"`` (option k walks ``2 pi k / M``) or
        ``"learned"`` (a heading parameter per option, initialised at random)
    :param execute_mean: the options act with pi^L's mean when executed (``OptionEnv`` reads this as the default of
        its ``deterministic_actions``); training is unchanged
    :param state_mean: per-dimension state mean for input normalisation (``None``: no normalisation)
    :param state_std: per-dimension state std for input normalisation
    :param state_layout: an observation preset's name (``"point"``, ``"ant"``): how :meth:`state` turns an env
        observation into an option state (the earlier form of ``observation_spec``)
    :param observation_spec: how :meth:`state` turns an env observation into an option state
        (:class:`~sb3_mo2.data.observation_spec.ObservationSpec` or its ``to_dict()``); it wins over ``state_layout``.
        With neither, 4-dim states take the ``"point"`` preset, as earlier versions did, and other states have no spec
        (:meth:`state` then takes option states only)
    :param action_type: ``"box"`` (a Gaussian pi^L, the paper's) or ``"discrete"`` (a categorical pi^L over
        ``action_dim`` actions; ``low_level_torso`` ``"separate"`` or ``"shared"``, no std or likelihood settings)
    :param action_start: Discrete actions: the first action's value (gymnasium's ``Discrete(n, start)``)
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
        low_level_headings: str = "fixed",
        execute_mean: bool = False,
        state_mean: Sequence[float] | np.ndarray | None = None,
        state_std: Sequence[float] | np.ndarray | None = None,
        state_layout: str | None = None,
        env_id: str | None = None,
        metadata: Mapping[str, Any] | None = None,
        observation_spec: ObservationSpec | Mapping[str, Any] | None = None,
        action_type: str = "box",
        action_start: int = 0,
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
        if action_type not in ACTION_TYPES:
            raise ValueError(f"action_type must be one of {ACTION_TYPES}, got {action_type!r}")
        self.action_type = action_type
        self.action_start = int(action_start)
        self.observation_spec = _resolve_spec(observation_spec, state_layout, self.state_dim)
        self.env_id = env_id
        self.metadata: dict[str, Any] = to_safe_metadata(dict(metadata or {}))
        if action_type == "discrete":  # one-hot actions: every column lies in [0, 1]
            action_low, action_high = np.zeros(self.action_dim), np.ones(self.action_dim)
        self.action_low = np.asarray(action_low, dtype=np.float32).reshape(self.action_dim)
        self.action_high = np.asarray(action_high, dtype=np.float32).reshape(self.action_dim)

        mean = None if state_mean is None else torch.as_tensor(np.asarray(state_mean, dtype=np.float32))
        std = None if state_std is None else torch.as_tensor(np.asarray(state_std, dtype=np.float32))
        self.normalizer = StateNormalizer(self.state_dim, mean, std)
        self.controller = ControllerNetwork(self.state_dim, self._num_options, self.net_arch, self.controller_component_size)
        low_widths = self.net_arch if self.low_level_net_arch is None else self.low_level_net_arch
        self.low_level: LowLevelNetwork | CategoricalLowLevelNetwork
        if action_type == "discrete":
            changed = [
                name
                for name, value, default in (
                    ("likelihood", likelihood, "gaussian"),
                    ("mean_range", mean_range, None),
                    ("low_level_std", low_level_std, "learned"),
                    ("low_level_fixed_std", low_level_fixed_std, DEFAULT_FIXED_STD),
                )
                if value != default and not (name == "likelihood" and value == "categorical")
            ]
            if changed:
                raise ValueError(f"a categorical pi^L (Discrete actions) has no {', '.join(changed)} setting")
            self.low_level = CategoricalLowLevelNetwork(
                self.state_dim,
                self.action_dim,
                self._num_options,
                low_widths,
                torso=low_level_torso,
                input_dims=low_level_inputs,
            )
        else:
            self.low_level = LowLevelNetwork(
                self.state_dim,
                self.action_dim,
                self._num_options,
                low_widths,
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
                headings=low_level_headings,
            )
        self.execute_mean = bool(execute_mean)
        #: where the training data's x, y went (:mod:`sb3_mo2.options.support`; saved with heading-frame options)
        self.position_support: PositionSupport | None = None
        self.likelihood = self.low_level.likelihood
        self.mean_range = getattr(self.low_level, "mean_range", 1.0)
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

    @property
    def state_layout(self) -> str | None:
        """The observation preset's name (``"point"``, ``"ant"``), ``None`` for other specs (and for no spec)."""
        return None if self.observation_spec is None else self.observation_spec.name

    @property
    def discrete_actions(self) -> bool:
        """Whether pi^L is categorical over Discrete actions."""
        return self.action_type == "discrete"

    @property
    def action_space(self) -> gym.Space:
        """The primitive action space these options act in (``Box`` bounds, or ``Discrete(n, start)``)."""
        if self.discrete_actions:
            return gym.spaces.Discrete(self.action_dim, start=self.action_start)
        return gym.spaces.Box(self.action_low, self.action_high, dtype=np.float32)

    def state(self, obs: Any) -> np.ndarray:
        """The option state of an env observation (the goal is dropped), through the options' observation spec.

        :param obs: an env observation (single or batched; a dict for Dict spaces), or an already extracted state
            array of :attr:`state_dim` dims (options whose spec reads a non-Dict observation take the raw observation)
        """
        spec = self.observation_spec
        if isinstance(obs, Mapping):
            if spec is None:
                raise ValueError(
                    f"these options have no observation spec, so they take {self.state_dim}-dim option states, not dicts"
                )
            return spec(obs)
        if spec is not None and spec.parts[0].key is None:
            return spec(obs)
        state = np.asarray(obs, dtype=np.float32)
        if state.shape[-1:] != (self.state_dim,):
            raise ValueError(f"expected an observation dict or a state with {self.state_dim} dims, got shape {state.shape}")
        return state

    def check_env(self, env: gym.Env, strict_env_id: bool = False) -> None:
        """Raise a one-line error if these options cannot drive ``env``: its observation space does not fit the
        options' observation spec, or its action space is not the one they were trained on (type, dims, bounds).

        :param env: a (possibly wrapped) env
        :param strict_env_id: also require ``env.spec.id`` to be the id the options were trained on (by default any
            env whose spaces fit is accepted: the transfer tasks have ids of their own)
        """
        spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", env), "spec", None)
        env_id = getattr(spec, "id", None)
        if strict_env_id and env_id is not None and self.env_id is not None and env_id != self.env_id:
            raise ValueError(f"options were trained on {self.env_id!r} but the env is {env_id!r}")
        action_space = env.action_space
        if self.discrete_actions:
            if not isinstance(action_space, gym.spaces.Discrete):
                raise ValueError(f"options act in Discrete({self.action_dim}), the env's action space is {action_space}")
            if int(action_space.n) != self.action_dim or int(action_space.start) != self.action_start:
                raise ValueError(
                    f"options act in Discrete({self.action_dim}, start={self.action_start}), the env's action space is "
                    f"Discrete({int(action_space.n)}, start={int(action_space.start)})"
                )
        else:
            if not isinstance(action_space, gym.spaces.Box) or action_space.shape != (self.action_dim,):
                raise ValueError(
                    f"options produce {self.action_dim}-dim Box actions, the env's action space is {action_space}"
                )
            if not (np.allclose(action_space.low, self.action_low) and np.allclose(action_space.high, self.action_high)):
                raise ValueError(
                    f"options were trained with action bounds [{self.action_low.tolist()}, {self.action_high.tolist()}], "
                    f"the env's are [{action_space.low.tolist()}, {action_space.high.tolist()}]"
                )
        obs_space = env.observation_space
        if self.observation_spec is not None:
            self.observation_spec.check_space(obs_space, "the env's observation space")
            return
        shape = getattr(obs_space, "shape", None)
        if not isinstance(obs_space, gym.spaces.Box) or shape != (self.state_dim,):
            raise ValueError(
                f"options without an observation spec take {self.state_dim}-dim Box observations, the env's observation "
                f"space is {obs_space}"
            )

    # ------------------------------------------------------------------------------------------- torch side
    def evaluate(self, states: torch.Tensor, actions: torch.Tensor) -> OptionOutputs:
        """All network outputs for states ``[..., D]`` and dataset actions ``[..., A]`` in one batched pass."""
        if states.shape[-1] != self.state_dim:
            raise ValueError(f"states must have {self.state_dim} dims in the last axis, got shape {tuple(states.shape)}")
        if actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must have {self.action_dim} dims in the last axis, got shape {tuple(actions.shape)}")
        x = self.normalizer(states)
        if isinstance(self.low_level, CategoricalLowLevelNetwork):
            log_probs = self.low_level(x)  # [..., M, n]
            log_pi_low = self.low_level.log_prob_from_params(actions.unsqueeze(-2), log_probs)
            probs = log_probs.exp()
            return OptionOutputs(
                log_pi_low, self.controller(x), self.termination(x), probs, torch.zeros_like(probs), log_probs
            )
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
            "state_layout": self._legacy_layout(),
            "env_id": self.env_id,
        }
        if self._legacy_layout() is None and self.observation_spec is not None:
            config["observation_spec"] = self.observation_spec.to_dict()
        if self.discrete_actions:
            config.update(action_type="discrete", action_start=self.action_start)
        elif self._format_version() >= 2:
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
        if isinstance(low, CategoricalLowLevelNetwork):
            inputs = f"all {self.state_dim} state dims" if low.input_dims is None else f"{len(low.input_dims)} state dims"
            return f"pi^L: {torso}, {inputs}, categorical over {self.action_dim} actions"
        if low.torso == "heading_frame":
            inputs = "yaw-free proprioception and the option's heading (not x, y)"
        elif low.input_dims is None:
            inputs = f"all {self.state_dim} state dims"
        else:
            hidden = sorted(set(range(self.state_dim)) - set(low.input_dims))
            inputs = f"{len(low.input_dims)} of {self.state_dim} state dims (not {hidden})"
        std = {"learned": "learned std", "state_independent": "state-independent std"}.get(
            low.std_mode, f"fixed std {getattr(low, 'fixed_std', 0.0):g}"
        )
        executed = "executed with the mean action" if self.execute_mean else "executed with sampled actions"
        return f"pi^L: {torso}, {inputs}, {std}, {self.likelihood} likelihood; {executed}"

    def _legacy_layout(self) -> str | None:
        """The preset name files of format version <= 3 stored as ``state_layout`` (the two maze presets exactly, or no
        spec at all: the 4-dim ``"point"`` default), ``None`` when the spec needs version 4's ``observation_spec``."""
        spec = self.observation_spec
        if spec is None:
            return None
        for name in ("point", "ant"):
            if spec.name == name and spec == ObservationSpec.preset(name):
                return name
        return None

    def _format_version(self) -> int:
        """The lowest options format version that holds these settings."""
        if (
            self.discrete_actions
            or (self.observation_spec is not None and self._legacy_layout() is None)
            or "low_level_headings" in self.low_level.config()
        ):
            return 4
        if self.low_level.config() or self.execute_mean or self.low_level_net_arch is not None:
            return 3
        return 1 if (self.likelihood == "gaussian" and self.mean_range == 1.0) else 2

    @property
    def option_headings(self) -> np.ndarray | None:
        """Heading-frame options (``low_level_torso="heading_frame"``): the world-frame compass heading each option
        walks, ``2 pi k / M`` radians (0 = +x, pi / 2 = +y; learned headings: their values); ``None`` for other pi^L
        (an optional part of OptionEnv's options protocol, read by the ``"support"`` availability rule)."""
        low = self.low_level
        if low.torso != "heading_frame":
            return None
        assert isinstance(low, LowLevelNetwork)  # the frame torso is a Box pi^L's
        if low.headings == "fixed":
            return 2 * np.pi * np.arange(self.num_options) / self.num_options
        return np.mod(low.option_angles.detach().cpu().double().numpy(), 2 * np.pi)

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

    # ----------------------------------------------------------------------- the numpy side's cache (NumpyForward)
    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> OptionPolicy:
        # .to() / .cpu() / .double() may swap tensors without bumping their versions: drop the numpy cache.
        self._np_cache = None
        self._cached_tensors = None
        return super()._apply(fn, *args, **kwargs)


def _resolve_spec(spec: Any, state_layout: str | None, state_dim: int) -> ObservationSpec | None:
    """The options' observation spec from the constructor's ``observation_spec`` / ``state_layout`` (see its
    docstring), checked against the state dimension."""
    if spec is not None:
        resolved = spec if isinstance(spec, ObservationSpec) else ObservationSpec.from_dict(spec)
    elif state_layout is not None:
        resolved = ObservationSpec.preset(state_layout)
    elif state_dim == 4:  # the default of earlier versions: options of the 4-dim point maze state
        resolved = ObservationSpec.preset("point")
    else:
        return None
    if resolved.dim >= 0 and resolved.dim != state_dim:
        raise ValueError(
            f"the observation spec gives {resolved.dim}-dim states ({resolved.describe()}), state_dim is {state_dim}"
        )
    return resolved
