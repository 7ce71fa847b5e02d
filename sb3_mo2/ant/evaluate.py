"""Measurements of the ant walker and of the AntMaze waypoint controller."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from sb3_mo2.ant.controller import DEFAULT_ACTION_SCALE, AntWaypointController
from sb3_mo2.ant.frames import is_flipped
from sb3_mo2.ant.walker import AntWalker, check_action_scale
from sb3_mo2.ant.walker_env import AntDirectionEnv


@dataclass
class WalkerStats:
    """Directional walking on the open floor; an episode ends only when the ant flips (torso up axis below horizontal).

    :param episodes: episodes run
    :param steps: environment steps run
    :param mean_velocity_along_direction: mean over all steps of the torso velocity along the command (m/s)
    :param steady_velocity_along_direction: the same, leaving out the first ``settle_steps`` after each new command
    :param mean_lateral_speed: mean absolute torso velocity across the command (m/s)
    :param flip_rate: share of episodes that ended with the ant flipped over (it cannot get up again in a maze)
    :param training_termination_rate: share of episodes in which the training task's fall check fired at some step
        (torso z outside its healthy range, e.g. a jump above 1 m, or a flip)
    :param mean_episode_length: mean steps per episode
    """

    episodes: int
    steps: int
    mean_velocity_along_direction: float
    steady_velocity_along_direction: float
    mean_lateral_speed: float
    flip_rate: float
    training_termination_rate: float
    mean_episode_length: float


@dataclass
class ControllerStats:
    """Goal reaching in an AntMaze env.

    :param episodes: episodes (random start and goal) run
    :param success_rate: share of episodes whose goal was reached (env ``info["success"]``) within the step limit
    :param flip_rate: share of episodes in which the ant flipped over (torso up axis below horizontal)
    :param mean_steps_to_success: mean steps of the successful episodes
    :param mean_path_cells: mean shortest-path length (cells) from start to goal
    :param success_rate_by_path_cells: success rate per shortest-path length
    """

    episodes: int
    success_rate: float
    flip_rate: float
    mean_steps_to_success: float
    mean_path_cells: float
    success_rate_by_path_cells: dict[int, float]


def evaluate_walker(
    walker: AntWalker,
    episodes: int = 10,
    max_episode_steps: int = 1000,
    direction_resample_steps: int = 100,
    settle_steps: int = 20,
    seed: int = 0,
    progress_bar: bool = False,
    action_scale: float = 1.0,
) -> WalkerStats:
    """Run the walker (deterministic) on :class:`AntDirectionEnv` with random commanded directions.

    :param walker: the walker
    :param episodes: number of episodes
    :param max_episode_steps: steps per episode
    :param direction_resample_steps: steps between new directions
    :param settle_steps: steps after each new direction left out of ``steady_velocity_along_direction``
    :param seed: seed of the first episode (episode k uses seed + k)
    :param progress_bar: show tqdm
    :param action_scale: shrink the actions towards the middle of the action range, as the waypoint controller's gait
        scale does (1.0: the walker's own actions)
    """
    check_action_scale(action_scale)
    train_check = AntDirectionEnv()  # only for its has_fallen() thresholds
    env = AntDirectionEnv(
        direction_resample_steps=direction_resample_steps,
        max_episode_steps=max_episode_steps,
        healthy_z_range=(-np.inf, np.inf),
        min_up_z=train_check.min_up_z,
    )
    low, high = train_check.healthy_z_range
    along, steady, lateral, lengths, flips, unhealthy = [], [], [], [], 0, 0
    for ep in tqdm(range(episodes), desc="walker", disable=not progress_bar):
        obs, _ = env.reset(seed=seed + ep)
        ever_unhealthy = False
        for t in range(max_episode_steps):
            obs, _, terminated, truncated, info = env.step(walker.act_from_observation(obs, action_scale=action_scale))
            d = info["direction"]
            v = info["xy_velocity"]
            along.append(info["velocity_along_direction"])
            lateral.append(abs(float(v[0] * d[1] - v[1] * d[0])))
            if t % direction_resample_steps >= settle_steps:
                steady.append(info["velocity_along_direction"])
            ever_unhealthy = ever_unhealthy or not (low <= float(env.ant.data.qpos[2]) <= high) or info["fell"]
            if terminated or truncated:
                break
        lengths.append(t + 1)
        flips += int(info["fell"])
        unhealthy += int(ever_unhealthy)
    env.close()
    train_check.close()
    return WalkerStats(
        episodes=episodes,
        steps=len(along),
        mean_velocity_along_direction=float(np.mean(along)),
        steady_velocity_along_direction=float(np.mean(steady)) if steady else float("nan"),
        mean_lateral_speed=float(np.mean(lateral)),
        flip_rate=flips / episodes,
        training_termination_rate=unhealthy / episodes,
        mean_episode_length=float(np.mean(lengths)),
    )


def evaluate_controller(
    walker: AntWalker,
    env_id: str = "AntMaze_Large_Diverse_GR-v5",
    episodes: int = 50,
    max_episode_steps: int = 1000,
    switch_radius: float = 1.5,
    noise_std: float = 0.0,
    seed: int = 0,
    action_scale: float = DEFAULT_ACTION_SCALE,
    progress_bar: bool = False,
    trajectories: list[np.ndarray] | None = None,
) -> ControllerStats:
    """Drive the ant to random goals with :class:`AntWaypointController`; one goal per episode.

    The env is made with ``continuing_task=False``, so an episode ends on reaching its goal.

    :param walker: the walker
    :param env_id: an AntMaze v5 id (random start and goal cells in the ``_Diverse_GR`` maps)
    :param episodes: number of episodes
    :param max_episode_steps: step limit per episode
    :param switch_radius: the controller's waypoint switch radius (m)
    :param noise_std: Gaussian action noise of the controller
    :param action_scale: the controller's shrink of the walker's actions (see :class:`AntWaypointController`)
    :param seed: seed of the first episode (episode k uses seed + k)
    :param progress_bar: show tqdm
    :param trajectories: if a list is given, each episode's xy trajectory [T + 1, 2] is appended to it
    """
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.data.maze import MazeGraph

    env = make_maze_env(
        env_id, continuing_task=False, max_episode_steps=max_episode_steps, include_cfrc_ext_in_observation=False
    )
    maze = MazeGraph.from_env(env)
    controller = AntWaypointController(
        maze, walker, switch_radius=switch_radius, noise_std=noise_std, seed=seed, action_scale=action_scale
    )
    successes, falls, steps_ok, path_cells = [], [], [], []
    by_len: dict[int, list[bool]] = {}
    for ep in tqdm(range(episodes), desc="controller", disable=not progress_bar):
        obs, _ = env.reset(seed=seed + ep)
        controller.set_goal(obs["desired_goal"], obs["achieved_goal"])
        n_cells = len(controller.path) - 1
        xy = [obs["achieved_goal"].copy()]
        success, fell, steps = False, False, 0
        for steps in range(1, max_episode_steps + 1):  # noqa: B007 (the count is used after the loop)
            obs, _, terminated, truncated, info = env.step(controller.act(obs))
            xy.append(obs["achieved_goal"].copy())
            fell = fell or is_flipped(obs["observation"])
            if info.get("success", False):
                success = True
            if terminated or truncated:
                break
        successes.append(success)
        falls.append(fell)
        path_cells.append(n_cells)
        by_len.setdefault(n_cells, []).append(success)
        if success:
            steps_ok.append(steps)
        if trajectories is not None:
            trajectories.append(np.asarray(xy))
    env.close()
    return ControllerStats(
        episodes=episodes,
        success_rate=float(np.mean(successes)),
        flip_rate=float(np.mean(falls)),
        mean_steps_to_success=float(np.mean(steps_ok)) if steps_ok else float("nan"),
        mean_path_cells=float(np.mean(path_cells)),
        success_rate_by_path_cells={k: float(np.mean(v)) for k, v in sorted(by_len.items())},
    )


def load_walker(weights: str | Path | None = None, run_dir: str | Path | None = None) -> AntWalker:
    """A walker from a weights file, or from the latest checkpoint of a training run (exported in memory).

    :param weights: a ``.pt`` weights file (default: the newest packaged one)
    :param run_dir: a ``train_walker`` run directory; takes precedence over ``weights``
    """
    if run_dir is None:
        return AntWalker.load(weights)
    from stable_baselines3 import SAC

    from sb3_mo2.ant.train_walker import actor_weights, latest_checkpoint, load_config

    ckpt = latest_checkpoint(run_dir)
    if ckpt is None:
        raise FileNotFoundError(f"no checkpoint in {Path(run_dir) / 'checkpoints'}")
    model = SAC.load(ckpt[0] / "model.zip", device="cpu", buffer_size=1)
    config = load_config(Path(run_dir) / "config.yml")
    return AntWalker(actor_weights(model, config["env"], final=ckpt[1] >= int(config["total_timesteps"])))


def as_dict(stats: Any) -> dict[str, Any]:
    """A dataclass of results as a JSON-ready dict."""
    return {k: (v if not isinstance(v, dict) else {str(a): b for a, b in v.items()}) for k, v in asdict(stats).items()}


__all__ = ["ControllerStats", "WalkerStats", "as_dict", "evaluate_controller", "evaluate_walker", "load_walker"]
