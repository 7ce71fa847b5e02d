"""sb3_mo2.experiments.transfer (``sb3-mo2 transfer``, ``benchmarks/transfer_experiment.py``): tiny run / flat /
summarise / plot end to end, the zoo hyperparameters, the evaluation."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.monitor import Monitor

import sb3_mo2.experiments.transfer as te
from sb3_mo2.common.hyperparams import ZOO_ONLY_KEYS

REPO = Path(__file__).resolve().parents[1]

TINY_RUN = [
    "--env",
    "point",
    "--eval-freq",
    "30",
    "--eval-episodes",
    "1",
    "--train-time-limit",
    "200",
    "--learning-starts",
    "20",
    "--gamma",
    "0.999",
    "--hyperparams",
    "batch_size=16",
    "buffer_size=2000",
    "policy_kwargs=dict(net_arch=[32, 32])",
]
RUN_GROUP = "point_pretrained-pointmaze_mo2_smdp"
FLAT_GROUP = "point_flat-sac"


def _main(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert te.main(argv) == 0
    return out.getvalue()


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Two seeds of a tiny MPO run over the packaged MO2 options and one tiny flat SAC run, in one output folder."""
    out = tmp_path_factory.mktemp("transfer")
    printed = {}
    for seed in (0, 1):
        argv = ["run", "--options", "pretrained:pointmaze_mo2", "--decisions", "60", "--seed", str(seed), *TINY_RUN]
        printed[f"run{seed}"] = _main([*argv, "--out", str(out)])
    flat_argv = ["flat", "--algo", "sac", "--steps", "60", *TINY_RUN, "--out", str(out)]
    printed["flat"] = _main(flat_argv)
    return {"out": out, "printed": printed, "run_argv": argv}


def test_run_writes_curve_summary_and_model(runs):
    run_dir = runs["out"] / f"{RUN_GROUP}_seed1"
    columns, rows = _read_csv(run_dir / "curve.csv")
    assert columns == list(te.CURVE_COLUMNS)
    assert [int(r["decisions"]) for r in rows] == [30, 60]
    steps = [int(r["primitive_steps"]) for r in rows]
    assert 30 <= steps[0] < steps[1] <= 60 * 100  # an option runs 1 to max_option_steps primitive steps
    for row in rows:
        for mode in ("greedy", "stochastic"):
            assert 0.0 <= float(row[f"success_{mode}"]) <= 1.0
            assert 1 <= float(row[f"ep_steps_{mode}"]) <= 800  # the registered evaluation time limit
        assert 0.0 <= float(row["policy_entropy"]) <= math.log(4) + 1e-6  # 4 packaged options
        assert float(row["eta"]) > 0
    assert int(rows[1]["train_episodes"]) >= steps[1] // 200  # training episodes are cut at 200 primitive steps
    assert "decisions 30 | primitive" in runs["printed"]["run1"]

    summary = json.loads((run_dir / "summary.json").read_text())
    for key in (
        "config",
        "command",
        "first_rewarded_primitive_step",
        "first_rewarded_decision",
        "train_successes",
        "final_success_greedy",
        "final_success_stochastic",
        "final_policy_entropy",
        "wall_s",
        "short_option_fraction",
    ):
        assert key in summary, key
    assert summary["name"] == run_dir.name and summary["group"] == RUN_GROUP
    assert summary["command"].startswith("python benchmarks/transfer_experiment.py run --options pretrained:pointmaze_mo2")
    assert summary["primitive_steps"] == steps[1] and summary["decisions"] == 60
    assert summary["final_success_greedy"] == float(rows[1]["success_greedy"])
    assert 0.0 <= summary["short_option_fraction"] <= 1.0 and summary["option_executions"] == 60
    hyperparams = summary["config"]["hyperparams"]
    # zoo values, then the flags, then --hyperparams
    assert (hyperparams["epsilon"], hyperparams["epsilon_kl"]) == (0.1, 0.01) and hyperparams["target_update_interval"] == 100
    assert hyperparams["gamma"] == 0.999 and hyperparams["learning_starts"] == 20 and hyperparams["batch_size"] == 16
    assert summary["config"]["option_env"] == {
        "options": "pretrained:pointmaze_mo2",
        "gamma": 0.999,
        "max_option_steps": 100,
        "availability": None,
    }
    assert summary["config"]["eval_time_limit"] == 800 and summary["config"]["train_time_limit"] == 200
    # which packaged file the run used: its hash and the offline run's metadata (the name alone changes meaning)
    import hashlib

    from sb3_mo2 import OptionPolicy
    from sb3_mo2.options.pretrained import resolve_options_path

    packaged = resolve_options_path("pretrained:pointmaze_mo2")
    provenance = summary["options_provenance"]
    assert provenance["sha256"] == hashlib.sha256(packaged.read_bytes()).hexdigest()
    metadata = OptionPolicy.load(packaged).metadata
    assert provenance["metadata"]["method"] == "mo2" and provenance["metadata"]["seed"] == metadata["seed"]
    assert provenance["metadata"]["likelihood"] == metadata["likelihood"]

    from sb3_mo2 import MPO

    model = MPO.load(run_dir / "model.zip", device="cpu")
    assert model.gamma == 0.999 and model.num_timesteps == 60 and model.value_learning == "smdp"


