"""Offline option discovery: HO2, HO2-lim and MO2 trained on a Minari dataset (paper section 3, appendix B).

``MO2(dataset)``, ``HO2(dataset)`` and ``HO2(dataset, max_switches=1)`` (HO2-lim) are thin presets of
:class:`OfflineOptionTrainer`. One gradient step samples B snippets of T steps, runs the option networks once,
the HO2 posterior once, and updates the options on ``-(O_bc + O_pred)`` and p~T on ``-O_tran`` with two Adam
optimisers (see :mod:`sb3_mo2.offline.objectives`).

This module holds the networks, the optimisers, the step and the ``learn`` loop. The settings, their defaults and
checks are :class:`~sb3_mo2.offline.settings.TrainerSettings`; the checkpoint file, the data fingerprint check and
restoring a run are :mod:`sb3_mo2.offline.checkpoints`; the periodic jobs are :mod:`sb3_mo2.offline.callbacks`;
the held-out metrics are :mod:`sb3_mo2.offline.validation`; training from a YAML config is :mod:`sb3_mo2.offline.config`.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import time
import warnings
from collections import defaultdict
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import HumanOutputFormat, Logger, configure
from stable_baselines3.common.utils import get_latest_run_id
from tqdm.auto import tqdm

from sb3_mo2.common.checks import check_int as _check_int
from sb3_mo2.common.configs import read_config
from sb3_mo2.common.outputs import atomic_torch_save, check_output_dir
from sb3_mo2.offline.callbacks import OfflineSteps, PeriodicCheckpointCallback, ValidationCallback, convert_callback
from sb3_mo2.offline.checkpoints import (
    DatasetMismatchError,
    check_dataset_fingerprint,
    checkpoint_payload,
    read_checkpoint,
    restore,
)
from sb3_mo2.offline.compiled import compile_option_networks, uncompile
from sb3_mo2.offline.heading import heading_labels
from sb3_mo2.offline.objectives import compute_losses
from sb3_mo2.offline.settings import (  # noqa: F401 (CLIPPED_ACTION_THRESHOLD, NO_XY, XY_LAYOUTS: importable here too)
    CLIPPED_ACTION_THRESHOLD,
    DEFAULT_SEQ_LEN,
    METHODS,
    NO_XY,
    SETTING_NAMES,
    XY_LAYOUTS,
    TrainerSettings,
    check_names,
    make_settings,
)
from sb3_mo2.offline.validation import validation_metrics
from sb3_mo2.options.networks import LowLevelNetwork
from sb3_mo2.options.policy import OptionPolicy, to_safe_metadata
from sb3_mo2.options.support import PositionSupport
from sb3_mo2.options.transition_model import TransitionModel

__all__ = [
    "HO2",
    "METHODS",
    "MO2",
    "DatasetMismatchError",
    "OfflineOptionTrainer",
    "TrainerSettings",
    "TrainingInterrupted",
    "resolve_device",
]

_TIMING_STEPS = 5  # learn() times this many steps (after its first) and warns when the run would take more than an hour
#: The settings a checkpoint stores (``config()``): the fields of :class:`TrainerSettings`.
_CONFIG_KEYS: tuple[str, ...] = SETTING_NAMES
#: The settings that read and write as trainer attributes (``trainer.batch_size``); ``m`` and ``device`` are the
#: trainer's own resolved values (p~T's bound for ``m="auto"``, a ``torch.device``), the settings keep what was asked.
_SETTING_ATTRIBUTES = frozenset(SETTING_NAMES) - {"m", "device"}


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during :meth:`OfflineOptionTrainer.learn`, raised between two gradient steps.

    The trainer is in a consistent state (``num_steps`` counts the finished steps), so :meth:`~OfflineOptionTrainer.save`
    writes an exactly resumable checkpoint.

    :param num_steps: the gradient steps done
    :param total_steps: the step count the interrupted :meth:`~OfflineOptionTrainer.learn` call aimed for
    """

    def __init__(self, num_steps: int, total_steps: int) -> None:
        super().__init__(f"interrupted after {num_steps} of {total_steps} gradient steps")
        self.num_steps = num_steps
        self.total_steps = total_steps


