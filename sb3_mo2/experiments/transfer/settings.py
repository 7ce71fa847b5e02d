"""The settings of one transfer run: a frozen dataclass with every setting, its default and its check.

:class:`TransferSettings` is what :func:`~sb3_mo2.experiments.transfer.run.run_transfer` takes, what
``sb3-mo2 transfer run|flat`` builds from its flags and what a transfer sweep builds from a trial's settings (its
field names are the flags' long names with ``_`` for ``-``). Building one checks each value (one-line ``ValueError``
naming the setting); nothing here imports torch.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sb3_mo2.common.checks import check_float, check_int
from sb3_mo2.common.configs import CONFIG_DIR
from sb3_mo2.common.hyperparams import parse_value
from sb3_mo2.common.registration import TRANSFER_ENV_IDS

__all__ = [
    "ALGOS",
    "DEFAULT_ZOO_CONFIG",
    "DISCRETE_FLAT_ALGOS",
    "ENV_ALIASES",
    "FIXED_KEYS",
    "FLAG_KEYS",
    "MPO_ONLY_FIELDS",
    "SUCCESS_RULES",
    "TransferError",
    "TransferSettings",
    "default_group_name",
    "options_label",
    "parse_hyperparams",
    "resolve_env_id",
    "run_directory",
    "sanitize",
]

#: The rl-zoo3 hyperparameters of MPO (``zoo_configs/mpo.yml``); the transfer entries are keyed by env id.
DEFAULT_ZOO_CONFIG = CONFIG_DIR / "mpo.yml"
#: Short names of the two transfer mazes (``--env point`` is ``--env sb3_mo2/PointMazeTransfer-v0``).
ENV_ALIASES = dict(TRANSFER_ENV_IDS)
#: ``"mpo"``: MPO over frozen options (``transfer run``); the others train on the raw env (``transfer flat``).
ALGOS = ("mpo", "sac", "tqc", "ho2", "dqn", "flat_mpo")
#: the flat algorithms of Discrete action spaces (the others take Box actions)
DISCRETE_FLAT_ALGOS = ("dqn", "flat_mpo")
#: How an episode counts as a success (:func:`~sb3_mo2.experiments.transfer.evaluation.episode_success`).
SUCCESS_RULES = ("auto", "positive_return")
VALUE_LEARNING = ("smdp", "mdp")
#: Hyperparameters with a setting of their own (``hyperparams`` may not set them), with the flag that sets them.
FLAG_KEYS = {
    "gamma": "--gamma",
    "learning_starts": "--learning-starts",
    "value_learning": "--value-learning",
    "seed": "--seed",
    "device": "--device",
}
#: Keyword arguments the harness itself passes (``hyperparams`` may not set them either).
FIXED_KEYS = ("policy", "env", "verbose")
#: The settings of MPO over options only (a flat run refuses them).
MPO_ONLY_FIELDS = (
    "options",
    "decisions",
    "max_option_steps",
    "zoo_config",
    "stall_termination",
    "availability",
    "terminate_unavailable",
    "decision_cost",
)


class TransferError(ValueError):
    """A transfer run that cannot start as asked (one line: an env without what a setting needs, a missing entry)."""


def sanitize(text: str) -> str:
    """A file-name-safe form of ``text``: runs of characters other than letters, digits, ``_``, ``.``, ``-`` become ``-``.

    :param text: any string
    :return: the sanitised string
    """
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "x"


def options_label(spec: str) -> str:
    """The options part of a default run name: ``pretrained:pointmaze_mo2`` -> ``pretrained-pointmaze_mo2``,
    ``scripted:corridor`` -> ``scripted-corridor``, ``runs/mo2/options.pt`` -> ``runs-mo2-options``.

    :param spec: the options argument
    :return: a file-name-safe label
    """
    if spec.endswith(".pt"):
        spec = spec[: -len(".pt")]
    return sanitize(spec)


def resolve_env_id(env: str) -> tuple[str, str]:
    """The Gymnasium id of an ``env`` setting and the label runs are named and grouped by.

    :param env: a Gymnasium id, or ``point`` / ``ant`` for the transfer mazes
    :return: ``(env_id, label)``: a transfer maze is labelled ``point`` / ``ant`` whichever way it was named
    """
    if env in ENV_ALIASES:
        return ENV_ALIASES[env], env
    for alias, env_id in ENV_ALIASES.items():
        if env == env_id:
            return env_id, alias
    return env, env


def parse_hyperparams(pairs: Sequence[str]) -> dict[str, Any]:
    """``["epsilon=0.5", "batch_size=16"]`` -> ``{"epsilon": 0.5, "batch_size": 16}``.

    :param pairs: ``key=value`` strings
    :return: the hyperparameters
    :raises ValueError: for an item without ``=``, a key with its own flag (``FLAG_KEYS``) or one in ``FIXED_KEYS``
    """
    parsed: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--hyperparams expects key=value items, got {pair!r}")
        parsed[key] = parse_value(value)
    _check_hyperparam_keys(parsed, "--hyperparams")
    return parsed


def _check_hyperparam_keys(hyperparams: Mapping[str, Any], where: str) -> None:
    for key in hyperparams:
        if not isinstance(key, str) or not key:
            raise ValueError(f"{where}: keys must be algorithm keyword names, got {key!r}")
        if key in FLAG_KEYS:
            raise ValueError(f"{where} {key}=...: use the {FLAG_KEYS[key]} flag instead (the setting {key})")
        if key in FIXED_KEYS:
            raise ValueError(f"{where} {key}=...: {key} is set by the harness")


def _stall(value: Any) -> tuple[int, float] | None:
    if value is None:
        return None
    if isinstance(value, str):
        from sb3_mo2.options.stall import parse_stall_termination

        return parse_stall_termination(value)
    if isinstance(value, Sequence) and len(value) == 2:
        window = check_int("stall_termination window", value[0], minimum=1)
        distance = check_float("stall_termination distance", value[1], minimum=0.0)
        return int(window), float(distance)  # type: ignore[arg-type]
    raise ValueError(f"stall_termination must be WINDOW,DISTANCE (e.g. 50,0.05) or [window, distance], got {value!r}")


def _number(name: str, value: Any, **kwargs: Any) -> float | None:
    """A float setting; numeric strings (YAML reads ``1e-3`` as a string) count as numbers."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError(f"{name} must be a number, got {value!r}") from None
    return check_float(name, value, **kwargs)


