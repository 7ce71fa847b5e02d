"""The offline trainer's periodic jobs as Stable-Baselines3 callbacks, and what SB3's own callbacks need from it.

:meth:`~sb3_mo2.offline.trainer.OfflineOptionTrainer.learn` runs its validation and periodic checkpoints as the
callbacks below, ahead of the user's callback (anything SB3's algorithms take, converted as
``BaseAlgorithm._init_callback`` converts it, :func:`convert_callback`: a ``BaseCallback``, a list of them, or a
callable ``callback(locals, globals)``). SB3's ``CheckpointCallback``, ``ProgressBarCallback``
and ``CallbackList`` work with the trainer as with an SB3 algorithm: the trainer's ``num_timesteps`` counts
gradient steps, ``learn``'s locals hold ``total_timesteps``, and ``get_env()`` returns :class:`OfflineSteps`.
"""

from __future__ import annotations

from typing import Any, cast

from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback

__all__ = ["OfflineSteps", "PeriodicCheckpointCallback", "ValidationCallback", "convert_callback"]


def convert_callback(callback: Any) -> BaseCallback | None:
    """A callback as SB3's algorithms convert it (``BaseAlgorithm._init_callback``): a list becomes a
    ``CallbackList``, a callable ``callback(locals, globals)`` a ``ConvertCallback``, a ``BaseCallback`` stays.

    :param callback: None, a ``BaseCallback``, a list of them, or a callable
    :return: the callback (None for None)
    :raises TypeError: for anything else
    """
    if callback is None or isinstance(callback, BaseCallback):
        return callback
    if isinstance(callback, list):
        return CallbackList(cast(list[BaseCallback], [convert_callback(c) for c in callback]))
    if callable(callback):
        return ConvertCallback(callback)
    raise TypeError(f"callback must be a BaseCallback, a list of them or a callable, got {type(callback).__name__}")


class OfflineSteps:
    """What an SB3 callback sees as the training env of an offline trainer: one gradient step per callback call
    (``num_envs = 1``), no environment to step (the trainer learns from a dataset)."""

    num_envs = 1

    def __repr__(self) -> str:
        return "OfflineSteps(num_envs=1)"


class ValidationCallback(BaseCallback):
    """Held-out metrics every ``eval_interval`` gradient steps, logged under ``val/`` (the trainer's ``validate``).

    :param eval_interval: gradient steps between validations (>= 1)
    """

    def __init__(self, eval_interval: int) -> None:
        super().__init__(verbose=0)
        self.eval_interval = int(eval_interval)

    def _on_step(self) -> bool:
        if self.num_timesteps % self.eval_interval == 0:
            trainer: Any = self.model  # the offline trainer, not an SB3 algorithm
            trainer.validate(log=True)
        return True


class PeriodicCheckpointCallback(BaseCallback):
    """A resumable trainer checkpoint every ``checkpoint_interval`` gradient steps at the trainer's
    ``checkpoint_path(step)``, keeping the latest ``keep`` of the run (None: all).

    :param checkpoint_interval: gradient steps between checkpoints (>= 1)
    :param keep: how many of the run's periodic checkpoints to keep (None or 0: every one)
    """

    def __init__(self, checkpoint_interval: int, keep: int | None = None) -> None:
        super().__init__(verbose=0)
        self.checkpoint_interval = int(checkpoint_interval)
        self.keep = keep

    def _on_step(self) -> bool:
        step = self.num_timesteps
        if step % self.checkpoint_interval == 0:
            trainer: Any = self.model
            trainer.save(trainer.checkpoint_path(step))
            if self.keep:
                from sb3_mo2.common.outputs import prune_checkpoints

                prune_checkpoints(trainer.checkpoint_dir or "checkpoints", trainer.tb_log_name, self.keep, step)
        return True
