"""sb3_mo2.experiments.gpu_antmaze at a tiny size on the CPU: parallel collection, a time budget, the results."""

from __future__ import annotations

import json

import minari
import pytest
import torch

from sb3_mo2.options.policy import OptionPolicy

TINY_SETTINGS = [
    "batch_size=4",
    "seq_len=20",
    "net_arch=[16,16]",
    "controller_component_size=8",
    "transition_net_arch=[16,16]",
    "low_level_torso=shared",
    "low_level_inputs=no_xy",
    "eval_interval=null",
    "total_steps=50",
]


@pytest.mark.slow
def test_gpu_script_collects_in_parallel_trains_and_brings_back_results(tmp_path):
    import sb3_mo2.experiments.gpu_antmaze as script

    torch.set_num_threads(1)
    result = script.main(
        [
            "--out", str(tmp_path / "out"), "--dataset", "sb3_mo2/antmaze-gputest-v0", "--collect-steps", "2000",
            "--shards", "2", "--minutes", "0.05", "--device", "cpu", "--eval-batches", "1", "--set", *TINY_SETTINGS,
        ]
    )  # fmt: skip
    dataset = minari.load_dataset("sb3_mo2/antmaze-gputest-v0")
    assert dataset.total_steps == 2000  # two shards of 1000 combined
    assert "sb3_mo2/antmaze-gputest-shard0-v0" not in minari.list_local_datasets()
    assert 1 <= result["num_steps"] <= 50 and result["device"] == "cpu"
    options = OptionPolicy.load(tmp_path / "out" / "options.pt")
    assert options.low_level.torso == "shared" and options.low_level.input_dims == list(range(2, 29))
    assert options.metadata["num_steps"] == result["num_steps"]
    written = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert {"switch_rate", "bc", "junction_lift"} <= set(written["metrics"])
    assert (tmp_path / "out" / "trainer.pt").is_file()


def test_overrides_are_read_as_yaml_and_bad_ones_are_refused():
    import sb3_mo2.experiments.gpu_antmaze as script

    assert script.parse_overrides(["net_arch=[64, 64]", "alpha=0.2", "device=cuda", "x=null"]) == {
        "net_arch": [64, 64],
        "alpha": 0.2,
        "device": "cuda",
        "x": None,
    }
    with pytest.raises(ValueError, match="--set takes key=value"):
        script.parse_overrides(["alpha"])
