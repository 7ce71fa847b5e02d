"""The AntMaze large-diverse collector: plain-Minari-loadable, finite, in bounds, shortest cell paths to goals, seeded."""

from __future__ import annotations

import itertools

import minari
import numpy as np
import pytest

from sb3_mo2.ant.collect import (
    ANTMAZE_ENV_ID,
    SUCCESS_RADIUS,
    GoalSegment,
    cell_sequence,
    collect_antmaze_dataset,
    goal_segments,
)
from sb3_mo2.ant.controller import DEFAULT_ACTION_SCALE
from sb3_mo2.ant.frames import up_z_from_quat
from sb3_mo2.ant.walker import AntWalker
from sb3_mo2.data.collect import collect
from sb3_mo2.data.maze import MazeGraph

DATASET_ID = "sb3_mo2_test/antmaze-tiny-v0"
N_STEPS = 2400
EPISODE_STEPS = 800


@pytest.fixture(scope="module")
def walker() -> AntWalker:
    return AntWalker.load()


@pytest.fixture(scope="module")
def maze() -> MazeGraph:
    return MazeGraph.from_env_id(ANTMAZE_ENV_ID)


@pytest.fixture(scope="module")
def ant_dataset_id(minari_root: str, walker: AntWalker) -> str:
    """A 2400-step dataset of 800-step episodes (seed 0, noise 0.1), collected once per module."""
    collect_antmaze_dataset(
        DATASET_ID, n_steps=N_STEPS, seed=0, noise=0.1, max_episode_steps=EPISODE_STEPS, walker=walker, progress_bar=False
    )
    return DATASET_ID


@pytest.fixture(scope="module")
def episodes(ant_dataset_id: str) -> list:
    return list(minari.load_dataset(ant_dataset_id).iterate_episodes())


def _flipped(ep) -> bool:
    return bool(up_z_from_quat(ep.observations["observation"][-1, 1:5]) < 0.0)


def test_dataset_loads_with_plain_minari_and_is_well_formed(ant_dataset_id, episodes):
    dataset = minari.load_dataset(ant_dataset_id)
    assert dataset.env_spec.id == ANTMAZE_ENV_ID
    assert dataset.env_spec.kwargs["include_cfrc_ext_in_observation"] is False
    assert dataset.total_steps == N_STEPS
    assert "flips" in dataset.storage.metadata["description"]
    low, high = dataset.action_space.low, dataset.action_space.high
    assert sum(len(ep) for ep in episodes) == N_STEPS
    for k, ep in enumerate(episodes):
        n = len(ep)
        obs = ep.observations
        assert obs["observation"].shape == (n + 1, 27)
        assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (n + 1, 2)
        for key in ("observation", "achieved_goal", "desired_goal"):
            assert np.isfinite(obs[key]).all()
        assert np.isfinite(ep.actions).all() and np.isfinite(ep.rewards).all()
        assert np.all(ep.actions >= low) and np.all(ep.actions <= high)
        # every episode ends truncated: at the time limit, when the ant flips, or when the step budget runs out
        assert not ep.terminations.any()
        assert ep.truncations[-1] and ep.truncations.sum() == 1
        assert n <= EPISODE_STEPS
        if n < EPISODE_STEPS:
            assert _flipped(ep) or k == len(episodes) - 1
        # a flipped ant ends its episode at once
        assert not (up_z_from_quat(obs["observation"][:-1, 1:5]) < 0.0).any()


def test_actions_use_the_action_range_and_are_not_constant(episodes):
    actions = np.concatenate([ep.actions for ep in episodes])
    assert actions.std(axis=0).min() > 0.05  # the walker moves every joint


