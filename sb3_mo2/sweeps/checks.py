"""The checks of a sweep file's values, each failing with one line that names the file and the problem, and the
settings of a transfer trial (:func:`transfer_trial_settings`). Nothing here imports Ray or torch."""

from __future__ import annotations

import copy
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import yaml

if TYPE_CHECKING:
    from sb3_mo2.sweeps.spec import TrialSpec

__all__ = [
    "DISTRIBUTIONS",
    "OFFLINE_SWEEP_KEYS",
    "TRANSFER_REQUIRED_KEYS",
    "TRANSFER_SWEEP_KEYS",
    "Checker",
    "format_value",
    "transfer_setting_names",
    "transfer_trial_settings",
]

#: Option-training config keys the sweep sets itself (a sweep file may not).
OFFLINE_SWEEP_KEYS = {
    "seed": "set by the sweep (use seeds: [...])",
    "checkpoint_dir": "set by the sweep (checkpoints go through Tune)",
    "checkpoint_interval": "set by the sweep (use report_interval: a Tune checkpoint at every report)",
    "keep_checkpoints": "set by the sweep (Tune keeps the latest checkpoints)",
    "tensorboard_log": "set by the sweep (each trial logs into its own folder)",
    "tb_log_name": "set by the sweep",
    "verbose": "set by the sweep",
}
#: ``sb3-mo2 transfer run`` arguments the sweep sets itself.
TRANSFER_SWEEP_KEYS = {
    "seed": "set by the sweep (use seeds: [...])",
    "out": "set by the sweep (each trial runs in its own folder)",
    "name": "set by the sweep",
    "zoo_config": "the sweep's base",
    "threads": "set by the sweep (resources: cpu)",
    "device": "set by the sweep (resources: gpu)",
    "verbose": "set by the sweep",
    "algo": "not for a transfer sweep, which trains MPO over options",
    "steps": "not for a transfer sweep (its budget is decisions)",
}
#: What a transfer trial's settings must name (in settings, grid or linked values).
TRANSFER_REQUIRED_KEYS = ("env", "decisions", "eval_freq")
DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")


def format_value(value: Any) -> str:
    """A grid value as it appears in trial names: ``0.2``, ``5000``, ``pretrained-pointmaze_mo2``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "-".join(format_value(v) for v in value)
    return re.sub(r"[^A-Za-z0-9_.+-]+", "-", str(value)).strip("-") or "x"


class Checker:
    """Collects the one-line errors of a sweep file, each prefixed with the file's name."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, message: str) -> NoReturn:
        raise ValueError(f"sweep file {self.source}: {message}")

    def mapping(self, name: str, value: Any, of: str) -> Mapping[Any, Any]:
        """A section that is a mapping: ``value`` (``None``: an empty one), else a failure naming what it maps.

        :param name: the section's key in the sweep file
        :param value: what the file gives
        :param of: what it maps, e.g. ``"key -> list of values"``
        """
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            self.fail(f"{name} must be a mapping of {of}, got {value!r}")
        return value


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(float(value))


def check_resources(check: Checker, resources: Any) -> dict[str, Any]:
    if resources is None:
        resources = {}
    if not isinstance(resources, Mapping):
        check.fail(f"resources must be a mapping such as {{cpu: 1, gpu: 0}}, got {resources!r}")
    unknown = sorted(set(resources) - {"cpu", "gpu"})
    if unknown:
        check.fail(f"resources: unknown key(s) {unknown}; allowed: cpu, gpu")
    cpu = resources.get("cpu", 1)
    if not is_number(cpu) or cpu <= 0:
        check.fail(f"resources: cpu must be a number > 0, got {cpu!r}")
    gpu = resources.get("gpu", 0)
    if gpu != "auto" and (not is_number(gpu) or gpu < 0):
        check.fail(f"resources: gpu must be a number >= 0 or 'auto', got {gpu!r}")
    return {"cpu": float(cpu), "gpu": gpu if gpu == "auto" else float(gpu)}


