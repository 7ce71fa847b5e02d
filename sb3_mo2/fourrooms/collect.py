"""Four-rooms data as D4RL collects maze data: shortest paths to random goals, goal after goal in one episode.

``sb3-mo2 collect fourrooms`` runs :func:`collect_fourrooms_dataset`: an agent in ``sb3_mo2/FourRooms-v0`` (with
``continuing_task``: a new random goal each time the goal is reached) follows a shortest path in primitive actions
(turn left, turn right, forward; breadth-first search over (x, y, direction)) to the current goal, ties between equally
short actions broken at random, and with probability ``noise`` takes a uniformly random action instead. Shortest
paths are what make the doorways the bottlenecks: every trip between two rooms crosses one.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from sb3_mo2.fourrooms.layout import DIRECTION_VECTORS, FourRoomsGeometry

__all__ = ["DEFAULT_FOURROOMS_DATASET_ID", "ShortestPathPlanner", "collect_fourrooms_dataset"]

DEFAULT_FOURROOMS_DATASET_ID = "sb3_mo2/fourrooms-v0"
FOURROOMS_ENV_ID = "sb3_mo2/FourRooms-v0"


class ShortestPathPlanner:
    """Primitive-action distances to every goal cell over agent states (x, y, direction), by breadth-first search.

    :param geometry: the four rooms' grid
    """

    def __init__(self, geometry: FourRoomsGeometry | None = None) -> None:
        self.geometry = geometry or FourRoomsGeometry()
        self._tables: dict[tuple[int, int], np.ndarray] = {}

    def next_state(self, x: int, y: int, direction: int, action: int) -> tuple[int, int, int]:
        """The state after an action (0 left, 1 right, 2 forward), as minigrid steps it."""
        if action == 0:
            return x, y, (direction - 1) % 4
        if action == 1:
            return x, y, (direction + 1) % 4
        dx, dy = DIRECTION_VECTORS[direction]
        if self.geometry.free_mask[y + dy, x + dx]:
            return x + dx, y + dy, direction
        return x, y, direction

    def distances(self, goal: tuple[int, int]) -> np.ndarray:
        """``[height, width, 4]`` primitive steps from each state to the goal cell (any direction); -1 for walls."""
        goal = (int(goal[0]), int(goal[1]))
        table = self._tables.get(goal)
        if table is not None:
            return table
        g = self.geometry
        # backward BFS: the predecessors of each state under the three actions
        predecessors: dict[tuple[int, int, int], list[tuple[int, int, int]]] = {}
        for x, y in g.free_cells:
            for d in range(4):
                for action in range(3):
                    predecessors.setdefault(self.next_state(x, y, d, action), []).append((x, y, d))
        table = np.full((g.height, g.width, 4), -1, dtype=np.int64)
        queue: deque[tuple[int, int, int]] = deque()
        for d in range(4):
            table[goal[1], goal[0], d] = 0
            queue.append((goal[0], goal[1], d))
        while queue:
            state = queue.popleft()
            for prev in predecessors.get(state, []):
                if table[prev[1], prev[0], prev[2]] < 0:
                    table[prev[1], prev[0], prev[2]] = table[state[1], state[0], state[2]] + 1
                    queue.append(prev)
        self._tables[goal] = table
        return table

    def best_actions(self, x: int, y: int, direction: int, goal: tuple[int, int]) -> list[int]:
        """The actions that start a shortest path from (x, y, direction) to the goal."""
        table = self.distances(goal)
        here = table[y, x, direction]
        return [a for a in range(3) if table[self._index(self.next_state(x, y, direction, a))] == here - 1]

    @staticmethod
    def _index(state: tuple[int, int, int]) -> tuple[int, int, int]:
        return state[1], state[0], state[2]


def collect_fourrooms_dataset(
    dataset_id: str = DEFAULT_FOURROOMS_DATASET_ID,
    n_steps: int = 200_000,
    seed: int = 0,
    noise: float = 0.1,
    max_episode_steps: int = 1000,
    progress_bar: bool = True,
    overwrite: bool = False,
) -> Any:
    """Collect shortest-path trips between random cells of the four rooms into a Minari dataset.

    :param dataset_id: the Minari id to write
    :param n_steps: steps in all (episodes of ``max_episode_steps``, the last one shorter)
    :param seed: seeds the starts, the goals, the ties and the noise
    :param noise: probability of a uniformly random action instead of the planner's
    :param max_episode_steps: steps per episode (the goals chain within an episode)
    :param progress_bar: show a progress bar
    :param overwrite: replace an existing dataset of that id
    :return: the written ``minari.MinariDataset``
    """
    import gymnasium as gym
    from minari.data_collector import EpisodeBuffer
    from tqdm.auto import tqdm

    from sb3_mo2.common.registration import register_envs
    from sb3_mo2.data.collect import check_new_dataset_id, write_minari_dataset

    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if not (np.isfinite(noise) and 0.0 <= noise <= 1.0):
        raise ValueError(f"noise must be a probability in [0, 1], got {noise}")
    if max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
    check_new_dataset_id(dataset_id, overwrite)
    register_envs()
    env = gym.make(FOURROOMS_ENV_ID, continuing_task=True, max_steps=max_episode_steps)
    core = env.unwrapped
    planner = ShortestPathPlanner(core.layout_geometry)
    rng = np.random.default_rng(seed)
    buffers: list[Any] = []
    done_steps, goals_reached = 0, 0
    bar = tqdm(total=n_steps, desc=f"collect {dataset_id}", disable=not progress_bar)
    episode_seed = seed
    while done_steps < n_steps:
        length = min(max_episode_steps, n_steps - done_steps)
        obs, _ = env.reset(seed=episode_seed)
        episode_seed += 1
        positions, directions, goals, actions, rewards = [obs["position"]], [obs["direction"]], [obs["desired_goal"]], [], []
        for _ in range(length):
            x, y = (int(v) for v in core.agent_pos)
            if rng.random() < noise:
                action = int(rng.integers(3))
            else:
                best = planner.best_actions(x, y, int(core.agent_dir), core.goal_pos)
                action = int(best[int(rng.integers(len(best)))])
            obs, reward, _, _, _ = env.step(action)
            goals_reached += int(reward > 0)
            positions.append(obs["position"])
            directions.append(obs["direction"])
            goals.append(obs["desired_goal"])
            actions.append(action)
            rewards.append(float(reward))
        n = len(actions)
        truncations = np.zeros(n, dtype=bool)
        truncations[-1] = True
        buffers.append(
            EpisodeBuffer(
                id=len(buffers),
                observations={
                    "desired_goal": np.asarray(goals, dtype=np.float32),
                    "direction": np.asarray(directions, dtype=np.int64),
                    "position": np.asarray(positions, dtype=np.float32),
                },
                actions=np.asarray(actions, dtype=np.int64),
                rewards=np.asarray(rewards),
                terminations=np.zeros(n, dtype=bool),
                truncations=truncations,
            )
        )
        done_steps += n
        bar.update(n)
    bar.close()
    description = (
        f"Four rooms (Sutton, Precup & Singh 1999 layout) on minigrid: shortest paths in primitive actions (turn "
        f"left, turn right, forward) to random goals, goal after goal, ties at random, random action with probability "
        f"{noise}, {n_steps} steps in episodes of {max_episode_steps}, seed {seed}; {goals_reached} goals reached. "
        "Written by sb3-mo2."
    )
    dataset = write_minari_dataset(
        dataset_id, buffers, env, "sb3_mo2 shortest-path planner", description, requirements=["minigrid>=3"]
    )
    env.close()
    return dataset
