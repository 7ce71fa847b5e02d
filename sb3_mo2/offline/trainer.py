"""Offline option discovery: HO2, HO2-lim and MO2 trained on a Minari dataset (paper section 3, appendix B).

``MO2(dataset)``, ``HO2(dataset)`` and ``HO2(dataset, max_switches=1)`` (HO2-lim) are thin presets of
:class:`OfflineOptionTrainer`. One gradient step samples B snippets of T steps, runs the option networks once,
the HO2 posterior once, and updates the options on ``-(O_bc + O_pred)`` and p~T on ``-O_tran`` with two Adam
optimisers (see :mod:`sb3_mo2.offline.objectives`).
"""

from __future__ import annotations

import inspect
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

from sb3_mo2.common.checks import check_float as _check_float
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
from sb3_mo2.offline.heading import heading_labels
from sb3_mo2.offline.metrics import posterior_metrics
from sb3_mo2.offline.objectives import CENSORED_MODES, compute_losses
from sb3_mo2.options.networks import (
    DEFAULT_FIXED_STD,
    DEFAULT_MEAN_RANGE,
    LIKELIHOODS,
    LOW_LEVEL_STD_MODES,
    LOW_LEVEL_TORSOS,
    check_input_dims,
)
from sb3_mo2.options.policy import OptionPolicy, to_safe_metadata
from sb3_mo2.options.support import PositionSupport
from sb3_mo2.options.transition_model import TransitionModel

__all__ = ["HO2", "METHODS", "MO2", "DatasetMismatchError", "OfflineOptionTrainer", "TrainingInterrupted"]

METHODS = ("mo2", "ho2", "ho2-lim")
#: ``likelihood="auto"`` picks the censored model when more than this share of training steps has an action dimension
#: exactly at a bound (D4RL-style Maze2D data: 82%; unclipped data: 0)
CLIPPED_ACTION_THRESHOLD = 0.01
_TIMING_STEPS = 5  # learn() times this many steps and warns when the whole run would take more than an hour
#: ``low_level_inputs="no_xy"``: pi^L sees every state dimension but the position (dims 0, 1 of these layouts)
NO_XY = "no_xy"
XY_LAYOUTS = ("point", "ant")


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


