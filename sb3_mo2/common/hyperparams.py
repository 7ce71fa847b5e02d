"""rl-zoo3 hyperparameter entries (``zoo_configs/mpo.yml``, rl-zoo3's own ``hyperparams/*.yml``) as keyword arguments.

One reader for every entry the project uses: the transfer harness (:mod:`sb3_mo2.experiments.transfer`), the MPO
benchmark (``benchmarks/bench_mpo.py``) and the notebooks. It follows rl-zoo3's conventions:

- a ``policy_kwargs`` string is evaluated with ``nn`` = ``torch.nn`` in scope;
- a ``"lin_<x>"`` learning rate is rl-zoo3's ``linear_schedule(x)``: ``progress_remaining * x``, from x to 0;
- ``n_timesteps``, ``policy``, ``env_wrapper`` and ``env_kwargs`` describe the experiment, not the algorithm's
  keyword arguments, and are returned apart.

Nothing here imports torch until a ``policy_kwargs`` string or a schedule is resolved.
"""

from __future__ import annotations

import ast
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "SCHEDULE_KEYS",
    "ZOO_ONLY_KEYS",
    "LinearSchedule",
    "ZooEntry",
    "load_zoo_entry",
    "parse_value",
    "resolve_hyperparams",
]

#: Keys of a zoo entry that describe the experiment rather than the algorithm's keyword arguments.
ZOO_ONLY_KEYS = ("n_timesteps", "env_wrapper", "policy", "env_kwargs")
#: Keyword arguments whose ``"lin_<x>"`` form is a linear schedule (MPO has a second learning rate for its critic).
SCHEDULE_KEYS = ("learning_rate", "critic_learning_rate")


class LinearSchedule:
    """rl-zoo3's ``lin_<x>``: ``progress_remaining * x`` (x at the start of training, 0 at the end).

    A class rather than rl-zoo3's closure so that it prints as the YAML wrote it and pickles without cloudpickle.

    :param initial_value: the value at the start of training
    """

    def __init__(self, initial_value: float) -> None:
        self.initial_value = float(initial_value)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial_value

    def __repr__(self) -> str:
        return f"lin_{self.initial_value:g}"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LinearSchedule) and other.initial_value == self.initial_value

    def __hash__(self) -> int:
        return hash(("lin", self.initial_value))


def parse_value(text: str) -> Any:
    """A command line value: a Python literal if it parses as one (``0.5``, ``[64, 64]``, ``True``), else the string.

    :param text: the value as typed
    :return: the parsed value
    """
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def resolve_hyperparams(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """Turn rl-zoo3 string forms into objects: a ``policy_kwargs`` string is evaluated (``nn`` = ``torch.nn`` in
    scope) and ``"lin_<x>"`` values of :data:`SCHEDULE_KEYS` become :class:`LinearSchedule` (x to 0).

    :param hyperparams: algorithm keyword arguments (not modified)
    :return: a new dict
    :raises ValueError: for a ``lin_`` value whose rest is not a number
    """
    resolved = dict(hyperparams)
    if isinstance(resolved.get("policy_kwargs"), str):
        from torch import nn

        resolved["policy_kwargs"] = eval(resolved["policy_kwargs"], {"nn": nn})
    for key in SCHEDULE_KEYS:
        value = resolved.get(key)
        if isinstance(value, str) and value.startswith("lin_"):
            try:
                resolved[key] = LinearSchedule(float(value[len("lin_") :]))
            except ValueError:
                raise ValueError(f"{key}: {value!r} is not lin_<number>") from None
    return resolved


@dataclass(frozen=True)
class ZooEntry:
    """One env's entry of an rl-zoo3 hyperparameter file, split by what each part is for.

    :param env_id: the entry's key
    :param hyperparams: the algorithm's keyword arguments, still in their YAML form (see :func:`resolve_hyperparams`)
    :param n_timesteps: the entry's ``n_timesteps`` (None if it has none)
    :param policy: the entry's ``policy`` (None if it has none)
    :param option_env: the keyword arguments of its ``sb3_mo2.OptionEnv`` wrapper (empty without one)
    :param env_kwargs: the entry's ``env_kwargs`` (empty without)
    """

    env_id: str
    hyperparams: dict[str, Any]
    n_timesteps: int | None = None
    policy: str | None = None
    option_env: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def kwargs(self) -> dict[str, Any]:
        """The algorithm's keyword arguments with rl-zoo3's string forms resolved (:func:`resolve_hyperparams`)."""
        return resolve_hyperparams(self.hyperparams)


def load_zoo_entry(env_id: str, path: str | os.PathLike[str] | None = None) -> ZooEntry:
    """Read one env's entry of an rl-zoo3 hyperparameter file.

    :param env_id: the entry (e.g. ``sb3_mo2/PointMazeTransfer-v0`` or ``CartPole-v1``)
    :param path: the YAML file (default: the project's ``zoo_configs/mpo.yml``)
    :return: the entry
    :raises KeyError: if the file has no entry for ``env_id``
    """
    import yaml

    from sb3_mo2.common.configs import config_file

    path = config_file("mpo") if path is None else Path(path)
    config = yaml.safe_load(Path(path).read_text()) or {}
    if env_id not in config:
        raise KeyError(f"{path} has no entry for {env_id!r} (entries: {', '.join(config)})")
    entry = dict(config[env_id])
    option_env: dict[str, Any] = {}
    for wrapper in entry.get("env_wrapper") or []:
        if isinstance(wrapper, dict):
            for name, kwargs in wrapper.items():
                if name.endswith("OptionEnv"):
                    option_env = dict(kwargs or {})
    n_timesteps = entry.get("n_timesteps")
    return ZooEntry(
        env_id=env_id,
        hyperparams={key: value for key, value in entry.items() if key not in ZOO_ONLY_KEYS},
        n_timesteps=None if n_timesteps is None else int(n_timesteps),
        policy=entry.get("policy"),
        option_env=option_env,
        env_kwargs=dict(entry.get("env_kwargs") or {}),
    )
