"""Pictures over the maze: walls, junction cells and trajectories (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mo2.data.maze import MazeGraph


def _pyplot() -> Any:
    import matplotlib

    # Headless by default, but never take Jupyter's inline backend away (matplotlib >= 3.9 may report it as "inline").
    if matplotlib.get_backend().lower() not in ("agg", "inline", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _pyplot().close(fig)
    return path


JUNCTION_COLOUR = "#f3e3a8"
WALL_COLOUR = "0.25"


def maze_legend_handles(show_junctions: bool = True) -> list[Any]:
    """Legend entries for what :func:`draw_maze` draws: walls and (optionally) junction cells."""
    from matplotlib.patches import Patch

    handles = [Patch(color=WALL_COLOUR, label="wall")]
    if show_junctions:
        handles.append(Patch(color=JUNCTION_COLOUR, label="junction cell (3+ free neighbours)"))
    return handles


def _legend_below(ax: Any, handles: list[Any], ncol: int = 4) -> None:
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=ncol, fontsize=8, frameon=False)


def draw_maze(ax: Any, maze: MazeGraph, show_junctions: bool = True) -> None:
    """Draw the maze's walls (dark) and, optionally, its junction cells (shaded) on a matplotlib axis.

    :param ax: a matplotlib axis
    :param maze: the maze graph
    :param show_junctions: shade the junction cells (free cells with three or more free neighbours)
    """
    from matplotlib.patches import Rectangle

    h = maze.cell_size / 2
    for r in range(maze.height):
        for c in range(maze.width):
            x, y = maze.cell_to_xy((r, c))
            if not maze.free_mask[r, c]:
                ax.add_patch(Rectangle((x - h, y - h), 2 * h, 2 * h, color=WALL_COLOUR, zorder=0))
            elif show_junctions and maze.is_junction((r, c)):
                ax.add_patch(Rectangle((x - h, y - h), 2 * h, 2 * h, color=JUNCTION_COLOUR, zorder=0))
    ax.set_xlim(-maze.x_map_center, maze.width * maze.cell_size - maze.x_map_center)
    ax.set_ylim(maze.y_map_center - maze.height * maze.cell_size, maze.y_map_center)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_trajectories(
    maze: MazeGraph,
    trajectories: Sequence[np.ndarray],
    path: str | Path,
    title: str = "",
    goals: Sequence[np.ndarray] | None = None,
) -> Path:
    """Save a picture of xy trajectories over the maze, with a legend (walls, junction cells, starts, goals).

    :param maze: the maze graph
    :param trajectories: arrays ``[n, 2]`` of xy positions, one per episode
    :param path: where to save the picture (PNG)
    :param title: figure title
    :param goals: optional goal positions, one per trajectory, drawn as stars
    :return: the saved path
    """
    from matplotlib.lines import Line2D

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    draw_maze(ax, maze)
    cmap = plt.get_cmap("viridis")
    for i, xy in enumerate(trajectories):
        colour = cmap(i / max(len(trajectories) - 1, 1))
        ax.plot(xy[:, 0], xy[:, 1], lw=0.8, alpha=0.7, color=colour)
        ax.plot(*xy[0], marker="o", ms=3.5, color=colour, mec="k", mew=0.4)
        if goals is not None:
            ax.plot(*goals[i], marker="*", ms=9, color=colour, mec="k", mew=0.5)
    handles = [
        *maze_legend_handles(),
        Line2D([], [], color=cmap(0.5), lw=1, label="trajectory (colour: episode order)"),
        Line2D([], [], ls="", marker="o", ms=4, color="w", mec="k", label="start"),
    ]
    if goals is not None:
        handles.append(Line2D([], [], ls="", marker="*", ms=9, color="w", mec="k", label="goal"))
    _legend_below(ax, handles, ncol=3)
    ax.set_title(title)
    return _save(fig, path)


def plot_dataset(dataset: Any, path: str | Path, max_episodes: int = 40) -> Path:
    """Save a picture of a maze dataset's first episodes over its maze (goal-to-goal trips, goals as stars).

    :param dataset: a ``minari.MinariDataset`` of a maze env, or its id
    :param path: where to save the picture (PNG)
    :param max_episodes: how many episodes to draw
    """
    from sb3_mo2.data.datasets import load_minari_dataset

    if isinstance(dataset, str):
        dataset = load_minari_dataset(dataset)
    env_id = dataset.spec.env_spec.id if dataset.spec.env_spec is not None else "PointMaze_Large-v3"
    maze = MazeGraph.from_env_id(env_id)
    xys, goals = [], []
    for episode in dataset.iterate_episodes(dataset.episode_indices[:max_episodes]):
        xys.append(np.asarray(episode.observations["achieved_goal"]))
        goals.append(np.asarray(episode.observations["desired_goal"][0]))
    steps = dataset.total_steps
    title = f"{dataset.id}: {len(xys)} of {dataset.total_episodes} episodes, {steps} steps"
    return plot_trajectories(maze, xys, path, title=title, goals=goals)


def plot_option_rollout(
    maze: MazeGraph,
    xy: np.ndarray,
    termination_xy: np.ndarray,
    next_options: Sequence[int],
    num_options: int,
    path: str | Path,
    title: str = "",
    goal_xy: np.ndarray | None = None,
) -> Path:
    """The paper's Figure 3: a rollout over the maze with option terminations as dots coloured by the next option.

    The legend names every mark: walls, junction cells, the path, the start (white circle), the goal (gold star,
    when given) and the termination dots of each option.

    :param maze: the maze graph
    :param xy: ``[n, 2]`` positions of the rollout
    :param termination_xy: ``[k, 2]`` positions where an option terminated
    :param next_options: the option chosen after each termination (``k`` entries)
    :param num_options: number of options (fixes the colours)
    :param path: where to save the picture (PNG)
    :param title: figure title
    :param goal_xy: optional goal, drawn as a star
    :return: the saved path
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    draw_maze(ax, maze)
    (path_line,) = ax.plot(xy[:, 0], xy[:, 1], lw=1.0, color="0.45", zorder=1, label="rollout path")
    colours = plt.get_cmap("tab10")
    termination_xy = np.asarray(termination_xy).reshape(-1, 2)
    next_options = np.asarray(next_options, dtype=int)
    dots = []
    for o in range(num_options):
        mask = next_options == o
        dots.append(
            ax.scatter(
                *termination_xy[mask].T,
                s=28,
                color=colours(o % 10),
                edgecolor="k",
                linewidth=0.4,
                zorder=3,
                label=f"termination, next option {o}",
            )
        )
    (start,) = ax.plot(*xy[0], ls="", marker="o", ms=7, color="w", mec="k", zorder=4, label="start")
    marks = [*maze_legend_handles(), path_line, start]
    if goal_xy is not None:
        (goal,) = ax.plot(*goal_xy, ls="", marker="*", ms=12, color="gold", mec="k", zorder=4, label="goal")
        marks.append(goal)
    _legend_below(ax, [*marks, *dots], ncol=3)
    ax.set_title(title)
    return _save(fig, path)


