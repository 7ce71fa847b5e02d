"""One transfer run from its settings: :func:`run_transfer`.

MPO over frozen options (``algo="mpo"``) trains ``sb3_mo2.MPO`` on ``sb3_mo2.OptionEnv`` (``Monitor`` inside) with the
hyperparameters of the env's entry in ``zoo_configs/mpo.yml`` (where it has one; else MPO's defaults, and the options
must be given) and the settings' overrides; a flat run trains SAC, TQC (sb3-contrib) or ``HO2Online`` on the raw env.
Both evaluate every ``eval_freq`` agent steps on a separate env with the registered time limit
(:class:`~sb3_mo2.experiments.transfer.evaluation.TransferEvalCallback`), and write ``<out>/<name>_seed<S>/``:
``curve.csv``, ``summary.json`` and ``model.zip``. A finished run (its ``summary.json`` exists) is not run again.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mo2.common.defaults import DEFAULT_GAMMA
from sb3_mo2.common.hyperparams import load_zoo_entry, resolve_hyperparams
from sb3_mo2.common.registration import TRANSFER_ENV_IDS
from sb3_mo2.experiments.transfer.evaluation import TransferEvalCallback, eval_seed
from sb3_mo2.experiments.transfer.settings import (
    DEFAULT_ZOO_CONFIG,
    DISCRETE_FLAT_ALGOS,
    TransferError,
    TransferSettings,
    default_group_name,
    run_directory,
    sanitize,
)

__all__ = [
    "OPTIONS_PROVENANCE_KEYS",
    "TransferResult",
    "load_zoo_hyperparams",
    "make_env",
    "options_provenance",
    "run_transfer",
]

#: The options' metadata keys copied into a run's ``summary.json`` (which offline run the options came from).
OPTIONS_PROVENANCE_KEYS = (
    "method",
    "alpha",
    "max_switches",
    "seed",
    "num_steps",
    "likelihood",
    "dataset_id",
    "selection",
)
#: The program a run started from Python records as its command (the ``sb3-mo2 transfer`` command of its settings).
API_PROG = ("sb3-mo2", "transfer")


@dataclass
class TransferResult:
    """What :func:`run_transfer` did.

    :param run_dir: the run's folder (``<out>/<name>_seed<seed>``)
    :param summary: its ``summary.json``
    :param rows: the evaluations, as in ``curve.csv`` (read back from it when the run had finished before)
    :param model: the trained model (None when the run had finished before)
    :param skipped: the run had finished before (its ``summary.json`` existed): nothing was trained
    """

    run_dir: Path
    summary: dict[str, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)
    model: Any = None
    skipped: bool = False


def load_zoo_hyperparams(env_id: str, path: str | os.PathLike[str] = DEFAULT_ZOO_CONFIG) -> tuple[dict[str, Any], dict]:
    """The MPO keyword arguments of a zoo entry and the keyword arguments of its ``OptionEnv`` wrapper.

    :param env_id: the entry (e.g. ``sb3_mo2/PointMazeTransfer-v0``)
    :param path: the zoo yaml file
    :return: (hyperparameters without ``ZOO_ONLY_KEYS``, still in their yaml form; OptionEnv kwargs, may be empty)
    :raises KeyError: if the file has no entry for ``env_id``
    """
    entry = load_zoo_entry(env_id, path)
    return dict(entry.hyperparams), dict(entry.option_env)


def _zoo(settings: TransferSettings) -> tuple[dict[str, Any], dict[str, Any], str | None]:
    """The zoo entry of the settings' env: (hyperparameters, OptionEnv kwargs, the file as ``summary.json`` records it).

    Without a ``zoo_config`` the packaged ``mpo.yml`` applies where it has an entry for the env; elsewhere the run
    takes MPO's defaults (and records no zoo file). A ``zoo_config`` given without an entry for the env is an error.
    """
    path = settings.zoo_config
    try:
        hyperparams, option_env = load_zoo_hyperparams(settings.env_id, DEFAULT_ZOO_CONFIG if path is None else path)
    except KeyError as error:
        if path is None:
            return {}, {}, None
        raise TransferError(f"zoo_config {path}: {error.args[0]}") from None
    except FileNotFoundError:
        raise TransferError(f"zoo_config {path!r} does not exist") from None
    return hyperparams, option_env, _config_label(DEFAULT_ZOO_CONFIG if path is None else path)


def _config_label(path: str | os.PathLike[str]) -> str:
    """A zoo config path as ``summary.json`` records it: ``zoo_configs/<name>`` for the project's own, else as given."""
    path = Path(path)
    if path.resolve().parent == DEFAULT_ZOO_CONFIG.resolve().parent:
        return f"zoo_configs/{path.name}"
    return os.fspath(path)