@dataclass(frozen=True, kw_only=True)
class TransferSettings:
    """One transfer run: MPO over frozen options (``algo="mpo"``, ``sb3-mo2 transfer run``) or a flat baseline on the
    raw env (``"sac"``, ``"tqc"``, ``"ho2"`` from scratch; ``sb3-mo2 transfer flat``). ``None`` where the default is
    the zoo entry's or the algorithm's own.

    :param env: a Gymnasium id (``sb3_mo2/PointMazeTransfer-v0``, ``LunarLander-v3``, ...), or ``point`` / ``ant`` for
        the two transfer mazes
    :param eval_freq: agent steps between evaluations (option decisions for MPO over options, env steps for flat runs)
    :param algo: ``"mpo"`` (over options), ``"sac"``, ``"tqc"`` (sb3-contrib) or ``"ho2"`` (``HO2Online``) for Box
        actions; ``"dqn"`` (SB3's DQN) or ``"flat_mpo"`` (``MPO`` over the primitive actions) for Discrete actions
    :param options: options file, ``pretrained:<name>`` or ``scripted:<name>`` (MPO; default: the zoo entry's)
    :param decisions: option decisions to train for (MPO over options)
    :param steps: env steps to train for (flat runs)
    :param seed: seeds the algorithm; the evaluation's reset seeds follow from it
    :param eval_episodes: episodes per evaluation mode (greedy and stochastic)
    :param train_time_limit: primitive steps per training episode (``None``: the env's registered limit)
    :param flip_termination: end training episodes when the ant flips (``sb3_mo2.ant.FlipTermination``; only for
        envs it accepts: an ant maze); the evaluation env is the task's, unchanged
    :param gamma: discount per primitive step (default: the zoo entry's, else the algorithm's)
    :param learning_starts: agent steps before learning starts (default: the zoo entry's, else the algorithm's)
    :param hyperparams: algorithm keyword overrides, over the zoo entry's (rl-zoo3 string forms allowed:
        ``policy_kwargs`` strings are evaluated with ``nn`` = ``torch.nn``, ``lin_<x>`` schedules)
    :param value_learning: MPO's ``"smdp"`` or ``"mdp"`` value learning
    :param max_option_steps: ``OptionEnv``'s cap on an execution (default: the zoo entry's, else 100)
    :param zoo_config: the rl-zoo3 file of MPO's hyperparameters (``None``: ``zoo_configs/mpo.yml`` where it has an
        entry for the env, else MPO's defaults); a file given here must have an entry for the env
    :param stall_termination: ``OptionEnv`` stall termination, ``(window, distance)`` or ``"WINDOW,DISTANCE"``
    :param availability: ``OptionEnv`` availability rule for options without their own (``"none"``: off, and the zoo
        entry's ``terminate_unavailable`` with it; default: the zoo entry's)
    :param terminate_unavailable: an execution also ends where its option is not available
    :param decision_cost: subtracted from every option execution's reward (default: the zoo entry's, else 0)
    :param success: how an episode counts as a success: ``"auto"``, the env's own ``info["is_success"]`` (or
        ``info["success"]``, as the gymnasium-robotics mazes report it) at the episode's last step, and no success
        at all (empty cells) for an env that reports neither; ``"positive_return"``: terminated with a return > 0,
        for sparse-reward goal tasks whose only reward comes at the goal
    :param out: the runs' folder (the run's folder is ``<out>/<name>_seed<seed>``)
    :param name: the run group (default: from the env, options and settings, :func:`default_group_name`)
    :param threads: torch threads
    :param device: the torch device
    :param verbose: 1 prints a line per evaluation and one at the end
    """

    env: str
    eval_freq: int
    algo: str = "mpo"
    options: str | None = None
    decisions: int | None = None
    steps: int | None = None
    seed: int = 0
    eval_episodes: int = 20
    train_time_limit: int | None = 5000
    flip_termination: bool = False
    gamma: float | None = None
    learning_starts: int | None = None
    hyperparams: dict[str, Any] = field(default_factory=dict)
    value_learning: str = "smdp"
    max_option_steps: int | None = None
    zoo_config: str | None = None
    stall_termination: tuple[int, float] | None = None
    availability: str | None = None
    terminate_unavailable: bool = False
    decision_cost: float | None = None
    success: str = "auto"
    out: str = "benchmarks/output/transfer"
    name: str | None = None
    threads: int = 1
    device: str = "auto"
    verbose: int = 1

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)  # a frozen dataclass normalises its own fields here only

    def __post_init__(self) -> None:
        """Check every value and normalise the types (ints, floats, tuples, paths as strings)."""
        if not isinstance(self.env, str) or not self.env.strip():
            raise ValueError(f"env must be a Gymnasium id (or point / ant), got {self.env!r}")
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        for name in ("eval_freq", "eval_episodes", "threads"):
            self._set(name, check_int(name, getattr(self, name), minimum=1))
        for name in ("decisions", "steps", "train_time_limit", "max_option_steps"):
            self._set(name, check_int(name, getattr(self, name), minimum=1, allow_none=True))
        self._set("learning_starts", check_int("learning_starts", self.learning_starts, minimum=0, allow_none=True))
        self._set("seed", check_int("seed", self.seed))
        self._set("verbose", check_int("verbose", self.verbose, minimum=0))
        gamma = _number("gamma", self.gamma, allow_none=True)
        if gamma is not None and not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        self._set("gamma", gamma)
        self._set("decision_cost", _number("decision_cost", self.decision_cost, minimum=0.0, allow_none=True))
        for name in ("flip_termination", "terminate_unavailable"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.hyperparams, Mapping):
            raise ValueError(f"hyperparams must be a mapping of algorithm keyword -> value, got {self.hyperparams!r}")
        self._set("hyperparams", dict(self.hyperparams))
        _check_hyperparam_keys(self.hyperparams, "hyperparams")
        if self.value_learning not in VALUE_LEARNING:
            raise ValueError(f"value_learning must be one of {', '.join(VALUE_LEARNING)}, got {self.value_learning!r}")
        if self.success not in SUCCESS_RULES:
            raise ValueError(f"success must be one of {', '.join(SUCCESS_RULES)}, got {self.success!r}")
        self._set("stall_termination", _stall(self.stall_termination))
        for name in ("options", "availability", "name", "zoo_config", "out"):
            value = getattr(self, name)
            if isinstance(value, os.PathLike):
                value = os.fspath(value)
            if value is not None and (not isinstance(value, str) or not value):
                raise ValueError(f"{name} must be a non-empty string, got {value!r}")
            self._set(name, value)
        self._set("device", self.device if isinstance(self.device, str) else str(self.device))
        if self.algo == "mpo":
            if self.decisions is None:
                raise ValueError("decisions is needed: the option decisions MPO over options trains for")
            if self.steps is not None:
                raise ValueError("steps is for flat runs (algo sac / tqc / ho2); MPO over options trains for decisions")
        else:
            if self.steps is None:
                raise ValueError(f"steps is needed: the env steps algo {self.algo!r} trains for")
            given = [n for n in MPO_ONLY_FIELDS if getattr(self, n) not in (None, False)]
            if self.value_learning != "smdp":
                given.append("value_learning")
            if given:
                raise ValueError(f"{', '.join(given)}: for MPO over options (algo 'mpo'), not algo {self.algo!r}")

    # ------------------------------------------------------------------------------------------------ derived
    @property
    def env_id(self) -> str:
        """The Gymnasium id of :attr:`env` (the aliases resolved)."""
        return resolve_env_id(self.env)[0]

    @property
    def env_label(self) -> str:
        """The env as runs are named and grouped: ``point`` / ``ant`` for the transfer mazes, else the id."""
        return resolve_env_id(self.env)[1]

    @property
    def total_steps(self) -> int:
        """The agent steps to train for: ``decisions`` (MPO over options) or ``steps`` (flat)."""
        return int(self.decisions if self.algo == "mpo" else self.steps)  # type: ignore[arg-type]

    @property
    def command(self) -> str:
        """``"run"`` (MPO over options) or ``"flat"``: the ``sb3-mo2 transfer`` command of these settings."""
        return "run" if self.algo == "mpo" else "flat"

    def replace(self, **changes: Any) -> TransferSettings:
        """A copy with some settings changed (checked again).

        :param changes: settings to change
        """
        return dataclasses.replace(self, **changes)

    def to_argv(self) -> list[str]:
        """The ``sb3-mo2 transfer`` arguments of these settings (what a run started from Python records as its
        command in ``summary.json``): the command, then every setting that differs from its default (``verbose``,
        which changes what is printed only, has no flag).

        :return: the arguments after ``sb3-mo2 transfer``
        """
        argv = [self.command]
        defaults = {f.name: f.default for f in fields(self) if f.default is not dataclasses.MISSING}
        required = {"env", "eval_freq", "decisions" if self.algo == "mpo" else "steps"}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "hyperparams":
                if value:
                    argv += ["--hyperparams", *(f"{k}={_hyperparam_text(v)}" for k, v in value.items())]
                continue
            if f.name == "verbose":
                continue
            if f.name == "algo":
                if self.algo != "mpo":
                    argv += ["--algo", self.algo]
                continue
            if f.name not in required and value == defaults.get(f.name):
                continue
            flag = "--" + f.name.replace("_", "-")
            if isinstance(value, bool):
                argv += [flag] if value else []
            elif f.name == "stall_termination":
                argv += [flag, f"{value[0]},{value[1]:g}"]
            elif value is not None:
                argv += [flag, str(value)]
        return argv

    def command_line(self, prog: Sequence[str] = ("sb3-mo2", "transfer")) -> str:
        """The shell command of these settings (:meth:`to_argv` after ``prog``).

        :param prog: the program
        """
        return shlex.join([*prog, *self.to_argv()])