def resolve_device(device: str | torch.device) -> torch.device:
    """The torch device of a ``device`` argument, with one-line errors for unknown or unavailable devices.

    :param device: ``"auto"`` (CUDA when available, else CPU), ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...
    """
    if isinstance(device, str) and device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"device {device!r} is not a torch device; use 'auto', 'cpu' or 'cuda'") from None
    if resolved.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device {str(device)!r} was requested but CUDA is not available (torch {torch.__version__} "
                "has no CUDA support or sees no GPU); use device 'cpu' or 'auto'"
            )
        if resolved.index is not None and resolved.index >= torch.cuda.device_count():
            raise ValueError(f"device {str(device)!r}: only {torch.cuda.device_count()} CUDA device(s) are visible")
    elif resolved.type == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise ValueError(f"device {str(device)!r} was requested but MPS is not available; use device 'cpu' or 'auto'")
    return resolved


class OfflineOptionTrainer:
    """Learn options offline with HO2 (``method="ho2"``), HO2-lim (``"ho2-lim"``) or MO2 (``"mo2"``).

    The settings are the fields of :class:`~sb3_mo2.offline.settings.TrainerSettings` (their meaning and paper
    defaults are documented there), given as keywords, as ``settings=TrainerSettings(...)``, or both (the keywords
    then replace the object's values)::

        OfflineOptionTrainer(dataset, "mo2", alpha=0.2, batch_size=32)
        OfflineOptionTrainer(dataset, settings=TrainerSettings(method="mo2", alpha=0.2, batch_size=32))

    :attr:`settings` holds them resolved for the method and the data (frozen); each also reads as an attribute
    (``trainer.batch_size``; layer widths as lists), and assigning one (``trainer.eval_exploration_episodes = 1``)
    replaces :attr:`settings` by a checked copy. ``trainer.m`` is O_pred's offset in use (p~T's bound for
    ``m="auto"``) and ``trainer.device`` the ``torch.device``.

    :param dataset: a Minari dataset id, a ``minari.MinariDataset`` or a :class:`~sb3_mo2.data.sequences.SequenceDataset`
    :param method: ``"mo2"`` (O_bc + alpha O_pred), ``"ho2"`` (O_bc) or ``"ho2-lim"`` (O_bc under a switch cap);
        ``None``: the method of ``settings`` (default ``"mo2"``)
    :param settings: settings to start from (default: the paper's)
    :param kwargs: any :class:`~sb3_mo2.offline.settings.TrainerSettings` field (``alpha``, ``m``, ``max_switches``,
        ``num_options``, ``batch_size``, ``seq_len``, ``net_arch``, ..., ``device``, ``seed``, ``verbose``)
    :raises TypeError: a keyword that is no setting (one line naming it)
    :raises ValueError: a value that is not allowed (one line naming the setting)
    """

    def __init__(
        self, dataset: Any, method: str | None = None, *, settings: TrainerSettings | None = None, **kwargs: Any
    ) -> None:
        resolved = make_settings(method, settings, kwargs, owner=f"{type(self).__name__}()")
        self._settings = resolved
        self.device = resolve_device(resolved.device)
        self.dataset = self._make_dataset(dataset, resolved.seq_len, resolved.observation)
        self.dataset_id: str | None = dataset if isinstance(dataset, str) else getattr(self.dataset, "dataset_id", None)
        self.clipped_action_fraction = float(self.dataset.clipped_action_fraction())
        self._settings = resolved.for_dataset(self.dataset, self.clipped_action_fraction)

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            stats = (
                {"state_mean": self.dataset.state_mean, "state_std": self.dataset.state_std} if self.normalize_states else {}
            )
            self.options = OptionPolicy(
                state_dim=self.dataset.state_dim,
                action_dim=self.dataset.action_dim,
                action_low=self.dataset.action_low,
                action_high=self.dataset.action_high,
                num_options=self.num_options,
                net_arch=self.net_arch,
                controller_component_size=self.controller_component_size,
                std_min=self.std_min,
                std_max=self.std_max,
                likelihood=self.likelihood,
                mean_range=self.mean_range,
                low_level_net_arch=self.low_level_net_arch,
                low_level_torso=self.low_level_torso,
                low_level_inputs=self.low_level_inputs,
                low_level_std=self.low_level_std,
                low_level_fixed_std=self.low_level_fixed_std,
                low_level_headings=self.low_level_headings,
                execute_mean=self.execute_mean,
                observation_spec=self.dataset.observation_spec,
                env_id=self.dataset.env_id,
                action_type="discrete" if self.dataset.discrete_actions else "box",
                action_start=int(getattr(self.dataset.action_space, "start", 0)),
                **stats,
            ).to(self.device)
            self.transition_model = TransitionModel(
                state_dim=self.dataset.state_dim,
                action_dim=self.dataset.action_dim,
                num_options=self.num_options,
                net_arch=self.transition_net_arch,
                n_components=self.n_components,
                target_dims=self.transition_dims,
                sigma_min=self.sigma_min,
                **stats,
            ).to(self.device)
        if self.low_level_torso == "heading_frame":
            # pi^L normalises the ant's yaw-free proprioception itself: statistics of (up to 100k) training states
            low_level = self.options.low_level
            assert isinstance(low_level, LowLevelNetwork)  # the frame torso is a Box pi^L's
            low_level.set_frame_statistics(self.dataset.train_state_sample(100_000, seed=self.seed))
            # where the training data's x, y went: the "support" availability rule of these heading options
            self.options.position_support = PositionSupport.from_training_split(self.dataset)
        self.m = self.transition_model.max_log_prob if self.settings.m == "auto" else float(self.settings.m)
        self.options_optimizer = torch.optim.Adam(self.options.parameters(), lr=self.learning_rate)
        self.transition_optimizer = torch.optim.Adam(self.transition_model.parameters(), lr=self.transition_learning_rate)

        self._data_rng = np.random.default_rng(np.random.SeedSequence([self.seed, 11]))
        self._torch_gen = torch.Generator(device=self.device).manual_seed(self.seed + 12345)
        # torch_compile: the networks compile on the first step, which falls back to eager if that fails
        self._compiled = compile_option_networks(self.options, self.transition_model) if self.torch_compile else []
        self._compile_pending = bool(self._compiled)
        #: seconds of the first compiled step (compiling included); None when not compiled
        self.compile_seconds: float | None = None
        self.num_steps = 0
        self.logger: Logger | None = None
        self._val_batches: list[Any] | None = None
        self._maze: Any = None
        self._maze_loaded = False
        self.last_validation: dict[str, float] = {}
        self._update_metadata()

    # ------------------------------------------------------------------------------------------- settings
    @property
    def settings(self) -> TrainerSettings:
        """The trainer's settings, resolved for its method and data (frozen; :meth:`config` is their stored form)."""
        return self._settings

    def __getattr__(self, name: str) -> Any:
        # only called when normal lookup fails: the settings read as attributes (tuples of widths as lists, as always)
        settings = self.__dict__.get("_settings")
        if settings is not None and name in _SETTING_ATTRIBUTES:
            value = getattr(settings, name)
            return list(value) if isinstance(value, tuple) else value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _SETTING_ATTRIBUTES and "_settings" in self.__dict__:
            self.__dict__["_settings"] = dataclasses.replace(self.__dict__["_settings"], **{name: value})  # checked
        else:
            super().__setattr__(name, value)

    # ---------------------------------------------------------------------------------------------- setup
    def _make_dataset(self, dataset: Any, seq_len: int | None, observation: Any) -> Any:
        from sb3_mo2.data.observation_spec import ObservationSpec
        from sb3_mo2.data.sequences import SequenceDataset

        if isinstance(dataset, SequenceDataset):
            if seq_len is not None and int(seq_len) != dataset.seq_len:
                raise ValueError(
                    f"seq_len={seq_len} differs from the SequenceDataset's seq_len={dataset.seq_len}; "
                    "pass seq_len=None to use the dataset's, or rebuild the dataset"
                )
            if observation is not None:
                wanted = ObservationSpec.resolve(observation, dataset.minari_dataset.observation_space)
                if wanted != dataset.observation_spec:
                    raise ValueError(
                        f"observation={observation!r} gives {wanted.describe()}, but the SequenceDataset was built with "
                        f"{dataset.observation_spec.describe()}; leave observation unset, or rebuild the dataset"
                    )
            return dataset
        if isinstance(dataset, (str, os.PathLike)) or (hasattr(dataset, "iterate_episodes") and hasattr(dataset, "id")):
            return SequenceDataset(
                os.fspath(dataset) if isinstance(dataset, os.PathLike) else dataset,
                seq_len=DEFAULT_SEQ_LEN if seq_len is None else int(seq_len),
                val_fraction=self.val_fraction,
                seed=self.seed,
                observation=observation,
            )
        raise TypeError(
            f"dataset must be a Minari dataset id, a minari.MinariDataset or a SequenceDataset, got {type(dataset).__name__}"
        )

    @property
    def uses_heading_labels(self) -> bool:
        """Whether training uses hindsight heading labels (a warm start or the label term)."""
        return self.settings.uses_heading_labels

    def heading_weight_at(self, step: int) -> float:
        """The label term's weight at gradient step ``step`` (:meth:`TrainerSettings.heading_weight_at`)."""
        return self.settings.heading_weight_at(step)

    @property
    def num_timesteps(self) -> int:
        """Gradient steps done so far (named like SB3's counter, for callbacks)."""
        return self.num_steps

    def get_env(self) -> OfflineSteps:
        """Offline training has no environment; SB3 callbacks get :class:`~sb3_mo2.offline.callbacks.OfflineSteps`
        (one step per call), so that e.g. ``ProgressBarCallback`` counts gradient steps."""
        return OfflineSteps()

    def config(self) -> dict[str, Any]:
        """The trainer's settings as checkpoints and options files store them (:meth:`TrainerSettings.to_config`;
        ``m`` and ``device`` as asked, e.g. ``"auto"``, ``seq_len`` the data's)."""
        return self.settings.to_config()

    def _update_metadata(self) -> None:
        self.options.metadata = to_safe_metadata(
            {
                "method": self.method,
                "alpha": self.alpha,
                "m": self.m,
                "max_switches": self.max_switches,
                "num_steps": self.num_steps,
                "dataset_id": self.dataset_id,
                "seed": self.seed,
                "seq_len": self.seq_len,
                "val_fraction": self.val_fraction,
                "likelihood": self.likelihood,
                "clipped_action_fraction": self.clipped_action_fraction,
                "hyperparameters": self.config(),
                "transition_model": self.transition_model.config(),
            }
        )

    def _setup_logger(self, reset: bool) -> None:
        if self.logger is not None and not reset:
            return
        formats: list[str] = ["stdout"] if self.verbose >= 1 else []
        folder = None
        if self.tensorboard_log is not None:
            latest = get_latest_run_id(self.tensorboard_log, self.tb_log_name)
            run_id = latest if (self.num_steps > 0 and latest > 0) else latest + 1  # continue a resumed run's folder
            folder = os.path.join(self.tensorboard_log, f"{self.tb_log_name}_{run_id}")
            formats.append("tensorboard")
            self.logger = configure(folder, formats)
        else:
            # SB3's configure(None, ...) makes a fresh /tmp/SB3-<date> folder every call even when nothing is written
            # there: build the stdout-only (or silent) logger directly
            self.logger = Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if self.verbose >= 1 else [])

    # ------------------------------------------------------------------------------------------- training
    def train_step(self) -> dict[str, float]:
        """One gradient step on a fresh training batch; returns the step's losses and diagnostics.

        On CPU this turns on ``torch.set_flush_denormal(True)`` (process-wide): the posterior's gradients reach
        option probabilities far below 1e-38, and subnormal floats make the backward pass up to 4x slower
        while carrying nothing the loss could see.
        """
        if self.device.type == "cpu":
            torch.set_flush_denormal(True)
        batch = self.dataset.sample(self.batch_size, "train", generator=self._data_rng).to(self.device)
        self.options.train()
        self.transition_model.train()
        labels, warm_start, weight = None, False, 0.0
        if self.uses_heading_labels:
            warm_start = self.num_steps < self.heading_warm_start_steps
            weight = self.heading_weight_at(self.num_steps)
            if warm_start or weight > 0:
                labels = heading_labels(batch.states[..., :2], self.heading_horizon, self.num_options)
        if not self._compile_pending:
            return self._optimise(batch, labels, warm_start, weight)
        generator_state = self._torch_gen.get_state()
        start = time.perf_counter()
        try:
            stats = self._optimise(batch, labels, warm_start, weight)
        except Exception as exc:  # whatever the compiler raises, the step can run eagerly
            uncompile(self._compiled)
            self._compiled = []
            warnings.warn(
                f"torch_compile: the first compiled step failed ({type(exc).__name__}: {str(exc)[:200]}); training eagerly",
                stacklevel=2,
            )
            self._torch_gen.set_state(generator_state)  # the eager retry draws what the failed step drew
            self.options_optimizer.zero_grad(set_to_none=True)
            self.transition_optimizer.zero_grad(set_to_none=True)
            stats = self._optimise(batch, labels, warm_start, weight)
        else:
            self.compile_seconds = time.perf_counter() - start
            if self.verbose >= 1:
                print(f"torch_compile: the first step (compiling the option networks) took {self.compile_seconds:.1f} s")
        self._compile_pending = False
        return stats

    def _objective_kwargs(self) -> dict[str, Any]:
        """The step's loss settings; alpha 0 during ``pred_warmup_steps``."""
        kwargs = self.settings.objective_kwargs()
        if self.num_steps < self.settings.pred_warmup_steps:
            kwargs["alpha"] = 0.0
        return kwargs

    def _optimise(self, batch: Any, labels: torch.Tensor | None, warm_start: bool, weight: float) -> dict[str, float]:
        """The losses of one batch, their backward pass and both optimiser updates; returns the step's statistics."""
        losses = compute_losses(
            self.options,
            self.transition_model,
            batch.states,
            batch.actions,
            batch.episode_start,
            m=self.m,
            generator=self._torch_gen,
            heading_labels=labels,
            heading_weight=weight,
            warm_start=warm_start,
            **self._objective_kwargs(),
        )
        self.options_optimizer.zero_grad(set_to_none=True)
        self.transition_optimizer.zero_grad(set_to_none=True)
        # the two losses share no parameters (p~T is detached in O_pred, the options in O_tran): one backward
        (losses.options_loss + losses.transition_loss).backward()
        stats = dict(losses.stats)
        if self.max_grad_norm is not None:
            stats["options_grad_norm"] = float(torch.nn.utils.clip_grad_norm_(self.options.parameters(), self.max_grad_norm))
            torch.nn.utils.clip_grad_norm_(self.transition_model.parameters(), self.max_grad_norm)
        self.options_optimizer.step()
        self.transition_optimizer.step()
        return stats

    def learn(
        self,
        total_steps: int,
        progress_bar: bool = True,
        callback: Callable[..., Any] | Any | None = None,
        reset_logger: bool = False,
    ) -> OfflineOptionTrainer:
        """Train until ``total_steps`` gradient steps have been done in total (a resumed trainer continues its count).

        :param total_steps: the target step count (paper: 1e6)
        :param progress_bar: show a tqdm progress bar
        :param callback: called after every step: an SB3 ``BaseCallback`` (e.g. ``CheckpointCallback``,
            ``ProgressBarCallback``), a list of them, or a callable ``callback(locals, globals)``, converted as SB3
            converts it (:func:`~sb3_mo2.offline.callbacks.convert_callback`); returning ``False`` stops training.
            It runs after the trainer's own periodic validation and checkpoint (:mod:`sb3_mo2.offline.callbacks`)
        :param reset_logger: start a new logger / tensorboard run even if one is configured
        :return: self
        :raises TrainingInterrupted: on Ctrl-C (SIGINT, main thread only), after the step under way has finished;
            a second Ctrl-C interrupts at once
        """
        total_steps = _check_int("total_steps", total_steps, minimum=1)
        if total_steps <= self.num_steps:
            warnings.warn(
                f"already trained for {self.num_steps} >= total_steps={total_steps} steps; nothing to do", stacklevel=2
            )
            return self
        self.check_outputs()
        self._setup_logger(reset_logger)
        assert self.logger is not None
        total_timesteps = total_steps  # SB3's name, for callbacks that read it (ProgressBarCallback)
        callbacks = self._callbacks(callback)
        callbacks.init_callback(self)  # type: ignore[arg-type]
        callbacks.on_training_start(locals(), globals())
        accumulated: dict[str, list[float]] = defaultdict(list)
        start_time, start_steps = time.time(), self.num_steps
        timing_start = start_time
        bar = tqdm(total=total_steps, initial=self.num_steps, disable=not progress_bar, desc=f"{self.method} offline")
        interrupted: list[bool] = []
        previous_handler = None
        if threading.current_thread() is threading.main_thread():

            def _on_sigint(signum: int, frame: Any) -> None:
                if interrupted:  # a second Ctrl-C: stop now
                    raise KeyboardInterrupt
                interrupted.append(True)

            previous_handler = signal.signal(signal.SIGINT, _on_sigint)
        try:
            while self.num_steps < total_steps:
                stats = self.train_step()
                self.num_steps += 1
                for key, value in stats.items():
                    accumulated[key].append(value)
                # the first step of a call is left out of the timing: with torch_compile it is the compile
                if self.num_steps - start_steps == 1:
                    timing_start = time.time()
                elif self.num_steps - start_steps == 1 + _TIMING_STEPS:
                    self._warn_if_slow(time.time() - timing_start, total_steps)
                if self.num_steps % self.log_interval == 0 or self.num_steps == total_steps:
                    self._dump_logs(accumulated, start_time, start_steps)
                    accumulated = defaultdict(list)
                bar.update(1)
                bar.set_postfix(bc=f"{stats['bc']:.3f}", switch=f"{stats['switch_rate']:.3f}", refresh=False)
                # validation, the periodic checkpoint, then the user's callback (a None return keeps going)
                callbacks.update_locals(locals())
                if callbacks.on_step() is False:
                    break
                if interrupted:
                    self._update_metadata()
                    raise TrainingInterrupted(self.num_steps, total_steps)
        finally:
            if previous_handler is not None:
                signal.signal(signal.SIGINT, previous_handler)
            bar.close()
            callbacks.on_training_end()
        self._update_metadata()
        return self

    def _callbacks(self, callback: Any) -> CallbackList:
        """The trainer's periodic validation and checkpoint, then ``callback`` (converted as SB3 converts it)."""
        callbacks: list[BaseCallback] = []
        if self.eval_interval:
            callbacks.append(ValidationCallback(self.eval_interval))
        if self.checkpoint_interval:
            callbacks.append(PeriodicCheckpointCallback(self.checkpoint_interval, self.keep_checkpoints))
        user = convert_callback(callback)
        if user is not None:
            callbacks.append(user)
        return CallbackList(callbacks)

    def _warn_if_slow(self, elapsed: float, total_steps: int) -> None:
        """Warn once, early, when the rest of the run will take more than an hour (e.g. the paper's setting on a CPU)."""
        per_step = elapsed / _TIMING_STEPS
        remaining = per_step * (total_steps - self.num_steps)
        if remaining > 3600:
            # the hint only where it would help: a CPU run that is not already at the CPU setting's batch and width
            cpu = read_config("options_pointmaze_cpu")
            cpu_sized = self.batch_size <= cpu["batch_size"] and max(self.net_arch, default=0) <= max(cpu["net_arch"])
            hint = (
                f"; on a CPU use the CPU setting (--config options_pointmaze_cpu / options_antmaze_cpu: "
                f"batch_size={cpu['batch_size']}, net_arch={tuple(cpu['net_arch'])})"
                if self.device.type == "cpu" and not cpu_sized
                else ""
            )
            warnings.warn(
                f"{per_step:.2f} s per gradient step (batch {self.batch_size}x{self.seq_len}, net_arch {self.net_arch}): "
                f"the remaining {total_steps - self.num_steps} steps take about {remaining / 3600:.1f} h{hint}",
                stacklevel=3,
            )

    def _dump_logs(self, accumulated: Mapping[str, list[float]], start_time: float, start_steps: int) -> None:
        assert self.logger is not None
        for key, values in accumulated.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))
        elapsed = max(time.time() - start_time, 1e-9)
        self.logger.record("time/steps_per_second", (self.num_steps - start_steps) / elapsed)
        self.logger.record("time/gradient_steps", self.num_steps)
        self.logger.dump(step=self.num_steps)

    # ------------------------------------------------------------------------------------------ validation
    def validate(self, log: bool = False) -> dict[str, float]:
        """Validation metrics on fixed held-out snippets (unconstrained posterior, docs/metrics.md).

        ``val/switch_rate``, ``val/bc``, ``val/tran_nll``, ``val/junction_lift``, ``val/turn_lift`` (with their visit
        and termination shares); for HO2-lim also ``val/bc_capped``, the BC under the training switch cap. With
        ``eval_exploration_episodes > 0`` also the exploration metrics of the transfer maze of the options' family:
        ``val/exploration_depth``, ``val/exploration_depth_max`` (that many random-controller episodes) and
        ``val/stalled_options``, ``val/stall_fraction`` (5 spawn resets in point mazes, 2 in ant mazes). Uses its own
        randomness, so it does not change the training run.
        """
        metrics = validation_metrics(self)
        self.last_validation = metrics
        if log and self.logger is not None:
            for key, value in metrics.items():
                self.logger.record(f"val/{key}", value)
            self.logger.dump(step=self.num_steps)
        return metrics

    # ---------------------------------------------------------------------------------------- checkpoints
    def checkpoint_path(self, step: int) -> str:
        """Where the checkpoint of ``step`` is written."""
        directory = self.checkpoint_dir or "checkpoints"
        return os.path.join(directory, f"{self.tb_log_name}_checkpoint_{step}_steps.pt")

    def check_outputs(self) -> None:
        """Check, before training, that the periodic checkpoints and tensorboard logs can be written.

        :raises OutputError: one line naming the directory and the problem
        """
        if self.checkpoint_interval:
            check_output_dir(self.checkpoint_dir or "checkpoints", what="checkpoint directory", create=False)
        if self.tensorboard_log is not None:
            check_output_dir(self.tensorboard_log, what="tensorboard log directory", create=False)

    def estimated_checkpoint_bytes(self) -> int:
        """An upper estimate of a checkpoint's size: parameters, Adam's two moments, and 64 KiB of overhead."""
        n = sum(p.numel() * p.element_size() for p in (*self.options.parameters(), *self.transition_model.parameters()))
        return 3 * n + 65536

    def dataset_fingerprint(self) -> dict[str, Any] | None:
        """The training data's fingerprint (:meth:`SequenceDataset.fingerprint`), stored in checkpoints."""
        if not hasattr(self, "_fingerprint"):  # the data do not change: hash them once
            fingerprint = getattr(self.dataset, "fingerprint", None)
            self._fingerprint = fingerprint() if callable(fingerprint) else None
        return self._fingerprint

    def save_options(self, path: str | os.PathLike) -> str:
        """Write the options file (as :meth:`OptionPolicy.save`) atomically; nothing is left behind on failure.

        :param path: destination, conventionally ``*.pt``
        :return: the path
        :raises OutputError: one line naming the file and the reason
        """
        self._update_metadata()
        return atomic_torch_save(self.options.to_payload(), path, what="options file")

    def save(self, path: str | os.PathLike) -> str:
        """Write a resumable checkpoint atomically (temporary file + ``os.replace``, removed again on failure).

        It holds the options (loadable with :meth:`OptionPolicy.load`), p~T, both optimisers, the RNG states,
        the step count, the trainer's configuration and the fingerprint of the training data.

        :param path: destination
        :return: the path
        :raises OutputError: one line naming the file and the reason (disk full, not writable, ...)
        """
        self._update_metadata()
        payload = checkpoint_payload(self)
        return atomic_torch_save(payload, os.fspath(path), what="trainer checkpoint")

    @classmethod
    def resume(
        cls,
        checkpoint_path: str | os.PathLike,
        dataset: Any = None,
        allow_dataset_change: bool = False,
        **overrides: Any,
    ) -> OfflineOptionTrainer:
        """Rebuild a trainer from a checkpoint so that further :meth:`learn` calls continue the run exactly.

        :param checkpoint_path: a file written by :meth:`save` (or by ``checkpoint_interval``)
        :param dataset: the dataset (default: the Minari id saved in the checkpoint)
        :param allow_dataset_change: resume even when the data's fingerprint (episodes, steps, hash of a sample)
            differs from the one in the checkpoint (otherwise a :class:`DatasetMismatchError`)
        :param overrides: settings to change (e.g. ``device``, ``tensorboard_log``, ``verbose``; changing the math,
            e.g. ``alpha``, gives a different run)
        :raises TypeError: an override that is no setting
        """
        check_names(overrides, f"{cls.__name__}.resume()")
        payload = read_checkpoint(checkpoint_path)
        config = dict(payload["trainer_config"])
        if "observation" not in config:
            # a checkpoint from before observation specs: its options say how the state was made
            options_config = payload.get("options", {}).get("config", {})
            config["observation"] = options_config.get("observation_spec") or options_config.get("state_layout")
        settings = TrainerSettings.from_config(config, **overrides)
        if dataset is None:
            dataset = payload.get("dataset_id")
            if dataset is None:
                raise ValueError("the checkpoint was trained on a dataset object, not a Minari id: pass dataset=")
        trainer = cls.__new__(cls)
        OfflineOptionTrainer.__init__(trainer, dataset, settings=settings)  # presets (MO2, HO2) share this constructor
        if not allow_dataset_change:
            check_dataset_fingerprint(payload.get("dataset_fingerprint"), trainer.dataset_fingerprint(), checkpoint_path)
        trainer._load_payload(payload)
        return trainer

    load = resume

    def _load_payload(self, payload: Mapping[str, Any]) -> None:
        restore(self, payload)
        self._update_metadata()

    def __repr__(self) -> str:
        extra = f", max_switches={self.max_switches}" if self.max_switches is not None else ""
        return (
            f"{type(self).__name__}(method={self.method!r}, alpha={self.alpha}, m={self.m:.3g}{extra}, "
            f"options={self.num_options}, batch={self.batch_size}x{self.seq_len}, steps={self.num_steps}, "
            f"dataset={self.dataset!r})"
        )


