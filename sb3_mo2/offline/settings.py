"""The offline trainer's settings: one frozen dataclass with every setting, its paper default and its check.

:class:`TrainerSettings` is what ``OfflineOptionTrainer(dataset, method, **kwargs)``, ``MO2(dataset, alpha=...)`` and
``HO2(dataset, max_switches=...)`` build from their keywords (or take as ``settings=``). Resolving it is two steps:

- :meth:`TrainerSettings.resolved`: the method's defaults (MO2: ``alpha = 1``; HO2 / HO2-lim: ``alpha = 0``;
  HO2-lim: ``max_switches = 1``) and the defaults that follow other settings (p~T's layers those of the options, the
  run name the method, ...);
- :meth:`TrainerSettings.for_dataset`: what depends on the data (the snippet length of a given ``SequenceDataset``,
  ``likelihood="auto"``, ``mean_range``, ``low_level_inputs="no_xy"``) and the checks that need it.

``trainer.settings`` is the result, and :meth:`TrainerSettings.to_config` is the dict that checkpoints and options
files store (``trainer.config()``). Each invalid value is refused in one line that names the setting.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from sb3_mo2.common.checks import check_float, check_int
from sb3_mo2.offline.objectives import CENSORED_MODES
from sb3_mo2.options.file_format import to_safe_metadata
from sb3_mo2.options.networks import (
    DEFAULT_FIXED_STD,
    DEFAULT_MEAN_RANGE,
    HEADING_MODES,
    LIKELIHOODS,
    LOW_LEVEL_STD_MODES,
    LOW_LEVEL_TORSOS,
    check_input_dims,
)

__all__ = [
    "CLIPPED_ACTION_THRESHOLD",
    "DEFAULT_SEQ_LEN",
    "METHODS",
    "NO_XY",
    "SETTING_NAMES",
    "XY_LAYOUTS",
    "TrainerSettings",
    "check_names",
    "make_settings",
    "yaml_kinds",
]

METHODS = ("mo2", "ho2", "ho2-lim")
#: ``likelihood="auto"`` picks the censored model when more than this share of training steps has an action dimension
#: exactly at a bound (D4RL-style Maze2D data: 82%; unclipped data: 0)
CLIPPED_ACTION_THRESHOLD = 0.01
#: ``low_level_inputs="no_xy"``: pi^L sees every state dimension but the position (dims 0, 1 of these layouts)
NO_XY = "no_xy"
XY_LAYOUTS = ("point", "ant")
#: the snippet length T of the paper (appendix B), also what ``seq_len=None`` gives a dataset loaded by its Minari id
DEFAULT_SEQ_LEN = 100
#: :meth:`TrainerSettings.to_config` writes these last: the key order of every file written before this class, kept so
#: that checkpoints and options files stay byte for byte what the earlier trainer wrote
_CONFIG_LAST = ("m", "device", "seq_len")


def _layers(name: str, value: Any, minimum: int = 1) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a list of integers, got {value!r}")
    return tuple(int(check_int(f"{name} entry", v, minimum)) for v in value)


@dataclass(frozen=True, kw_only=True)
class TrainerSettings:
    """Every setting of :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer`, with the paper's defaults (appendix
    A-B). Building one checks each value (one-line ``ValueError`` naming the setting); ``None`` where a default
    depends on the method or on other settings, filled in by :meth:`resolved`.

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
    :param transition_dims: state dims p~T predicts (default: the observation spec's position dims, x, y of the maze
        presets; every state dim when the spec names no position)
    :param sigma_min: p~T's standard deviation floor (paper: 1e-3)
    :param std_min: pi^L's standard deviation floor
    :param std_max: pi^L's standard deviation ceiling
    :param likelihood: pi^L's likelihood of the dataset actions: ``"gaussian"`` (the paper's), ``"censored"`` (a
        Gaussian clipped at the action bounds, :func:`sb3_mo2.options.networks.censored_gaussian_log_prob`) or
        ``"auto"``: censored when more than 1% of the training steps have an action dimension exactly at a bound
        (the choice and that share are recorded in the options' metadata); Discrete actions always take the
        categorical pi^L (``"auto"`` or ``"categorical"``)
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
    :param low_level_headings: with ``low_level_torso="heading_frame"``: ``"fixed"`` (option k walks the given compass
        heading ``2 pi k / M``) or ``"learned"`` (a heading parameter per option, initialised at random and trained)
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
    :param pred_warmup_steps: MO2 leaves O_pred out for this many first steps (the options form under O_bc alone, as
        HO2's), then weighs it by alpha; beyond the paper (0: from the first step, the paper's)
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
    :param checkpoint_interval: steps between checkpoints (``None``: only when the trainer's ``save`` is called)
    :param checkpoint_dir: where checkpoints go (default ``"checkpoints"`` when ``checkpoint_interval`` is set)
    :param keep_checkpoints: keep only this many of the latest periodic checkpoints of this run name (older ones
        are deleted as new ones are written; ``None``: keep all)
    :param tensorboard_log: tensorboard log root (``None``: no tensorboard)
    :param tb_log_name: run name inside ``tensorboard_log`` and of the periodic checkpoints (default: the method)
    :param device: ``"auto"``, ``"cpu"``, ``"cuda"``, ... (or a ``torch.device``; kept as its name). The trainer
        checks that it exists (:func:`~sb3_mo2.offline.trainer.resolve_device`)
    :param torch_compile: compile pi^L, pi^C, beta and p~T's network pass with ``torch.compile`` for the training step
        (:mod:`sb3_mo2.offline.compiled`: the ant heading setting's CPU step 1.12-1.15x faster, seconds to a minute to
        compile; an eager fallback where compiling fails). Off by default. Stored in files only when on
    :param observation: how the dataset's observations become option states
        (:class:`~sb3_mo2.data.observation_spec.ObservationSpec`, saved with the options): ``None`` (default) for the
        default spec of the observation space (a Box as it is, Discrete one-hot, a Dict as every key but the goal keys),
        a preset name (``"point"`` / ``"ant"``: the paper's maze states), a list of keys (``"observation[0:27]"`` takes a
        slice of one) or a mapping ``{keys: [...], position_dims: [x, y]}``
    :param seed: seeds the networks' initialisation, the data split, the batches and all sampling
    :param verbose: 0 silent, 1 logger output to stdout, 2 also per-validation prints
    """

    method: str = "mo2"
    alpha: float | None = None
    m: float | str = "auto"
    max_switches: int | None = None
    num_options: int = 4
    batch_size: int = 256
    seq_len: int | None = DEFAULT_SEQ_LEN
    learning_rate: float = 3e-4
    transition_learning_rate: float = 3e-4
    net_arch: tuple[int, ...] = (256, 256)
    controller_component_size: int = 128
    transition_net_arch: tuple[int, ...] | None = None
    n_components: int = 4
    transition_dims: tuple[int, ...] | None = None
    sigma_min: float = 1e-3
    std_min: float = 0.01
    std_max: float = 2.0
    likelihood: str = "auto"
    mean_range: float | None = None
    low_level_net_arch: tuple[int, ...] | None = None
    low_level_torso: str = "separate"
    low_level_inputs: tuple[int, ...] | str | None = None
    low_level_std: str = "learned"
    low_level_fixed_std: float = DEFAULT_FIXED_STD
    low_level_headings: str = "fixed"
    execute_mean: bool = False
    heading_warm_start_steps: int = 0
    heading_weight: float = 0.0
    heading_decay_steps: int | None = None
    heading_horizon: int = 25
    heading_controller_weight: float = 0.0
    heading_termination_weight: float = 0.0
    pred_fraction: float = 1.0
    pred_warmup_steps: int = 0
    normalize_states: bool = True
    censored_targets: str = "drop"
    max_grad_norm: float | None = None
    val_fraction: float = 0.05
    eval_interval: int | None = 1000
    n_eval_batches: int = 4
    eval_exploration_episodes: int = 0
    log_interval: int = 100
    checkpoint_interval: int | None = None
    checkpoint_dir: str | os.PathLike[str] | None = None
    keep_checkpoints: int | None = None
    tensorboard_log: str | os.PathLike[str] | None = None
    tb_log_name: str | None = None
    device: str = "auto"
    torch_compile: bool = False
    observation: str | tuple[str, ...] | dict[str, Any] | None = None
    seed: int = 0
    verbose: int = 1

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)  # a frozen dataclass normalises its own fields here only

    def __post_init__(self) -> None:
        """Check every value (in the order the trainer always checked them) and normalise the types (floats, ints,
        tuples of layer widths); a string that is already normal is kept as the same object."""
        method = self.method if self.method in METHODS else str(self.method).lower()
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self._set("method", method)
        if method == "mo2":
            if self.alpha is not None:
                self._set("alpha", check_float("alpha", self.alpha, minimum=0.0))
        elif self.alpha not in (None, 0, 0.0):
            raise ValueError(f"method {method!r} trains on O_bc only (alpha = 0); use method='mo2' for alpha={self.alpha}")
        elif self.alpha is not None:
            self._set("alpha", 0.0)
        max_switches = self.max_switches
        if method == "ho2" and max_switches is not None:
            raise ValueError("method='ho2' has no switch cap; use method='ho2-lim' (or HO2(..., max_switches=N))")
        if max_switches is not None and (
            isinstance(max_switches, bool) or not isinstance(max_switches, int) or max_switches < 0
        ):
            raise ValueError(f"max_switches must be None or an int >= 0, got {max_switches!r}")
        if not (isinstance(self.m, str) and self.m == "auto"):
            if isinstance(self.m, str):
                raise ValueError(f"m must be a number or 'auto', got {self.m!r}")
            self._set("m", check_float("m", self.m))
        if self.censored_targets not in CENSORED_MODES:
            raise ValueError(f"censored_targets must be one of {CENSORED_MODES}, got {self.censored_targets!r}")
        for name in (
            "batch_size",
            "num_options",
            "log_interval",
            "controller_component_size",
            "n_components",
            "n_eval_batches",
        ):
            self._set(name, check_int(name, getattr(self, name), minimum=1))
        for name in ("seq_len", "checkpoint_interval", "keep_checkpoints"):
            self._set(name, check_int(name, getattr(self, name), minimum=1, allow_none=True))
        self._set("eval_interval", check_int("eval_interval", self.eval_interval, minimum=0, allow_none=True))
        self._set("eval_exploration_episodes", check_int("eval_exploration_episodes", self.eval_exploration_episodes, 0))
        if self.likelihood not in ("auto", "categorical", *LIKELIHOODS):
            raise ValueError(f"likelihood must be 'auto', 'categorical' or one of {LIKELIHOODS}, got {self.likelihood!r}")
        self._set("mean_range", check_float("mean_range", self.mean_range, positive=True, allow_none=True))
        if self.low_level_torso not in LOW_LEVEL_TORSOS:
            raise ValueError(f"low_level_torso must be one of {LOW_LEVEL_TORSOS}, got {self.low_level_torso!r}")
        if self.low_level_std not in LOW_LEVEL_STD_MODES:
            raise ValueError(f"low_level_std must be one of {LOW_LEVEL_STD_MODES}, got {self.low_level_std!r}")
        self._set("low_level_fixed_std", check_float("low_level_fixed_std", self.low_level_fixed_std, positive=True))
        if self.low_level_headings not in HEADING_MODES:
            raise ValueError(f"low_level_headings must be one of {HEADING_MODES}, got {self.low_level_headings!r}")
        if self.low_level_headings != "fixed" and self.low_level_torso != "heading_frame":
            raise ValueError("low_level_headings='learned' needs low_level_torso='heading_frame'")
        if self.low_level_net_arch is not None:
            self._set("low_level_net_arch", _layers("low_level_net_arch", self.low_level_net_arch))
        inputs = self.low_level_inputs
        if isinstance(inputs, str) and inputs != NO_XY:
            raise ValueError(f"low_level_inputs must be a list of state dims, None or {NO_XY!r}, got {inputs!r}")
        if inputs is not None and not isinstance(inputs, str) and isinstance(inputs, Iterable):
            self._set("low_level_inputs", tuple(inputs))  # checked against the data's state in for_dataset()
        self._set("execute_mean", bool(self.execute_mean))
        self._set("heading_warm_start_steps", check_int("heading_warm_start_steps", self.heading_warm_start_steps, 0))
        self._set("heading_weight", check_float("heading_weight", self.heading_weight, minimum=0.0))
        self._set("heading_decay_steps", check_int("heading_decay_steps", self.heading_decay_steps, 1, allow_none=True))
        self._set("heading_horizon", check_int("heading_horizon", self.heading_horizon, minimum=1))
        for name in ("heading_controller_weight", "heading_termination_weight"):
            self._set(name, check_float(name, getattr(self, name), minimum=0.0))
        if (self.heading_controller_weight or self.heading_termination_weight) and not (
            self.heading_weight or self.heading_warm_start_steps
        ):
            raise ValueError(
                "heading_controller_weight / heading_termination_weight act through the heading labels: also set "
                "heading_weight > 0 or heading_warm_start_steps > 0"
            )
        self._set("pred_warmup_steps", check_int("pred_warmup_steps", self.pred_warmup_steps, minimum=0))
        pred_fraction = check_float("pred_fraction", self.pred_fraction)
        if not 0.0 < pred_fraction <= 1.0:
            raise ValueError(f"pred_fraction must be in (0, 1], got {pred_fraction}")
        self._set("pred_fraction", pred_fraction)
        self._set("normalize_states", bool(self.normalize_states))
        if not isinstance(self.torch_compile, (bool, np.bool_)):
            raise ValueError(f"torch_compile must be True or False, got {self.torch_compile!r}")
        self._set("torch_compile", bool(self.torch_compile))
        self._set("seed", check_int("seed", self.seed))
        self._set("verbose", check_int("verbose", self.verbose, minimum=0))
        for name in ("learning_rate", "transition_learning_rate", "sigma_min", "std_min", "std_max"):
            self._set(name, check_float(name, getattr(self, name), positive=True))
        if self.std_max <= self.std_min:
            raise ValueError(f"std_max ({self.std_max}) must be larger than std_min ({self.std_min})")
        self._set("max_grad_norm", check_float("max_grad_norm", self.max_grad_norm, positive=True, allow_none=True))
        val_fraction = check_float("val_fraction", self.val_fraction)
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
        self._set("val_fraction", val_fraction)
        self._set("net_arch", _layers("net_arch", self.net_arch))
        if self.transition_net_arch is not None:
            self._set("transition_net_arch", _layers("transition_net_arch", self.transition_net_arch))
        if self.transition_dims is not None:
            self._set("transition_dims", _layers("transition_dims", self.transition_dims, minimum=0))
            if not self.transition_dims:
                raise ValueError("transition_dims must name at least one state dimension")
        self._set("observation", _observation_setting(self.observation))
        self._set("device", self.device if isinstance(self.device, str) else str(self.device))

    # ------------------------------------------------------------------------------------------- resolving
    def resolved(self) -> TrainerSettings:
        """These settings with the defaults that depend on the method and on other settings filled in: ``alpha``
        (1.0 for MO2, 0 for HO2 / HO2-lim), ``max_switches`` (1 for HO2-lim), ``transition_net_arch`` (``net_arch``),
        ``eval_interval`` (``None``: 0, never), ``checkpoint_dir`` (``"checkpoints"`` when ``checkpoint_interval`` is
        set) and ``tb_log_name`` (the method). Resolving resolved settings changes nothing.

        Resolved settings carry their method's values: to reuse them for another method, reset those
        (``dataclasses.replace(settings, method="ho2", alpha=None)``).
        """
        alpha = self.alpha if self.alpha is not None else (1.0 if self.method == "mo2" else 0.0)
        max_switches = 1 if self.method == "ho2-lim" and self.max_switches is None else self.max_switches
        checkpoint_dir = self.checkpoint_dir
        if checkpoint_dir is None and self.checkpoint_interval:
            checkpoint_dir = "checkpoints"
        return dataclasses.replace(
            self,
            alpha=alpha,
            max_switches=max_switches,
            transition_net_arch=self.net_arch if self.transition_net_arch is None else self.transition_net_arch,
            eval_interval=self.eval_interval or 0,
            checkpoint_dir=checkpoint_dir,
            tb_log_name=self.tb_log_name or self.method,
        )

    def for_dataset(self, dataset: Any, clipped_action_fraction: float | None = None) -> TrainerSettings:
        """These settings resolved (:meth:`resolved`) and fitted to a dataset, with the checks that need it.

        ``seq_len`` becomes the dataset's; ``likelihood="auto"`` the censored model when more than
        :data:`CLIPPED_ACTION_THRESHOLD` of the training steps have an action dimension at a bound, else the Gaussian;
        ``mean_range`` that likelihood's default; ``low_level_inputs`` the list of state dims pi^L sees (``"no_xy"``:
        all but x, y). The transition dims, pi^L's inputs and the heading labels are checked against the data's state.

        :param dataset: the :class:`~sb3_mo2.data.sequences.SequenceDataset` the trainer trains on
        :param clipped_action_fraction: the dataset's ``clipped_action_fraction()`` when the caller has it already
        :raises ValueError: a setting that does not fit the data (one line)
        """
        settings = self.resolved()
        state_dim = dataset.state_dim
        spec = dataset.observation_spec
        position = spec.position_dims
        transition_dims = settings.transition_dims
        if transition_dims is None:
            transition_dims = tuple(position) if position is not None else tuple(range(state_dim))
        if max(transition_dims) >= state_dim:
            raise ValueError(f"transition_dims {list(transition_dims)} name a dimension beyond the {state_dim}-dim state")
        likelihood = settings.likelihood
        discrete = bool(getattr(dataset, "discrete_actions", False))
        if discrete:
            if likelihood not in ("auto", "categorical"):
                raise ValueError(
                    f"likelihood {likelihood!r} models Box actions; this dataset's actions are Discrete (a categorical "
                    "pi^L): leave likelihood at 'auto'"
                )
            changed = [n for n in ("mean_range",) if getattr(settings, n) is not None]
            changed += [n for n, d in (("low_level_std", "learned"), ("execute_mean", False)) if getattr(settings, n) != d]
            if settings.low_level_torso == "heading_frame":
                changed.append("low_level_torso='heading_frame'")
            if changed:
                raise ValueError(f"{', '.join(changed)} apply to Box actions; this dataset's actions are Discrete")
            likelihood = "categorical"
        elif likelihood == "categorical":
            raise ValueError("likelihood 'categorical' is for Discrete actions; this dataset's actions are a Box")
        elif likelihood == "auto":
            if clipped_action_fraction is None:
                clipped_action_fraction = float(dataset.clipped_action_fraction())
            likelihood = "censored" if clipped_action_fraction > CLIPPED_ACTION_THRESHOLD else "gaussian"
        mean_range = (
            None if discrete else (DEFAULT_MEAN_RANGE[likelihood] if settings.mean_range is None else settings.mean_range)
        )
        if settings.low_level_torso == "heading_frame" and spec.name != "ant":
            raise ValueError(
                "low_level_torso='heading_frame' needs the ant maze state (observation: ant: x, y and the 27-dim "
                f"proprioception); this dataset's state is {spec.describe()}"
            )
        inputs: Any = settings.low_level_inputs
        if isinstance(inputs, str):  # NO_XY, checked when built
            if position is None:
                raise ValueError(
                    f"low_level_inputs={NO_XY!r} leaves out the position, and this dataset's observation spec names none "
                    f"({spec.describe()}); give position_dims in the observation setting, or list the dims"
                )
            inputs = [d for d in range(state_dim) if d not in position]
        inputs = check_input_dims(inputs, state_dim)
        fitted = dataclasses.replace(
            settings,
            seq_len=int(dataset.seq_len),
            likelihood=likelihood,
            mean_range=mean_range,
            low_level_inputs=None if inputs is None else tuple(inputs),
            transition_dims=tuple(int(d) for d in transition_dims),
        )
        if fitted.uses_heading_labels:
            fitted._check_heading_data(dataset)
        return fitted

    @property
    def uses_heading_labels(self) -> bool:
        """Whether training uses hindsight heading labels (a warm start or the label term)."""
        return self.heading_warm_start_steps > 0 or self.heading_weight > 0

    def heading_weight_at(self, step: int) -> float:
        """The label term's weight at gradient step ``step``: 0 in the warm start, then ``heading_weight``, falling
        linearly to 0 over ``heading_decay_steps`` when that is set.

        :param step: the gradient step
        """
        if step < self.heading_warm_start_steps or self.heading_weight == 0:
            return 0.0
        if self.heading_decay_steps is None:
            return self.heading_weight
        done = (step - self.heading_warm_start_steps) / self.heading_decay_steps
        return self.heading_weight * max(0.0, 1.0 - done)

    def objective_kwargs(self) -> dict[str, Any]:
        """The settings that shape the step's losses, by the names of
        :func:`~sb3_mo2.offline.objectives.compute_losses`' arguments (``m`` is the trainer's resolved offset)."""
        return {
            "alpha": self.alpha,
            "max_switches": self.max_switches,
            "censored": self.censored_targets,
            "pred_fraction": self.pred_fraction,
            "heading_controller_weight": self.heading_controller_weight,
            "heading_termination_weight": self.heading_termination_weight,
        }

    def _check_heading_data(self, dataset: Any) -> None:
        spec = dataset.observation_spec
        if spec.position_dims != (0, 1):
            raise ValueError(
                "heading labels (heading_warm_start_steps / heading_weight) need the position x, y at state dims 0, 1 "
                f"(position_dims [0, 1], as the maze presets have); this dataset's state is {spec.describe()}"
            )
        spread = np.asarray(dataset.state_std, dtype=np.float64)[:2]
        if not np.all(spread > 1e-5):  # state_std adds 1e-6
            raise ValueError(
                f"heading labels need moving x, y in state dims 0, 1; their std in this dataset is {spread.tolist()}"
            )
        if self.seq_len is not None and self.heading_horizon >= self.seq_len:
            raise ValueError(
                f"heading_horizon ({self.heading_horizon}) must be shorter than the snippets (seq_len {self.seq_len})"
            )

    # ------------------------------------------------------------------------------------------- as a config
    def to_config(self) -> dict[str, Any]:
        """The settings as the plain dict that checkpoints (``trainer_config``) and options files
        (``metadata["hyperparameters"]``) store: lists for the layer tuples, in the key order of the earlier files."""
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in _CONFIG_LAST}
        if not self.torch_compile:
            del values["torch_compile"]  # how a run executes, not what it learns: files without it stay as they were
        if self.observation is None:
            del values["observation"]  # the default spec: files of the two maze datasets before specs stay as they were
        if not self.pred_warmup_steps:
            del values["pred_warmup_steps"]  # O_pred from the first step: files from before the setting stay as they were
        if self.low_level_headings == "fixed":
            del values["low_level_headings"]  # the given headings: files from before the setting stay as they were
        values.update((name, getattr(self, name)) for name in _CONFIG_LAST)
        return to_safe_metadata(values)

    @classmethod
    def from_config(cls, config: Mapping[str, Any], **overrides: Any) -> TrainerSettings:
        """Settings from a stored config (:meth:`to_config`; a checkpoint's ``trainer_config``, an options file's
        ``metadata["hyperparameters"]``), with keyword overrides. A setting the file predates takes its default;
        files from before the censored likelihood existed were trained with the Gaussian one.

        :param config: the stored dict
        :param overrides: settings to change (unknown names: ``TypeError``)
        """
        check_names(overrides, "overrides of a stored trainer config")
        values = {"likelihood": "gaussian", **config, **overrides}
        check_names(values, "the stored trainer config")
        return cls(**values)


#: The settings' names, in their order (the trainer's keyword arguments and the YAML configs' trainer keys).
SETTING_NAMES: tuple[str, ...] = tuple(f.name for f in fields(TrainerSettings))
_SETTING_SET = frozenset(SETTING_NAMES)


def check_names(names: Iterable[str], owner: str) -> None:
    """Refuse names that are no :class:`TrainerSettings` field, in one line that names them (and the closest
    settings, for a typo).

    :param names: the keyword names given
    :param owner: who was called, for the message (e.g. ``"MO2()"``)
    :raises TypeError: naming the unknown names
    """
    unknown = sorted(set(names) - _SETTING_SET)
    if not unknown:
        return
    close = sorted({match for name in unknown for match in difflib.get_close_matches(name, SETTING_NAMES, n=2)})
    hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
    listing = ", ".join(repr(name) for name in unknown)
    raise TypeError(f"{owner} got unknown setting(s) {listing}{hint}; the settings are TrainerSettings' fields")


def make_settings(
    method: str | None, settings: TrainerSettings | None, overrides: Mapping[str, Any], owner: str
) -> TrainerSettings:
    """The resolved settings of a trainer call: ``settings`` (default: all defaults) with the keyword ``overrides``
    and ``method`` (``None``: the settings' own) put in, then :meth:`TrainerSettings.resolved`.

    :param method: the method argument
    :param settings: the ``settings=`` argument
    :param overrides: the other keyword arguments (each a :class:`TrainerSettings` field)
    :param owner: who was called, for the messages
    :raises TypeError: an unknown keyword or a ``settings`` of another type
    """
    check_names(overrides, owner)
    values = dict(overrides)
    if method is not None:
        values["method"] = method
    if settings is None:
        return TrainerSettings(**values).resolved()
    if not isinstance(settings, TrainerSettings):
        raise TypeError(f"{owner}: settings must be a TrainerSettings, got {type(settings).__name__}")
    return dataclasses.replace(settings, **values).resolved()


def yaml_kinds() -> dict[str, set[str]]:
    """The trainer keys of a YAML config by the kind of value their field holds: ``"int"``, ``"float"`` and
    ``"list"`` (a list of integers), read from :class:`TrainerSettings`' annotations (``X | None`` counts as X)."""
    kinds: dict[str, set[str]] = {"int": set(), "float": set(), "list": set()}
    for name, hint in typing.get_type_hints(TrainerSettings).items():
        union = typing.get_origin(hint) in (typing.Union, types.UnionType)
        members = set(typing.get_args(hint) if union else (hint,)) - {type(None)}
        if members == {int}:
            kinds["int"].add(name)
        elif members == {float}:
            kinds["float"].add(name)
        elif members == {tuple[int, ...]}:
            kinds["list"].add(name)
    return kinds


def _observation_setting(value: Any) -> Any:
    """The ``observation`` setting in plain values (a spec as its ``to_dict()``, a key list as a tuple), with the
    checks that need no data: a known preset name, the allowed mapping entries."""
    from sb3_mo2.data.observation_spec import ObservationSpec, observation_presets

    if value is None:
        return None
    if isinstance(value, ObservationSpec):
        return value.to_dict()
    if isinstance(value, str):
        if value not in observation_presets():
            raise ValueError(f"observation: unknown preset {value!r}; the presets: {', '.join(observation_presets())}")
        return value
    if isinstance(value, Mapping):
        data = dict(value)
        if "parts" not in data:
            unknown = sorted(set(data) - {"keys", "position_dims", "preset"})
            if unknown:
                raise ValueError(f"observation: unknown entries {unknown}; use keys, position_dims or preset")
            if "keys" in data and data["keys"] is not None:
                data["keys"] = [str(k) for k in data["keys"]]
            if data.get("position_dims") is not None:
                data["position_dims"] = [int(d) for d in data["position_dims"]]
        return data
    if isinstance(value, Iterable) and not isinstance(value, bytes):
        keys = tuple(str(k) for k in value)
        if not keys:
            raise ValueError("observation: an empty list of keys; name at least one, or leave observation unset")
        return keys
    raise ValueError(f"observation must be a preset name, a list of keys or a mapping, got {value!r}")
