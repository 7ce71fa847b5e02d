"""sb3_mo2.experiments.ant_bc_gait: BC of the ant collector's data, with and without the replayed walker command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sb3_mo2.ant.collect import collect_antmaze_dataset
from sb3_mo2.ant.walker import AntWalker

DATASET_ID = "sb3_mo2_test/ant-bc-gait-v0"


@pytest.fixture(scope="module")
def ant_dataset(minari_root: str) -> str:
    walker = AntWalker.load()
    collect_antmaze_dataset(
        DATASET_ID, n_steps=1500, seed=1, noise=0.1, max_episode_steps=500, walker=walker, progress_bar=False
    )
    return DATASET_ID


def test_rows_report_the_expert_and_both_inputs(ant_dataset: str, tmp_path: Path) -> None:
    import sb3_mo2.experiments.ant_bc_gait as script

    out = tmp_path / "bc.json"
    argv = ["--dataset", ant_dataset, "--steps", "2", "4", "--batch", "64", "--goals", "1", "--episodes", "1"]
    rows = script.main([*argv, "--episode-steps", "30", "--json", str(out)])
    assert [(r["input"], r["steps"]) for r in rows] == [
        ("expert (walker)", None),
        ("state+command", 2),
        ("state+command", 4),
        ("state", 2),
        ("state", 4),
    ]
    # the noise floor: the walker's replayed actions plus N(0, 0.1) noise score about 8 * (log N(0; 0, 0.1) - 1/2)
    assert rows[0]["val_log_lik"] == pytest.approx(8 * (-np.log(0.1) - 0.5 * np.log(2 * np.pi) - 0.5), abs=0.6)
    for r in rows[1:]:
        assert r["val_log_lik"] < rows[0]["val_log_lik"]  # four gradient steps are far from the expert
    for r in rows[1:3]:
        assert 0.0 <= r["success"] <= 1.0 and 0.0 <= r["flip_rate"] <= 1.0
    for r in rows[3:]:
        assert 0.0 <= r["flip_fraction"] <= 1.0 and r["distance_median"] >= 0.0
    saved = json.loads(out.read_text())
    assert saved["rows"] == json.loads(json.dumps(rows)) and "benchmarks/ant_bc_gait.py" in saved["command"]


def test_steps_must_increase(ant_dataset: str) -> None:
    import sb3_mo2.experiments.ant_bc_gait as script

    with pytest.raises(SystemExit):
        script.main(["--dataset", ant_dataset, "--steps", "8", "4"])