def _check_layers(name: str, value: Any, minimum: int = 1) -> list[int]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a list of integers, got {value!r}")
    return [int(_check_int(f"{name} entry", v, minimum)) for v in value]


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

    :param dataset: a Minari dataset id, a ``minari.MinariDataset`` or a :class:`~sb3_mo2.data.sequences.SequenceDataset`
    :param method: ``"mo2"`` (O_bc + alpha O_pred), ``"ho2"`` (O_bc) or ``"ho2-lim"`` (O_bc under a switch cap)
    :param alpha: O_pred weight; default 1.0 for MO2 (paper, Maze2D); must be 0 (the default) for HO2 / HO2-lim
    :param m: O_pred's log-density offset: a number (paper: 13 Maze2D, 103 AntMaze) or ``"auto"`` for p~T's
        largest log-density ``-(d/2) log(2 pi sigma_min^2)`` (11.98 for d = 2), which keeps ``log p~T - m <= 0``
    :param max_switches: switch cap N of HO2-lim (default 1 for ``"ho2-lim"``; ``None`` otherwise)
    :param num_options: M (paper: 4)
    :param batch_size: snippets per gradient step (paper: 256 Maze2D, 128 AntMaze)
    :param seq_len: snippet length T (paper: 100); ``None`` takes a given SequenceDataset's own
    :param learning_rate: Adam learning rate of pi^C, pi^L, beta (paper: 3e-4)
    :param transition_learning_rate: Adam learning rate of p~T (paper: 3e-4)
    :param net_arch: hidden layers of the option networks (paper: (256, 256))
    :param controller_component_size: pi^C's per-option component layer (paper: 128)
    :param transition_net_arch: hidden layers of p~T (default: ``net_arch``)
    :param n_components: p~T mixture components (paper: 4)
    :param transition_dims: state dims p~T predicts (default ``(0, 1)``: xy)
    :param sigma_min: p~T's standard deviation floor (paper: 1e-3)
    :param std_min: pi^L's standard deviation floor
    :param std_max: pi^L's standard deviation ceiling
    :param likelihood: pi^L's likelihood of the dataset actions: ``"gaussian"`` (the paper's), ``"censored"`` (a
        Gaussian clipped at the action bounds, :func:`sb3_mo2.options.networks.censored_gaussian_log_prob`) or
        ``"auto"``: censored when more than 1% of the training steps have an action dimension exactly at a bound
        (the choice and that share are recorded in the options' metadata)
    :param mean_range: pi^L's mean range in half-widths of the action bounds (default: 1 for ``"gaussian"``, 5 for
        ``"censored"``)
    :param low_level_net_arch: pi^L's hidden layers when they differ from ``net_arch`` (``None``: ``net_arch``)
    :param low_level_torso: ``"separate"`` (the paper's: one torso per option) or ``"shared"`` (one torso and a head per
        option; cheaper, and every step trains the shared gait features)
    :param low_level_inputs: the state dimensions pi^L sees (``None``: all, the paper's; ``"no_xy"``: all but the
        position x, y of a point or ant maze state); pi^C, beta and p~T always see the full state
    :param low_level_std: pi^L's std, ``"learned"`` (the paper's state-dependent head), ``"state_independent"`` or
        ``"fixed"`` (see :class:`~sb3_mo2.options.networks.LowLevelNetwork`)
    :param low_level_fixed_std: the std of ``low_level_std="fixed"``
    :param execute_mean: the saved options act with pi^L's mean when ``OptionEnv`` runs them (training is unchanged)
    :param heading_warm_start_steps: for this many first steps, option k's pi^L is trained only to clone the steps whose
        x, y displacement over the next ``heading_horizon`` steps points into compass sector k
        (:mod:`sb3_mo2.offline.heading`; 0: off, the paper's start)
    :param heading_weight: weight of the label term ``mean log pi^L(a_t | s_t, o = label_t)`` (and of the controller
        and termination label terms below) in the options loss after the warm start (0: off)
    :param heading_decay_steps: the label term's weight falls linearly to 0 over this many steps after the warm start
        (``None``: constant)
    :param heading_horizon: steps ahead over which the heading labels' displacement is measured
    :param heading_controller_weight: also train pi^C on the labels, ``w_C mean log pi^C(label_t | s_t)``, in the warm
        start and (scaled by ``heading_weight``) after it; with the ``controller`` availability rule a controller then
        starts only options whose heading the data takes at that state (0: off)
    :param heading_termination_weight: also train beta to fire where the label changes, ``w_beta`` times the
        log-likelihood of ``[label_t != label_{t-1}]`` under ``beta(s_t, label_{t-1})`` (0: off)
    :param pred_fraction: MO2's O_pred is estimated on this share of the (b, t) of a batch, drawn uniformly (an
        unbiased estimate; 1: all of them, exact). p~T's pass over ``[B, T, M]`` inputs is the step's largest part
    :param normalize_states: normalise network inputs with the training split's state mean / std
    :param censored_targets: O_tran's treatment of options that do not terminate inside a snippet (``"drop"`` / ``"last"``)
    :param max_grad_norm: clip each optimiser's gradient norm (``None``: no clipping; the paper does not clip)
    :param val_fraction: share of episodes held out for validation
    :param eval_interval: steps between validations (0 / ``None``: never)
    :param n_eval_batches: held-out batches per validation
    :param eval_exploration_episodes: at each validation also run this many episodes of a uniformly random controller
        over the options in the transfer maze (exploration depth, stalled options; 0: off, they are slow)
    :param log_interval: steps between logger dumps (losses are averaged over the interval)
    :param checkpoint_interval: steps between checkpoints (``None``: only when :meth:`save` is called)
    :param checkpoint_dir: where checkpoints go (default ``"checkpoints"`` when ``checkpoint_interval`` is set)
    :param keep_checkpoints: keep only this many of the latest periodic checkpoints of this run name (older ones
        are deleted as new ones are written; ``None``: keep all)
    :param tensorboard_log: tensorboard log root (``None``: no tensorboard)
    :param tb_log_name: run name inside ``tensorboard_log`` (default: the method)
    :param device: ``"auto"``, ``"cpu"``, ``"cuda"``, ...
    :param seed: seeds the networks' initialisation, the data split, the batches and all sampling
    :param verbose: 0 silent, 1 logger output to stdout, 2 also per-validation prints
    """

    def __init__(
        self,
        dataset: Any,
        method: str = "mo2",
        *,
        alpha: float | None = None,
        m: float | str = "auto",
        max_switches: int | None = None,
        num_options: int = 4,
        batch_size: int = 256,
        seq_len: int | None = 100,
        learning_rate: float = 3e-4,
        transition_learning_rate: float = 3e-4,
        net_arch: tuple[int, ...] | list[int] = (256, 256),
        controller_component_size: int = 128,
        transition_net_arch: tuple[int, ...] | list[int] | None = None,
        n_components: int = 4,
        transition_dims: tuple[int, ...] | list[int] = (0, 1),
        sigma_min: float = 1e-3,
        std_min: float = 0.01,
        std_max: float = 2.0,
        likelihood: str = "auto",
        mean_range: float | None = None,
        low_level_net_arch: tuple[int, ...] | list[int] | None = None,
        low_level_torso: str = "separate",
        low_level_inputs: list[int] | tuple[int, ...] | str | None = None,
        low_level_std: str = "learned",
        low_level_fixed_std: float = DEFAULT_FIXED_STD,
        execute_mean: bool = False,
        heading_warm_start_steps: int = 0,
        heading_weight: float = 0.0,
        heading_decay_steps: int | None = None,
        heading_horizon: int = 25,
        heading_controller_weight: float = 0.0,
        heading_termination_weight: float = 0.0,
        pred_fraction: float = 1.0,
        normalize_states: bool = True,
        censored_targets: str = "drop",
        max_grad_norm: float | None = None,
        val_fraction: float = 0.05,
        eval_interval: int | None = 1000,
        n_eval_batches: int = 4,
        eval_exploration_episodes: int = 0,
        log_interval: int = 100,
        checkpoint_interval: int | None = None,
        checkpoint_dir: str | None = None,
        keep_checkpoints: int | None = None,
        tensorboard_log: str | None = None,
        tb_log_name: str | None = None,
        device: str | torch.device = "auto",
        seed: int = 0,
        verbose: int = 1,
    ) -> None:
        method = str(method).lower()
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method == "mo2":
            alpha = 1.0 if alpha is None else _check_float("alpha", alpha, minimum=0.0)
        else:
            if alpha not in (None, 0, 0.0):
                raise ValueError(f"method {method!r} trains on O_bc only (alpha = 0); use method='mo2' for alpha={alpha}")
            alpha = 0.0
        if method == "ho2-lim" and max_switches is None:
            max_switches = 1
        if method == "ho2" and max_switches is not None:
            raise ValueError("method='ho2' has no switch cap; use method='ho2-lim' (or HO2(..., max_switches=N))")
        if max_switches is not None and (
            isinstance(max_switches, bool) or not isinstance(max_switches, int) or max_switches < 0
        ):
            raise ValueError(f"max_switches must be None or an int >= 0, got {max_switches!r}")
        if not (isinstance(m, str) and m == "auto"):
            if isinstance(m, str):
                raise ValueError(f"m must be a number or 'auto', got {m!r}")
            m = _check_float("m", m)
        if censored_targets not in CENSORED_MODES:
            raise ValueError(f"censored_targets must be one of {CENSORED_MODES}, got {censored_targets!r}")
        for name, value in (
            ("batch_size", batch_size),
            ("num_options", num_options),
            ("log_interval", log_interval),
            ("controller_component_size", controller_component_size),
            ("n_components", n_components),
            ("n_eval_batches", n_eval_batches),
        ):
            _check_int(name, value, minimum=1)
        _check_int("seq_len", seq_len, minimum=1, allow_none=True)
        _check_int("checkpoint_interval", checkpoint_interval, minimum=1, allow_none=True)
        _check_int("keep_checkpoints", keep_checkpoints, minimum=1, allow_none=True)
        _check_int("eval_interval", eval_interval, minimum=0, allow_none=True)
        _check_int("eval_exploration_episodes", eval_exploration_episodes, minimum=0)
        if likelihood not in ("auto", *LIKELIHOODS):
            raise ValueError(f"likelihood must be 'auto' or one of {LIKELIHOODS}, got {likelihood!r}")
        _check_float("mean_range", mean_range, positive=True, allow_none=True)
        if low_level_torso not in LOW_LEVEL_TORSOS:
            raise ValueError(f"low_level_torso must be one of {LOW_LEVEL_TORSOS}, got {low_level_torso!r}")
        if low_level_std not in LOW_LEVEL_STD_MODES:
            raise ValueError(f"low_level_std must be one of {LOW_LEVEL_STD_MODES}, got {low_level_std!r}")
        _check_float("low_level_fixed_std", low_level_fixed_std, positive=True)
        if low_level_net_arch is not None:
            low_level_net_arch = _check_layers("low_level_net_arch", low_level_net_arch)
        if isinstance(low_level_inputs, str) and low_level_inputs != NO_XY:
            raise ValueError(f"low_level_inputs must be a list of state dims, None or {NO_XY!r}, got {low_level_inputs!r}")
        _check_int("heading_warm_start_steps", heading_warm_start_steps, minimum=0)
        _check_float("heading_weight", heading_weight, minimum=0.0)
        _check_int("heading_decay_steps", heading_decay_steps, minimum=1, allow_none=True)
        _check_int("heading_horizon", heading_horizon, minimum=1)
        _check_float("heading_controller_weight", heading_controller_weight, minimum=0.0)
        _check_float("heading_termination_weight", heading_termination_weight, minimum=0.0)
        if (heading_controller_weight or heading_termination_weight) and not (heading_weight or heading_warm_start_steps):
            raise ValueError(
                "heading_controller_weight / heading_termination_weight act through the heading labels: also set "
                "heading_weight > 0 or heading_warm_start_steps > 0"
            )
        if not 0.0 < _check_float("pred_fraction", pred_fraction) <= 1.0:
            raise ValueError(f"pred_fraction must be in (0, 1], got {pred_fraction}")
        _check_int("seed", seed)
        _check_int("verbose", verbose, minimum=0)
        for name, value in (
            ("learning_rate", learning_rate),
            ("transition_learning_rate", transition_learning_rate),
            ("sigma_min", sigma_min),
            ("std_min", std_min),
            ("std_max", std_max),
        ):
            _check_float(name, value, positive=True)
        if std_max <= std_min:
            raise ValueError(f"std_max ({std_max}) must be larger than std_min ({std_min})")
        _check_float("max_grad_norm", max_grad_norm, positive=True, allow_none=True)
        if not 0.0 <= _check_float("val_fraction", val_fraction) < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
        net_arch = _check_layers("net_arch", net_arch)
        if transition_net_arch is not None:
            transition_net_arch = _check_layers("transition_net_arch", transition_net_arch)
        transition_dims = _check_layers("transition_dims", transition_dims, minimum=0)
        if not transition_dims:
            raise ValueError("transition_dims must name at least one state dimension")

        self.method = method
        self.alpha = float(alpha)
        self.max_switches = max_switches
        self.num_options = int(num_options)
        self.batch_size = int(batch_size)
        self.learning_rate = float(learning_rate)
        self.transition_learning_rate = float(transition_learning_rate)
        self.net_arch = [int(w) for w in net_arch]
        self.controller_component_size = int(controller_component_size)
        self.transition_net_arch = [int(w) for w in (transition_net_arch if transition_net_arch is not None else net_arch)]
        self.n_components = int(n_components)
        self.transition_dims = [int(d) for d in transition_dims]
        self.sigma_min = float(sigma_min)
        self.std_min = float(std_min)
        self.std_max = float(std_max)
        self.low_level_net_arch = None if low_level_net_arch is None else [int(w) for w in low_level_net_arch]
        self.low_level_torso = low_level_torso
        self.low_level_std = low_level_std
        self.low_level_fixed_std = float(low_level_fixed_std)
        self.execute_mean = bool(execute_mean)
        self.heading_warm_start_steps = int(heading_warm_start_steps)
        self.heading_weight = float(heading_weight)
        self.heading_decay_steps = None if heading_decay_steps is None else int(heading_decay_steps)
        self.heading_horizon = int(heading_horizon)
        self.heading_controller_weight = float(heading_controller_weight)
        self.heading_termination_weight = float(heading_termination_weight)
        self.pred_fraction = float(pred_fraction)
        self.normalize_states = bool(normalize_states)
        self.censored_targets = censored_targets
        self.max_grad_norm = None if max_grad_norm is None else float(max_grad_norm)
        self.val_fraction = float(val_fraction)
        self.eval_interval = int(eval_interval) if eval_interval else 0
        self.n_eval_batches = int(n_eval_batches)
        self.eval_exploration_episodes = int(eval_exploration_episodes)
        self.log_interval = int(log_interval)
        self.checkpoint_interval = None if checkpoint_interval is None else int(checkpoint_interval)
        self.checkpoint_dir = (
            checkpoint_dir if checkpoint_dir is not None else ("checkpoints" if checkpoint_interval else None)
        )
        self.keep_checkpoints = None if keep_checkpoints is None else int(keep_checkpoints)
        self.tensorboard_log = tensorboard_log
        self.tb_log_name = tb_log_name or method
        self.seed = int(seed)
        self.verbose = int(verbose)
        self._device_arg = str(device)
        self.device = resolve_device(device)

        self.dataset = self._make_dataset(dataset, None if seq_len is None else int(seq_len))
        if max(self.transition_dims) >= self.dataset.state_dim:
            raise ValueError(
                f"transition_dims {self.transition_dims} name a dimension beyond the {self.dataset.state_dim}-dim state"
            )
        self.seq_len = int(self.dataset.seq_len)
        self.dataset_id: str | None = dataset if isinstance(dataset, str) else getattr(self.dataset, "dataset_id", None)
        self.clipped_action_fraction = float(self.dataset.clipped_action_fraction())
        if likelihood == "auto":
            likelihood = "censored" if self.clipped_action_fraction > CLIPPED_ACTION_THRESHOLD else "gaussian"
        self.likelihood = likelihood
        self.mean_range = DEFAULT_MEAN_RANGE[likelihood] if mean_range is None else float(mean_range)
        self.low_level_inputs = self._resolve_low_level_inputs(low_level_inputs)
        if self.uses_heading_labels:
            self._check_heading_data()

        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            stats = {"state_mean": self.dataset.state_mean, "state_std": self.dataset.state_std} if normalize_states else {}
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
                execute_mean=self.execute_mean,
                state_layout=self.dataset.state_layout,
                env_id=self.dataset.env_id,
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
            self.options.low_level.set_frame_statistics(self.dataset.train_state_sample(100_000, seed=self.seed))
            # where the training data's x, y went: the "support" availability rule of these heading options
            self.options.position_support = PositionSupport.from_training_split(self.dataset)
        self.m = self.transition_model.max_log_prob if m == "auto" else float(m)
        self._m_arg = m
        self.options_optimizer = torch.optim.Adam(self.options.parameters(), lr=self.learning_rate)
        self.transition_optimizer = torch.optim.Adam(self.transition_model.parameters(), lr=self.transition_learning_rate)

        self._data_rng = np.random.default_rng(np.random.SeedSequence([self.seed, 11]))
        self._torch_gen = torch.Generator(device=self.device).manual_seed(self.seed + 12345)
        self.num_steps = 0
        self.logger: Logger | None = None
        self._val_batches: list[Any] | None = None
        self._maze: Any = None
        self._maze_loaded = False
        self.last_validation: dict[str, float] = {}
        self._update_metadata()

    # ---------------------------------------------------------------------------------------------- setup
    def _make_dataset(self, dataset: Any, seq_len: int | None) -> Any:
        from sb3_mo2.data.sequences import SequenceDataset

        if isinstance(dataset, SequenceDataset):
            if seq_len is not None and int(seq_len) != dataset.seq_len:
                raise ValueError(
                    f"seq_len={seq_len} differs from the SequenceDataset's seq_len={dataset.seq_len}; "
                    "pass seq_len=None to use the dataset's, or rebuild the dataset"
                )
            return dataset
        if isinstance(dataset, (str, os.PathLike)) or (hasattr(dataset, "iterate_episodes") and hasattr(dataset, "id")):
            return SequenceDataset(
                os.fspath(dataset) if isinstance(dataset, os.PathLike) else dataset,
                seq_len=100 if seq_len is None else int(seq_len),
                val_fraction=self.val_fraction,
                seed=self.seed,
            )
        raise TypeError(
            f"dataset must be a Minari dataset id, a minari.MinariDataset or a SequenceDataset, got {type(dataset).__name__}"
        )

    def _resolve_low_level_inputs(self, low_level_inputs: Any) -> list[int] | None:
        """pi^L's input dims for this dataset (``"no_xy"``: all but x, y), with a one-line error for bad dims."""
        state_dim = self.dataset.state_dim
        if self.low_level_torso == "heading_frame" and self.dataset.state_layout != "ant":
            raise ValueError(
                f"low_level_torso='heading_frame' needs an ant maze dataset (x, y and the 27-dim proprioception); "
                f"this dataset's state layout is {self.dataset.state_layout!r}"
            )
        if isinstance(low_level_inputs, str):  # NO_XY, checked in __init__
            if self.dataset.state_layout not in XY_LAYOUTS:
                raise ValueError(
                    f"low_level_inputs={NO_XY!r} needs x, y at state dims 0, 1 (a point or ant maze dataset); "
                    f"this dataset's state layout is {self.dataset.state_layout!r}"
                )
            low_level_inputs = list(range(2, state_dim))
        return check_input_dims(low_level_inputs, state_dim)

    @property
    def uses_heading_labels(self) -> bool:
        """Whether training uses hindsight heading labels (a warm start or the label term)."""
        return self.heading_warm_start_steps > 0 or self.heading_weight > 0

    def _check_heading_data(self) -> None:
        layout = self.dataset.state_layout
        if layout not in XY_LAYOUTS or self.dataset.state_dim < 2:
            raise ValueError(
                f"heading labels (heading_warm_start_steps / heading_weight) need x, y at state dims 0, 1 (a point or ant "
                f"maze dataset); this dataset's state layout is {layout!r}"
            )
        spread = np.asarray(self.dataset.state_std, dtype=np.float64)[:2]
        if not np.all(spread > 1e-5):  # state_std adds 1e-6
            raise ValueError(
                f"heading labels need moving x, y in state dims 0, 1; their std in this dataset is {spread.tolist()}"
            )
        if self.heading_horizon >= self.seq_len:
            raise ValueError(
                f"heading_horizon ({self.heading_horizon}) must be shorter than the snippets (seq_len {self.seq_len})"
            )

    def heading_weight_at(self, step: int) -> float:
        """The label term's weight at gradient step ``step`` (after the warm start; decaying when set)."""
        if step < self.heading_warm_start_steps or self.heading_weight == 0:
            return 0.0
        if self.heading_decay_steps is None:
            return self.heading_weight
        done = (step - self.heading_warm_start_steps) / self.heading_decay_steps
        return self.heading_weight * max(0.0, 1.0 - done)

    @property
    def num_timesteps(self) -> int:
        """Gradient steps done so far (named like SB3's counter, for callbacks)."""
        return self.num_steps

    def get_env(self) -> OfflineSteps:
        """Offline training has no environment; SB3 callbacks get :class:`~sb3_mo2.offline.callbacks.OfflineSteps`
        (one step per call), so that e.g. ``ProgressBarCallback`` counts gradient steps."""
        return OfflineSteps()

    def config(self) -> dict[str, Any]:
        """The constructor arguments of this trainer (without the dataset)."""
        values = {key: getattr(self, key) for key in _CONFIG_KEYS if key not in ("m", "device", "seq_len")}
        values.update(m=self._m_arg, device=self._device_arg, seq_len=self.seq_len)
        return to_safe_metadata(values)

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
        losses = compute_losses(
            self.options,
            self.transition_model,
            batch.states,
            batch.actions,
            batch.episode_start,
            alpha=self.alpha,
            m=self.m,
            max_switches=self.max_switches,
            censored=self.censored_targets,
            generator=self._torch_gen,
            heading_labels=labels,
            heading_weight=weight,
            warm_start=warm_start,
            pred_fraction=self.pred_fraction,
            heading_controller_weight=self.heading_controller_weight,
            heading_termination_weight=self.heading_termination_weight,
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
                if self.num_steps - start_steps == _TIMING_STEPS:
                    self._warn_if_slow(time.time() - start_time, total_steps)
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
    def _validation_batches(self) -> list[Any]:
        if self._val_batches is None:
            try:
                self._val_batches = self.dataset.validation_batches(self.batch_size, self.n_eval_batches, seed=self.seed)
            except ValueError:
                warnings.warn(
                    "no validation episodes (val_fraction=0 or too few episodes): validating on training snippets",
                    stacklevel=2,
                )
                rng = np.random.default_rng(np.random.SeedSequence([self.seed, 13]))
                self._val_batches = [
                    self.dataset.sample(self.batch_size, "train", generator=rng) for _ in range(self.n_eval_batches)
                ]
        return self._val_batches

    def _maze_graph(self) -> Any:
        if not self._maze_loaded:
            self._maze_loaded = True
            env_id = self.dataset.env_id
            if env_id is not None:
                try:
                    from sb3_mo2.data.maze import MazeGraph
                    from sb3_mo2.envs.registration import make_maze_env

                    env = make_maze_env(env_id)
                    self._maze = MazeGraph.from_env(env)
                    env.close()
                except Exception as exc:  # a dataset of an env that is not installed: no junction lift
                    warnings.warn(f"no maze graph for {env_id!r} ({exc}); the junction lift is not computed", stacklevel=2)
        return self._maze

    def validate(self, log: bool = False) -> dict[str, float]:
        """Validation metrics on fixed held-out snippets (unconstrained posterior, docs/metrics.md).

        ``val/switch_rate``, ``val/bc``, ``val/tran_nll``, ``val/junction_lift``, ``val/turn_lift`` (with their visit
        and termination shares); for HO2-lim also ``val/bc_capped``, the BC under the training switch cap. With
        ``eval_exploration_episodes > 0`` also the exploration metrics of the transfer maze of the options' family:
        ``val/exploration_depth``, ``val/exploration_depth_max`` (that many random-controller episodes) and
        ``val/stalled_options``, ``val/stall_fraction`` (5 spawn resets in point mazes, 2 in ant mazes). Uses its own
        randomness, so it does not change the training run.
        """
        batches = self._validation_batches()
        self.options.eval()
        self.transition_model.eval()
        try:
            metrics = posterior_metrics(self.options, self.transition_model, batches, maze=self._maze_graph(), seed=self.seed)
            if self.max_switches is not None:
                capped = posterior_metrics(self.options, None, batches, max_switches=self.max_switches)
                metrics["bc_capped"] = capped["bc"]
                metrics["switch_rate_capped"] = capped["switch_rate"]
            if self.eval_exploration_episodes > 0:
                from sb3_mo2.envs.exploration import exploration_metrics

                metrics.update(exploration_metrics(self.options, n_episodes=self.eval_exploration_episodes, seed=self.seed))
        finally:
            self.options.train()
            self.transition_model.train()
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
        :param overrides: constructor arguments to change (e.g. ``device``, ``tensorboard_log``, ``verbose``;
            changing the math, e.g. ``alpha``, gives a different run)
        """
        payload = read_checkpoint(checkpoint_path)
        config = dict(payload["trainer_config"])
        config.setdefault("likelihood", "gaussian")  # checkpoints of releases before the censored likelihood
        unknown = set(overrides) - set(_CONFIG_KEYS)
        if unknown:
            raise TypeError(f"unknown trainer arguments {sorted(unknown)}")
        config.update(overrides)
        if dataset is None:
            dataset = payload.get("dataset_id")
            if dataset is None:
                raise ValueError("the checkpoint was trained on a dataset object, not a Minari id: pass dataset=")
        method = config.pop("method")
        trainer = cls.__new__(cls)
        OfflineOptionTrainer.__init__(trainer, dataset, method, **config)  # presets (MO2, HO2) share this constructor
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


#: The constructor arguments a checkpoint stores (``config()``), in signature order: derived from the signature, so
#: that a new argument cannot be forgotten here.
_CONFIG_KEYS: tuple[str, ...] = tuple(
    name for name in inspect.signature(OfflineOptionTrainer.__init__).parameters if name not in ("self", "dataset")
)


class MO2(OfflineOptionTrainer):
    """MO2: HO2 plus the predictability objective (``alpha`` O_pred with p~T), paper eq. 9.

    :param dataset: a Minari dataset id, a Minari dataset or a SequenceDataset
    :param alpha: predictability weight (paper: 1.0 Maze2D, 0.2 AntMaze)
    :param kwargs: any other :class:`OfflineOptionTrainer` argument
    """

    def __init__(self, dataset: Any, alpha: float = 1.0, **kwargs: Any) -> None:
        kwargs.pop("method", None)
        super().__init__(dataset, "mo2", alpha=alpha, **kwargs)


class HO2(OfflineOptionTrainer):
    """HO2 (offline): options trained on O_bc only; with ``max_switches=N``, HO2-lim (at most N switches per snippet).

    :param dataset: a Minari dataset id, a Minari dataset or a SequenceDataset
    :param max_switches: ``None`` for HO2; ``N`` for HO2-lim (paper: N = 1, sweep 1, 5, 10)
    :param kwargs: any other :class:`OfflineOptionTrainer` argument
    """

    def __init__(self, dataset: Any, max_switches: int | None = None, **kwargs: Any) -> None:
        method = kwargs.pop("method", None) or ("ho2" if max_switches is None else "ho2-lim")
        super().__init__(dataset, method, max_switches=max_switches, **kwargs)