def _option_segments(ax: Any, xy: np.ndarray, options: np.ndarray, colours: Any, lw: float = 1.8) -> None:
    """Draw ``xy`` as consecutive runs of one option each, every run in its option's colour."""
    options = np.asarray(options, dtype=int)
    change = np.flatnonzero(np.diff(options)) + 1
    for start, end in zip(np.concatenate([[0], change]), np.concatenate([change, [len(options)]])):
        stop = min(end + 1, len(xy))  # overlap by one point so that the runs join up
        ax.plot(xy[start:stop, 0], xy[start:stop, 1], lw=lw, color=colours(int(options[start]) % 10), zorder=2)


def plot_option_switches(
    maze: MazeGraph,
    trips: Sequence[dict[str, Any]],
    num_options: int,
    path: str | Path,
    title: str = "",
) -> Path:
    """Dataset trips segmented by learnt options: each step coloured by the option the hindsight posterior gives it,
    with a dot where the posterior switches to a new option. Long single-coloured runs are temporally extended options.

    One panel per trip (at most four), with a legend for every mark: walls, junction cells, each option's colour,
    switch points, start and goal.

    :param maze: the maze graph
    :param trips: dicts with ``xy`` (``[n, 2]`` positions), ``options`` (``[n]`` the option of each step),
        ``switches`` (indices of the steps where a new option starts, excluding step 0) and optionally ``goal``
        (the trip's goal xy) and ``label`` (the panel title)
    :param num_options: number of options (fixes the colours)
    :param path: where to save the picture (PNG)
    :param title: figure title
    :return: the saved path
    """
    from matplotlib.lines import Line2D

    if not trips:
        raise ValueError("plot_option_switches needs at least one trip")
    trips = list(trips)[:4]
    plt = _pyplot()
    ncols = min(len(trips), 2)
    nrows = (len(trips) + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.2 * ncols, 5.0 * nrows + 1.0), squeeze=False, layout="constrained")
    colours = plt.get_cmap("tab10")
    for ax, trip in zip(axes.flat, trips):
        xy = np.asarray(trip["xy"], dtype=float).reshape(-1, 2)
        options = np.asarray(trip["options"], dtype=int)
        switches = np.asarray(trip.get("switches", []), dtype=int)
        draw_maze(ax, maze)
        _option_segments(ax, xy, options, colours, lw=2.4)
        if switches.size:
            ax.scatter(
                *xy[switches].T, s=22, c=[colours(int(o) % 10) for o in options[switches]], edgecolor="k", lw=0.6, zorder=3
            )
        ax.plot(*xy[0], ls="", marker="o", ms=8, color="w", mec="k", zorder=4)
        if trip.get("goal") is not None:
            ax.plot(*np.asarray(trip["goal"]), ls="", marker="*", ms=14, color="gold", mec="k", zorder=4)
        ax.set_title(trip.get("label", ""), fontsize=10)
    for ax in list(axes.flat)[len(trips) :]:
        ax.axis("off")
    handles = [
        *maze_legend_handles(),
        *(Line2D([], [], color=colours(o % 10), lw=2, label=f"option {o}") for o in range(num_options)),
        Line2D([], [], ls="", marker="o", ms=6, color="0.6", mec="k", label="switch: a new option starts"),
        Line2D([], [], ls="", marker="o", ms=7, color="w", mec="k", label="start"),
        Line2D([], [], ls="", marker="*", ms=11, color="gold", mec="k", label="goal"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=9, frameon=False)
    fig.suptitle(title, fontsize=11)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_option_route(
    maze: MazeGraph,
    segments: Sequence[tuple[int, np.ndarray]],
    path: str | Path,
    option_names: Sequence[str],
    title: str = "",
    goal_xy: np.ndarray | None = None,
) -> Path:
    """One episode of a controller over options: the path coloured by the executing option, a dot where each
    option execution ends, the start and the goal (the transfer result of the quickstart).

    :param maze: the maze graph
    :param segments: ``(option, xy [k, 2])`` per option execution, in order
    :param path: where to save the picture (PNG)
    :param option_names: a legend label per option
    :param title: figure title
    :param goal_xy: the goal, drawn as a star
    :return: the saved path
    """
    from matplotlib.lines import Line2D

    if not segments:
        raise ValueError("plot_option_route needs at least one option execution")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6.4))
    draw_maze(ax, maze)
    colours = plt.get_cmap("tab10")
    for option, xy in segments:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ax.plot(xy[:, 0], xy[:, 1], lw=2.2, color=colours(int(option) % 10), zorder=2)
        ax.plot(*xy[-1], ls="", marker="o", ms=5, color=colours(int(option) % 10), mec="k", mew=0.5, zorder=3)
    ax.plot(*np.asarray(segments[0][1]).reshape(-1, 2)[0], ls="", marker="o", ms=10, color="w", mec="k", zorder=4)
    if goal_xy is not None:
        ax.plot(*np.asarray(goal_xy), ls="", marker="*", ms=16, color="gold", mec="k", zorder=4)
    handles = [
        *maze_legend_handles(),
        Line2D([], [], ls="", marker="o", ms=9, color="w", mec="k", label="start"),
        Line2D([], [], ls="", marker="*", ms=13, color="gold", mec="k", label="goal"),
        Line2D([], [], ls="", marker="o", ms=5, color="0.6", mec="k", label="an option execution ends"),
        *(Line2D([], [], color=colours(k % 10), lw=2, label=name) for k, name in enumerate(option_names)),
    ]
    _legend_below(ax, handles, ncol=3)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)