def check_search(check: Checker, search: Any) -> dict[str, dict[str, Any]]:
    result = {}
    for key, distribution in check.mapping("search", search, "key -> distribution").items():
        if not isinstance(distribution, Mapping) or len(distribution) != 1:
            check.fail(
                f"search: {key} must be one of {{uniform: [low, high]}}, {{loguniform: [low, high]}}, "
                f"{{randint: [low, high]}}, {{choice: [values]}}, got {distribution!r}"
            )
        ((kind, args),) = distribution.items()
        if kind not in DISTRIBUTIONS:
            check.fail(f"search: {key}: unknown distribution {kind!r}; use one of {', '.join(DISTRIBUTIONS)}")
        if kind == "choice":
            if not isinstance(args, list) or not args:
                check.fail(f"search: {key}: choice needs a non-empty list of values, got {args!r}")
        else:
            if not (isinstance(args, list) and len(args) == 2 and all(is_number(a) for a in args) and args[0] < args[1]):
                check.fail(f"search: {key}: {kind} needs [low, high] with low < high, got {args!r}")
            if kind == "loguniform" and args[0] <= 0:
                check.fail(f"search: {key}: loguniform needs low > 0, got {args!r}")
            if kind == "randint" and not all(isinstance(a, int) for a in args):
                check.fail(f"search: {key}: randint needs integer bounds, got {args!r}")
        result[str(key)] = {kind: copy.deepcopy(args)}
    return result


def check_grid(check: Checker, grid: Any) -> dict[str, list[Any]]:
    result = {}
    for key, values in check.mapping("grid", grid, "key -> list of values").items():
        if not isinstance(values, list) or not values:
            check.fail(f"grid: {key} must be a non-empty list of values, got {values!r}")
        labels = [format_value(v) for v in values]
        duplicates = sorted({v for v in labels if labels.count(v) > 1})
        if duplicates:
            check.fail(f"grid: {key} lists the same value more than once: {', '.join(duplicates)}")
        result[str(key)] = copy.deepcopy(values)
    return result


