"""What the package's MPO-style off-policy algorithms (``MPO`` and ``HO2Online``) share, on Stable-Baselines3's
``OffPolicyAlgorithm``:

- the checks of SB3's constructor arguments, each a one-line ``ValueError`` that names the algorithm;
- ``n_steps`` (SB3's name) for n-step critic targets, which the algorithm computes itself (in its replay buffer or its
  update), and the earlier keyword ``n_step``, which still works and warns;
- a stdout-only (or silent) logger where SB3's ``configure`` would create an empty log folder on every ``learn``;
- ``learn`` with the class's name as the default ``tb_log_name``;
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
from typing import Any, TypeVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean

from sb3_mo2.common.checks import check_float, check_int
from sb3_mo2.common.duals import dual_value

__all__ = ["OptionOffPolicyAlgorithm", "RenamedAttribute", "fast_optimizer_kwargs"]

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


class OptionOffPolicyAlgorithm(OffPolicyAlgorithm):
    """The common part of ``MPO`` and ``HO2Online`` (see the module docstring); not an algorithm of its own.

    Subclasses implement ``train`` with one :meth:`_finish_gradient_step` per gradient step,
    :meth:`_update_target_networks`, and create the raw dual ``log_temperature`` in ``_setup_model``.

    :param policy: the policy (an alias of ``policy_aliases`` or a class)
    :param env: the environment
    :param learning_rate: learning rate, constant or schedule
    :param buffer_size: replay buffer size
    :param learning_starts: steps collected before learning starts
    :param batch_size: minibatch size
    :param tau: target update coefficient (1.0: a periodic copy)
    :param gamma: discount factor (per primitive step)
    :param train_freq: update the model every ``train_freq`` steps (int or (int, "step" | "episode"))
    :param gradient_steps: gradient steps per update (-1: as many as env steps collected)
    :param replay_buffer_class: replay buffer class
    :param replay_buffer_kwargs: its keyword arguments
    :param target_update_interval: gradient steps between target updates
    :param n_steps: steps (decisions) per critic target (1: TD(0)); the subclass computes the targets
    :param dual_learning_rate: Adam learning rate of the duals
    :param max_grad_norm: gradient norm clip
    :param stats_window_size: window for the rollout logging averages
    :param tensorboard_log: tensorboard log folder
    :param policy_kwargs: keyword arguments for the policy
    :param verbose: verbosity (0, 1, 2)
    :param seed: random seed
    :param device: PyTorch device
    :param supported_action_spaces: the action spaces the algorithm supports
    :param positive_settings: further settings that must be finite numbers > 0, by name
    :param n_step: deprecated name of ``n_steps``; warns
    """

    log_temperature: th.Tensor
    n_step = RenamedAttribute("n_steps")

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule,
        buffer_size: int,
        learning_starts: int,
        batch_size: int,
        tau: float,
        gamma: float,
        train_freq: int | tuple[int, str],
        gradient_steps: int,
        replay_buffer_class: type[ReplayBuffer] | None,
        replay_buffer_kwargs: dict[str, Any] | None,
        target_update_interval: int,
        n_steps: int,
        dual_learning_rate: float,
        max_grad_norm: float,
        stats_window_size: int,
        tensorboard_log: str | None,
        policy_kwargs: dict[str, Any] | None,
        verbose: int,
        seed: int | None,
        device: th.device | str,
        supported_action_spaces: tuple[type[spaces.Space], ...],
        positive_settings: dict[str, Any] | None = None,
        n_step: int | None = None,
    ) -> None:
        name = type(self).__name__
        if n_step is not None:
            check_int(f"{name}: n_step", n_step, minimum=1)
            warnings.warn(f"{name}: n_step is deprecated, use n_steps (Stable-Baselines3's name)", FutureWarning, stacklevel=3)
            n_steps = n_step
        ints = {}
        for key, value, minimum in (
            ("batch_size", batch_size, 1),
            ("buffer_size", buffer_size, 1),
            ("learning_starts", learning_starts, 0),
            ("n_steps", n_steps, 1),
            ("target_update_interval", target_update_interval, 1),
            ("stats_window_size", stats_window_size, 1),
        ):
            ints[key] = int(check_int(f"{name}: {key}", value, minimum=minimum))  # type: ignore[arg-type]
        _check_unit_interval(f"{name}: gamma", gamma)
        _check_unit_interval(f"{name}: tau", tau)
        check_learning_rate(f"{name}: learning_rate", learning_rate)
        positive = {"dual_learning_rate": dual_learning_rate, "max_grad_norm": max_grad_norm, **(positive_settings or {})}
        for key, value in positive.items():
            check_float(f"{name}: {key}", value, positive=True)
        try:
            gradient_steps = -1 if gradient_steps == -1 else int(check_int("gradient_steps", gradient_steps, minimum=1))  # type: ignore[arg-type]
        except (ValueError, TypeError):
            raise ValueError(
                f"{name}: gradient_steps must be an integer >= 1, or -1 (as many as the env steps collected), "
                f"got {gradient_steps!r}"
            ) from None
        if isinstance(train_freq, numbers.Real):
            train_freq = int(check_int(f"{name}: train_freq", train_freq, minimum=1))  # type: ignore[arg-type]
        super().__init__(
            policy,
            env,
            learning_rate,
            ints["buffer_size"],
            ints["learning_starts"],
            ints["batch_size"],
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=None,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=False,
            n_steps=ints["n_steps"],
            policy_kwargs=policy_kwargs,
            stats_window_size=ints["stats_window_size"],
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=supported_action_spaces,
            support_multi_env=True,
        )
        self.target_update_interval = ints["target_update_interval"]
        self.dual_learning_rate = float(dual_learning_rate)
        self.max_grad_norm = float(max_grad_norm)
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
