"""The Maze2D collector: a plain-Minari-loadable dataset of goal-to-goal trips along shortest paths, seeded."""

from __future__ import annotations

import minari
import numpy as np
import pytest

from sb3_mo2.cli import main
from sb3_mo2.data.collect import collect_pointmaze_dataset
from sb3_mo2.data.maze import MazeGraph


@pytest.fixture(scope="module")
def maze():
    return MazeGraph.from_env_id("PointMaze_Large-v3")


def _cell_path(maze, xy):
    cells = [tuple(c) for c in maze.xy_to_cells(xy)]
    path = [cells[0]]
    for c in cells[1:]:
        if c != path[-1]:
            path.append(c)
    return path


def test_dataset_loads_with_plain_minari_and_is_well_formed(pointmaze_dataset_id):
    dataset = minari.load_dataset(pointmaze_dataset_id)
    assert dataset.total_steps == 20_000
    assert dataset.env_spec.id == "PointMaze_Large-v3"
    episodes = list(dataset.iterate_episodes())
    assert sum(len(e) for e in episodes) == 20_000
    for prev, ep in zip([None, *episodes[:-1]], episodes):
        for key in ("observation", "achieved_goal", "desired_goal"):
            assert np.isfinite(ep.observations[key]).all()
        assert np.all(np.abs(ep.actions) <= 1.0)
        assert np.all(ep.observations["desired_goal"] == ep.observations["desired_goal"][0])  # one goal per episode
        assert ep.terminations.sum() + ep.truncations.sum() == 1 and (ep.terminations[-1] or ep.truncations[-1])
        if ep.terminations[-1]:  # arrival: within the env's success radius of the goal
            assert np.linalg.norm(ep.observations["achieved_goal"][-1] - ep.observations["desired_goal"][-1]) <= 0.45
        if prev is not None and prev.terminations[-1]:  # the next trip starts where the previous one arrived
            np.testing.assert_array_equal(ep.observations["observation"][0], prev.observations["observation"][-1])


def test_completed_trips_follow_shortest_cell_paths(pointmaze_dataset_id, maze):
    dataset = minari.load_dataset(pointmaze_dataset_id)
    ratios = []
    for ep in dataset.iterate_episodes():
        if not ep.terminations[-1]:
            continue
        path = _cell_path(maze, ep.observations["achieved_goal"])
        goal_cell = maze.xy_to_cell(ep.observations["desired_goal"][0])
        assert path[-1] == goal_cell or path[-1] in maze.neighbours(goal_cell)  # success radius 0.45 can reach over
        ratios.append((len(path) - 1) / max(maze.distance(path[0], goal_cell), 1))
    assert len(ratios) >= 50
    assert np.mean(np.array(ratios) <= 1.3) >= 0.9


def test_collection_is_seeded():
    a = collect_pointmaze_dataset("sb3_mo2_test/seed-a-v0", n_steps=2000, seed=7, progress_bar=False)
    b = collect_pointmaze_dataset("sb3_mo2_test/seed-b-v0", n_steps=2000, seed=7, progress_bar=False)
    c = collect_pointmaze_dataset("sb3_mo2_test/seed-c-v0", n_steps=2000, seed=8, progress_bar=False)
    ea, eb, ec = (list(d.iterate_episodes()) for d in (a, b, c))
    assert len(ea) == len(eb)
    for x, y in zip(ea, eb):
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.observations["observation"], y.observations["observation"])
    assert not np.array_equal(ea[0].actions[:50], ec[0].actions[:50])


def test_existing_and_invalid_ids_fail_before_collecting(pointmaze_dataset_id, capsys):
    with pytest.raises(FileExistsError, match="already exists"):
        collect_pointmaze_dataset(pointmaze_dataset_id, n_steps=10, progress_bar=False)
    assert minari.load_dataset(pointmaze_dataset_id).total_steps == 20_000  # nothing lost
    with pytest.raises(ValueError, match="not a valid Minari dataset id"):
        collect_pointmaze_dataset("X", n_steps=10, progress_bar=False)
    assert "X" not in minari.list_local_datasets()


def test_cli_collect_and_unsupported_env(capsys, tmp_path):
    picture = tmp_path / "data.png"
    argv = ["collect", "pointmaze-large", "--steps", "1500", "--seed", "3", "--dataset-id", "sb3_mo2_test/cli-v0"]
    assert main([*argv, "--no-progress", "--plot", str(picture)]) == 0
    assert minari.load_dataset("sb3_mo2_test/cli-v0").total_steps == 1500
    assert picture.stat().st_size > 10_000
    assert main(["collect", "cheetah-run"]) == 2
    err = capsys.readouterr().err
    assert "no collector for 'cheetah-run'" in err and "pointmaze-large" in err
    assert main([*argv, "--no-progress"]) == 1  # exists already
    assert "already exists" in capsys.readouterr().err


@pytest.mark.parametrize("bad_id", ["sb3_mo2/antmaze-noise0.25-v0", "sb3_mo2/with space-v1", "no-version"])
def test_an_invalid_id_error_suggests_an_id_minari_accepts(bad_id):
    from minari.dataset.minari_dataset import parse_dataset_id

    from sb3_mo2.data.collect import validate_dataset_id

    with pytest.raises(ValueError, match="not a valid Minari dataset id") as info:
        validate_dataset_id(bad_id)
    suggestion = str(info.value).rsplit(" or ", 1)[1].strip("'")
    assert suggestion != bad_id
    parse_dataset_id(suggestion)  # the id the message proposes is one the user can actually use


def test_collectors_are_a_registry_of_entry_points(monkeypatch):
    import sys

    from sb3_mo2.common import collectors

    assert list(collectors.COLLECTORS) == ["pointmaze-large", "antmaze-large-diverse", "fourrooms"]
    assert collectors.collector("antmaze-large-diverse").load().__module__ == "sb3_mo2.ant.collect"
    monkeypatch.setitem(collectors.COLLECTORS, "dummy", collectors.COLLECTORS["pointmaze-large"])  # restored after
    spec = collectors.register_collector("dummy", "json:dumps", env_id="none", dataset_id="x/y-v0", noise=0.0)
    assert collectors.collect("dummy", obj=[1]) == "[1]" and spec.noise == 0.0
    with pytest.raises(ValueError, match=r"no collector for 'nowhere'; supported: .*pointmaze-large"):
        collectors.collect("nowhere")
    with pytest.raises(ValueError, match="module:function"):
        collectors.register_collector("bad", "json.dumps", env_id="none", dataset_id="x/y-v0", noise=0.0)
    assert "sb3_mo2.data.collect" in sys.modules  # the point maze's module reads its defaults from the registry
    from sb3_mo2.data.collect import DEFAULT_POINTMAZE_DATASET_ID, SUPPORTED_COLLECTORS

    assert collectors.COLLECTORS["pointmaze-large"].dataset_id == DEFAULT_POINTMAZE_DATASET_ID
    assert SUPPORTED_COLLECTORS["antmaze-large-diverse"] == "AntMaze_Large_Diverse_GR-v5"
