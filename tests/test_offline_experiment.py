"""sb3_mo2.experiments.offline (``benchmarks/offline_experiment.py``): a run from a config, resumed from its latest
checkpoint, the summary table, and ``select``, the paper's packaging rule (the seed that explores deepest)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import TINY_TRAINER

import sb3_mo2.experiments.offline as oe
from sb3_mo2.options.policy import OptionPolicy


def _options(seed: int) -> OptionPolicy:
    torch.manual_seed(seed)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=4, net_arch=(8,), state_layout="point")
    options.metadata = {"method": "mo2", "seed": seed}
    return options


def test_select_packages_the_deepest_seed_and_records_why(tmp_path, monkeypatch):
    out = tmp_path / "runs"
    for seed in (0, 1, 2):
        _options(seed).save(out / f"mo2_a0.2_seed{seed}" / "options.pt")
    depths = {0: 3.0, 1: 5.5, 2: 5.5}  # a tie between seeds 1 and 2 goes to the lower seed

    def fake_depths(path, env_id, n_episodes, seed, variants):
        run_seed = int(Path(path).parent.name.rsplit("_seed", 1)[1])
        return {variant: {"depth_mean": depths[run_seed] + (variant != "plain")} for variant in variants}

    monkeypatch.setattr(oe, "exploration_depths", fake_depths)
    package = tmp_path / "pretrained"
    argv = ["select", "--out", str(out), "--names", "mo2_a0.2", "--episodes", "2", "--package", str(package)]
    assert oe.main([*argv, "--results", str(tmp_path / "sel.json")]) == 0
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
    path = tmp_path / "options.pt"
    _options(0).save(path)
    result = oe.exploration_depths(str(path), "sb3_mo2/PointMazeTransfer-v0", 1, 0, oe.DEPTH_VARIANTS)
    assert set(result) == set(oe.DEPTH_VARIANTS)
    for metrics in result.values():
        assert 0 <= metrics["depth_mean"] <= metrics["depth_max"] <= 40


def test_run_trains_from_the_config_resumes_by_step_and_summarises(pointmaze_dataset_id, tmp_path, capsys):
    config = tmp_path / "tiny.yml"
    tiny = {**TINY_TRAINER, "dataset": pointmaze_dataset_id, "method": "mo2", "total_steps": 4, "checkpoint_interval": 2}
    config.write_text(yaml.safe_dump(tiny))
    out = tmp_path / "runs"
    run = ["run", "--config", str(config), "--name", "ho2", "--method", "ho2", "--alpha", "0", "--out", str(out)]
    fast = ["--val-batches", "1", "--rollouts", "0", "--no-progress"]
    assert oe.main([*run, "--seed", "0", *fast]) == 0
    run_dir = out / "ho2_seed0"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert (metrics["method"], metrics["steps"], metrics["seed"], metrics["config"]) == ("ho2", 4, 0, "tiny.yml")
    assert OptionPolicy.load(run_dir / "options.pt").metadata["num_steps"] == 4
    assert set(torch.load(run_dir / "transition_model.pt", weights_only=True)) == set(
        torch.load(run_dir / "final_checkpoint.pt", weights_only=False)["transition_model"]["state_dict"]
    )
    assert oe.latest_checkpoint(run_dir / "checkpoints", "ho2").name == "ho2_checkpoint_4_steps.pt"
    capsys.readouterr()
    assert oe.main([*run, "--seed", "0"]) == 0
    assert "nothing to do" in capsys.readouterr().out
    # an interrupted run (checkpoints at steps 2 and 4, no metrics) resumes from the highest step, not the newest file
    second = out / "ho2_seed1"
    assert oe.main([*run, "--seed", "1", *fast, "--steps", "2"]) == 0
    (second / "metrics.json").unlink()
    from sb3_mo2.offline.run import ResumeMismatchError

    with pytest.raises(ResumeMismatchError, match=r"batch_size 4 \(the checkpoint's: 8\)"):  # not silently ignored
        oe.main([*run, "--seed", "1", *fast, "--steps", "4", "--batch-size", "4"])
    capsys.readouterr()
    assert oe.main([*run, "--seed", "1", *fast, "--steps", "4"]) == 0
    assert "at step 2" in capsys.readouterr().out
    assert json.loads((second / "metrics.json").read_text())["steps"] == 4
    assert oe.main(["summarise", "--out", str(out), "--results", str(tmp_path / "results")]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| run | likelihood | seeds | steps | switch_rate |") and table[2].startswith("| ho2 | ")
    assert "| 0,1 | 4 |" in table[2]
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == ["ho2_seed0.json", "ho2_seed1.json"]
