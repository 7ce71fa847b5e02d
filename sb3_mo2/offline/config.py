"""YAML configurations of offline option training (``zoo_configs/options_*.yml``).

A config is one flat mapping: ``dataset`` (a Minari id), ``method`` (``mo2`` / ``ho2`` / ``ho2-lim``),
``total_steps`` (gradient steps), and any trainer setting (a :class:`~sb3_mo2.offline.settings.TrainerSettings` field)::

    dataset: sb3_mo2/pointmaze-large-v0
    method: mo2
    total_steps: 1000000
    alpha: 1.0
    m: 13
    batch_size: 256

Unknown keys are an error (a typo would otherwise silently fall back to a default). :func:`build_trainer` is the
train-from-config path of ``sb3-mo2 train-options --config`` and of the offline experiment
(:func:`sb3_mo2.experiments.offline.run_offline`). The configs of ``zoo_configs/`` also ship inside the package
(``sb3_mo2/configs/``, :mod:`sb3_mo2.common.configs`): :func:`resolve_config_path` finds them by name
(``options_pointmaze_cpu``) when no such file exists, so they work from a non-editable install too.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from sb3_mo2.common.configs import CONFIG_DIR, LOGGING_KEYS, config_file
from sb3_mo2.offline.settings import METHODS, SETTING_NAMES, TrainerSettings, yaml_kinds

__all__ = [
    "CONFIG_KEYS",
    "PACKAGED_CONFIGS",
    "build_trainer",
    "load_trainer_config",
    "resolve_config_path",
    "trainer_settings",
    "validate_trainer_config",
]

#: The configs shipped with the package (in a clone: a link to the repository's ``zoo_configs/``).
PACKAGED_CONFIGS = CONFIG_DIR

_RUN_KEYS = ("dataset", "method", "total_steps")


#: The keys of a config: the run's (``dataset``, ``method``, ``total_steps``), then every other trainer setting (the
#: fields of :class:`~sb3_mo2.offline.settings.TrainerSettings`, in their order).
CONFIG_KEYS: tuple[str, ...] = (*_RUN_KEYS, *(name for name in SETTING_NAMES if name != "method"))

#: The keys whose values must be integers, numbers, or lists of integers, read from the settings' annotations.
_KINDS = yaml_kinds()
_INT_KEYS = {"total_steps", *_KINDS["int"]}
_FLOAT_KEYS = _KINDS["float"]
_LIST_KEYS = _KINDS["list"]


def validate_trainer_config(config: Mapping[str, Any], source: str = "config") -> dict[str, Any]:
    """Check a config mapping: known keys and basic types. Returns a plain dict (lists for the layer tuples).

    :param config: the mapping
    :param source: what to call it in error messages (e.g. the file name)
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"{source} must be a mapping of option-training settings, got {type(config).__name__}")
    unknown = sorted(set(config) - set(CONFIG_KEYS))
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {unknown}; allowed keys: {', '.join(CONFIG_KEYS)}")
    result = dict(config)
    for key, value in result.items():
        if value is None:
            continue
        if key in _INT_KEYS and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"{source}: {key} must be an integer, got {value!r}")
        if key in _FLOAT_KEYS and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ValueError(f"{source}: {key} must be a number, got {value!r}")
        if key in _LIST_KEYS:
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
                raise ValueError(f"{source}: {key} must be a list of integers, got {value!r}")
            result[key] = list(value)
    if "m" in result and not (result["m"] == "auto" or isinstance(result["m"], (int, float))):
        raise ValueError(f"{source}: m must be a number or 'auto', got {result['m']!r}")
    if "likelihood" in result and result["likelihood"] not in ("auto", "gaussian", "censored", "categorical"):
        raise ValueError(
            f"{source}: likelihood must be one of auto, gaussian, censored, categorical, got {result['likelihood']!r}"
        )
    if "method" in result and result["method"] not in METHODS:
        raise ValueError(f"{source}: method must be one of {', '.join(METHODS)}, got {result['method']!r}")
    return result


def resolve_config_path(path: str | os.PathLike) -> Path:
    """A config file: ``path`` itself when it exists, else the packaged config of that name.

    ``"zoo_configs/options_pointmaze_cpu.yml"``, ``"options_pointmaze_cpu.yml"`` and ``"options_pointmaze_cpu"`` all
    find the packaged copy when there is no such file (e.g. outside a clone of the repository).

    :param path: a file path or the name of a packaged config
    :raises FileNotFoundError: neither exists (the message lists the packaged configs)
    """
    candidate = Path(path)
    if candidate.is_file():
        return candidate
    if candidate.is_dir():
        raise ValueError(f"config {os.fspath(path)!r} is a directory, not a YAML file")
    return config_file(candidate)


def load_trainer_config(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a YAML option-training config.

    :param path: the YAML file (or the name of a packaged config, see :func:`resolve_config_path`)
    :return: the settings as a dict (``dataset``, ``method``, ``total_steps`` and trainer arguments)
    """
    resolved = resolve_config_path(path)
    path = os.fspath(path)
    try:
        with open(resolved, encoding="utf-8") as handle:
            config = yaml.safe_load(handle)
    except UnicodeDecodeError:
        raise ValueError(f"config {path!r} is not a text (UTF-8) YAML file") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"config {path!r} is not valid YAML{where}: {problem}") from None
    if config is None:
        raise ValueError(f"{path!r} is empty")
    return validate_trainer_config(config, source=repr(path))


def build_trainer(config: Mapping[str, Any], **overrides: Any) -> tuple[Any, int | None]:
    """A trainer from a config (e.g. :func:`load_trainer_config`'s result), with keyword overrides.

    :return: ``(trainer, total_steps)`` (``total_steps`` is ``None`` if the config has none)
    """
    from sb3_mo2.offline.trainer import OfflineOptionTrainer

    values = validate_trainer_config({**config, **overrides})
    dataset = values.pop("dataset", None)
    if dataset is None:
        raise ValueError("the config names no dataset (key 'dataset')")
    total_steps = values.pop("total_steps", None)
    values.setdefault("method", "mo2")
    return OfflineOptionTrainer(dataset, settings=TrainerSettings(**values)), total_steps


#: The keys of a config that belong to its method rather than to the networks and data (MO2's alpha and m, HO2-lim's N).
METHOD_KEYS = ("method", "alpha", "m", "max_switches")


def trainer_settings(path: str | os.PathLike) -> dict[str, Any]:
    """What a config says about the networks and the data, as keyword arguments for ``MO2(...)`` or ``HO2(...)``:
    the config without its run keys (``dataset``, ``total_steps``), where and how it logs, and its method's own
    settings (``method``, ``alpha``, ``m``, ``max_switches``).

    ``MO2(dataset, alpha=0.2, **trainer_settings("options_pointmaze_cpu"))`` is the CPU setting of the README.

    :param path: a YAML file or the name of a packaged config (:func:`resolve_config_path`)
    :return: trainer keyword arguments
    """
    dropped = {*LOGGING_KEYS, *METHOD_KEYS, "total_steps"}
    return {key: value for key, value in load_trainer_config(path).items() if key not in dropped}
