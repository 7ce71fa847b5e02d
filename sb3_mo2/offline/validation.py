"""The offline trainer's validation: metrics on fixed held-out snippets, and the source env's maze for the lifts.

:meth:`OfflineOptionTrainer.validate <sb3_mo2.offline.trainer.OfflineOptionTrainer.validate>` computes
:func:`validation_metrics` (every ``eval_interval`` steps through :class:`~sb3_mo2.offline.callbacks.ValidationCallback`)
and logs them under ``val/``. The held-out batches and the maze are read once per trainer; validation draws from its own
generators, so it does not change the training run.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from sb3_mo2.offline.metrics import posterior_metrics

__all__ = ["maze_graph", "validation_batches", "validation_metrics"]


def validation_batches(trainer: Any) -> list[Any]:
    """The trainer's fixed held-out batches (its training snippets when the data have no validation episodes), made once.

    :param trainer: an :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer`
    """
    if trainer._val_batches is None:
        try:
            trainer._val_batches = trainer.dataset.validation_batches(
                trainer.batch_size, trainer.n_eval_batches, seed=trainer.seed
            )
        except ValueError:
            warnings.warn(
                "no validation episodes (val_fraction=0 or too few episodes): validating on training snippets",
                stacklevel=3,
            )
            rng = np.random.default_rng(np.random.SeedSequence([trainer.seed, 13]))
            trainer._val_batches = [
                trainer.dataset.sample(trainer.batch_size, "train", generator=rng) for _ in range(trainer.n_eval_batches)
            ]
    return trainer._val_batches


def maze_graph(trainer: Any) -> Any:
    """The source env's grid geometry for the bottleneck lifts (:func:`sb3_mo2.data.geometry.geometry_of`), read once;
    ``None`` when the env cannot be made here, has no grid, or the option state names no position.

    :param trainer: an :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer`
    """
    if not trainer._maze_loaded:
        trainer._maze_loaded = True
        if trainer.dataset.observation_spec.position_dims is not None:
            from sb3_mo2.data.geometry import geometry_of
            from sb3_mo2.offline.metrics import source_env

            env = source_env(trainer.dataset)
            if env is not None:
                try:
                    trainer._maze = geometry_of(env)
                finally:
                    env.close()
    return trainer._maze


def validation_metrics(trainer: Any) -> dict[str, float]:
    """The metrics of :meth:`OfflineOptionTrainer.validate <sb3_mo2.offline.trainer.OfflineOptionTrainer.validate>`
    (without the ``val/`` prefix), the networks in eval mode and handed back in training mode.

    :param trainer: an :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer`
    """
    batches = validation_batches(trainer)
    options, transition_model = trainer.options, trainer.transition_model
    options.eval()
    transition_model.eval()
    try:
        metrics = posterior_metrics(options, transition_model, batches, maze=maze_graph(trainer), seed=trainer.seed)
        if trainer.max_switches is not None:
            capped = posterior_metrics(options, None, batches, max_switches=trainer.max_switches)
            metrics["bc_capped"] = capped["bc"]
            metrics["switch_rate_capped"] = capped["switch_rate"]
        if trainer.eval_exploration_episodes > 0:
            from sb3_mo2.envs.exploration import exploration_metrics

            metrics.update(exploration_metrics(options, n_episodes=trainer.eval_exploration_episodes, seed=trainer.seed))
    finally:
        options.train()
        transition_model.train()
    return metrics
