"""Reading finished transfer runs back and aggregating them over seeds.

:func:`load_runs` groups the runs under a folder by run group (the run name without ``_seed<S>``), each run its
``summary.json`` with its ``curve.csv`` under ``"curve"``; :func:`aggregate` gives one row per group (means and spreads
over seeds of the last evaluation and of the last five), the table that ``sb3-mo2 transfer summarise`` prints and
writes as JSON.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mo2.experiments.transfer.evaluation import CURVE_COLUMNS

__all__ = ["aggregate", "load_runs", "mean_std", "read_curve", "read_curve_empty", "read_curve_rows"]


def read_curve(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """A ``curve.csv`` as float columns (empty cells are NaN).

    :param path: the file
    :return: column name -> values
    """
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    columns = rows[0].keys() if rows else CURVE_COLUMNS
    return {c: np.array([float(r[c]) if r.get(c) not in (None, "") else np.nan for r in rows]) for c in columns}


def read_curve_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The complete rows of a ``curve.csv``, possibly still being written (numbers as floats, empty cells None).

    :param path: the file (missing: no rows)
    """
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return [
        {k: (float(v) if v not in ("", None) else None) for k, v in row.items()} for row in csv.DictReader(text.splitlines())
    ]


def read_curve_empty() -> dict[str, np.ndarray]:
    """An empty curve (a run whose ``curve.csv`` is missing)."""
    return {c: np.zeros(0) for c in CURVE_COLUMNS}


def load_runs(out: str | os.PathLike[str]) -> dict[str, list[dict[str, Any]]]:
    """The finished runs under ``out``, grouped by run name without the seed (sorted by seed).

    :param out: the runs' folder
    :return: group -> list of ``summary.json`` dicts, each with its curve under ``"curve"``
    """
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted(Path(out).glob("*/summary.json")):
        summary = json.loads(path.read_text())
        curve_path = path.parent / "curve.csv"
        summary["curve"] = read_curve(curve_path) if curve_path.exists() else read_curve_empty()
        group = summary.get("group") or path.parent.name.rsplit("_seed", 1)[0]
        groups[group].append(summary)
    for runs in groups.values():
        runs.sort(key=lambda r: r.get("seed", 0))
    return dict(sorted(groups.items()))


def mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    """Mean and standard deviation of the finite values (None, None without any).

    :param values: numbers or None
    """
    finite = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return None, None
    return float(finite.mean()), float(finite.std())


def _last(curve: dict[str, np.ndarray], column: str, n: int = 1) -> np.ndarray:
    values = curve.get(column, np.zeros(0))
    return values[-n:]


def aggregate(groups: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per group: means and spreads over seeds of the last evaluation, the mean and the minimum over the last
    5, the first rewarded primitive step (over the seeds that found a reward) and the wall time.

    :param groups: from :func:`load_runs`
    :return: the rows (JSON-ready)
    """
    table = []
    for group, runs in groups.items():
        row: dict[str, Any] = {
            "group": group,
            "kind": runs[0].get("kind"),
            "algo": runs[0].get("algo"),
            "options": runs[0].get("options"),
            "value_learning": runs[0].get("value_learning"),
            "seeds": [r.get("seed") for r in runs],
            "primitive_steps": mean_std([r.get("primitive_steps") for r in runs])[0],
            "decisions": mean_std([r.get("decisions") for r in runs])[0],
        }
        for mode in ("greedy", "stochastic"):
            last = [float(v[0]) if (v := _last(r["curve"], f"success_{mode}")).size else None for r in runs]
            min5 = [float(v.min()) if (v := _last(r["curve"], f"success_{mode}", 5)).size else None for r in runs]
            mean5 = [float(v.mean()) if (v := _last(r["curve"], f"success_{mode}", 5)).size else None for r in runs]
            row[f"success_{mode}"], row[f"success_{mode}_std"] = mean_std(last)
            row[f"success_{mode}_mean5"], row[f"success_{mode}_mean5_std"] = mean_std(mean5)
            row[f"success_{mode}_mean5_per_seed"] = mean5
            row[f"success_{mode}_min5"], row[f"success_{mode}_min5_std"] = mean_std(min5)
            row[f"success_{mode}_per_seed"] = last
        first = [r.get("first_rewarded_primitive_step") for r in runs]
        row["first_rewarded_step"], row["first_rewarded_step_std"] = mean_std(first)
        row["runs_rewarded"] = sum(f is not None for f in first)
        row["first_rewarded_step_per_seed"] = first
        row["wall_s"], row["wall_s_std"] = mean_std([r.get("wall_s") for r in runs])
        row["final_policy_entropy"] = mean_std([r.get("final_policy_entropy") for r in runs])[0]
        row["short_option_fraction"] = mean_std([r.get("short_option_fraction") for r in runs])[0]
        table.append(row)
    return table