def check_linked(check: Checker, linked: Any, grid: Mapping[str, list[Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    linked = check.mapping("linked", linked, "grid key -> grid value -> settings")
    result: dict[str, dict[str, dict[str, Any]]] = {}
    for key, table in linked.items():
        if key not in grid:
            check.fail(f"linked: {key!r} is not a grid key (grid keys: {', '.join(grid) or 'none'})")
        if not isinstance(table, Mapping):
            check.fail(f"linked: {key} must map its grid values to settings, got {table!r}")
        labels = [format_value(v) for v in grid[key]]
        result[str(key)] = {}
        for value, values in table.items():
            label = format_value(value)
            if label not in labels:
                check.fail(f"linked: {key}: {value!r} is not one of its grid values ({', '.join(labels)})")
            if not isinstance(values, Mapping) or not values:
                check.fail(f"linked: {key}: {value} must map to a non-empty mapping of settings, got {values!r}")
            if key in values or any(k in grid for k in values):
                check.fail(f"linked: {key}: {value} sets a grid key ({', '.join(k for k in values if k in grid)})")
            result[str(key)][label] = copy.deepcopy(dict(values))
    return result


def check_seeds(check: Checker, seeds: Any) -> list[int]:
    if seeds is None:
        return [0]
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        check.fail(f"seeds must be a list of integers (e.g. [0, 1, 2]), got {seeds!r}")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        check.fail(f"seeds must be a non-empty list of integers, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        check.fail(f"seeds lists a seed more than once: {seeds!r}")
    return list(seeds)


def offline_base(check: Checker, base: str) -> tuple[Path, dict[str, Any]]:
    from sb3_mo2.offline.config import load_trainer_config, resolve_config_path

    try:
        path = resolve_config_path(base)
        config = load_trainer_config(path)
    except FileNotFoundError as exc:
        check.fail(f"base: unknown base config {base!r}: {exc}")
    except ValueError as exc:
        check.fail(f"base {base!r} is not an option-training config: {exc}")
    return path, config


def check_offline_values(check: Checker, where: str, values: Mapping[str, Any], keys_only: bool = False) -> None:
    from sb3_mo2.offline.config import CONFIG_KEYS, validate_trainer_config

    for key in values:
        if key in OFFLINE_SWEEP_KEYS:
            check.fail(f"{where}: {key!r} is {OFFLINE_SWEEP_KEYS[key]}")
        if key not in CONFIG_KEYS:
            allowed = ", ".join(k for k in CONFIG_KEYS if k not in OFFLINE_SWEEP_KEYS)
            check.fail(f"{where}: unknown key {key!r}; allowed keys: {allowed}")
    if keys_only:
        return
    try:
        validate_trainer_config(values, source=where)
    except ValueError as exc:
        check.fail(str(exc))


def check_offline_trial(check: Checker, trial: TrialSpec) -> None:
    settings = trial.settings
    method = settings.get("method", "mo2")
    alpha = settings.get("alpha")
    where = f"trial {trial.key}"
    try:
        from sb3_mo2.offline.config import validate_trainer_config

        validate_trainer_config(settings, source=where)
    except ValueError as exc:
        check.fail(str(exc))
    if method != "mo2" and alpha not in (None, 0, 0.0):
        check.fail(
            f"{where}: method {method!r} trains on O_bc only, so alpha must be 0 (got {alpha}); add alpha: 0 to settings"
        )
    if method == "ho2" and settings.get("max_switches") is not None:
        check.fail(f"{where}: method 'ho2' has no switch cap (max_switches={settings['max_switches']}); use method: ho2-lim")
    if not settings.get("dataset"):
        check.fail(f"{where}: no dataset (set dataset in the base config or in settings)")
    steps = settings.get("total_steps")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        check.fail(f"{where}: total_steps must be an integer >= 1, got {steps!r}")


def transfer_setting_names() -> tuple[str, ...]:
    """The keys of a transfer sweep's settings: the fields of ``TransferSettings`` (no torch is imported)."""
    from dataclasses import fields

    from sb3_mo2.experiments.transfer.settings import TransferSettings

    return tuple(f.name for f in fields(TransferSettings))


def transfer_trial_settings(
    trial: TrialSpec, out: str, threads: int, device: str, zoo_config: str, name: str = "run", verbose: int = 1
) -> Any:
    """The :class:`~sb3_mo2.experiments.transfer.settings.TransferSettings` of a transfer trial.

    :param trial: the trial (its settings are ``TransferSettings`` fields, ``hyperparams`` a mapping)
    :param out: the runs' folder
    :param threads: torch threads
    :param device: the torch device
    :param zoo_config: the rl-zoo3 file of the hyperparameters (the sweep's base)
    :param name: the run group (the run's folder is ``<out>/<name>_seed<seed>``)
    :param verbose: the run's verbosity
    :raises ValueError: a bad value (one line naming the setting)
    """
    from sb3_mo2.experiments.transfer.settings import TransferSettings

    values = {key: value for key, value in trial.settings.items() if value is not None or key == "hyperparams"}
    values["hyperparams"] = dict(values.get("hyperparams") or {})
    return TransferSettings(
        **values, seed=trial.seed, out=out, name=name, threads=threads, device=device, zoo_config=zoo_config, verbose=verbose
    )


def transfer_base(check: Checker, base: str) -> Path:
    from sb3_mo2.common.configs import config_file

    candidate = Path(base)
    try:
        path = candidate if candidate.is_file() else config_file(base)
    except FileNotFoundError as exc:
        check.fail(f"base: unknown base config {base!r}: {exc}")
    try:
        entries = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        check.fail(f"base {base!r} is not valid YAML: {str(exc).splitlines()[0]}")
    if not isinstance(entries, Mapping) or not any(isinstance(v, Mapping) for v in entries.values()):
        check.fail(f"base {base!r} is not an rl-zoo3 hyperparameter file (env id -> entry)")
    return path


def absolute_options(value: Any) -> Any:
    """An options file given by a relative path, made absolute (``pretrained:`` / ``scripted:`` names unchanged)."""
    if isinstance(value, str) and not value.startswith(("pretrained:", "scripted:")) and Path(value).is_file():
        return os.fspath(Path(value).resolve())
    return value


def check_transfer_values(check: Checker, where: str, values: Mapping[str, Any], names: Sequence[str]) -> None:
    for key, value in values.items():
        name = key.split(".", 1)[0] if key.startswith("hyperparams.") else key
        if name in TRANSFER_SWEEP_KEYS:
            check.fail(f"{where}: {name!r} is {TRANSFER_SWEEP_KEYS[name]}")
        if key.startswith("hyperparams."):
            if not key.split(".", 1)[1]:
                check.fail(f"{where}: {key!r} names no hyperparameter")
            continue
        if key == "hyperparams":
            if value is not None and not isinstance(value, Mapping):
                check.fail(f"{where}: hyperparams must be a mapping of MPO keyword -> value, got {value!r}")
            continue
        if key not in names:
            allowed = ", ".join(sorted(k for k in names if k not in TRANSFER_SWEEP_KEYS and k != "hyperparams"))
            check.fail(f"{where}: unknown key {key!r}; allowed keys (sb3-mo2 transfer run flags): {allowed}, hyperparams")


def check_transfer_trial(check: Checker, trial: TrialSpec, base_path: Path) -> None:
    where = f"trial {trial.key}"
    missing = [key for key in TRANSFER_REQUIRED_KEYS if trial.settings.get(key) is None]
    if missing:
        check.fail(f"{where}: no {', '.join(missing)} (set it in settings or the grid)")
    try:
        settings = transfer_trial_settings(trial, "out", 1, "cpu", os.fspath(base_path))
    except (ValueError, TypeError) as exc:
        check.fail(f"{where}: {exc}")
    entries = yaml.safe_load(base_path.read_text(encoding="utf-8"))
    if settings.env_id not in entries:
        check.fail(f"{where}: the base {base_path.name} has no entry for {settings.env_id}")