def test_run_skips_a_finished_run(runs):
    summary_path = runs["out"] / f"{RUN_GROUP}_seed1" / "summary.json"
    before = summary_path.read_text()
    printed = _main([*runs["run_argv"], "--out", str(runs["out"])])
    assert "nothing to do" in printed
    assert summary_path.read_text() == before


def test_flat_sac_writes_the_same_format(runs):
    run_dir = runs["out"] / f"{FLAT_GROUP}_seed0"
    columns, rows = _read_csv(run_dir / "curve.csv")
    assert columns == list(te.CURVE_COLUMNS)
    assert [int(r["decisions"]) for r in rows] == [30, 60]
    assert [int(r["primitive_steps"]) for r in rows] == [30, 60]
    assert all(float(r["eta"]) > 0 and math.isfinite(float(r["policy_entropy"])) for r in rows)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["kind"] == "flat" and summary["algo"] == "sac" and summary["short_option_fraction"] is None
    assert summary["config"]["gamma"] == 0.999 and summary["config"]["learning_starts"] == 20
    assert (run_dir / "model.zip").is_file()


def test_summarise_table_plot_and_json(runs, tmp_path):
    plot, results = tmp_path / "fig4.png", tmp_path / "results" / "transfer.json"
    printed = _main(["summarise", "--out", str(runs["out"]), "--plot", str(plot), "--json", str(results)])
    lines = [line for line in printed.splitlines() if line.startswith("|")]
    assert lines[0].startswith("| run | seeds |") and len(lines) == 4  # header, rule, two groups
    assert any(line.startswith(f"| {RUN_GROUP} | 0,1 |") for line in lines)
    assert any(line.startswith(f"| {FLAT_GROUP} | 0 |") for line in lines)
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    groups = {row["group"]: row for row in json.loads(results.read_text())["groups"]}
    assert set(groups) == {RUN_GROUP, FLAT_GROUP}
    assert groups[RUN_GROUP]["seeds"] == [0, 1] and len(groups[RUN_GROUP]["success_greedy_per_seed"]) == 2
    assert 0.0 <= groups[RUN_GROUP]["success_greedy_min5"] <= groups[RUN_GROUP]["success_greedy"] + 1e-12
    for seed, mean5 in zip((0, 1), groups[RUN_GROUP]["success_greedy_mean5_per_seed"], strict=True):
        _, rows = _read_csv(runs["out"] / f"{RUN_GROUP}_seed{seed}" / "curve.csv")
        assert mean5 == pytest.approx(np.mean([float(r["success_greedy"]) for r in rows[-5:]]))


