"""benchmarks/offline_experiment.py ``select``: the paper's packaging rule (the seed that explores deepest) as code."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import torch
from conftest import load_benchmark_script

from sb3_mo2.options.policy import OptionPolicy


def _load_script() -> ModuleType:
    return load_benchmark_script("offline_experiment")


def _options(seed: int) -> OptionPolicy:
    torch.manual_seed(seed)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=4, net_arch=(8,), state_layout="point")
    options.metadata = {"method": "mo2", "seed": seed}
    return options


def test_select_packages_the_deepest_seed_and_records_why(tmp_path, monkeypatch):
    script = _load_script()
    out = tmp_path / "runs"
    for seed in (0, 1, 2):
        _options(seed).save(out / f"mo2_a0.2_seed{seed}" / "options.pt")
    depths = {0: 3.0, 1: 5.5, 2: 5.5}  # a tie between seeds 1 and 2 goes to the lower seed

    def fake_depths(path, env_id, n_episodes, seed, variants):
        run_seed = int(Path(path).parent.name.rsplit("_seed", 1)[1])
        return {variant: {"depth_mean": depths[run_seed] + (variant != "plain")} for variant in variants}

    monkeypatch.setattr(script, "exploration_depths", fake_depths)
    package = tmp_path / "pretrained"
    argv = ["select", "--out", str(out), "--names", "mo2_a0.2", "--episodes", "2", "--package", str(package)]
    monkeypatch.setattr(sys, "argv", ["offline_experiment.py", *argv, "--results", str(tmp_path / "sel.json")])
    script.main()
    selection = json.loads((out / "selection.json").read_text())
    assert selection["runs"]["mo2_a0.2"]["selected_seed"] == 1
    assert json.loads((tmp_path / "sel.json").read_text()) == selection
    packaged = OptionPolicy.load(package / "pointmaze_mo2.pt")
    assert packaged.metadata["seed"] == 1
    assert packaged.metadata["selection"]["depth_by_seed"] == {"0": 3.0, "1": 5.5, "2": 5.5}
    reference = OptionPolicy.load(out / "mo2_a0.2_seed1" / "options.pt")
    state = np.zeros(4, dtype=np.float32)
    np.testing.assert_allclose(packaged.controller_probs(state), reference.controller_probs(state))


def test_exploration_depths_runs_every_variant(tmp_path):
    script = _load_script()
    path = tmp_path / "options.pt"
    _options(0).save(path)
    result = script.exploration_depths(str(path), "sb3_mo2/PointMazeTransfer-v0", 1, 0, script.DEPTH_VARIANTS)
    assert set(result) == set(script.DEPTH_VARIANTS)
    for metrics in result.values():
        assert 0 <= metrics["depth_mean"] <= metrics["depth_max"] <= 40
