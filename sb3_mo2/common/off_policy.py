"""What the package's MPO-style off-policy algorithms (``MPO`` and ``HO2Online``) share, on Stable-Baselines3's
``OffPolicyAlgorithm``:

- Stable-Baselines3's settings (:class:`OffPolicySettings`), passed as keywords, defaulted in one place
  (:data:`SHARED_DEFAULTS`, and each algorithm's ``default_settings`` where they differ) and checked here, each with a
  one-line ``ValueError`` that names the algorithm;
- ``n_steps`` (SB3's name) for n-step critic targets, which the algorithm computes itself (in its replay buffer or its
  update), and the earlier keyword ``n_step``, which still works and warns;
- a stdout-only (or silent) logger where SB3's ``configure`` would create an empty log folder on every ``learn``;
- ``learn`` with the class's name as the default ``tb_log_name``, and hooks into its set-up and into each stored
  transition (what the replay buffers store beside SB3's fields is handed over just before SB3 adds a transition);
- the target networks' update every ``target_update_interval`` gradient steps and the ``train/`` averages;
- ``rollout/option_duration_mean``, the mean length in primitive steps of the recent option executions;
- the E-step temperature ``eta`` as a dual (:mod:`sb3_mo2.common.duals`);
- renamed attributes (:class:`RenamedAttribute`): reading an earlier name warns, and a model saved under an earlier
  name loads under the current one;
- the fastest Adam implementation for small networks (:func:`fast_optimizer_kwargs`).
"""

from __future__ import annotations

import functools
import io
import numbers
import pathlib
import sys
import warnings
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, ClassVar, TypedDict, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean
from typing_extensions import Unpack

from sb3_mo2.common.checks import check_float, check_int
from sb3_mo2.common.defaults import DEFAULT_GAMMA
from sb3_mo2.common.duals import dual_value

__all__ = [
    "SHARED_DEFAULTS",
    "OffPolicySettings",
    "OptionOffPolicyAlgorithm",
    "RenamedAttribute",
    "check_learning_rate",
    "check_positive",
    "fast_optimizer_kwargs",
]

SelfOptionOffPolicyAlgorithm = TypeVar("SelfOptionOffPolicyAlgorithm", bound="OptionOffPolicyAlgorithm")

#: > 0 while a model loads: reading an earlier attribute name (a saved model's) does not warn then
_loading = 0


@contextmanager
def _quiet_renames() -> Iterator[None]:
    global _loading
    _loading += 1
    try:
        yield
    finally:
        _loading -= 1


class RenamedAttribute:
    """The earlier name of an attribute: reading it warns (``FutureWarning``) and reads the current one; a value that
    ``load`` puts under the earlier name (a model saved before the rename) moves to the current name.

    :param new: the current name
    """

    def __init__(self, new: str) -> None:
        self.new = new
        self.old = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.old = name

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        if not _loading:
            name = type(obj).__name__
            warnings.warn(f"{name}.{self.old} is deprecated, use {name}.{self.new}", FutureWarning, stacklevel=2)
        return getattr(obj, self.new)


@functools.cache
def _fastest_adam() -> dict[str, bool]:
    try:
        th.optim.Adam([th.nn.Parameter(th.zeros(1))], fused=True)
    except (RuntimeError, ValueError):
        return {"foreach": True}
    return {"fused": True}


def fast_optimizer_kwargs(
    optimizer_class: type[th.optim.Optimizer], optimizer_kwargs: dict[str, Any] | None
) -> dict[str, Any]:
    """The optimizer's keyword arguments, with Adam's fastest implementation where the caller chose none.

    For Adam and AdamW without ``fused`` or ``foreach``: ``fused=True`` (one kernel per tensor, several times faster
    than the per-tensor loop for small networks, also on CPUs since torch 2.4), else ``foreach=True``.

    :param optimizer_class: the optimizer class
    :param optimizer_kwargs: the caller's keyword arguments (not changed)
    :return: a new dict
    """
    kwargs = dict(optimizer_kwargs or {})
    if optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"fused", "foreach"} & set(kwargs):
        kwargs.update(_fastest_adam())
    return kwargs


def _check_unit_interval(name: str, value: Any) -> float:
    """``value`` as a float in (0, 1] (a discount or a target-update coefficient), else a one-line error."""
    value = float(check_float(name, value))  # type: ignore[arg-type]
    if not 0.0 < value <= 1.0:
        raise ValueError(f"{name} must be in (0, 1], got {value}")
    return value