class MO2(OfflineOptionTrainer):
    """MO2: HO2 plus the predictability objective (``alpha`` O_pred with p~T), paper eq. 9.

    :param dataset: a Minari dataset id, a Minari dataset or a SequenceDataset
    :param alpha: predictability weight (paper: 1.0 Maze2D, 0.2 AntMaze; ``None``: that of ``settings=``, default 1.0)
    :param kwargs: any other :class:`OfflineOptionTrainer` argument (``settings=`` or any setting)
    """

    def __init__(self, dataset: Any, alpha: float | None = None, **kwargs: Any) -> None:
        kwargs.pop("method", None)
        if alpha is not None:
            kwargs["alpha"] = alpha
        super().__init__(dataset, "mo2", **kwargs)


class HO2(OfflineOptionTrainer):
    """HO2 (offline): options trained on O_bc only; with ``max_switches=N``, HO2-lim (at most N switches per snippet).

    :param dataset: a Minari dataset id, a Minari dataset or a SequenceDataset
    :param max_switches: ``None`` for HO2 (or the cap of ``settings=``); ``N`` for HO2-lim (paper: N = 1, sweep 1, 5, 10)
    :param kwargs: any other :class:`OfflineOptionTrainer` argument (``settings=`` or any setting)
    """

    def __init__(self, dataset: Any, max_switches: int | None = None, **kwargs: Any) -> None:
        method = kwargs.pop("method", None)
        settings = kwargs.get("settings")
        if max_switches is not None:
            kwargs["max_switches"] = max_switches
        if not method:  # the method of HO2-style settings; else HO2, or HO2-lim under a cap
            inherited = getattr(settings, "method", "mo2")
            if max_switches is None and inherited != "mo2":
                method = inherited
            else:
                capped = max_switches is not None or getattr(settings, "max_switches", None) is not None
                method = "ho2-lim" if capped else "ho2"
        super().__init__(dataset, method, **kwargs)
