"""Metrics of whether options help exploration: turn cells and the turn lift, stalled options, the random-controller
exploration depth, and their wiring into evaluate_options, the trainer's validation and ``evaluate-options``."""

from __future__ import annotations

import itertools
import json
from collections import deque
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

from sb3_mo2.data.maze import MazeGraph
from sb3_mo2.envs.exploration import (
    TRANSFER_ENV_IDS,
    exploration_metrics,
    option_stall_metrics,
    transfer_env_id,
)

POINT_TRANSFER = TRANSFER_ENV_IDS["point"]

# a corridor with a dead end, two corners, a T-junction, a 4-way junction and an open 2x2 room
SMALL_MAP = [
    [1, 1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 1, 0, 0, 1],
    [1, 1, 1, 0, 1, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 1, 1],
    [1, 1, 1, 0, 1, 0, 1, 1],
    [1, 1, 1, 0, 1, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1, 1],
]


@pytest.fixture(autouse=True)
def _one_thread(restore_torch_threads):
    torch.set_num_threads(1)


def _cells_where_shortest_paths_turn(maze_map: list[list[int]]) -> set[tuple[int, int]]:
    """Brute force: every shortest path between every pair of free cells; the interior cells where one turns."""
    free = {(r, c) for r, row in enumerate(maze_map) for c, v in enumerate(row) if v != 1}

    def neighbours(cell):
        return [n for n in ((cell[0] + dr, cell[1] + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))) if n in free]

    turning = set()
    for start in free:
        dist = {start: 0}
        queue = deque([start])
        while queue:
            cell = queue.popleft()
            for n in neighbours(cell):
                if n not in dist:
                    dist[n] = dist[cell] + 1
                    queue.append(n)

        paths = [[start]]  # every shortest path from start: each step goes one cell further from it
        while paths:
            path = paths.pop()
            if len(path) >= 3:
                a, b, c = path[-3:]
                if (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1]):
                    turning.add(b)
            paths += [[*path, n] for n in neighbours(path[-1]) if dist[n] == dist[path[-1]] + 1]
    return turning


def test_turn_cells_are_where_shortest_paths_turn_or_branch():
    maze = MazeGraph(SMALL_MAP)
    assert maze.turn_cells == _cells_where_shortest_paths_turn(SMALL_MAP)
    # the rule itself, cell by cell: junctions, and corners (two free neighbours that are not opposite)
    assert maze.is_turn((3, 3)) and maze.is_junction((3, 3))  # 4-way junction
    assert maze.is_turn((1, 3)) and not maze.is_junction((1, 3))  # corner
    assert not maze.is_turn((3, 1)) and not maze.is_turn((2, 3))  # dead end, straight corridor
    assert maze.junction_cells <= maze.turn_cells
    # the vectorised lookup agrees at every cell centre and away from it
    offsets = np.array([[0.0, 0.0], [0.3, -0.2], [-0.45, 0.45]])
    for r, c in itertools.product(range(maze.height), range(maze.width)):
        points = maze.cell_to_xy((r, c)) + offsets
        assert maze.in_turn(points).tolist() == [maze.is_turn((r, c))] * 3, (r, c)


def test_turn_lift_of_posterior_metrics_against_direct_computation():
    from sb3_mo2.offline.metrics import posterior_metrics
    from sb3_mo2.options.policy import OptionPolicy

    torch.manual_seed(0)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=3, net_arch=(16, 16), controller_component_size=8)
    gen = torch.Generator().manual_seed(0)
    batch = SimpleNamespace(states=torch.randn(6, 8, 4, generator=gen), actions=torch.rand(6, 8, 2, generator=gen) * 2 - 1)
    quadrants = SimpleNamespace(
        in_junction=lambda xy: np.asarray(xy)[..., 0] > 0, in_turn=lambda xy: np.asarray(xy)[..., 1] > 0
    )
    result = posterior_metrics(options, None, [batch], maze=quadrants)
    with torch.no_grad():
        init = options.posterior(batch.states, batch.actions)[0].init_prob[:, 1:].double()
    in_turn = (batch.states[:, 1:, 1] > 0).double()
    visit, term = in_turn.mean().item(), ((init * in_turn).sum() / init.sum()).item()
    assert result["turn_visit_share"] == pytest.approx(visit)
    assert result["turn_termination_share"] == pytest.approx(term)
    assert result["turn_lift"] == pytest.approx(term / visit)
    # a maze graph without turn cells (e.g. a stand-in with in_junction only) gives the junction lift alone
    only_junctions = posterior_metrics(options, None, [batch], maze=SimpleNamespace(in_junction=quadrants.in_junction))
    assert "junction_lift" in only_junctions and "turn_lift" not in only_junctions