def check_learning_rate(name: str, value: Any) -> None:
    """A learning rate: a number > 0, or a schedule (a callable of the remaining progress) that starts > 0.

    :param name: the setting's name, as the error message should call it
    :param value: the value given
    """
    if callable(value):
        try:
            start = value(1.0)
        except Exception as exc:
            raise ValueError(f"{name} is a schedule that fails at progress 1.0: {exc}") from None
        check_float(f"{name} (the schedule's value at the start)", start, positive=True)
    else:
        check_float(name, value, positive=True)


def check_positive(owner: str, **values: Any) -> dict[str, float]:
    """Settings that must be finite numbers > 0, as floats; else a one-line error naming ``owner`` and the setting.

    :param owner: the algorithm's name, as the error should call it
    :param values: the settings by name
    :return: the values as floats
    """
    return {key: float(check_float(f"{owner}: {key}", value, positive=True)) for key, value in values.items()}  # type: ignore[arg-type]


class OffPolicySettings(TypedDict, total=False):
    """The Stable-Baselines3 settings that ``MPO`` and ``HO2Online`` share, passed as keywords (SB3's names and
    meanings; the defaults are :data:`SHARED_DEFAULTS` and each algorithm's ``default_settings``)."""

    buffer_size: int  #: replay buffer size (rows)
    learning_starts: int  #: steps collected before learning starts
    batch_size: int  #: minibatch size
    tau: float  #: target update coefficient (1.0: a periodic copy), in (0, 1]
    gamma: float  #: discount factor per primitive step, in (0, 1]
    train_freq: int | tuple[int, str]  #: update every ``train_freq`` steps (int or (int, "step" | "episode"))
    gradient_steps: int  #: gradient steps per update (-1: as many as env steps collected)
    replay_buffer_class: type[ReplayBuffer] | None  #: replay buffer class (None: the algorithm's own)
    replay_buffer_kwargs: dict[str, Any] | None  #: its keyword arguments
    target_update_interval: int  #: gradient steps between target updates
    n_steps: int  #: steps (decisions) per critic target (1: TD(0)); the algorithm computes the targets itself
    dual_learning_rate: float  #: Adam learning rate of the duals (acme: 1e-2)
    max_grad_norm: float  #: gradient norm clip (acme: 40)
    stats_window_size: int  #: window for the rollout logging averages
    tensorboard_log: str | None  #: tensorboard log folder
    policy_kwargs: dict[str, Any] | None  #: keyword arguments for the policy
    verbose: int  #: verbosity (0, 1, 2)
    seed: int | None  #: random seed
    device: th.device | str  #: PyTorch device
    n_step: int  #: deprecated name of ``n_steps``; warns


#: the defaults of the shared settings where the algorithms agree (each algorithm's ``default_settings`` has the rest)
SHARED_DEFAULTS: dict[str, Any] = {
    "buffer_size": 1_000_000,
    "learning_starts": 1000,
    "tau": 1.0,
    "gamma": DEFAULT_GAMMA,
    "gradient_steps": 1,
    "replay_buffer_class": None,
    "replay_buffer_kwargs": None,
    "dual_learning_rate": 1e-2,
    "max_grad_norm": 40.0,
    "stats_window_size": 100,
    "tensorboard_log": None,
    "policy_kwargs": None,
    "verbose": 0,
    "seed": None,
    "device": "auto",
}


