"""YAML configurations of offline option training (``zoo_configs/options_*.yml``).

A config is one flat mapping: ``dataset`` (a Minari id), ``method`` (``mo2`` / ``ho2`` / ``ho2-lim``),
``total_steps`` (gradient steps), and any :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer` argument::

    dataset: sb3_mo2/pointmaze-large-v0
    method: mo2
    total_steps: 1000000
    alpha: 1.0
    m: 13
    batch_size: 256

Unknown keys are an error (a typo would otherwise silently fall back to a default). The configs of ``zoo_configs/``
also ship inside the package (``sb3_mo2/configs/``, :mod:`sb3_mo2.common.configs`): :func:`resolve_config_path` finds
them by name (``options_pointmaze_cpu``) when no such file exists, so they work from a non-editable install too.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from sb3_mo2.common.configs import CONFIG_DIR, LOGGING_KEYS, config_file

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


def _trainer_keys() -> tuple[str, ...]:
    from sb3_mo2.offline.trainer import OfflineOptionTrainer

    params = inspect.signature(OfflineOptionTrainer.__init__).parameters
    return tuple(name for name in params if name not in ("self", "dataset", "method"))


CONFIG_KEYS: tuple[str, ...] = (*_RUN_KEYS, *_trainer_keys())

_INT_KEYS = {
    "total_steps",
    "num_options",
    "batch_size",
    "seq_len",
    "controller_component_size",
    "n_components",
    "n_eval_batches",
    "eval_exploration_episodes",
    "log_interval",
    "seed",
    "verbose",
}
_FLOAT_KEYS = {"learning_rate", "transition_learning_rate", "sigma_min", "std_min", "std_max", "val_fraction", "mean_range"}
_LIST_KEYS = {"net_arch", "transition_net_arch", "transition_dims", "low_level_net_arch"}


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
    if "alpha" in result and result["alpha"] is not None and not isinstance(result["alpha"], (int, float)):
        raise ValueError(f"{source}: alpha must be a number, got {result['alpha']!r}")
    if "m" in result and not (result["m"] == "auto" or isinstance(result["m"], (int, float))):
        raise ValueError(f"{source}: m must be a number or 'auto', got {result['m']!r}")
    if "likelihood" in result and result["likelihood"] not in ("auto", "gaussian", "censored"):
        raise ValueError(f"{source}: likelihood must be one of auto, gaussian, censored, got {result['likelihood']!r}")
    if "method" in result and result["method"] not in ("mo2", "ho2", "ho2-lim"):
        raise ValueError(f"{source}: method must be one of mo2, ho2, ho2-lim, got {result['method']!r}")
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

    settings = validate_trainer_config({**config, **overrides})
    dataset = settings.pop("dataset", None)
    if dataset is None:
        raise ValueError("the config names no dataset (key 'dataset')")
    total_steps = settings.pop("total_steps", None)
    method = settings.pop("method", "mo2")
    return OfflineOptionTrainer(dataset, method, **settings), total_steps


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