class _StuckOptions:
    """Options double: zero actions; beta is ``beta`` everywhere."""

    num_options = 3
    observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def __init__(self, beta: float) -> None:
        self.beta = beta

    def state(self, obs):
        return np.asarray(obs["observation"], dtype=np.float32)

    def act(self, state, option, deterministic=False):
        return np.zeros(2, dtype=np.float32)

    def termination_prob(self, state, option):
        return self.beta


def test_options_that_neither_move_nor_terminate_all_stall():
    stuck = option_stall_metrics(POINT_TRANSFER, _StuckOptions(0.0), n_resets=2, max_steps=60)
    assert stuck["stalled_options"] == 3 and stuck["stall_fraction"] == 1.0
    assert stuck["execution_steps_mean"] == 60
    # options that hand control back at once never stall, however little they move
    quitting = option_stall_metrics(POINT_TRANSFER, _StuckOptions(1.0), n_resets=2, max_steps=60)
    assert quitting["stalled_options"] == 0 and quitting["stall_fraction"] == 0.0
    with pytest.raises(ValueError, match="window"):
        option_stall_metrics(POINT_TRANSFER, _StuckOptions(0.0), max_steps=20)


def test_scripted_corridor_options_never_stall():
    # at the transfer spawn (a dead end) only the corridor option out of it is available and executed
    spawn = option_stall_metrics(POINT_TRANSFER, "scripted:corridor", n_resets=2)
    assert spawn["stalled_options"] == 0 and spawn["options_executed"] == 1
    # from random cells of the large maze, every available option runs to its decision point without stalling
    anywhere = option_stall_metrics("PointMaze_Large-v3", "scripted:corridor", n_resets=3)
    assert anywhere["stall_fraction"] == 0.0 and anywhere["options_executed"] > 1


@pytest.mark.parametrize("name", ["pointmaze_mo2", "pointmaze_ho2", "pointmaze_ho2-lim"])
def test_stall_termination_removes_every_stall_the_metric_counts(name):
    # OptionEnv(stall_termination=True) and the stalled-option metric use the same rule (50 steps, 5 cm)
    from sb3_mo2.options.policy import OptionPolicy
    from sb3_mo2.options.stall import with_stall_termination

    wrapped = with_stall_termination(OptionPolicy.load(f"pretrained:{name}"), True)
    result = option_stall_metrics(POINT_TRANSFER, wrapped, n_resets=3, seed=0)
    assert result["stalled_options"] == 0 and result["stall_fraction"] == 0.0


def test_transfer_env_of_the_options_family():
    assert transfer_env_id(SimpleNamespace(state_layout="ant")) == "sb3_mo2/AntMazeTransfer-v0"
    assert transfer_env_id(SimpleNamespace(layout="point")) == "sb3_mo2/PointMazeTransfer-v0"
    # by the options' observation preset, never by the text of an env id
    with pytest.raises(ValueError, match="no transfer task is registered for the observation preset"):
        transfer_env_id(SimpleNamespace(env_id="AntMaze_Large-v5"))
    with pytest.raises(ValueError, match="no transfer task is registered"):
        transfer_env_id(_StuckOptions(0.0))
    # a stuck agent never leaves the spawn cell: depth 0; 0 counts skip a part
    stuck = exploration_metrics(_StuckOptions(0.0), POINT_TRANSFER, n_episodes=1, episode_steps=30, n_stall_resets=0)
    assert stuck == {"exploration_depth": 0.0, "exploration_depth_max": 0.0}
    assert exploration_metrics(_StuckOptions(0.0), n_episodes=0, n_stall_resets=0) == {}


def test_evaluate_options_reports_exploration_and_turn_metrics(pointmaze_dataset_id):
    from sb3_mo2.data.sequences import SequenceDataset
    from sb3_mo2.offline.metrics import METRIC_DESCRIPTIONS, evaluate_options, format_metrics_report
    from sb3_mo2.options.policy import OptionPolicy

    torch.manual_seed(0)
    options = OptionPolicy(
        4, 2, [-1, -1], [1, 1], num_options=3, net_arch=(16, 16), controller_component_size=8, env_id="PointMaze_Large-v3"
    )
    dataset = SequenceDataset(pointmaze_dataset_id, seq_len=20, val_fraction=0.1, observation="point")
    kwargs = {"n_val_batches": 1, "batch_size": 8, "n_rollout_episodes": 0, "seed": 0}
    result = evaluate_options(
        options, None, dataset, n_exploration_episodes=2, exploration_max_steps=100, n_stall_resets=1, **kwargs
    )
    new = ("exploration_depth", "exploration_depth_max", "stalled_options", "stall_fraction", "turn_lift")
    for key in new:
        assert np.isfinite(result[key]), key
    assert 0 <= result["exploration_depth"] <= result["exploration_depth_max"] <= 19  # R -> G is 19 cells
    assert 0 <= result["stalled_options"] <= 3
    assert result["junction_visit_share"] < result["turn_visit_share"] < 1  # junctions are turn cells too
    report = format_metrics_report({"MO2 (quickstart)": result})
    assert all(METRIC_DESCRIPTIONS[key] in report for key in new)
    assert max(len(line) for line in report.splitlines()) <= 127  # the one-run table stays narrow
    skipped = evaluate_options(options, None, dataset, n_exploration_episodes=0, n_stall_resets=0, **kwargs)
    assert "turn_lift" in skipped and not {"exploration_depth", "stalled_options"} & set(skipped)


