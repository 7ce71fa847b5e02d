"""The generic option-training setting of a dataset no config was written for (``sb3-mo2 train-options --dataset ID``).

The maze configs of ``zoo_configs/`` are tuned for two datasets; any other dataset gets :func:`default_config`: MO2 at a
CPU scale (minutes on one core for small state spaces) with sizes taken from the dataset's spaces and snippet length
from its episodes. The rules, each a starting point rather than a tuned value:

- **networks**: two hidden layers of ``width`` units for pi^C, pi^L, beta and p~T, where ``width`` is 64 when the
  option state and action together have at most 16 dims, 128 up to 64 dims, else 256 (the paper's width); pi^C's
  per-option component layer has ``width / 2`` units (the paper's ratio 128 / 256).
- **state**: the default observation spec (a Box as it is, Discrete one-hot, a Dict as every key but the goal keys);
  p~T predicts every state dim (a spec with ``position_dims`` predicts the position, as the mazes do).
- **snippets**: B = 32 snippets of T steps, T the paper's 100 when at least 90% of the steps lie in episodes of 100
  steps or more, else the largest of 50, 25, 10 that keeps 90% (at least 10); shorter episodes are never sampled.
- **objective**: MO2 with ``alpha = 0.3 / m``, where ``m = (d / 2) log(1 / (2 pi sigma_min^2))`` is p~T's largest
  log-density over the d predicted dims (``m = "auto"``, the predictability offset): a switch then costs about the
  same whatever the state's size, as the paper's own values do (alpha x m = 13 on Maze2D, 20 on AntMaze). The 0.3 is
  the four rooms' (alpha 0.03 at m = 12; at 0.2 MO2 stopped switching there, and on LunarLander-v3 data with m = 48);
  4 options, Adam 3e-4.
- **budget**: 5000 gradient steps, validation and a checkpoint every 1000.

Every value can be overridden on the command line (``--steps``, ``--method``, ``--alpha``, ...) or by writing a config
(``--config``), starting from the one :func:`default_config` returns (``sb3-mo2 train-options --dataset ID
--print-config`` prints it as YAML).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["ALPHA_TIMES_M", "DEFAULT_SEQ_LENS", "default_alpha", "default_config", "default_seq_len", "default_width"]

#: the snippet lengths the generic setting chooses from, longest first (the paper's 100 first)
DEFAULT_SEQ_LENS = (100, 50, 25, 10)
#: the share of a dataset's steps that must lie in episodes at least T steps long for T to be chosen
KEPT_SHARE = 0.9


def default_width(state_dim: int, action_dim: int) -> int:
    """The hidden width of the generic setting for a state of ``state_dim`` and an action of ``action_dim`` dims
    (Discrete actions: their number)."""
    size = int(state_dim) + int(action_dim)
    return 64 if size <= 16 else 128 if size <= 64 else 256


def default_seq_len(episode_lengths: np.ndarray) -> int:
    """The longest of :data:`DEFAULT_SEQ_LENS` such that at least 90% of the steps lie in episodes that long (the
    shortest, 10, when none is).

    :param episode_lengths: the steps (actions) of each episode
    """
    lengths = np.asarray(episode_lengths, dtype=np.int64)
    total = max(int(lengths.sum()), 1)
    for seq_len in DEFAULT_SEQ_LENS:
        if lengths[lengths >= seq_len].sum() >= KEPT_SHARE * total:
            return seq_len
    return DEFAULT_SEQ_LENS[-1]


#: the predictability offset's share the generic alpha keeps: alpha = ALPHA_TIMES_M / m
ALPHA_TIMES_M = 0.3


def default_alpha(predicted_dims: int, sigma_min: float = 1e-3) -> float:
    """The generic MO2 alpha for p~T predicting ``predicted_dims`` state dims: ``ALPHA_TIMES_M / m`` (4 digits).

    :param predicted_dims: d, the dims p~T predicts (every state dim in the generic setting)
    :param sigma_min: p~T's standard deviation floor
    """
    m = -0.5 * predicted_dims * math.log(2 * math.pi * sigma_min**2)
    return float(f"{ALPHA_TIMES_M / m:.4g}")


def _space_dim(space: Any) -> int:
    from sb3_mo2.data.observation_spec import ObservationSpec

    return ObservationSpec.resolve(None, space).dim


def default_config(dataset_id: str) -> dict[str, Any]:
    """The generic option-training config of a Minari dataset (the module docstring's rules), read from its spaces and
    episode lengths without loading its steps.

    :param dataset_id: a local Minari dataset id
    :return: a config mapping (``dataset``, ``method``, ``total_steps`` and trainer settings), as a YAML config holds
    :raises sb3_mo2.data.datasets.DatasetNotFoundError: no such local dataset
    :raises ValueError: spaces that options cannot model (one line)
    """
    import gymnasium as gym

    from sb3_mo2.data.datasets import check_action_space, load_minari_dataset

    dataset = load_minari_dataset(dataset_id)
    check_action_space(dataset.action_space, f"dataset {dataset_id!r}")
    try:
        state_dim = _space_dim(dataset.observation_space)
    except ValueError as exc:
        raise ValueError(f"dataset {dataset_id!r}: {exc}") from None
    action_space = dataset.action_space
    action_dim = int(action_space.n) if isinstance(action_space, gym.spaces.Discrete) else int(np.prod(action_space.shape))
    lengths = np.asarray(
        [int(meta["total_steps"]) for meta in dataset.storage.get_episode_metadata(dataset.episode_indices)], dtype=np.int64
    )
    width = default_width(state_dim, action_dim)
    return {
        "dataset": dataset_id,
        "method": "mo2",
        "total_steps": 5000,
        "alpha": default_alpha(state_dim),  # p~T predicts every state dim: the default spec names no position
        "m": "auto",
        "num_options": 4,
        "batch_size": 32,
        "seq_len": default_seq_len(lengths),
        "learning_rate": 3e-4,
        "transition_learning_rate": 3e-4,
        "net_arch": [width, width],
        "controller_component_size": width // 2,
        "n_components": 4,
        "eval_interval": 1000,
        "n_eval_batches": 4,
        "log_interval": 100,
        "checkpoint_interval": 1000,
        "seed": 0,
    }
