"""The online transfer experiment (paper Figure 4) as a Python API and the ``sb3-mo2 transfer`` commands.

- :mod:`.settings`: :class:`TransferSettings`, every setting of one run with its default and its check;
- :mod:`.run`: :func:`run_transfer` (MPO over frozen options, or a flat SAC / TQC / HO2 baseline) and its result;
- :mod:`.evaluation`: the periodic evaluation callback, the episodes, the policy entropy, the success rule;
- :mod:`.aggregation`, :mod:`.tables`, :mod:`.plotting`: finished runs read back, aggregated over seeds, as a
  markdown table and as Figure 4;
- :mod:`.routes`: route statistics of finished option runs on a maze;
- :mod:`.cli`: the command line (``sb3-mo2 transfer run|flat|routes|summarise|plot``, whose help has the examples).

The names below are re-exported lazily: importing :mod:`.settings` alone imports no torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY_EXPORTS: dict[str, str] = {
    "ALGOS": "settings",
    "DEFAULT_ZOO_CONFIG": "settings",
    "ENV_ALIASES": "settings",
    "TransferError": "settings",
    "TransferSettings": "settings",
    "default_group_name": "settings",
    "options_label": "settings",
    "parse_hyperparams": "settings",
    "resolve_env_id": "settings",
    "run_directory": "settings",
    "sanitize": "settings",
    "CURVE_COLUMNS": "evaluation",
    "EVAL_SEED_OFFSET": "evaluation",
    "TransferEvalCallback": "evaluation",
    "current_eta": "evaluation",
    "episode_success": "evaluation",
    "policy_entropy": "evaluation",
    "run_episodes": "evaluation",
    "TransferResult": "run",
    "load_zoo_hyperparams": "run",
    "make_env": "run",
    "options_provenance": "run",
    "run_transfer": "run",
    "aggregate": "aggregation",
    "load_runs": "aggregation",
    "read_curve": "aggregation",
    "read_curve_rows": "aggregation",
    "format_mean_std": "tables",
    "markdown_table": "tables",
    "PANEL_TITLES": "plotting",
    "parse_group_labels": "plotting",
    "plot_success": "plotting",
    "route_statistics": "routes",
    "run_routes": "routes",
    "build_parser": "cli",
    "main": "cli",
    "plot": "cli",
    "summarise": "cli",
}
#: Names kept for code written against the single-module harness: the transfer mazes by short name, and the
#: hyperparameter resolver it imported.
_ALIASES = {"ENV_IDS": ("settings", "ENV_ALIASES"), "resolve_hyperparams": ("sb3_mo2.common.hyperparams", None)}

__all__ = sorted([*_LAZY_EXPORTS, *_ALIASES])


def __getattr__(name: str) -> Any:
    if name in _LAZY_EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY_EXPORTS[name]}"), name)
    elif name in _ALIASES:
        module, attribute = _ALIASES[name]
        target = importlib.import_module(module if "." in module else f"{__name__}.{module}")
        value = getattr(target, attribute or name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
