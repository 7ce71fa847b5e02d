"""Collect D4RL-style Maze2D data into a Minari dataset: goal-to-goal episodes along shortest paths.

Each episode is one trip: it starts where the previous trip ended (the point is not reset), a goal cell is drawn
uniformly among the other free cells (position jittered inside the cell as gymnasium-robotics does), and the
:class:`~sb3_mo2.data.controllers.WaypointController` drives the point there. The episode ends with
``terminated=True`` on arrival (the env's own success test, distance <= 0.45, at a speed of at most
``arrival_speed``, since D4RL's controller also waited to come to rest at a goal) and the next trip begins from that state
with a new goal, as in D4RL/Minari's pointmaze datasets. A trip that takes longer than ``max_episode_steps`` is
truncated and the point is reset to a random cell; the last trip is truncated when the step budget runs out.

Replacing a dataset (``overwrite=True``, CLI ``--overwrite``) never deletes the old one first: the new data are
collected in memory, written into a hidden staging folder of the datasets root, and only then swapped in for the old
dataset (two renames). An interrupted or failed collection leaves the old dataset as it was.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from sb3_mo2.common.collectors import COLLECTORS
from sb3_mo2.common.collectors import collect as run_collector
from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.data.controllers import WaypointController
from sb3_mo2.data.maze import MazeGraph

_POINTMAZE = COLLECTORS["pointmaze-large"]
DEFAULT_POINTMAZE_DATASET_ID = _POINTMAZE.dataset_id
POINTMAZE_ENV_ID = _POINTMAZE.env_id
ARRIVAL_SPEED = 0.5

#: collector name (``sb3-mo2 collect <name>``) -> the env its data come from (:mod:`sb3_mo2.common.collectors`)
SUPPORTED_COLLECTORS: dict[str, str] = {name: spec.env_id for name, spec in COLLECTORS.items()}


@dataclass
class EpisodeArrays:
    """Preallocated arrays of one maze episode (dict observations), written out as a Minari ``EpisodeBuffer``."""

    observation: np.ndarray
    achieved_goal: np.ndarray
    desired_goal: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    success: np.ndarray
    length: int = 0

    @classmethod
    def empty(cls, capacity: int, obs_dim: int, act_dim: int) -> EpisodeArrays:
        return cls(
            observation=np.empty((capacity + 1, obs_dim)),
            achieved_goal=np.empty((capacity + 1, 2)),
            desired_goal=np.empty((capacity + 1, 2)),
            actions=np.empty((capacity, act_dim), dtype=np.float32),
            rewards=np.empty(capacity),
            success=np.zeros(capacity + 1, dtype=bool),
        )

    def record_obs(self, i: int, obs: dict[str, np.ndarray]) -> None:
        self.observation[i] = obs["observation"]
        self.achieved_goal[i] = obs["achieved_goal"]
        self.desired_goal[i] = obs["desired_goal"]

    def to_buffer(self, episode_id: int, terminated: bool) -> Any:
        from minari.data_collector import EpisodeBuffer

        n = self.length
        terminations = np.zeros(n, dtype=bool)
        truncations = np.zeros(n, dtype=bool)
        (terminations if terminated else truncations)[-1] = True
        return EpisodeBuffer(
            id=episode_id,
            observations={
                "achieved_goal": self.achieved_goal[: n + 1].copy(),
                "desired_goal": self.desired_goal[: n + 1].copy(),
                "observation": self.observation[: n + 1].copy(),
            },
            actions=self.actions[:n].copy(),
            rewards=self.rewards[:n].copy(),
            terminations=terminations,
            truncations=truncations,
            infos={"success": self.success[: n + 1].copy()},
        )


def validate_dataset_id(dataset_id: str) -> None:
    """Raise a clear error for an id Minari cannot store, before any data is collected.

    :param dataset_id: a Minari id, ``(namespace/)name-v(version)``, e.g. ``"sb3_mo2/pointmaze-large-v0"``
    """
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):
        suggestion = _suggest_dataset_id(dataset_id)
        raise ValueError(
            f"{dataset_id!r} is not a valid Minari dataset id: it must look like (namespace/)name-v<version>, with a "
            f"namespace of at least two characters, and only letters, digits, '_' and '-' in the name, e.g. "
            f"{DEFAULT_POINTMAZE_DATASET_ID!r}" + (f" or {suggestion!r}" if suggestion else "")
        ) from None


def _suggest_dataset_id(dataset_id: str) -> str | None:
    """A valid id close to ``dataset_id`` (characters Minari rejects replaced by ``-``, ``-v0`` added), or None."""
    from minari.dataset.minari_dataset import parse_dataset_id

    if not isinstance(dataset_id, str):
        return None
    namespace, _, name = dataset_id.rpartition("/")
    match = re.fullmatch(r"(.*?)(-v\d+)?", name)  # always matches: the version part is optional
    base, version = match.group(1), match.group(2) or "-v0"
    base = re.sub(r"[^\w-]+", "-", base).strip("-")
    namespace = re.sub(r"[^\w/-]+", "-", namespace).strip("-/")
    if not base:
        return None
    suggestion = f"{namespace}/{base}{version}" if len(namespace) >= 2 else f"{base}{version}"
    try:
        parse_dataset_id(suggestion)
    except (ValueError, TypeError):
        return None
    return suggestion if suggestion != dataset_id else None


# ids that check_new_dataset_id(..., overwrite=True) allowed write_minari_dataset to replace
_APPROVED_OVERWRITES: set[str] = set()


def check_new_dataset_id(dataset_id: str, overwrite: bool) -> None:
    """Before collecting: a valid id that is not taken locally (or, with ``overwrite``, may be replaced).

    An existing dataset is not touched here: with ``overwrite`` it is replaced by :func:`write_minari_dataset` once
    the new data are written, so that a failed or interrupted collection loses nothing.

    :param dataset_id: the Minari id the collector will write
    :param overwrite: allow replacing an existing local dataset of that id instead of raising
    """
    import minari

    if not isinstance(dataset_id, str):
        raise TypeError(f"dataset_id must be a string, got {type(dataset_id).__name__}")
    validate_dataset_id(dataset_id)
    local = minari.list_local_datasets()
    if dataset_id in local:
        if not overwrite:
            raise FileExistsError(
                f"dataset {dataset_id!r} already exists in {minari.storage.get_dataset_path()}; "
                "pick another --dataset-id or pass overwrite=True (CLI: --overwrite)"
            )
        _APPROVED_OVERWRITES.add(dataset_id)


@contextlib.contextmanager
def _datasets_path(root: Path) -> Iterator[None]:
    """Point Minari at another datasets root for the duration of the block."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = os.fspath(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _swap_in(new: Path, target: Path, trash: Path) -> None:
    """Replace the dataset folder ``target`` by ``new`` with two renames; the old folder is restored on failure."""
    trash.parent.mkdir(parents=True, exist_ok=True)
    os.replace(target, trash)
    try:
        os.replace(new, target)
    except BaseException:
        os.replace(trash, target)
        raise