def test_plot_draws_one_curve_per_label_with_the_legend_outside(runs, tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from sb3_mo2.experiments import figures

    drawn = []
    monkeypatch.setattr(plt, "close", lambda fig: drawn.append(fig))  # keep the figure to look at it
    figure = tmp_path / "figure4.png"
    printed = _main(["plot", str(figure), "--out", str(runs["out"]), "--group", f"MO2 options={RUN_GROUP}"])
    assert f"plot: {figure}" in printed and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (ax,) = drawn[-1].axes
    (line,) = ax.get_lines()  # the flat group was not asked for; the two seeds are one curve
    assert line.get_label() == "MO2 options (2 seeds)" and line.get_color() == figures.METHOD_COLOURS["mo2"]
    legend = ax.get_legend()
    assert legend is not None and legend.get_bbox_to_anchor().y0 < ax.get_window_extent().y0  # below the axes
    with pytest.raises(SystemExit, match="no finished runs of group"):
        te.main(["plot", str(figure), "--out", str(runs["out"]), "--group", "X=no_such_group"])
    assert te.parse_group_labels(["SAC=a,b", "c"]) == {"a": "SAC", "b": "SAC", "c": "c"}
    for bad in (["=a"], ["A=a", "B=a"]):
        with pytest.raises(ValueError):
            te.parse_group_labels(bad)


def test_the_cli_runs_the_same_commands_and_records_its_own_command_line(runs, tmp_path, capsys):
    from sb3_mo2.cli import main as cli_main

    argv = ["run", "--options", "scripted:corridor", "--decisions", "30", *TINY_RUN, "--out", str(tmp_path)]
    assert cli_main(["transfer", *argv]) == 0
    (summary_path,) = tmp_path.glob("*/summary.json")
    summary = json.loads(summary_path.read_text())
    assert summary["command"].startswith("sb3-mo2 transfer run --options scripted:corridor")
    assert summary["config"]["zoo_config"] == "zoo_configs/mpo.yml"
    assert cli_main(["transfer", "summarise", "--out", str(tmp_path)]) == 0
    assert "| point_scripted-corridor_smdp | 0 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli_main(["transfer", "--help"])
    assert "usage: sb3-mo2 transfer" in capsys.readouterr().out


def test_zoo_hyperparams_and_overrides():
    from torch import nn

    # the point entry drives the scripted corridor options, the ant entry the packaged heading options (with the
    # support rule); both with MPO's trust region 0.1 / 0.01 (benchmarks/RESULTS.md)
    for env_id, options, trust_region in (
        ("sb3_mo2/PointMazeTransfer-v0", "scripted:corridor", (0.1, 0.01)),
        ("sb3_mo2/AntMazeTransfer-v0", "pretrained:antmaze_mo2_heading", (0.1, 0.01)),
    ):
        hyperparams, option_env = te.load_zoo_hyperparams(env_id)
        assert not set(ZOO_ONLY_KEYS) & set(hyperparams)  # env_kwargs (the training time limit) included
        assert option_env["options"] == options and option_env["max_option_steps"] == 100
        assert option_env["gamma"] == hyperparams["gamma"] == 0.999
        resolved = te.resolve_hyperparams(hyperparams)
        assert resolved["policy_kwargs"] == {"net_arch": [256, 256], "activation_fn": nn.ELU}
        assert (resolved["epsilon"], resolved["epsilon_kl"]) == trust_region and resolved["batch_size"] == 256
    schedule = te.resolve_hyperparams({"learning_rate": "lin_2e-3"})["learning_rate"]
    assert schedule(1.0) == pytest.approx(2e-3) and schedule(0.0) == pytest.approx(0.0)
    assert te.parse_hyperparams(["epsilon=0.5", "net=[64, 64]", "critic_loss=huber"]) == {
        "epsilon": 0.5,
        "net": [64, 64],
        "critic_loss": "huber",
    }
    for bad in (["gamma=0.9"], ["policy=MlpPolicy"], ["epsilon"]):
        with pytest.raises(ValueError):
            te.parse_hyperparams(bad)
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()):
        te.main(["run", "--env", "point", "--decisions", "1", "--eval-freq", "1", "--hyperparams", "gamma=0.9"])


