"""Metrics: switch rate, BC, junction lift, CE rollouts, evaluate_options and the table helper."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from sb3_mo2.offline.metrics import evaluate_options, format_metrics_table, posterior_metrics, rollout_metrics
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.transition_model import TransitionModel


def make_models(seed=0):
    torch.manual_seed(seed)
    options = OptionPolicy(
        4, 2, [-1, -1], [1, 1], num_options=3, net_arch=(16, 16), controller_component_size=8, env_id="PointMaze_Large-v3"
    )
    model = TransitionModel(4, 2, 3, net_arch=(16, 16))
    return options, model


class _HalfPlaneMaze:
    """A stand-in maze graph: a point is "in a junction" when its x > 0."""

    @staticmethod
    def in_junction(xy):
        return np.asarray(xy)[..., 0] > 0


def test_posterior_metrics_against_direct_computation():
    options, model = make_models()
    gen = torch.Generator().manual_seed(0)
    batches = [
        SimpleNamespace(states=torch.randn(5, 8, 4, generator=gen), actions=torch.rand(5, 8, 2, generator=gen) * 2 - 1)
        for _ in range(2)
    ]
    result = posterior_metrics(options, model, batches, maze=_HalfPlaneMaze())
    with torch.no_grad():
        posts = [options.posterior(b.states, b.actions)[0] for b in batches]
    init = torch.cat([p.init_prob[:, 1:] for p in posts]).double()
    assert result["switch_rate"] == pytest.approx(init.mean().item())
    assert result["bc"] == pytest.approx(torch.cat([p.log_likelihood for p in posts]).mean().item(), rel=1e-6)
    in_j = torch.cat([b.states[:, 1:, 0] > 0 for b in batches]).double()
    visit = in_j.mean().item()
    term = (init * in_j).sum().item() / init.sum().item()
    assert result["junction_visit_share"] == pytest.approx(visit)
    assert result["junction_termination_share"] == pytest.approx(term)
    assert result["junction_lift"] == pytest.approx(term / visit)
    assert np.isfinite(result["tran_nll"])
    # a switch cap changes the posterior; the metrics default to the unconstrained one
    capped = posterior_metrics(options, None, batches, max_switches=0)
    assert capped["switch_rate"] == 0.0 and "tran_nll" not in capped


class _ScriptedOptions:
    """Options double: constant action, fixed termination probability, uniform controller."""

    num_options = 3

    def __init__(self, beta):
        self.beta = beta

    def state(self, obs):
        return np.asarray(obs["observation"], dtype=np.float32)

    def act(self, state, option, deterministic=False, rng=None):
        return np.array([0.5, -0.5], dtype=np.float32)

    def termination_prob(self, state, option):
        return self.beta

    def sample_option(self, state, rng=None):
        return int(rng.integers(3))


@pytest.fixture
def point_env():
    from sb3_mo2.common.registration import make_maze_env

    env = make_maze_env("PointMaze_Large-v3")
    yield env
    env.close()


def test_rollout_metrics_counts_transitions(point_env):
    _, model = make_models()
    always = rollout_metrics(_ScriptedOptions(1.0), model, point_env, n_episodes=2, max_steps=15, seed=0)
    assert always["episode_length"] == 15 and always["transitions_per_episode"] == 15
    assert always["rollout_switch_rate"] == pytest.approx(14 / 15)
    never = rollout_metrics(_ScriptedOptions(0.0), model, point_env, n_episodes=2, max_steps=15, seed=0)
    assert never["transitions_per_episode"] == 1  # the segment cut by the episode's end still counts
    assert np.isfinite(never["ce"]) and np.isfinite(always["ce"])


def test_rollout_ce_is_the_sum_of_transition_nlls(point_env):
    # with beta = 0 there is one transition: from the reset state, with the first action, to the last state
    options, model = make_models()
    with torch.no_grad():
        options.termination.net[-1].bias.fill_(-60.0)
        options.termination.net[-1].weight.zero_()
    result = rollout_metrics(options, model, point_env, n_episodes=1, max_steps=10, seed=3, deterministic=True)
    obs, _ = point_env.reset(seed=3000)
    start = options.state(obs)
    rng = np.random.default_rng(3)
    option = options.sample_option(start, rng)
    first = options.act(start, option, deterministic=True)
    action = first
    for _ in range(10):
        obs, *_ = point_env.step(action)
        action = options.act(options.state(obs), option, deterministic=True)
    with torch.no_grad():
        nll = -model.log_prob(
            torch.as_tensor(options.state(obs))[None],
            torch.as_tensor(start)[None],
            torch.eye(3)[[option]],
            torch.as_tensor(first)[None],
        )
    assert result["transitions_per_episode"] == 1
    assert result["ce"] == pytest.approx(nll.item(), rel=1e-4)


def test_evaluate_options_end_to_end(pointmaze_dataset_id):
    from sb3_mo2.data.sequences import SequenceDataset

    options, model = make_models()
    dataset = SequenceDataset(pointmaze_dataset_id, seq_len=20, val_fraction=0.1, observation="point")
    # (the exploration metrics are tested in tests/test_exploration_metrics.py)
    kwargs = {"n_val_batches": 2, "batch_size": 8, "seed": 0, "n_exploration_episodes": 0, "n_stall_resets": 0}
    result = evaluate_options(options, model, dataset, n_rollout_episodes=1, rollout_max_steps=30, **kwargs)
    for key in ("switch_rate", "bc", "tran_nll", "junction_lift", "ce", "transitions_per_episode"):
        assert np.isfinite(result[key]), key
    assert 0.0 < result["junction_visit_share"] < 1.0
    # the same held-out snippets for the same seed
    again = evaluate_options(options, model, dataset, n_rollout_episodes=0, **kwargs)
    assert again["switch_rate"] == result["switch_rate"] and "ce" not in again


def test_format_metrics_table():
    table = format_metrics_table(
        {"HO2": {"switch_rate": 0.27, "bc": 2.97}, "MO2": {"switch_rate": 0.0071, "ce": float("nan")}}
    )
    lines = table.splitlines()
    assert lines[0].split(" | ")[0].strip() == "run" and "switch_rate" in lines[0] and "ce" in lines[0]
    assert "0.270" in lines[2] and "2.970" in lines[2] and "0.007" in lines[3] and "nan" in lines[3]
    rows = format_metrics_table([{"name": "a", "x": 1.0}], digits=1)
    assert "1.0" in rows and rows.splitlines()[2].startswith("a")


def test_metrics_report_is_narrow_named_and_counts_are_whole():
    from sb3_mo2.offline.metrics import METRIC_DESCRIPTIONS, format_metrics_report

    metrics = {
        "switch_rate": 0.0312,
        "bc": 2.71,
        "tran_nll": -3.2,
        "junction_visit_share": 0.29,
        "junction_termination_share": 0.31,
        "junction_lift": 1.07,
        "ce": 41.5,
        "transitions_per_episode": 6.0,
        "episode_length": 400.0,
        "rollout_switch_rate": 0.0125,
    }
    lines = format_metrics_report({"MO2 (quickstart)": metrics}).splitlines()
    assert lines[0].split(" | ")[:2] == ["metric                    ", "MO2 (quickstart)"]
    assert len(lines) == 2 + len(metrics) and max(len(line) for line in lines) <= 127
    rows = {line.split(" | ")[0].strip(): line.split(" | ") for line in lines[2:]}
    assert rows["episode_length"][1].strip() == "400" and rows["transitions_per_episode"][1].strip() == "6"
    assert rows["switch_rate"][1].strip() == "0.031"
    assert "bottleneck" in rows["junction_lift"][2]
    assert set(metrics) <= set(METRIC_DESCRIPTIONS)
    docs = Path(__file__).resolve().parents[1] / "docs" / "metrics.md"
    assert all(f"`{name}`" in docs.read_text() for name in METRIC_DESCRIPTIONS)
