"""Where the project's YAML configs live, and reading one by name (no torch, no gymnasium).

The configs are kept once on disk, in the repository's top-level ``zoo_configs/`` (the files to edit).
``sb3_mo2/configs`` is a symbolic link to that folder, so an editable install reads the same files, and a wheel or
sdist copies them into the package under ``sb3_mo2/configs/`` (``tests/test_packaging.py`` builds a wheel and checks).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

__all__ = ["CONFIG_DIR", "LOGGING_KEYS", "available_configs", "config_file", "read_config"]

#: The folder of the configs inside the package (in a clone: a link to ``zoo_configs/``).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
#: Keys of an option-training config that say where and how a run logs, not what it learns.
LOGGING_KEYS = (
    "dataset",
    "eval_interval",
    "n_eval_batches",
    "log_interval",
    "checkpoint_interval",
    "checkpoint_dir",
    "tensorboard_log",
    "device",
    "seed",
)


def available_configs() -> list[str]:
    """The names of the packaged configs (file stems, sorted)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yml"))


def config_file(name: str | os.PathLike[str]) -> Path:
    """The packaged config of a name: ``"options_pointmaze_cpu"``, ``"options_pointmaze_cpu.yml"`` or
    ``"zoo_configs/options_pointmaze_cpu.yml"`` all give ``CONFIG_DIR / "options_pointmaze_cpu.yml"``.

    :param name: a config name (its folder, if any, is ignored)
    :return: the file
    :raises FileNotFoundError: no packaged config has that name (the message lists them)
    """
    stem = Path(name).name
    file_name = stem if stem.endswith((".yml", ".yaml")) else f"{stem}.yml"
    path = CONFIG_DIR / file_name
    if not path.is_file():
        raise FileNotFoundError(
            f"config {os.fspath(name)!r} not found (packaged configs: {', '.join(available_configs()) or 'none'})"
        )
    return path


def read_config(name: str | os.PathLike[str]) -> Any:
    """The parsed YAML of a packaged config (see :func:`config_file` for the names).

    :param name: a config name
    :return: what the YAML holds (a mapping for every config of the project)
    """
    import yaml

    return yaml.safe_load(config_file(name).read_text(encoding="utf-8"))
