"""The experiments' figures: one colour per method everywhere, one curve per method with its seeds as a band.

The notebooks and the ``plot`` / ``summarise --plot`` commands draw with these helpers, so a method has the same
colour in every committed figure (:data:`METHOD_COLOURS`). Legends go outside the axes (below each panel), so that
they never cover a curve.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "EXTRA_COLOURS",
    "METHOD_COLOURS",
    "METHOD_ORDER",
    "legend_below",
    "legend_right",
    "method_key",
    "plot_transfer_curves",
    "seed_band",
    "steps_axis",
    "styles_for",
]

#: One colour per method, shared by every figure of the project (notebooks, ``sb3-mo2 transfer plot``).
METHOD_COLOURS = {
    "corridor": "k",
    "mo2": "tab:purple",
    "ho2": "tab:orange",
    "ho2-lim": "tab:green",
    "ho2-scratch": "tab:brown",  # HO2 trained online from scratch (sb3_mo2.HO2Online), not over offline options
    "sac": "tab:blue",
    "tqc": "tab:red",
}
#: Legend order of the methods.
METHOD_ORDER = tuple(METHOD_COLOURS)
#: Colours for curves that are none of the methods above (none of them is a method's colour).
EXTRA_COLOURS = ("tab:pink", "tab:gray", "tab:olive", "tab:cyan")
_LINE_STYLES = ("-", "--", ":", "-.")


def method_key(text: str) -> str | None:
    """The method a label or run name is about: ``"MO2 options"`` -> ``"mo2"``, ``"ho2lim_tr01_60k"`` -> ``"ho2-lim"``,
    ``"point_flat-sac_budget"`` -> ``"sac"``, ``"scripted corridor options"`` -> ``"corridor"``, ``"HO2 scratch"`` /
    ``"ho2_scratch_ant_800k"`` -> ``"ho2-scratch"``.

    :param text: a legend label, a run group name or an options spec
    :return: a key of :data:`METHOD_COLOURS`, or None when it names none of them
    """
    lowered = text.lower().replace("_", "-")
    if "ho2" in lowered and "scratch" in lowered:
        return "ho2-scratch"
    if "ho2-lim" in lowered or "ho2lim" in lowered:
        return "ho2-lim"
    for key in ("mo2", "ho2", "corridor", "sac", "tqc"):
        if key in lowered:
            return key
    return None


def styles_for(labels: Sequence[str]) -> dict[str, dict[str, str]]:
    """A colour and a line style per label: the method's colour (:func:`method_key`), solid for its first label, dashed,
    dotted ... for further labels of the same method; labels of no known method take :data:`EXTRA_COLOURS` in turn.

    :param labels: the curves' labels, in legend order
    :return: label -> ``{"color": ..., "linestyle": ...}``
    """
    styles: dict[str, dict[str, str]] = {}
    used: dict[str, int] = {}
    extra = 0
    for label in labels:
        key = method_key(label)
        if key is None:
            colour, style = EXTRA_COLOURS[extra % len(EXTRA_COLOURS)], _LINE_STYLES[(extra // len(EXTRA_COLOURS)) % 4]
            extra += 1
        else:
            colour, style = METHOD_COLOURS[key], _LINE_STYLES[used.get(key, 0) % len(_LINE_STYLES)]
            used[key] = used.get(key, 0) + 1
        styles[label] = {"color": colour, "linestyle": style}
    return styles


def seed_band(
    curves: Sequence[tuple[np.ndarray, np.ndarray]], n_points: int = 200
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean and the spread over seeds of curves evaluated at different x (e.g. primitive steps).

    Each seed's curve is interpolated on a common grid spanning the x that all seeds cover; a single curve is returned
    as it is (spread 0); seeds that share no x range give one point at the mean of their last values.

    :param curves: ``(x, y)`` per seed, x increasing
    :param n_points: grid points
    :return: ``(x, mean, std)``
    """
    if not curves:
        raise ValueError("seed_band needs at least one curve")
    if len(curves) == 1:
        x, y = (np.asarray(a, dtype=float) for a in curves[0])
        return x, y, np.zeros_like(y)
    lo = max(float(x[0]) for x, _ in curves)
    hi = min(float(x[-1]) for x, _ in curves)
    if hi <= lo:
        y = np.array([np.mean([float(c[1][-1]) for c in curves])])
        return np.array([lo]), y, np.zeros_like(y)
    x = np.linspace(lo, hi, n_points)
    stacked = np.stack([np.interp(x, cx, cy) for cx, cy in curves])
    return x, stacked.mean(0), stacked.std(0)