def _jsonable(obj: Any) -> Any:
    """``json.dumps`` default: classes by qualified name, numpy scalars as numbers, anything else by repr."""
    if isinstance(obj, type):
        return f"{obj.__module__}.{obj.__qualname__}"
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def options_provenance(spec: str, options: Any) -> dict[str, Any] | None:
    """Where a run's options came from, for ``summary.json``: the file's sha256 and the offline run's metadata.

    A packaged name such as ``pretrained:pointmaze_mo2`` is retrained from time to time, so the name alone does not say
    which options a committed result used.

    :param spec: the options setting
    :param options: the options object ``OptionEnv`` loaded (its ``metadata``, when it has one, is read)
    :return: ``{"sha256": ..., "metadata": {...}}``, or None for scripted options
    """
    if spec.startswith("scripted:"):
        return None
    from sb3_mo2.options.pretrained import resolve_options_path

    path = resolve_options_path(spec)
    metadata = getattr(options, "metadata", None) or {}
    return {
        "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest() if Path(path).is_file() else None,
        "metadata": {k: metadata[k] for k in OPTIONS_PROVENANCE_KEYS if k in metadata},
    }


def make_env(env_id: str, max_episode_steps: int | None, flip_termination: bool = False) -> Any:
    """The env with its time limit (None: the registered one), optionally ``FlipTermination``, inside a ``Monitor``.

    :param env_id: a Gymnasium id (``import sb3_mo2`` registers the transfer mazes; gymnasium-robotics' ids are
        registered here too)
    :param max_episode_steps: the time limit
    :param flip_termination: end episodes when the ant flips
    :raises TransferError: flip termination on an env it does not fit, or an unknown id
    """
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    from sb3_mo2.common.registration import ensure_robotics_registered, register_envs

    register_envs()
    if env_id not in gym.registry:
        ensure_robotics_registered()  # PointMaze_*, AntMaze_*: made without any project code naming them
    try:
        env = gym.make(env_id, max_episode_steps=None if max_episode_steps is None else int(max_episode_steps))
    except gym.error.Error as error:
        raise TransferError(f"env {env_id!r}: {error}") from None
    if flip_termination:
        from sb3_mo2.ant.flip_termination import FlipTermination

        try:
            env = FlipTermination(env)
        except ValueError as error:
            raise TransferError(f"flip_termination is for ant mazes, not {env_id}: {error}") from None
    return Monitor(env)


def _check_flat_spaces(settings: TransferSettings, env: Any) -> None:
    import gymnasium as gym

    if settings.algo in DISCRETE_FLAT_ALGOS:
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise TransferError(
                f"algo {settings.algo!r} needs a Discrete action space; {settings.env_id} has {env.action_space}"
            )
        return
    if not isinstance(env.action_space, gym.spaces.Box):
        raise TransferError(
            f"algo {settings.algo!r} needs a Box action space; {settings.env_id} has {env.action_space} "
            "(over options, MPO takes any env: algo 'mpo')"
        )


