"""Figure 4 of finished transfer runs: success rate vs primitive env steps (``sb3-mo2 transfer plot`` / ``summarise``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["PANEL_TITLES", "parse_group_labels", "plot_success"]

#: Figure 4's panel titles (other envs' panels are titled by their id).
PANEL_TITLES = {
    "point": "PointMaze transfer (sb3_mo2/PointMazeTransfer-v0)",
    "ant": "AntMaze transfer (sb3_mo2/AntMazeTransfer-v0)",
}


def plot_success(
    groups: dict[str, list[dict[str, Any]]],
    path: str | os.PathLike[str],
    mode: str = "greedy",
    labels: dict[str, str] | None = None,
) -> Path:
    """Figure 4: success rate vs primitive env steps, one panel per env, one curve per label (its seeds as a band).

    See :func:`sb3_mo2.experiments.figures.plot_transfer_curves`, which draws it. Runs of an env that reports no
    success (their success cells are empty) draw no curve.

    :param groups: from :func:`~sb3_mo2.experiments.transfer.aggregation.load_runs`
    :param path: the image file
    :param mode: ``"greedy"`` or ``"stochastic"`` evaluation
    :param labels: group -> the curve's label (groups with the same label are one curve); None: every group, by name
    :return: the path
    """
    import numpy as np

    from sb3_mo2.experiments.figures import plot_transfer_curves

    with_success = {
        group: runs
        for group, runs in groups.items()
        if any(np.isfinite(run["curve"].get(f"success_{mode}", np.zeros(0))).any() for run in runs)
    }
    if labels is not None:
        labels = {group: label for group, label in labels.items() if group in with_success}
    return plot_transfer_curves(with_success, path, mode=mode, labels=labels, titles=PANEL_TITLES)


def parse_group_labels(items: Sequence[str]) -> dict[str, str]:
    """``["MO2=mo2_tr01_60k", "SAC=point_flat-sac_budget,ant_flat-sac-flip_budget"]`` -> group -> label.

    :param items: ``LABEL=GROUP[,GROUP...]`` strings (a bare ``GROUP`` is its own label)
    :return: group -> label, in the order given
    :raises ValueError: for an empty label or group, or a group given twice
    """
    labels: dict[str, str] = {}
    for item in items:
        label, sep, names = item.partition("=")
        if not sep:
            label, names = item, item
        label = label.strip()
        for group in (g.strip() for g in names.split(",")):
            if not label or not group:
                raise ValueError(f"--group expects LABEL=GROUP[,GROUP...], got {item!r}")
            if group in labels:
                raise ValueError(f"--group: {group!r} is given twice")
            labels[group] = label
    return labels