def legend_below(ax: Any, ncol: int = 2, fontsize: float = 8, **kwargs: Any) -> Any:
    """A legend under ``ax``, outside it (``savefig(bbox_inches="tight")`` keeps it on the canvas).

    :param ax: the axes
    :param ncol: legend columns
    :param fontsize: the entries' font size
    :param kwargs: more :meth:`matplotlib.axes.Axes.legend` arguments
    :return: the legend (None when the axes hold no labelled artist)
    """
    options = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.16), "ncol": ncol, "fontsize": fontsize}
    return _legend_outside(ax, {**options, **kwargs})


def legend_right(ax: Any, fontsize: float = 7, **kwargs: Any) -> Any:
    """A legend right of ``ax``, outside it, for panels stacked in one column (long labels, many entries).

    :param ax: the axes
    :param fontsize: the entries' font size
    :param kwargs: more :meth:`matplotlib.axes.Axes.legend` arguments
    :return: the legend (None when the axes hold no labelled artist)
    """
    return _legend_outside(ax, {"loc": "center left", "bbox_to_anchor": (1.02, 0.5), "fontsize": fontsize, **kwargs})


def _legend_outside(ax: Any, options: dict[str, Any]) -> Any:
    """``ax.legend`` of the axes' labelled artists without a frame (None when there are none)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, **{"frameon": False, **options})


def _millions(value: float, _position: int) -> str:
    if not value:
        return "0"
    return f"{value / 1e6:g}M" if abs(value) >= 1e5 else f"{value / 1e3:g}k"


def steps_axis(ax: Any, label: str = "primitive environment steps") -> None:
    """Label the x axis of a curve over steps and print its ticks as ``200k``, ``1.5M`` (no ``1e6`` offset).

    :param ax: the axes
    :param label: the axis label
    """
    from matplotlib.ticker import FuncFormatter

    ax.xaxis.set_major_formatter(FuncFormatter(_millions))
    ax.set_xlabel(label)


def plot_transfer_curves(
    groups: Mapping[str, list[dict[str, Any]]],
    path: str | os.PathLike[str],
    mode: str = "greedy",
    labels: Mapping[str, str] | None = None,
    titles: Mapping[str, str] | None = None,
    dpi: int = 150,
) -> Path:
    """Success rate vs primitive env steps (the paper's Figure 4): one panel per maze, one curve per label with the
    mean over its seeds and a ± std band, the legend under each panel.

    :param groups: run group -> the runs' ``summary.json`` dicts, each with its ``"curve"`` (``transfer.load_runs``)
    :param path: the image file
    :param mode: ``"greedy"`` or ``"stochastic"`` evaluation
    :param labels: group -> its curve's label; groups with one label on one maze are one curve (their seeds pooled);
        groups not in it are left out. None: every group, labelled by its name
    :param titles: maze (a run's ``"env"``, ``point`` / ``ant``) -> panel title
    :param dpi: the image's resolution
    :return: the path
    """
    import matplotlib

    if matplotlib.get_backend().lower() != "agg":
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {group: group for group in groups} if labels is None else dict(labels)
    # maze -> label -> the seeds' (x, y), in the order of ``labels``
    panels: dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]] = {}
    for group, label in labels.items():
        for run in groups.get(group, []):
            curve = run["curve"]
            if curve["primitive_steps"].size:
                env = str(run.get("env", "?"))
                panels.setdefault(env, {}).setdefault(label, []).append((curve["primitive_steps"], curve[f"success_{mode}"]))
    envs = sorted(panels, key=lambda e: (e != "point", e != "ant", e)) or ["?"]
    styles = styles_for(list(dict.fromkeys(labels.values())))
    fig, axes = plt.subplots(1, len(envs), figsize=(6.0 * len(envs), 4.0), squeeze=False)
    for env, ax in zip(envs, axes[0]):
        for label, curves in panels.get(env, {}).items():
            x, mean, std = seed_band(curves)
            seeds = f"{len(curves)} seed{'s' if len(curves) > 1 else ''}"
            marker = "o" if x.size <= 30 else None  # the evaluation points themselves, when they are few
            (line,) = ax.plot(x, mean, marker=marker, markersize=3, label=f"{label} ({seeds})", lw=1.8, **styles[label])
            if len(curves) > 1:
                ax.fill_between(x, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1), color=line.get_color(), alpha=0.15)
        ax.set_title((titles or {}).get(env, env), fontsize=10)
        steps_axis(ax)
        ax.set_ylabel(f"success rate ({mode})")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        legend_below(ax, ncol=2 if len(panels.get(env, {})) > 3 else 1)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path