def _summary_header(
    settings: TransferSettings,
    argv: Sequence[str],
    prog: Sequence[str],
    run_dir: Path,
    group: str,
    kind: str,
    options: str | None,
) -> dict[str, Any]:
    """The identifying fields of a run's ``summary.json`` (MPO over options and flat alike)."""
    import shlex

    return {
        "name": run_dir.name,
        "group": group,
        "kind": kind,
        "algo": settings.algo,
        "env": settings.env_label,
        "env_id": settings.env_id,
        "options": options,
        "value_learning": settings.value_learning if kind == "transfer" else None,
        "seed": settings.seed,
        "command": shlex.join([*prog, *argv]),
        "argv": list(argv),
        "cwd": os.getcwd(),
    }


def _run_settings(settings: TransferSettings, eval_env: Any, callback: TransferEvalCallback, model: Any) -> dict[str, Any]:
    """The time limits, evaluation and machine settings shared by every run's ``summary["config"]``."""
    values = {
        "train_time_limit": settings.train_time_limit,
        "flip_termination": settings.flip_termination,
        "eval_time_limit": eval_env.spec.max_episode_steps if eval_env.spec is not None else None,
        "eval_freq": settings.eval_freq,
        "eval_episodes": settings.eval_episodes,
        "eval_seed": callback.eval_seed,
        "threads": settings.threads,
        "device": str(model.device),
    }
    if settings.success != "auto":  # runs of the default rule record what they always recorded
        values["success"] = settings.success
    return values


def _finished(run_dir: Path, verbose: int) -> TransferResult:
    from sb3_mo2.experiments.transfer.aggregation import read_curve_rows

    summary_path = run_dir / "summary.json"
    if verbose:
        print(f"{summary_path} exists: nothing to do")
    rows = read_curve_rows(run_dir / "curve.csv")
    return TransferResult(run_dir, json.loads(summary_path.read_text()), rows, None, skipped=True)


def _learn(
    settings: TransferSettings,
    model: Any,
    callback: TransferEvalCallback,
    run_dir: Path,
    summary: dict[str, Any],
    start: float,
) -> TransferResult:
    model.learn(total_timesteps=settings.total_steps, callback=callback)
    summary.update(callback.summary())
    summary["wall_s"] = round(time.time() - start, 3)
    model.save(run_dir / "model.zip")
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_jsonable))
    if settings.verbose:
        successes = summary["train_successes"]
        print(
            f"{summary['name']}: final success greedy {summary['final_success_greedy']} stochastic "
            f"{summary['final_success_stochastic']}, {'no' if successes is None else successes} training successes, "
            f"{summary['wall_s']:.0f} s -> {run_dir}"
        )
    return TransferResult(run_dir, summary, [dict(r) for r in callback.rows], model)


def run_transfer(
    settings: TransferSettings,
    callback: Callable[[dict[str, Any]], Any] | None = None,
    argv: Sequence[str] | None = None,
    prog: Sequence[str] = API_PROG,
) -> TransferResult:
    """Train and evaluate one transfer run (see the module docstring); a finished run is read back, not run again.

    :param settings: the run
    :param callback: called with each evaluation's row (the ``curve.csv`` columns) once it is written
    :param argv: the command line to record in ``summary.json`` (default: the ``sb3-mo2 transfer`` arguments of the
        settings, :meth:`TransferSettings.to_argv`)
    :param prog: the program ``argv`` follows, e.g. ``("python", "benchmarks/transfer_experiment.py")``
    :return: the run's folder, summary, evaluation rows and model
    :raises TransferError: a setting the env or the zoo file cannot serve (one line), before anything is written
    """
    import torch

    torch.set_num_threads(settings.threads)
    argv = settings.to_argv() if argv is None else list(argv)
    if settings.algo == "mpo":
        return _run_mpo(settings, callback, argv, prog)
    return _run_flat(settings, callback, argv, prog)