def test_options_labels():
    assert te.options_label("pretrained:pointmaze_mo2") == "pretrained-pointmaze_mo2"
    assert te.options_label("scripted:corridor") == "scripted-corridor"
    assert te.options_label("runs/mo2 seed0/options.pt") == "runs-mo2-seed0-options"


def test_default_group_names_say_what_changed():
    plain = te.default_group_name("point", "pretrained:pointmaze_mo2", None, None, "smdp")
    assert plain == RUN_GROUP
    assert te.default_group_name("point", "pretrained:pointmaze_mo2", "none", None, "smdp", 0.0) == RUN_GROUP
    full = te.default_group_name("point", "pretrained:pointmaze_mo2", "continuation", [50, 0.05], "mdp", 0.01)
    assert full == "point_pretrained-pointmaze_mo2-avail-continuation-stall50-cost0.01_mdp"
    flipped = te.default_group_name("ant", "pretrained:antmaze_mo2", None, None, "smdp", 0.0, True)
    assert flipped == "ant_pretrained-antmaze_mo2-flip_smdp"


def test_a_name_that_ends_in_its_seed_gets_no_second_suffix_and_another_seed_is_refused(tmp_path):
    def run_dir(name: str | None, seed: int) -> tuple[str, Path]:
        return te.run_directory(tmp_path, name, seed, "point_default_smdp")

    assert run_dir(None, 3) == ("point_default_smdp", tmp_path / "point_default_smdp_seed3")
    assert run_dir("ant_mo2_support", 1) == ("ant_mo2_support", tmp_path / "ant_mo2_support_seed1")
    # runs that named their folders themselves once got ant_mo2_support_seed1_seed1
    assert run_dir("ant_mo2_support_seed1", 1) == ("ant_mo2_support", tmp_path / "ant_mo2_support_seed1")
    with pytest.raises(te.TransferError, match="ends in _seed0 but the seed is 1"):
        run_dir("ant_mo2_support_seed0", 1)