class OptionOffPolicyAlgorithm(OffPolicyAlgorithm):
    """The common part of ``MPO`` and ``HO2Online`` (see the module docstring); not an algorithm of its own.

    Subclasses give the defaults of the shared settings that differ between them in ``default_settings``, implement
    ``train`` with one :meth:`_finish_gradient_step` per gradient step and :meth:`_update_target_networks`, create the
    raw dual ``log_temperature`` in ``_setup_model``, and may hook into ``learn``'s set-up
    (:meth:`_on_setup_learn`) and into each stored transition (:meth:`_before_store`, :meth:`_after_store`).

    :param policy: the policy (an alias of ``policy_aliases`` or a class)
    :param env: the environment
    :param learning_rate: learning rate, constant or schedule
    :param supported_action_spaces: the action spaces the algorithm supports
    :param settings: the shared settings (:class:`OffPolicySettings`), each checked here with a one-line error
    """

    #: the algorithm's defaults of the shared settings beyond :data:`SHARED_DEFAULTS`
    default_settings: ClassVar[OffPolicySettings] = {}
    log_temperature: th.Tensor
    n_step = RenamedAttribute("n_steps")

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule,
        supported_action_spaces: tuple[type[spaces.Space], ...],
        **settings: Unpack[OffPolicySettings],
    ) -> None:
        name = type(self).__name__
        unknown = sorted(set(settings) - set(OffPolicySettings.__annotations__))
        if unknown:
            raise TypeError(f"{name}.__init__() got an unexpected keyword argument {unknown[0]!r}")
        given: dict[str, Any] = {**SHARED_DEFAULTS, **self.default_settings, **settings}
        n_step = given.pop("n_step", None)
        if n_step is not None:
            check_int(f"{name}: n_step", n_step, minimum=1)
            warnings.warn(f"{name}: n_step is deprecated, use n_steps (Stable-Baselines3's name)", FutureWarning, stacklevel=3)
            given["n_steps"] = n_step
        for key, minimum in (
            ("batch_size", 1),
            ("buffer_size", 1),
            ("learning_starts", 0),
            ("n_steps", 1),
            ("target_update_interval", 1),
            ("stats_window_size", 1),
        ):
            given[key] = int(check_int(f"{name}: {key}", given[key], minimum=minimum))  # type: ignore[arg-type]
        _check_unit_interval(f"{name}: gamma", given["gamma"])
        _check_unit_interval(f"{name}: tau", given["tau"])
        check_learning_rate(f"{name}: learning_rate", learning_rate)
        check_positive(name, dual_learning_rate=given["dual_learning_rate"], max_grad_norm=given["max_grad_norm"])
        gradient_steps = given["gradient_steps"]
        try:
            gradient_steps = -1 if gradient_steps == -1 else int(check_int("gradient_steps", gradient_steps, minimum=1))  # type: ignore[arg-type]
        except (ValueError, TypeError):
            raise ValueError(
                f"{name}: gradient_steps must be an integer >= 1, or -1 (as many as the env steps collected), "
                f"got {gradient_steps!r}"
            ) from None
        train_freq = given["train_freq"]
        if isinstance(train_freq, numbers.Real):
            train_freq = int(check_int(f"{name}: train_freq", train_freq, minimum=1))  # type: ignore[arg-type]
        super().__init__(
            policy,
            env,
            learning_rate,
            given["buffer_size"],
            given["learning_starts"],
            given["batch_size"],
            given["tau"],
            given["gamma"],
            train_freq,
            gradient_steps,
            action_noise=None,
            replay_buffer_class=given["replay_buffer_class"],
            replay_buffer_kwargs=given["replay_buffer_kwargs"],
            optimize_memory_usage=False,
            n_steps=given["n_steps"],
            policy_kwargs=given["policy_kwargs"],
            stats_window_size=given["stats_window_size"],
            tensorboard_log=given["tensorboard_log"],
            verbose=given["verbose"],
            device=given["device"],
            seed=given["seed"],
            sde_support=False,
            supported_action_spaces=supported_action_spaces,
            support_multi_env=True,
        )
        self.target_update_interval = given["target_update_interval"]
        self.dual_learning_rate = float(given["dual_learning_rate"])
        self.max_grad_norm = float(given["max_grad_norm"])
        self._option_durations: list[int] = []

    # ------------------------------------------------------------------ setup

    def _rename_saved_attributes(self) -> None:
        """Move what ``load`` put under an earlier attribute name (a model saved before a rename) to the current name;
        subclasses call it first in ``_setup_model``."""
        for cls in type(self).__mro__:
            for attribute in vars(cls).values():
                if isinstance(attribute, RenamedAttribute) and attribute.old in self.__dict__:
                    self.__dict__[attribute.new] = self.__dict__.pop(attribute.old)
        if "n_step" in self.replay_buffer_kwargs:
            self.replay_buffer_kwargs["n_steps"] = self.replay_buffer_kwargs.pop("n_step")

    def _setup_model(self) -> None:
        # The subclasses compute their n-step targets themselves (the replay buffer or the update): SB3's own set-up,
        # which warns that a custom replay buffer ignores n_steps, sees n_steps = 1.
        n_steps, self.n_steps = self.n_steps, 1
        try:
            super()._setup_model()
        finally:
            self.n_steps = n_steps
        self._option_durations = []

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        self._on_setup_learn(reset_num_timesteps, env_resets=reset_num_timesteps or self._last_obs is None)
        if self._custom_logger or self.tensorboard_log is not None:
            return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        # Without a log folder SB3's configure() still creates an empty tempdir/SB3-<date-time> folder on every learn()
        # call; a stdout-only (or silent) logger needs no folder.
        self._logger = Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if self.verbose >= 1 else [])
        self._custom_logger = True
        try:
            return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        finally:
            self._custom_logger = False

    def _on_setup_learn(self, reset_num_timesteps: bool, env_resets: bool) -> None:
        """Called by ``learn`` before SB3's set-up (which resets the env where ``env_resets``).

        :param reset_num_timesteps: the run starts anew (counters, logger)
        :param env_resets: the env is reset before the first step (every env's next step starts an episode)
        """

    def learn(
        self: SelfOptionOffPolicyAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfOptionOffPolicyAlgorithm:
        """SB3's ``learn``; the tensorboard run is named after the class unless ``tb_log_name`` says otherwise.

        :param total_timesteps: env steps to collect (option decisions over an option env)
        :param callback: callback(s) called at every step
        :param log_interval: episodes between log dumps
        :param tb_log_name: the tensorboard run's name (None: the class's name, e.g. ``"MPO"``)
        :param reset_num_timesteps: start the step count (and the logger) anew
        :param progress_bar: show a progress bar
        :return: the trained model
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=type(self).__name__ if tb_log_name is None else tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    # ------------------------------------------------------------------ collecting

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        # SB3's add() has no place for what these replay buffers store beside a transition (the executing options, the
        # action masks): the algorithm hands it over just before.
        self._before_store(replay_buffer, dones, infos)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        self._after_store(dones)

    def _before_store(self, replay_buffer: ReplayBuffer, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Hand the replay buffer what it stores beside the transition of this env step (before SB3 adds it).

        :param replay_buffer: the buffer
        :param dones: the step's episode ends
        :param infos: the step's infos
        """

    def _after_store(self, dones: np.ndarray) -> None:
        """Called after each env step's transition is stored.

        :param dones: the step's episode ends
        """

    # ------------------------------------------------------------------ training

    @property
    def temperature(self) -> float:
        """The current E-step temperature eta."""
        return float(dual_value(self.log_temperature.detach()))

    def _finish_gradient_step(self) -> None:
        """Count a gradient step; every ``target_update_interval`` steps update the target networks."""
        self._n_updates += 1
        if self._n_updates % self.target_update_interval == 0:
            self._update_target_networks()

    def _update_target_networks(self) -> None:
        """Move the target networks towards the online ones (Polyak averaging with ``tau``)."""
        raise NotImplementedError

    def _record_train_stats(self, names: Sequence[str], stats: list[th.Tensor]) -> None:
        """Log ``train/n_updates`` and the mean over the gradient steps of each named statistic.

        :param names: the statistics' names (``train/<name>``)
        :param stats: one stacked tensor of the statistics per gradient step
        """
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if stats:
            for name, value in zip(names, th.stack(stats).mean(0).tolist(), strict=True):
                self.logger.record(f"train/{name}", value)

    # ------------------------------------------------------------------ logging of option executions

    def _add_option_durations(self, durations: Iterable[int]) -> None:
        """Keep the lengths (primitive steps) of finished option executions, the last ``stats_window_size`` of them."""
        self._option_durations.extend(durations)
        if len(self._option_durations) > self._stats_window_size:
            del self._option_durations[: -self._stats_window_size]

    def dump_logs(self) -> None:
        """Write the logs, with the mean option execution length (primitive steps) of the recent executions."""
        if self._option_durations:
            self.logger.record("rollout/option_duration_mean", safe_mean(self._option_durations))
        super().dump_logs()

    # ------------------------------------------------------------------ save / load

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfOptionOffPolicyAlgorithm],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfOptionOffPolicyAlgorithm:
        """SB3's ``load``; a model saved under earlier attribute names loads without warnings.

        :param path: the saved model (a zip file)
        :param env: the env to run it on (None: none; ``set_env`` later)
        :param device: PyTorch device
        :param custom_objects: objects to replace on load (SB3's ``custom_objects``)
        :param print_system_info: print the saving and the current system's versions
        :param force_reset: reset the env at the next ``learn``
        :param kwargs: attributes to change on load
        :return: the model
        """
        with _quiet_renames():
            return super().load(  # type: ignore[return-value]
                path,
                env=env,
                device=device,
                custom_objects=custom_objects,
                print_system_info=print_system_info,
                force_reset=force_reset,
                **kwargs,
            )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_option_durations"]
