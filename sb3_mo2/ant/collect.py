"""Collect D4RL-style AntMaze large-diverse data into a Minari dataset: the ant walks shortest cell paths to goals.

As D4RL generated ``antmaze-large-diverse``: every episode starts in a random free cell (the ``_Diverse_GR`` map's
own reset) and has a fixed step budget; inside it the ant is given a random goal cell (any free cell other than its
own, the goal xy jittered inside the cell by the env's position noise) and :class:`AntWaypointController` walks it
there along a BFS shortest path of cells. When the ant reaches the goal (the env's success test, within 0.45 m) a new
goal is drawn and the controller re-plans, within the same episode. So ``desired_goal`` changes inside an episode,
and :func:`goal_segments` splits an episode back into its goal-to-goal trips.

Conventions of the stored data:

- Observations are the normal AntMaze dicts (``observation`` 27 dims, ``achieved_goal`` and ``desired_goal`` 2 dims),
  so plain ``minari.load_dataset`` and :class:`~sb3_mo2.data.sequences.SequenceDataset` (29-dim ``"ant"`` state)
  both read them. ``observations["desired_goal"][t]`` is the goal the action ``actions[t]`` heads for: on arrival
  the new goal is already in the arrival observation (gymnasium-robotics' own ``reset_target`` shows it one step
  later). ``infos["success"][t]`` is the env's success flag for the observation ``t`` and the goal pursued before it.
- Actions: the walker's deterministic action, shrunk by the controller's gait scale ``action_scale``, plus Gaussian
  noise of std ``noise``, clipped to the action bounds.
- Episodes end ``truncated`` after ``max_episode_steps`` steps (the time limit). A flipped ant (torso up axis below
  horizontal) cannot get up again, so an episode is also truncated at the first flipped observation and the ant is
  reset; the last episode is truncated when the step budget runs out. No episode is ``terminated``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from sb3_mo2.ant.controller import DEFAULT_ACTION_SCALE, AntWaypointController
from sb3_mo2.ant.frames import is_flipped
from sb3_mo2.ant.walker import AntWalker
from sb3_mo2.common.collectors import COLLECTORS
from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.data.collect import EpisodeArrays, check_new_dataset_id, set_random_goal, write_minari_dataset
from sb3_mo2.data.maze import MazeGraph

DEFAULT_ANTMAZE_DATASET_ID = COLLECTORS["antmaze-large-diverse"].dataset_id
ANTMAZE_ENV_ID = "AntMaze_Large_Diverse_GR-v5"
DEFAULT_ANT_NOISE = COLLECTORS["antmaze-large-diverse"].noise
SUCCESS_RADIUS = 0.45  # gymnasium-robotics' maze success distance (m)


@dataclass(frozen=True)
class GoalSegment:
    """One goal-to-goal trip inside an episode.

    :param start: index of its first action (and of its first observation)
    :param end: index one past its last action, i.e. of its last observation (arrival, or the episode's end)
    :param goal: the goal xy pursued over ``actions[start:end]``
    :param reached: the ant is within the env's success radius of ``goal`` at observation ``end``
    """

    start: int
    end: int
    goal: np.ndarray
    reached: bool

    @property
    def length(self) -> int:
        """Number of actions in the segment."""
        return self.end - self.start


def goal_segments(episode: Any, success_radius: float = SUCCESS_RADIUS) -> list[GoalSegment]:
    """Split an AntMaze episode into its goal segments: maximal runs of actions that pursue one ``desired_goal``.

    A segment covers ``actions[start:end]`` and observations ``start..end``; a new one begins where
    ``desired_goal`` changes. Works on this collector's data and on any episode of maze dict observations.

    :param episode: a ``minari`` ``EpisodeData`` (or any object with ``observations`` holding ``achieved_goal`` and
        ``desired_goal`` arrays of ``len(actions) + 1`` rows)
    :param success_radius: distance (m) of ``achieved_goal[end]`` to the goal that counts as reached
    :return: the segments in time order, covering every action once
    """
    obs = episode.observations
    if not isinstance(obs, dict) or "desired_goal" not in obs or "achieved_goal" not in obs:
        raise ValueError("goal_segments needs maze dict observations with 'achieved_goal' and 'desired_goal'")
    goals = np.asarray(obs["desired_goal"])
    achieved = np.asarray(obs["achieved_goal"])
    n = len(goals) - 1
    if n < 1:
        return []
    changed = np.any(goals[1:n] != goals[: n - 1], axis=-1)  # a new goal at observation t (1 <= t < n)
    bounds = [0, *(np.flatnonzero(changed) + 1).tolist(), n]
    segments = []
    for start, end in itertools.pairwise(bounds):
        goal = goals[start].copy()
        reached = bool(np.linalg.norm(achieved[end] - goal) <= success_radius)
        segments.append(GoalSegment(start=int(start), end=int(end), goal=goal, reached=reached))
    return segments


def replay_walker_commands(episode: Any, maze: MazeGraph, switch_radius: float = 1.5) -> np.ndarray:
    """The world-frame walking directions the collector commanded, replayed from an episode of this collector's data.

    The dataset stores what the ant did, not what the waypoint controller told the walker. The controller is a
    deterministic function of the goal, the ant's xy at the goal's start and the xy trajectory since, so running a
    fresh :class:`AntWaypointController` along each :func:`goal_segments` trip recovers the commands exactly (with the
    collector's ``switch_radius``). With them, ``walker.act(observation[t], command[t], action_scale=...)`` is the
    data's action before the noise: the residual of the 1M-step dataset is the noise itself (std 0.097-0.102 for
    noise 0.1; ``benchmarks/ant_bc_gait.py`` prints it). Used to ask how well a policy can imitate the walker when it
    is given the walker's own input (the oracle a perfect set of heading options would approach).

    :param episode: a ``minari`` ``EpisodeData`` of maze dict observations (``achieved_goal``, ``desired_goal``)
    :param maze: the maze graph of the collecting env (:meth:`MazeGraph.from_env`)
    :param switch_radius: the collector's waypoint switch radius (m)
    :return: float64 unit directions ``[len(actions), 2]``, row ``t`` the command behind ``actions[t]``
    """
    xy = np.asarray(episode.observations["achieved_goal"], dtype=np.float64)
    controller = AntWaypointController(maze, walker=None, switch_radius=switch_radius)
    commands = np.zeros((len(xy) - 1, 2))
    for segment in goal_segments(episode):
        controller.set_goal(segment.goal, xy[segment.start])
        for t in range(segment.start, segment.end):
            commands[t] = controller.direction(xy[t])
    return commands


def cell_sequence(maze: MazeGraph, xy: np.ndarray) -> list[tuple[int, int]]:
    """The cells an xy trajectory [N, 2] passes through, consecutive repeats removed."""
    cells = maze.xy_to_cells(np.asarray(xy))
    keep = np.ones(len(cells), dtype=bool)
    keep[1:] = np.any(cells[1:] != cells[:-1], axis=1)
    return [(int(r), int(c)) for r, c in cells[keep]]


def collect_antmaze_dataset(
    dataset_id: str = DEFAULT_ANTMAZE_DATASET_ID,
    n_steps: int = 1_000_000,
    seed: int = 0,
    noise: float = DEFAULT_ANT_NOISE,
    max_episode_steps: int = 1000,
    walker: AntWalker | None = None,
    switch_radius: float = 1.5,
    env_id: str = ANTMAZE_ENV_ID,
    progress_bar: bool = True,
    overwrite: bool = False,
    action_scale: float = DEFAULT_ACTION_SCALE,
) -> Any:
    """Collect ``n_steps`` steps of D4RL-style AntMaze large-diverse data and write them as a Minari dataset.

    The dataset lands under ``MINARI_DATASETS_PATH`` (Minari's default root when unset) and loads with plain
    ``minari.load_dataset(dataset_id)``. See the module docstring for the episode and goal conventions; the
    dataset description records the number of flips (episodes cut short by a flipped ant) and goals reached.

    :param dataset_id: Minari id, ``(namespace/)name-v(version)``
    :param n_steps: number of environment steps (D4RL's antmaze-large-diverse has 1,000,000)
    :param seed: seeds the env (start cells, goal jitter), the goal cells and the action noise
    :param noise: standard deviation of the Gaussian noise added to the walker's actions before clipping (0.1 keeps
        flips rare with the packaged walker; see the project's measurements)
    :param max_episode_steps: steps per episode (the time limit; D4RL: 1000)
    :param walker: the ant walker (default: the newest packaged weights, :meth:`AntWalker.load`)
    :param switch_radius: the controller's waypoint switch radius (m), see :class:`AntWaypointController`
    :param env_id: the AntMaze v5 id to collect in
    :param progress_bar: show a tqdm progress bar
    :param overwrite: replace an existing local dataset of the same id (otherwise that is an error)
    :param action_scale: the controller's gait scale (walker actions shrunk towards the middle of the range before the
        noise), see :class:`AntWaypointController`
    :return: the written ``minari.MinariDataset``
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if not np.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be a finite number >= 0, got {noise}")
    if max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
    check_new_dataset_id(dataset_id, overwrite)

    not_ant = f"collect_antmaze_dataset drives the AntMaze v5 ant; {env_id!r} is not an AntMaze v5 env"
    try:  # the D4RL layout: 27 proprioceptive dims, no contact forces
        env = make_maze_env(
            env_id,
            continuing_task=True,
            reset_target=False,
            max_episode_steps=max_episode_steps,
            include_cfrc_ext_in_observation=False,
        )
    except TypeError:  # an env without the ant's keyword arguments
        raise ValueError(not_ant) from None
    if not hasattr(env.unwrapped, "ant_env"):
        env.close()
        raise ValueError(not_ant)
    core = env.unwrapped  # step the core env: the collector handles goals and time limits itself
    maze = MazeGraph.from_env(env)
    walker = walker if walker is not None else AntWalker.load()
    rng = np.random.default_rng(seed)
    controller = AntWaypointController(
        maze,
        walker,
        switch_radius=switch_radius,
        noise_std=noise,
        deterministic=True,
        seed=int(rng.integers(2**31)),
        action_scale=action_scale,
    )
    act_low = np.maximum(core.action_space.low, walker.action_low)
    act_high = np.minimum(core.action_space.high, walker.action_high)

    obs, _ = core.reset(seed=seed)
    episode = EpisodeArrays.empty(max_episode_steps, obs["observation"].shape[0], core.action_space.shape[0])
    buffers: list[Any] = []

    obs = set_random_goal(core, maze, controller, rng, obs)
    episode.record_obs(0, obs)
    flips = goals_reached = 0
    bar = tqdm(total=n_steps, desc=f"collect {dataset_id}", unit="step", disable=not progress_bar, mininterval=0.5)
    steps = 0
    try:
        while steps < n_steps:
            action = np.clip(controller.act(obs), act_low, act_high)
            obs, reward, _, _, info = core.step(action)
            i = episode.length
            episode.actions[i] = action
            episode.rewards[i] = reward
            episode.length = i + 1
            success = bool(info.get("success", False))
            episode.success[i + 1] = success
            steps += 1
            if steps % 1000 == 0:
                bar.update(1000)
            flipped = is_flipped(obs["observation"])
            if flipped or episode.length >= max_episode_steps or steps >= n_steps:
                goals_reached += int(success)
                flips += int(flipped)
                episode.record_obs(i + 1, obs)
                buffers.append(episode.to_buffer(len(buffers), terminated=False))
                episode.length = 0
                if steps >= n_steps:
                    break
                obs, _ = core.reset()
                obs = set_random_goal(core, maze, controller, rng, obs)
                episode.success[0] = False
                episode.record_obs(0, obs)
                continue
            if success:  # D4RL: a new goal on arrival, same episode
                goals_reached += 1
                obs = set_random_goal(core, maze, controller, rng, obs)
            episode.record_obs(i + 1, obs)
        bar.update(steps - bar.n)
    finally:
        bar.close()

    description = (
        f"D4RL-style AntMaze large-diverse data ({env_id}, 27-dim proprioception): random start cell per episode, "
        f"random goal cells re-drawn on arrival, BFS shortest-path cell waypoints followed by the sb3-mo2 ant walker "
        f"({walker!r}, gait scale {action_scale}), Gaussian action noise {noise}, episodes of {max_episode_steps} steps "
        f"(cut short when the ant flips), {n_steps} steps, seed {seed}. {len(buffers)} episodes, {goals_reached} goals "
        f"reached, {flips} flips. "
        "Written by sb3-mo2."
    )
    algorithm = "sb3_mo2.AntWaypointController (BFS shortest path, SAC ant walker)"
    dataset = write_minari_dataset(dataset_id, buffers, env, algorithm, description)
    env.close()
    return dataset


__all__ = [
    "ANTMAZE_ENV_ID",
    "DEFAULT_ANTMAZE_DATASET_ID",
    "DEFAULT_ANT_NOISE",
    "GoalSegment",
    "cell_sequence",
    "collect_antmaze_dataset",
    "goal_segments",
    "replay_walker_commands",
]