def test_flip_termination_ends_ant_training_episodes_and_is_refused_for_the_point_maze(tmp_path, capsys):
    argv = ["flat", "--env", "ant", "--algo", "sac", "--steps", "40", "--eval-freq", "40", "--eval-episodes", "1"]
    argv += ["--train-time-limit", "20", "--learning-starts", "10", "--flip-termination", "--out", str(tmp_path)]
    _main([*argv, "--hyperparams", "batch_size=8", "buffer_size=100", "policy_kwargs=dict(net_arch=[16])"])
    summary = json.loads((tmp_path / "ant_flat-sac-flip_seed0" / "summary.json").read_text())
    assert summary["config"]["flip_termination"] is True
    # 40 steps of random torques in episodes of at most 20 steps (fewer when a flip ends one early)
    assert summary["train_episodes"] >= 2 and 0 <= summary["train_flips"] <= summary["train_episodes"]
    capsys.readouterr()
    point = ["flat", "--env", "point", "--algo", "sac", "--steps", "10", "--eval-freq", "10", "--flip-termination"]
    with pytest.raises(SystemExit):
        te.main([*point, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert (
        "flip_termination is for ant mazes, not sb3_mo2/PointMazeTransfer-v0" in err
        and len([line for line in err.splitlines() if "error:" in line]) == 1
    )
    assert not (tmp_path / "point_flat-sac-flip_seed0").exists()  # refused before anything was written


class CorridorEnv(gym.Env):
    """x in {0, ..., 3} on a line; +1 and termination at x = 3; action > 0 moves right, else left."""

    observation_space = spaces.Box(0, 3, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._x = 0
        return np.array([self._x], np.float32), {}

    def step(self, action):
        self._x = int(np.clip(self._x + (1 if float(np.asarray(action).reshape(-1)[0]) > 0 else -1), 0, 3))
        done = self._x == 3
        return np.array([self._x], np.float32), float(done), done, False, {}


class CorridorOptions:
    """Option 0 walks left, option 1 right; terminates with probability 0.5."""

    num_options = 2
    observation_space = spaces.Box(0, 3, (1,), np.float32)

    def state(self, obs):
        return obs

    def act(self, state, option, deterministic=False):
        return np.array([-1.0 if option == 0 else 1.0], np.float32)

    def termination_prob(self, state, option):
        return 0.5


class FlippingCorridorEnv(CorridorEnv):
    """CorridorEnv where stepping left from x = 0 ends the episode as a flip would (reward 0, ``info["flipped"]``)."""

    def step(self, action):
        if self._x == 0 and float(np.asarray(action).reshape(-1)[0]) <= 0:
            return np.array([0.0], np.float32), 0.0, True, False, {"flipped": True}
        return super().step(action)


class ScriptedModel:
    """Moves right when greedy, left when stochastic."""

    def predict(self, obs, deterministic=False):
        return np.array([1.0 if deterministic else -1.0], np.float32), None


def test_evaluation_counts_successes_returns_and_primitive_steps():
    env = Monitor(gym.wrappers.TimeLimit(CorridorEnv(), max_episode_steps=10))
    greedy = te.run_episodes(ScriptedModel(), env, 3, True, 0, success="positive_return")
    stochastic = te.run_episodes(ScriptedModel(), env, 2, False, 0, success="positive_return")
    assert (greedy["success"], greedy["mean_return"], greedy["mean_steps"]) == (1.0, 1.0, 3.0)
    assert (stochastic["success"], stochastic["mean_return"], stochastic["mean_steps"]) == (0.0, 0.0, 10.0)
    assert len(greedy["observations"]) == 9


def test_callback_counts_training_successes_on_an_option_env(tmp_path):
    from sb3_mo2 import MPO, OptionEnv

    def make() -> OptionEnv:
        return OptionEnv(Monitor(gym.wrappers.TimeLimit(CorridorEnv(), max_episode_steps=12)), CorridorOptions(), gamma=0.9)

    model = MPO("MlpPolicy", make(), gamma=0.9, learning_starts=1000, batch_size=8, policy_kwargs={"net_arch": [8]}, seed=0)
    callback = te.TransferEvalCallback(
        make(), tmp_path / "curve.csv", 50, 2, 0, "corridor", verbose=0, success="positive_return"
    )
    model.learn(120, callback=callback)  # uniformly random options throughout (learning_starts > 120)
    summary = callback.summary()
    assert summary["decisions"] == 120 and summary["n_evaluations"] == 3  # at 50, 100 and the end (120)
    assert summary["primitive_steps"] == model.primitive_steps
    assert 0 < summary["train_successes"] <= summary["train_episodes"] and summary["train_flips"] == 0
    assert 1 <= summary["first_rewarded_decision"] <= summary["first_rewarded_primitive_step"] <= model.primitive_steps
    assert 0.0 < summary["short_option_fraction"] < 1.0  # beta = 0.5: about half the executions last one step
    _, rows = _read_csv(tmp_path / "curve.csv")
    assert [int(r["decisions"]) for r in rows] == [50, 100, 120]

    # the entropy of the policy as it acts: over the available options only when the env reports masks
    states = [np.array([x], np.float32) for x in (0, 1, 2)]
    unmasked = te.policy_entropy(model, states)
    assert 0.0 < unmasked <= math.log(2) + 1e-6
    assert te.policy_entropy(model, states, [np.array([True, True])] * 3) == pytest.approx(unmasked, abs=1e-6)
    assert te.policy_entropy(model, states, [np.array([False, True])] * 3) == pytest.approx(0.0, abs=1e-6)

    # episodes that end with info["flipped"] (FlipTermination) are counted, and are not successes
    flipping = OptionEnv(Monitor(gym.wrappers.TimeLimit(FlippingCorridorEnv(), max_episode_steps=12)), CorridorOptions())
    model = MPO("MlpPolicy", flipping, learning_starts=1000, batch_size=8, policy_kwargs={"net_arch": [8]}, seed=0)
    callback = te.TransferEvalCallback(
        make(), tmp_path / "curve_flip.csv", 100, 1, 0, "flip", verbose=0, success="positive_return"
    )
    model.learn(100, callback=callback)
    summary = callback.summary()
    assert 0 < summary["train_flips"] < summary["train_episodes"]
    assert summary["train_successes"] + summary["train_flips"] == summary["train_episodes"]  # no time-limit ends here


class LineMaze:
    """A one-row 'maze': the cell of x is (0, x)."""

    def xy_to_cell(self, xy):
        return 0, round(float(xy[0]))


class OptionPicker:
    """Always picks option 1 (right) greedily; a trained MPO in place."""

    def predict(self, obs, deterministic=False):
        assert deterministic
        return np.array(1), None


def test_route_statistics_counts_route_lengths_and_where_the_steps_go():
    from sb3_mo2 import OptionEnv

    limit = 10
    env = OptionEnv(Monitor(gym.wrappers.TimeLimit(CorridorEnv(), max_episode_steps=limit)), CorridorOptions(), gamma=0.9)
    stats = te.route_statistics(OptionPicker(), env, LineMaze(), n_episodes=4, first_seed=0, success="positive_return")
    # right every step: x = 0 -> 3 in 3 primitive steps, whatever the termination draws
    assert stats["success"] == 1.0 and stats["lengths"] == [3, 3, 3, 3] and stats["median_length"] == 3.0
    assert stats["success_within"] == {"800": 1.0, "1000": 1.0, "2000": 1.0}
    shares = {tuple(c["cell"]): c["step_share"] for c in stats["cells"]}
    assert sum(shares.values()) == pytest.approx(1.0) and set(shares) <= {(0, 0), (0, 1), (0, 2)}
    assert shares[(0, 0)] > 0  # every episode's first decision is at x = 0
    assert all(c["still_share"] == 0.0 for c in stats["cells"])  # every execution moves at least one cell

    class Stuck(OptionPicker):
        def predict(self, obs, deterministic=False):
            return np.array(0), None  # left: pushes into the wall at x = 0

    stuck = te.route_statistics(Stuck(), env, LineMaze(), n_episodes=2, first_seed=0, success="positive_return")
    assert stuck["success"] == 0.0 and stuck["lengths"] == [limit, limit]
    assert stuck["cells"][0]["cell"] == [0, 0] and stuck["cells"][0]["still_share"] == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------------- the Python API
TINY_SETTINGS = {
    "env": "point",
    "eval_freq": 30,
    "eval_episodes": 1,
    "train_time_limit": 200,
    "learning_starts": 20,
    "gamma": 0.999,
    "hyperparams": {"batch_size": 16, "buffer_size": 2000, "policy_kwargs": "dict(net_arch=[32, 32])"},
    "verbose": 0,
}


def test_the_package_exports_the_api():
    from sb3_mo2 import TransferResult, TransferSettings, run_transfer

    assert TransferSettings is te.TransferSettings and run_transfer is te.run_transfer
    assert TransferResult is te.TransferResult


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"eval_freq": 0}, r"^eval_freq must be >= 1, got 0$"),
        ({"decisions": None}, r"^decisions is needed"),
        ({"steps": 10}, r"^steps is for flat runs"),
        ({"algo": "ppo"}, r"^algo must be one of mpo, sac, tqc, ho2, dqn, flat_mpo, got 'ppo'$"),
        ({"gamma": 1.5}, r"^gamma must be in \(0, 1\], got 1.5$"),
        ({"value_learning": "td"}, r"^value_learning must be one of smdp, mdp"),
        ({"success": "maybe"}, r"^success must be one of auto, positive_return"),
        ({"hyperparams": {"gamma": 0.9}}, r"use the --gamma flag instead"),
        ({"hyperparams": {"env": "x"}}, r"env is set by the harness"),
        ({"stall_termination": "50"}, r"stall termination must be WINDOW,DISTANCE"),
        ({"algo": "sac", "steps": 10, "decisions": None, "options": "scripted:corridor"}, r"^options: for MPO over options"),
        ({"env": ""}, r"^env must be a Gymnasium id"),
    ],
)
def test_settings_refuse_a_bad_value_in_one_line_naming_it(changes, message):
    base = {**TINY_SETTINGS, "decisions": 60}
    with pytest.raises(ValueError, match=message) as error:
        te.TransferSettings(**{**base, **changes})
    assert "\n" not in str(error.value)