def test_trainer_validation_logs_exploration_metrics_when_asked(pointmaze_dataset_id):
    from sb3_mo2.offline.trainer import MO2

    tiny = {"seq_len": 20, "batch_size": 8, "net_arch": (16, 16), "controller_component_size": 8, "observation": "point"}
    trainer = MO2(pointmaze_dataset_id, eval_interval=None, verbose=0, transition_net_arch=(16, 16), **tiny)
    plain = trainer.validate()
    assert "turn_lift" in plain and "exploration_depth" not in plain
    trainer.eval_exploration_episodes = 1
    trainer.eval_stall_resets = 1
    metrics = trainer.validate()
    assert {"exploration_depth", "exploration_depth_max", "stalled_options", "stall_fraction"} <= set(metrics)
    assert trainer.options.training  # validation hands the options back in training mode


def test_evaluate_options_help_explains_every_column(capsys):
    from sb3_mo2.cli import main
    from sb3_mo2.offline.metric_descriptions import METRIC_DESCRIPTIONS, METRIC_SECTIONS

    with pytest.raises(SystemExit):
        main(["evaluate-options", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # unwrapped
    for name, description in METRIC_DESCRIPTIONS.items():
        assert f"{name} {description}" in text, name
    assert sorted(n for names in METRIC_SECTIONS.values() for n in names) == sorted(METRIC_DESCRIPTIONS)
    for flag in ("--exploration-episodes", "--exploration-env", "--exploration-steps", "--stall-resets"):
        assert flag in text


def test_evaluate_options_command_passes_the_exploration_flags(tmp_path, monkeypatch, capsys):
    import sb3_mo2.cli as cli
    import sb3_mo2.cli.evaluate_options as evaluate_options_command
    import sb3_mo2.offline.metrics as metrics

    path = tmp_path / "options.pt"
    path.write_bytes(b"")
    calls = []
    monkeypatch.setattr(
        evaluate_options_command, "_load_options_and_model", lambda p: (SimpleNamespace(metadata={"dataset_id": "d"}), None)
    )
    monkeypatch.setattr(metrics, "evaluate_options", lambda *args, **kwargs: calls.append(kwargs) or {"stall_fraction": 0.5})
    monkeypatch.setattr(metrics, "held_out_dataset", lambda options, dataset: dataset)
    monkeypatch.setattr(metrics, "metric_applicability", lambda *args, **kwargs: {"all": "applies: a stand-in"})
    argv = ["evaluate-options", str(path), "--exploration-episodes", "0", "--stall-resets", "3"]
    assert cli.main([*argv, "--exploration-env", "sb3_mo2/AntMazeTransfer-v0", "--exploration-steps", "200"]) == 0
    assert calls[-1]["n_exploration_episodes"] == 0 and calls[-1]["n_stall_resets"] == 3
    assert calls[-1]["exploration_env_id"] == "sb3_mo2/AntMazeTransfer-v0" and calls[-1]["exploration_max_steps"] == 200
    assert "stall_fraction" in capsys.readouterr().out
    assert cli.main(["evaluate-options", str(path)]) == 0  # the defaults: the family's maze and counts
    assert calls[-1]["n_exploration_episodes"] is None and calls[-1]["n_stall_resets"] is None
    assert calls[-1]["exploration_env_id"] is None


def test_exploration_depth_script_takes_the_episode_length_and_writes_it(tmp_path, capsys):

    import sb3_mo2.experiments.exploration as script

    out = tmp_path / "depth.json"
    argv = ["--env", "point", "--episodes", "2", "--episode-steps", "120", "--options", "scripted:corridor"]
    (row,) = script.main([*argv, "--json", str(out)])
    assert row["episode_steps"] == 120 and 0 < row["steps_mean"] <= 120 and "flip_fraction" not in row
    saved = json.loads(out.read_text())
    assert saved["rows"][0]["episode_steps"] == 120 and "--episode-steps 120" in saved["command"]
    assert "| scripted:corridor | none |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        script.main(["--env", "point", "--episodes", "1", "--episode-steps", "0", "--options", "scripted:corridor"])