def _option_env_kwargs(settings: TransferSettings, zoo_option_env: dict[str, Any], options: str, gamma: float) -> dict:
    from sb3_mo2.envs.option_env import DEFAULT_MAX_OPTION_STEPS

    availability = zoo_option_env.get("availability") if settings.availability is None else settings.availability
    availability = None if availability in (None, "none") else str(availability)
    max_option_steps = settings.max_option_steps or zoo_option_env.get("max_option_steps", DEFAULT_MAX_OPTION_STEPS)
    kwargs = {
        **zoo_option_env,
        "options": options,
        "gamma": gamma,
        "max_option_steps": int(max_option_steps),
        "availability": availability,
    }
    if settings.stall_termination is not None:
        kwargs["stall_termination"] = list(settings.stall_termination)
    # the zoo entry's terminate_unavailable goes with its availability rule: availability "none" turns both off
    zoo_terminate = zoo_option_env.get("terminate_unavailable") and settings.availability != "none"
    kwargs.pop("terminate_unavailable", None)
    if settings.terminate_unavailable or zoo_terminate:
        if availability is None:
            raise TransferError("terminate_unavailable needs an availability rule (availability), which is off")
        kwargs["terminate_unavailable"] = True
    decision_cost = float(
        zoo_option_env.get("decision_cost", 0.0) if settings.decision_cost is None else settings.decision_cost
    )
    if decision_cost:
        kwargs["decision_cost"] = decision_cost
    else:
        kwargs.pop("decision_cost", None)
    return kwargs


def _run_mpo(
    settings: TransferSettings, callback: Callable[[dict[str, Any]], Any] | None, argv: list[str], prog: Sequence[str]
) -> TransferResult:
    from sb3_mo2 import MPO, OptionEnv

    env_id = settings.env_id
    zoo_hyperparams, zoo_option_env, zoo_label = _zoo(settings)
    options = settings.options or zoo_option_env.get("options")
    if options is None:
        where = f"{zoo_label} names no options for {env_id}" if zoo_label else f"no zoo entry for {env_id}"
        raise TransferError(f"options are needed: {where}")
    hyperparams = dict(zoo_hyperparams)
    hyperparams["value_learning"] = settings.value_learning
    if settings.gamma is not None:
        hyperparams["gamma"] = settings.gamma
    if settings.learning_starts is not None:
        hyperparams["learning_starts"] = settings.learning_starts
    hyperparams.update(settings.hyperparams)
    gamma = float(hyperparams.get("gamma", DEFAULT_GAMMA))
    option_env_kwargs = _option_env_kwargs(settings, zoo_option_env, str(options), gamma)
    availability = option_env_kwargs["availability"]
    stall = option_env_kwargs.get("stall_termination")
    decision_cost = option_env_kwargs.get("decision_cost", 0.0)
    default = default_group_name(
        settings.env_label, options, availability, stall, settings.value_learning, decision_cost, settings.flip_termination
    )
    group, run_dir = run_directory(settings.out, settings.name, settings.seed, default)
    if (run_dir / "summary.json").exists():
        return _finished(run_dir, settings.verbose)

    start = time.time()
    train_env = make_env(env_id, settings.train_time_limit, settings.flip_termination)
    try:
        train_env = OptionEnv(train_env, **option_env_kwargs)
    except (ValueError, TypeError) as error:  # OptionEnv's own one-line refusal of options that do not fit the env
        reason = str(error).removeprefix("OptionEnv: ")  # the message names the options and the env already
        raise TransferError(f"options {options} on {env_id}: {reason}") from None
    eval_env = OptionEnv(make_env(env_id, None), **option_env_kwargs)
    run_dir.mkdir(parents=True, exist_ok=True)
    kwargs = resolve_hyperparams(hyperparams)
    model = MPO("MlpPolicy", train_env, seed=settings.seed, device=settings.device, verbose=0, **kwargs)
    evaluation = _eval_callback(settings, eval_env, run_dir, callback)
    summary = _summary_header(settings, argv, prog, run_dir, group, "transfer", str(options))
    summary["options_provenance"] = options_provenance(str(options), getattr(eval_env, "options", None))
    summary["config"] = {
        "hyperparams": hyperparams,
        "option_env": option_env_kwargs,
        "zoo_config": zoo_label,
        "total_decisions": settings.decisions,
        **_run_settings(settings, eval_env, evaluation, model),
    }
    result = _learn(settings, model, evaluation, run_dir, summary, start)
    if int(model.primitive_steps) != result.summary["primitive_steps"]:
        print(
            f"warning: MPO counted {model.primitive_steps} primitive steps, the callback {result.summary['primitive_steps']}"
        )
    return result