def test_settings_normalise_their_values_and_name_the_env():
    settings = te.TransferSettings(
        env="sb3_mo2/PointMazeTransfer-v0", eval_freq=30.0, decisions=60, stall_termination=[50, 0.05]
    )
    assert settings.env_id == "sb3_mo2/PointMazeTransfer-v0" and settings.env_label == "point"  # the alias's runs
    assert settings.eval_freq == 30 and isinstance(settings.eval_freq, int) and settings.stall_termination == (50, 0.05)
    assert settings.replace(stall_termination="20,0.1").stall_termination == (20, 0.1)
    other = te.TransferSettings(env="LunarLander-v3", eval_freq=10, decisions=10)
    assert (other.env_id, other.env_label, other.total_steps, other.command) == ("LunarLander-v3", "LunarLander-v3", 10, "run")
    # the command line of the settings parses back into the same settings
    from sb3_mo2.experiments.transfer.cli import build_parser, settings_from_args

    for case in (settings, te.TransferSettings(**{**TINY_SETTINGS, "algo": "sac", "steps": 40, "success": "positive_return"})):
        assert settings_from_args(build_parser().parse_args(case.to_argv())).replace(verbose=case.verbose) == case


def test_run_transfer_reports_each_evaluation_and_is_the_run_of_its_command_line(tmp_path):
    settings = te.TransferSettings(**TINY_SETTINGS, options="scripted:corridor", decisions=60, out=str(tmp_path / "api"))
    reported: list[dict] = []
    result = te.run_transfer(settings, callback=reported.append)
    assert (
        not result.skipped
        and result.model is not None
        and result.run_dir == tmp_path / "api" / ("point_scripted-corridor_smdp_seed0")
    )
    assert [r["decisions"] for r in reported] == [30, 60] and reported == result.rows
    _, rows = _read_csv(result.run_dir / "curve.csv")
    assert [float(r["return_greedy"]) for r in rows] == [r["return_greedy"] for r in reported]
    summary = json.loads((result.run_dir / "summary.json").read_text())
    assert summary == json.loads(json.dumps(result.summary, default=str))
    assert summary["command"] == settings.command_line() and summary["argv"] == settings.to_argv()
    # the command it records runs the same run (the same curve, wall times aside)
    assert te.main([*settings.to_argv()[:-2], "--out", str(tmp_path / "cli")], prog=("sb3-mo2", "transfer")) == 0
    _, cli_rows = _read_csv(tmp_path / "cli" / result.run_dir.name / "curve.csv")
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in cli_rows] == [
        {k: v for k, v in r.items() if k != "wall_s"} for r in rows
    ]
    again = te.run_transfer(settings, callback=reported.append)  # finished: read back, nothing trained or reported
    assert again.skipped and again.model is None and len(reported) == 2 and again.rows == result.rows