def test_sequence_dataset_reads_the_29_dim_ant_state(ant_dataset_id, episodes):
    from sb3_mo2.data.sequences import SequenceDataset

    data = SequenceDataset(ant_dataset_id, seq_len=50, val_fraction=0.0, observation="ant")
    assert data.state_layout == "ant" and data.env_id == ANTMAZE_ENV_ID
    assert data.state_dim == 29 and data.action_dim == 8
    assert data.total_steps == N_STEPS
    states, actions = data.episode(0)
    obs = episodes[0].observations
    n = len(episodes[0])
    expected = np.concatenate([obs["achieved_goal"][:n], obs["observation"][:n]], axis=1)
    np.testing.assert_allclose(states, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(actions, episodes[0].actions, rtol=1e-6)
    batch = data.sample(4)
    assert batch.states.shape == (4, 50, 29) and batch.actions.shape == (4, 50, 8)


def test_goal_segments_follow_the_goal_changes(episodes, maze):
    n_reached = 0
    for ep in episodes:
        segments = goal_segments(ep)
        assert all(isinstance(s, GoalSegment) for s in segments)
        assert segments[0].start == 0 and segments[-1].end == len(ep)
        goals = ep.observations["desired_goal"]
        xy = ep.observations["achieved_goal"]
        for prev, seg in zip([None, *segments[:-1]], segments):
            assert seg.length >= 1
            assert np.all(goals[seg.start : seg.end] == seg.goal)  # one goal per segment
            assert maze.is_free(maze.xy_to_cell(seg.goal))
            if prev is not None:
                assert prev.end == seg.start
                # the goal changes only on arrival, and the new goal is in another cell
                assert prev.reached and np.linalg.norm(xy[prev.end] - prev.goal) <= SUCCESS_RADIUS
                assert maze.xy_to_cell(seg.goal) != maze.xy_to_cell(xy[seg.start])
                assert ep.infos["success"][seg.start]
            n_reached += int(seg.reached)
    assert n_reached >= 1


def test_reached_goals_follow_shortest_cell_paths(episodes, maze):
    ratios = []
    for ep in episodes:
        for seg in goal_segments(ep):
            if not seg.reached:
                continue
            path = cell_sequence(maze, ep.observations["achieved_goal"][seg.start : seg.end + 1])
            goal_cell = maze.xy_to_cell(seg.goal)
            assert path[-1] == goal_cell
            assert all(b in maze.neighbours(a) for a, b in itertools.pairwise(path))  # no jumps through walls
            ratios.append((len(path) - 1) / max(maze.distance(path[0], goal_cell), 1))
    assert len(ratios) >= 2
    assert np.mean(np.array(ratios) <= 1.3) >= 0.75
    assert min(ratios) == 1.0


def test_goal_segments_needs_goal_observations():
    class _Flat:
        observations = np.zeros((3, 4))

    with pytest.raises(ValueError, match="achieved_goal"):
        goal_segments(_Flat())


def test_collection_is_seeded(walker):
    kwargs = {"n_steps": 150, "max_episode_steps": 100, "noise": 0.1, "walker": walker, "progress_bar": False}
    a = collect_antmaze_dataset("sb3_mo2_test/ant-seed-a-v0", seed=3, **kwargs)
    b = collect_antmaze_dataset("sb3_mo2_test/ant-seed-b-v0", seed=3, **kwargs)
    c = collect_antmaze_dataset("sb3_mo2_test/ant-seed-c-v0", seed=4, **kwargs)
    ea, eb, ec = (list(d.iterate_episodes()) for d in (a, b, c))
    assert len(ea) == len(eb) >= 2
    for x, y in zip(ea, eb):
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.observations["observation"], y.observations["observation"])
        np.testing.assert_array_equal(x.observations["desired_goal"], y.observations["desired_goal"])
    assert not np.array_equal(ea[0].actions[:50], ec[0].actions[:50])


def test_the_cli_dispatch_reaches_the_ant_collector(walker):
    dataset = collect(
        "antmaze-large-diverse",
        dataset_id="sb3_mo2_test/ant-cli-v0",
        n_steps=20,
        seed=0,
        noise=0.0,
        max_episode_steps=1000,
        progress_bar=False,
        overwrite=False,
    )
    assert dataset.total_steps == 20 and dataset.env_spec.id == ANTMAZE_ENV_ID


def test_bad_arguments_fail_before_collecting(ant_dataset_id):
    with pytest.raises(FileExistsError, match="already exists"):
        collect_antmaze_dataset(ant_dataset_id, n_steps=10, progress_bar=False)
    assert minari.load_dataset(ant_dataset_id).total_steps == N_STEPS  # nothing lost
    with pytest.raises(ValueError, match="not a valid Minari dataset id"):
        collect_antmaze_dataset("X", n_steps=10, progress_bar=False)
    with pytest.raises(ValueError, match="n_steps"):
        collect_antmaze_dataset("sb3_mo2_test/ant-bad-v0", n_steps=0, progress_bar=False)
    with pytest.raises(ValueError, match="noise"):
        collect_antmaze_dataset("sb3_mo2_test/ant-bad-v0", n_steps=10, noise=-0.1, progress_bar=False)
    with pytest.raises(ValueError, match="max_episode_steps"):
        collect_antmaze_dataset("sb3_mo2_test/ant-bad-v0", n_steps=10, max_episode_steps=0, progress_bar=False)
    with pytest.raises(ValueError, match="AntMaze v5"):
        collect_antmaze_dataset("sb3_mo2_test/ant-bad-v0", n_steps=10, env_id="PointMaze_Large-v3", progress_bar=False)
    assert "sb3_mo2_test/ant-bad-v0" not in minari.list_local_datasets()


def test_replayed_commands_reproduce_the_walkers_actions(walker, maze):
    """With no action noise, the walker given the replayed commands gives back every stored action."""
    from sb3_mo2.ant.collect import replay_walker_commands

    settings = {"n_steps": 1200, "seed": 2, "noise": 0.0, "max_episode_steps": 600, "walker": walker, "progress_bar": False}
    dataset = collect_antmaze_dataset("sb3_mo2_test/ant-noiseless-v0", **settings)
    checked = 0
    for ep in dataset.iterate_episodes():
        commands = replay_walker_commands(ep, maze)
        assert commands.shape == (len(ep.actions), 2)
        np.testing.assert_allclose(np.linalg.norm(commands, axis=1), 1.0, atol=1e-9)
        proprio = ep.observations["observation"][:-1]
        replayed = walker.act(proprio, commands, deterministic=True, action_scale=DEFAULT_ACTION_SCALE)
        np.testing.assert_allclose(np.clip(replayed, -1.0, 1.0), ep.actions, atol=1e-4)
        checked += len(ep.actions)
    assert checked == 1200
