"""One offline option-training run: build or resume the trainer, learn (with a reporting hook), save, evaluate.

:class:`OfflineRun` is the lifecycle that ``sb3-mo2 train-options``, the offline experiment
(:func:`sb3_mo2.experiments.offline.run_offline`) and a sweep's offline trial share::

    run = OfflineRun.start(config, resume=checkpoint_or_none, seed=0, tensorboard_log="tb")
    run.learn(progress_bar=True, report=hook, report_interval=500)
    run.save_files(run_dir)                    # options.pt, transition_model.pt, final_checkpoint.pt
    metrics = run.evaluate(DEFAULT_EVALUATION)  # evaluate_options + the run's own numbers

A resumed run keeps the settings of its checkpoint: only where it writes and how it reports may change
(:data:`RESUMABLE_SETTINGS`). Any other setting asked for, by a config or a keyword, must agree with the checkpoint
(compared as the trainer resolves them, so ``likelihood: auto`` agrees with the censored model it chose); a setting that
disagrees is refused in one line (:class:`ResumeMismatchError`), since it would silently be ignored otherwise.
Resuming then continues the run exactly: it ends bitwise where an uninterrupted run would.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_EVALUATION",
    "RESUMABLE_SETTINGS",
    "RUN_FILES",
    "OfflineRun",
    "ResumeMismatchError",
    "check_resume_agrees",
]

#: The settings a resumed run may change: where it writes (checkpoints, logs), how much it prints, the device.
RESUMABLE_SETTINGS = ("device", "tensorboard_log", "checkpoint_dir", "checkpoint_interval", "keep_checkpoints", "verbose")
#: The final :func:`~sb3_mo2.offline.metrics.evaluate_options` arguments of the offline experiment and of a sweep's
#: offline trial: 16 held-out batches of 64 snippets, 4 CE rollout episodes, seed 0.
DEFAULT_EVALUATION = {"n_val_batches": 16, "batch_size": 64, "n_rollout_episodes": 4, "seed": 0}
#: What :meth:`OfflineRun.save_files` writes into a run's folder.
RUN_FILES = {"options": "options.pt", "transition_model": "transition_model.pt", "checkpoint": "final_checkpoint.pt"}
#: A config's keys that are no trainer setting (the run's data and budget).
_RUN_KEYS = ("dataset", "total_steps")


class ResumeMismatchError(ValueError):
    """Settings asked of a resumed run that disagree with its checkpoint.

    :param message: the one-line message
    :param disagreements: setting -> (asked for, the checkpoint's)
    """

    def __init__(self, message: str, disagreements: Mapping[str, tuple[Any, Any]]) -> None:
        super().__init__(message)
        self.disagreements = dict(disagreements)


def _comparable(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return tuple(_comparable(v) for v in value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def check_resume_agrees(
    trainer: Any,
    requested: Mapping[str, Any],
    checkpoint: str | os.PathLike[str],
    labels: Mapping[str, str] | None = None,
) -> None:
    """Refuse settings asked of a resumed trainer that disagree with its checkpoint (:data:`RESUMABLE_SETTINGS` and
    the config's run keys aside).

    Each setting is compared as the trainer resolves it on the checkpoint's data (the method's defaults, the
    likelihood and mean range ``"auto"`` / ``None`` choose, ``low_level_inputs="no_xy"``), so a config that repeats
    the run's own settings agrees.

    :param trainer: the resumed trainer
    :param requested: the settings asked for (a config and keyword overrides merged)
    :param checkpoint: the checkpoint, for the message
    :param labels: setting -> how the message names it (e.g. ``{"alpha": "--alpha"}``; default: the setting's name)
    :raises ResumeMismatchError: one line naming each setting that disagrees, with both values
    """
    from sb3_mo2.offline.settings import SETTING_NAMES

    current = trainer.settings
    given = {k: v for k, v in requested.items() if k in SETTING_NAMES and k not in RESUMABLE_SETTINGS}
    if not given:
        return
    try:
        fitted = dataclasses.replace(current, **given).for_dataset(trainer.dataset, trainer.clipped_action_fraction)
        asked = {k: getattr(fitted, k) for k in given}
        if given.get("seq_len") is not None:  # fitting takes the data's snippet length: compare the one asked for
            asked["seq_len"] = given["seq_len"]
    except (ValueError, TypeError):  # settings that cannot go together (e.g. HO2 with MO2's alpha): as given
        asked = dict(given)
    differ = {k: (given[k], getattr(current, k)) for k in given if _comparable(asked[k]) != _comparable(getattr(current, k))}
    if differ:
        names = labels or {}
        listed = ", ".join(f"{names.get(k, k)} {a!r} (the checkpoint's: {b!r})" for k, (a, b) in differ.items())
        raise ResumeMismatchError(
            f"{os.fspath(checkpoint)}: a resumed run keeps its checkpoint's settings, and {listed} disagree; leave them "
            "out, or start a new run",
            differ,
        )


@dataclasses.dataclass
class OfflineRun:
    """An offline run: its trainer and budget, where it was resumed from, and its training time.

    :param trainer: the :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer`
    :param total_steps: the gradient steps to reach (None: :meth:`learn` needs them)
    :param resumed_from: the checkpoint the trainer was resumed from (None: built afresh)
    :param earlier_seconds: training time of the run's earlier starts (a resumed run's)
    """

    trainer: Any
    total_steps: int | None = None
    resumed_from: str | None = None
    earlier_seconds: float = 0.0
    _learn_start: float | None = dataclasses.field(default=None, repr=False)
    _learn_seconds: float = dataclasses.field(default=0.0, repr=False)

    @classmethod
    def start(
        cls,
        config: Mapping[str, Any] | None = None,
        resume: str | os.PathLike[str] | None = None,
        total_steps: int | None = None,
        dataset: Any = None,
        allow_dataset_change: bool = False,
        labels: Mapping[str, str] | None = None,
        earlier_seconds: float = 0.0,
        **overrides: Any,
    ) -> OfflineRun:
        """Build the trainer from a config with keyword overrides, or resume it from a checkpoint.

        :param config: an option-training config (``dataset``, ``method``, ``total_steps``, trainer settings;
            :func:`~sb3_mo2.offline.config.load_trainer_config`); with ``resume``, what it asks must agree with the
            checkpoint
        :param resume: a trainer checkpoint to continue (None: a new run)
        :param total_steps: the gradient steps to reach (default: the config's ``total_steps``)
        :param dataset: the dataset (default: the config's; resuming: else the checkpoint's Minari id)
        :param allow_dataset_change: resuming: continue on data whose fingerprint differs from the checkpoint's
        :param labels: setting -> its name in a refusal (e.g. the command line flag)
        :param earlier_seconds: training time before this start (a resumed run's, for :attr:`train_seconds`)
        :param overrides: trainer settings over the config's; resuming, the :data:`RESUMABLE_SETTINGS` among them
            change the run, the others must agree with the checkpoint
        :raises ResumeMismatchError: resuming with settings that disagree with the checkpoint
        """
        from sb3_mo2.offline.config import build_trainer, validate_trainer_config

        config = dict(config or {})
        if dataset is None:
            dataset = overrides.pop("dataset", None) or config.get("dataset")
        else:
            overrides.pop("dataset", None)
        steps = total_steps if total_steps is not None else config.get("total_steps")
        if resume is None:
            values = {**config, **overrides}
            if dataset is not None:
                values["dataset"] = dataset
            trainer, _ = build_trainer(values)
            return cls(trainer, None if steps is None else int(steps), earlier_seconds=earlier_seconds)
        from sb3_mo2.offline.trainer import OfflineOptionTrainer

        requested = validate_trainer_config({k: v for k, v in {**config, **overrides}.items() if k not in _RUN_KEYS})
        changes = {k: v for k, v in overrides.items() if k in RESUMABLE_SETTINGS}
        trainer = OfflineOptionTrainer.resume(resume, dataset=dataset, allow_dataset_change=allow_dataset_change, **changes)
        check_resume_agrees(trainer, requested, resume, labels)
        steps = None if steps is None else int(steps)
        return cls(trainer, steps, resumed_from=os.fspath(resume), earlier_seconds=earlier_seconds)

    # ------------------------------------------------------------------------------------------------ training
    def learn(
        self,
        total_steps: int | None = None,
        progress_bar: bool = False,
        callback: Any = None,
        report: Callable[[Any], Any] | None = None,
        report_interval: int | None = None,
    ) -> OfflineRun:
        """Train to ``total_steps`` (the trainer's periodic checkpoints as its settings say).

        :param total_steps: the gradient steps to reach (default: the run's)
        :param progress_bar: show the trainer's progress bar
        :param callback: an SB3-style callback for the trainer's ``learn``
        :param report: called with the trainer every ``report_interval`` steps before the last one (the hook through
            which a caller reports and checkpoints as the run trains)
        :param report_interval: steps between reports (default: the trainer's ``eval_interval``, else a tenth)
        :return: this run
        """
        from stable_baselines3.common.callbacks import BaseCallback

        from sb3_mo2.offline.callbacks import convert_callback

        if total_steps is None and self.total_steps is None:
            raise ValueError("give the gradient steps to reach (total_steps): the run's config has none")
        total = int(total_steps if total_steps is not None else self.total_steps)  # type: ignore[arg-type]
        self.total_steps = total
        user = convert_callback(callback)
        callbacks = [] if user is None else [user]
        if report is not None:
            hook = report
            interval = int(report_interval or self.trainer.eval_interval or max(1, total // 10))

            class _Report(BaseCallback):
                def _on_step(self) -> bool:
                    step = self.num_timesteps
                    if step % interval == 0 and step < total:
                        hook(self.model)
                    return True

            callbacks.append(_Report())
        self._learn_start = time.time()
        try:
            self.trainer.learn(total, progress_bar=progress_bar, callback=callbacks or None)
        finally:
            self._learn_seconds += time.time() - self._learn_start
            self._learn_start = None
        return self

    @property
    def train_seconds(self) -> float:
        """Training time so far: the earlier starts' and this start's (the current :meth:`learn` call included)."""
        running = 0.0 if self._learn_start is None else time.time() - self._learn_start
        return float(self.earlier_seconds) + self._learn_seconds + running

    # ----------------------------------------------------------------------------------------------- results
    def save_files(self, directory: str | os.PathLike[str]) -> dict[str, Path]:
        """Write the run's files into ``directory`` (:data:`RUN_FILES`): the options, p~T's weights and the trainer's
        resumable checkpoint, each atomically.

        :param directory: the run's folder (made if missing)
        :return: file kind -> its path
        """
        from sb3_mo2.common.outputs import atomic_torch_save

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        paths = {kind: directory / name for kind, name in RUN_FILES.items()}
        self.trainer.save_options(paths["options"])
        transition = self.trainer.transition_model.state_dict()
        atomic_torch_save(transition, paths["transition_model"], what="transition model")
        self.trainer.save(paths["checkpoint"])
        return paths

    def metrics(self, **evaluation: Any) -> dict[str, Any]:
        """:func:`~sb3_mo2.offline.metrics.evaluate_options` of the trained options on held-out snippets.

        :param evaluation: its arguments (``n_val_batches``, ``n_rollout_episodes``, ``seed``, ...)
        """
        from sb3_mo2.offline.metrics import evaluate_options

        trainer = self.trainer
        return evaluate_options(trainer.options, trainer.transition_model, trainer.dataset, **evaluation)

    def evaluate(self, evaluation: Mapping[str, Any] | None = None, config: str | None = None, **extra: Any) -> dict:
        """The run's metrics (:meth:`metrics`) and its own numbers: training minutes, steps, method, alpha, N, seed,
        batch size, snippet length, likelihood and the data's clipped-action share.

        :param evaluation: :meth:`metrics`' arguments (default: :data:`DEFAULT_EVALUATION`)
        :param config: the config's label, recorded after the seed (None: not recorded)
        :param extra: more fields, recorded last
        :return: the metrics
        """
        trainer = self.trainer
        metrics = self.metrics(**(DEFAULT_EVALUATION if evaluation is None else evaluation))
        metrics.update(
            train_minutes=self.train_seconds / 60,
            steps=int(trainer.num_steps),
            method=trainer.method,
            alpha=float(trainer.alpha),
            max_switches=trainer.max_switches,
            seed=int(trainer.seed),
        )
        if config is not None:
            metrics["config"] = config
        metrics.update(
            batch_size=int(trainer.batch_size),
            seq_len=int(trainer.seq_len),
            likelihood=trainer.likelihood,
            clipped_action_fraction=trainer.clipped_action_fraction,
            **extra,
        )
        return metrics