def test_any_gymnasium_env_runs_flat_and_records_returns_without_a_success_it_does_not_report(tmp_path, capsys):
    settings = te.TransferSettings(
        env="Pendulum-v1",
        algo="sac",
        steps=40,
        eval_freq=20,
        eval_episodes=1,
        train_time_limit=15,  # training episodes end (the evaluation keeps the registered 200 steps)
        learning_starts=10,
        hyperparams={"batch_size": 8, "buffer_size": 100, "policy_kwargs": {"net_arch": [16]}},
        out=str(tmp_path),
        verbose=0,
    )
    result = te.run_transfer(settings)
    assert result.run_dir.name == "Pendulum-v1_flat-sac_seed0"
    assert [r["success_greedy"] for r in result.rows] == [None, None]  # Pendulum reports no success
    assert all(r["return_greedy"] < 0 and r["ep_steps_greedy"] == 200 for r in result.rows)
    _, rows = _read_csv(result.run_dir / "curve.csv")
    assert [r["success_greedy"] for r in rows] == ["", ""] and rows[0]["return_greedy"] != ""
    summary = result.summary
    assert (summary["env"], summary["env_id"], summary["train_successes"]) == ("Pendulum-v1", "Pendulum-v1", None)
    assert summary["config"]["eval_time_limit"] == 200 and summary["final_success_greedy"] is None
    capsys.readouterr()
    te.main(["summarise", "--out", str(tmp_path), "--plot", str(tmp_path / "figure.png")])
    assert "| Pendulum-v1_flat-sac | 0 | 40 | n/a | n/a |" in capsys.readouterr().out