def _run_flat(
    settings: TransferSettings, callback: Callable[[dict[str, Any]], Any] | None, argv: list[str], prog: Sequence[str]
) -> TransferResult:
    import gymnasium as gym

    from sb3_mo2.ho2_online import OptionStateObservation

    algo_class: type[Any]
    if settings.algo == "sac":
        from stable_baselines3 import SAC as algo_class
    elif settings.algo == "tqc":
        from sb3_contrib import TQC as algo_class
    elif settings.algo == "dqn":
        from stable_baselines3 import DQN as algo_class
    elif settings.algo == "flat_mpo":  # MPO's categorical controller over the primitive actions
        from sb3_mo2.mpo import MPO as algo_class
    else:  # HO2 from scratch: options learnt online, acting call-and-return
        from sb3_mo2.ho2_online import HO2Online as algo_class
    env_id = settings.env_id
    flip = "-flip" if settings.flip_termination else ""
    default = f"{sanitize(settings.env_label)}_flat-{settings.algo}{flip}"
    group, run_dir = run_directory(settings.out, settings.name, settings.seed, default)
    if (run_dir / "summary.json").exists():
        return _finished(run_dir, settings.verbose)

    hyperparams: dict[str, Any] = {}
    if settings.gamma is not None:
        hyperparams["gamma"] = settings.gamma
    if settings.learning_starts is not None:
        hyperparams["learning_starts"] = settings.learning_starts
    hyperparams.update(settings.hyperparams)

    start = time.time()
    train_env = make_env(env_id, settings.train_time_limit, settings.flip_termination)
    eval_env = make_env(env_id, None)
    _check_flat_spaces(settings, train_env)
    dict_observations = isinstance(train_env.observation_space, gym.spaces.Dict)
    policy = "MultiInputPolicy" if dict_observations else "MlpPolicy"
    if settings.algo in ("ho2", *DISCRETE_FLAT_ALGOS):
        if dict_observations:  # a goal-conditioned env: HO2 acts on the option state, as the option-based runs do
            # the transfer tasks' own presets (x, y, vx, vy for the point maze, ...), else the default spec (no goal)
            preset = settings.env_label if settings.env_label in TRANSFER_ENV_IDS else None
            train_env = OptionStateObservation(train_env, observation=preset)
            eval_env = OptionStateObservation(eval_env, observation=preset)
        policy = "MlpPolicy"
    run_dir.mkdir(parents=True, exist_ok=True)
    kwargs = resolve_hyperparams(hyperparams)
    model = algo_class(policy, train_env, seed=settings.seed, device=settings.device, verbose=0, **kwargs)
    evaluation = _eval_callback(settings, eval_env, run_dir, callback)
    summary = _summary_header(settings, argv, prog, run_dir, group, "flat", None)
    summary["config"] = {
        "hyperparams": hyperparams,
        "gamma": float(model.gamma),
        "learning_starts": int(model.learning_starts),
        "total_steps": settings.steps,
        **_run_settings(settings, eval_env, evaluation, model),
    }
    return _learn(settings, model, evaluation, run_dir, summary, start)


def _eval_callback(
    settings: TransferSettings, eval_env: Any, run_dir: Path, callback: Callable[[dict[str, Any]], Any] | None
) -> TransferEvalCallback:
    """The periodic evaluation of a run (its reset seeds depend on the run's seed only)."""
    return TransferEvalCallback(
        eval_env,
        run_dir / "curve.csv",
        settings.eval_freq,
        settings.eval_episodes,
        eval_seed(settings.seed),
        run_dir.name,
        verbose=settings.verbose,
        success=settings.success,
        on_evaluation=callback,
    )
