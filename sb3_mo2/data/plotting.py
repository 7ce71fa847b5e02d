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