def set_random_goal(
    core: Any, maze: MazeGraph, controller: Any, rng: np.random.Generator, obs: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Give a maze env a new goal in a random free cell other than the agent's, and plan the controller's path to it.

    :param core: the unwrapped maze env (its ``goal`` is set, with the env's own xy position noise)
    :param maze: the maze graph
    :param controller: a waypoint controller with ``set_goal(goal_xy, current_xy)``
    :param rng: the goal-drawing generator
    :param obs: the current observation dict
    :return: ``obs`` with the new ``desired_goal``
    """
    here = maze.xy_to_cell(obs["achieved_goal"])
    while True:
        goal_cell = maze.free_cells[int(rng.integers(len(maze.free_cells)))]
        if goal_cell != here:
            break
    core.goal = core.add_xy_position_noise(maze.cell_to_xy(goal_cell))
    core.update_target_site_pos()
    controller.set_goal(core.goal, obs["achieved_goal"])
    return {**obs, "desired_goal": core.goal.copy()}


def write_minari_dataset(
    dataset_id: str,
    buffers: list[Any],
    env: gym.Env,
    algorithm_name: str,
    description: str,
    overwrite: bool | None = None,
    requirements: list[str] | None = None,
) -> Any:
    """Write collected episodes as a local Minari dataset (hdf5) with sb3-mo2's metadata.

    An existing dataset of the same id is replaced only after the new one is completely written (staging folder,
    then a swap), and only when allowed.

    :param dataset_id: the Minari id
    :param buffers: Minari ``EpisodeBuffer`` objects
    :param env: the env the data were collected in (its spec is stored as env and eval env)
    :param algorithm_name: the data-collecting policy
    :param description: the dataset description
    :param overwrite: replace an existing dataset of that id; ``None``: only if :func:`check_new_dataset_id`
        allowed it
    :param requirements: the packages the env needs besides sb3-mo2 (default: gymnasium-robotics, the mazes')
    :return: the written ``minari.MinariDataset``
    """
    import minari

    exists = dataset_id in minari.list_local_datasets()
    if not exists:
        _APPROVED_OVERWRITES.discard(dataset_id)
        return _create_dataset(dataset_id, buffers, env, algorithm_name, description, requirements)
    if not (overwrite or (overwrite is None and dataset_id in _APPROVED_OVERWRITES)):
        raise FileExistsError(f"dataset {dataset_id!r} already exists in {datasets_root()}; pass overwrite=True to replace it")
    root = Path(datasets_root())
    staging = root / f".sb3_mo2_staging_{os.getpid()}"
    trash = root / f".sb3_mo2_replaced_{os.getpid()}"
    try:
        with _datasets_path(staging):
            _create_dataset(dataset_id, buffers, env, algorithm_name, description, requirements)
        _swap_in(staging / dataset_id, root / dataset_id, trash / dataset_id)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(trash, ignore_errors=True)
    _APPROVED_OVERWRITES.discard(dataset_id)
    return minari.load_dataset(dataset_id)


def _create_dataset(
    dataset_id: str,
    buffers: list[Any],
    env: gym.Env,
    algorithm_name: str,
    description: str,
    requirements: list[str] | None = None,
) -> Any:
    import minari

    from sb3_mo2.version import __version__

    extra = ["gymnasium-robotics>=1.4"] if requirements is None else list(requirements)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(author_email|code_permalink).*")
        return minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=env,
            eval_env=env.spec,
            algorithm_name=algorithm_name,
            author="sb3-mo2",
            description=description,
            requirements=[f"sb3-mo2=={__version__}", *extra],
            data_format="hdf5",
        )


def collect_pointmaze_dataset(
    dataset_id: str = DEFAULT_POINTMAZE_DATASET_ID,
    n_steps: int = 1_000_000,
    seed: int = 0,
    noise: float = _POINTMAZE.noise,
    max_episode_steps: int = 1000,
    arrival_speed: float = ARRIVAL_SPEED,
    env_id: str = POINTMAZE_ENV_ID,
    progress_bar: bool = True,
    overwrite: bool = False,
) -> Any:
    """Collect ``n_steps`` steps of D4RL-style goal-to-goal Maze2D data and write them as a Minari dataset.

    The dataset lands under ``MINARI_DATASETS_PATH`` (Minari's default root when unset) and loads with plain
    ``minari.load_dataset(dataset_id)``.

    :param dataset_id: Minari id, ``(namespace/)name-v(version)``
    :param n_steps: number of environment steps (D4RL's Maze2D-large used 4,000,000)
    :param seed: seeds the env (start position, goal jitter), the goal draws and the action noise
    :param noise: standard deviation of the Gaussian action noise (D4RL's noisy datasets: 0.5)
    :param max_episode_steps: a trip still under way after this many steps is truncated and the point reset
    :param arrival_speed: a trip ends (``terminated``) once the point is within the env's success radius of the goal
        and no faster than this (m/s)
    :param env_id: the PointMaze id to collect in
    :param progress_bar: show a tqdm progress bar
    :param overwrite: replace an existing local dataset of the same id (otherwise that is an error)
    :return: the written ``minari.MinariDataset``
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if not math.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be a finite number >= 0, got {noise}")
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
    check_new_dataset_id(dataset_id, overwrite)
    not_point = f"collect_pointmaze_dataset drives a point mass; {env_id!r} is not a PointMaze env"
    try:
        env = make_maze_env(env_id, continuing_task=True, reset_target=False, max_episode_steps=max_episode_steps)
    except TypeError:  # an env without the maze's keyword arguments
        raise ValueError(not_point) from None
    core = env.unwrapped  # step the core env: the collector handles goals and time limits itself
    if getattr(core, "maze", None) is None or hasattr(core, "ant_env"):  # a gymnasium-robotics maze, not the ant's
        env.close()
        raise ValueError(not_point)
    maze = MazeGraph.from_env(env)
    rng = np.random.default_rng(seed)
    controller = WaypointController(maze, noise_std=noise, seed=int(rng.integers(2**31)))
    act_low, act_high = core.action_space.low, core.action_space.high
    controller.action_low, controller.action_high = float(act_low.min()), float(act_high.max())

    obs, _ = core.reset(seed=seed)
    trip = EpisodeArrays.empty(max_episode_steps, obs["observation"].shape[0], core.action_space.shape[0])
    buffers: list[Any] = []

    obs = set_random_goal(core, maze, controller, rng, obs)
    trip.record_obs(0, obs)
    bar = tqdm(total=n_steps, desc=f"collect {dataset_id}", unit="step", disable=not progress_bar, mininterval=0.5)
    steps = 0
    try:
        while steps < n_steps:
            xy = obs["observation"]
            action = controller.act(xy[:2], xy[2:4])
            obs, reward, _, _, info = core.step(action)
            i = trip.length
            trip.actions[i] = action
            trip.rewards[i] = reward
            trip.length = i + 1
            trip.record_obs(i + 1, obs)
            success = bool(info.get("success", False))
            trip.success[i + 1] = success
            steps += 1
            if steps % 2048 == 0:
                bar.update(2048)
            # D4RL's controller declares a goal done only once the point has (almost) stopped there; arriving at
            # speed would carry the next trip backwards through the neighbouring cell.
            arrived = success and math.hypot(obs["observation"][2], obs["observation"][3]) <= arrival_speed
            if arrived or trip.length >= max_episode_steps or steps >= n_steps:
                buffers.append(trip.to_buffer(len(buffers), terminated=arrived))
                trip.length = 0
                if not arrived:
                    obs, _ = core.reset()
                obs = set_random_goal(core, maze, controller, rng, obs)
                trip.success[0] = False
                trip.record_obs(0, obs)
        bar.update(steps - bar.n)
    finally:
        bar.close()

    description = (
        f"D4RL-style Maze2D-large data: goal-to-goal trips along BFS shortest paths, PD waypoint controller "
        f"(p=10, d=1), Gaussian action noise {noise}, {n_steps} steps, seed {seed}. Written by sb3-mo2."
    )
    dataset = write_minari_dataset(dataset_id, buffers, env, "sb3_mo2.WaypointController (BFS shortest path, PD)", description)
    env.close()
    return dataset


def collect(name: str, **kwargs: Any) -> Any:
    """Dispatch ``sb3-mo2 collect <name>`` to the collector of that environment (:func:`sb3_mo2.common.collectors.collect`).

    :param name: one of :data:`SUPPORTED_COLLECTORS`
    :param kwargs: passed to the collector
    """
    return run_collector(name, **kwargs)


def datasets_root() -> str:
    """Where Minari reads and writes datasets (``MINARI_DATASETS_PATH`` or Minari's default)."""
    from minari.storage import get_dataset_path

    return os.fspath(get_dataset_path())


def make_env_for(dataset_env_id: str, **kwargs: Any) -> gym.Env:
    """Make the env a dataset was collected in (alias of :func:`~sb3_mo2.common.registration.make_maze_env`)."""
    return make_maze_env(dataset_env_id, **kwargs)