def _hyperparam_text(value: Any) -> str:
    """A hyperparameter value as ``--hyperparams`` reads it back (``ast.literal_eval``; strings as they are)."""
    return value if isinstance(value, str) else repr(value)


def default_group_name(
    env: str,
    options: str,
    availability: str | None,
    stall: Sequence[float] | None,
    value_learning: str,
    decision_cost: float | None = None,
    flip_termination: bool = False,
) -> str:
    """The run group of MPO over options without a ``name``.

    ``<env>_<options>[-avail-<rule>][-stall<W>][-cost<c>][-flip]_<value_learning>``.

    :param env: the env's label (``point``, ``ant`` or a Gymnasium id)
    :param options: the options spec
    :param availability: the availability rule (None or ``"none"``: off)
    :param stall: the stall termination ``(window, distance)`` (None: off)
    :param value_learning: ``smdp`` or ``mdp``
    :param decision_cost: OptionEnv's ``decision_cost`` (None or 0: off)
    :param flip_termination: training episodes end when the ant flips
    """
    mask = "" if availability in (None, "none") else f"-avail-{sanitize(str(availability))}"
    stall_label = f"-stall{int(stall[0])}" if stall else ""
    cost_label = f"-cost{float(decision_cost):g}" if decision_cost else ""
    flip_label = "-flip" if flip_termination else ""
    return f"{sanitize(env)}_{options_label(options)}{mask}{stall_label}{cost_label}{flip_label}_{value_learning}"


def run_directory(out: str | os.PathLike[str], name: str | None, seed: int, default_name: str) -> tuple[str, Path]:
    """A run's group and folder, ``<out>/<group>_seed<seed>``.

    A ``name`` that already ends in ``_seed<seed>`` (the run's own seed) names the folder itself rather than getting a
    second suffix; one that ends in another seed is refused, since the summaries group runs by the part before
    ``_seed``.

    :param out: the runs' folder
    :param name: the group name given (None: ``default_name``)
    :param seed: the run's seed
    :param default_name: the group without a name
    :raises TransferError: a name that ends in another seed
    """
    group = name or default_name
    ending = re.search(r"_seed(\d+)$", group)
    if ending is not None:
        if int(ending.group(1)) != int(seed):
            raise TransferError(
                f"name {group!r} ends in _seed{ending.group(1)} but the seed is {seed}: "
                "give the group name without the seed (the folder is <name>_seed<seed>)"
            )
        group = group[: ending.start()]
    return group, Path(out) / f"{group}_seed{seed}"