def test_what_an_env_cannot_serve_is_refused_in_one_line_before_anything_is_written(tmp_path):
    plain = {"eval_freq": 10, "out": str(tmp_path), "verbose": 0}
    cases = [
        (te.TransferSettings(env="Pendulum-v1", decisions=10, **plain), "options are needed: no zoo entry for Pendulum-v1"),
        (
            te.TransferSettings(env="Pendulum-v1", decisions=10, zoo_config=str(te.DEFAULT_ZOO_CONFIG), **plain),
            r"mpo.yml has no entry for 'Pendulum-v1'",
        ),
        (te.TransferSettings(env="CartPole-v1", algo="sac", steps=10, **plain), r"needs a Box action space; CartPole-v1 has"),
        (
            te.TransferSettings(env="Pendulum-v1", algo="sac", steps=10, flip_termination=True, **plain),
            "flip_termination is for ant mazes, not Pendulum-v1",
        ),
        (te.TransferSettings(env="NoSuchEnv-v0", algo="sac", steps=10, **plain), "env 'NoSuchEnv-v0'"),
        (
            te.TransferSettings(env="Pendulum-v1", decisions=10, options="pretrained:pointmaze_mo2", **plain),
            r"options pretrained:pointmaze_mo2 on Pendulum-v1: options produce 2-dim Box actions",
        ),
    ]
    for settings, message in cases:
        with pytest.raises(te.TransferError, match=message) as error:
            te.run_transfer(settings)
        assert "\n" not in str(error.value)
    assert list(tmp_path.iterdir()) == []


def test_success_is_the_envs_own_report_or_a_positive_return_at_termination():
    assert te.episode_success({"is_success": 1.0}, False, -3.0) is True  # SB3's key, even when truncated
    assert te.episode_success({"success": False, "is_success": True}, True, 0.0) is True  # is_success first
    assert te.episode_success({"success": True}, True, 1.0) is True  # the gymnasium-robotics mazes' key
    assert te.episode_success({}, True, 5.0) is None  # nothing reported: no success
    assert te.episode_success({}, True, 5.0, "positive_return") is True
    assert te.episode_success({}, False, 5.0, "positive_return") is False  # truncated
    assert te.episode_success({"success": True}, True, 0.0, "positive_return") is False
