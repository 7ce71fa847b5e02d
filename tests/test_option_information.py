"""sb3_mo2.experiments.information: what options encode (cell vs heading), its estimators against analytic values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

import sb3_mo2.experiments.information as oi
from sb3_mo2.options.policy import OptionPolicy


def test_mutual_information_and_entropy_match_analytic_values():
    labels = np.repeat(np.arange(4), 25)
    assert oi.entropy(labels) == pytest.approx(math.log(4))
    assert oi.mutual_information(labels, labels) == pytest.approx(math.log(4))  # I(X; X) = H(X)
    assert oi.mutual_information(labels, labels * 7 + 3) == pytest.approx(math.log(4))  # relabelling changes nothing
    x, y = np.meshgrid(np.arange(4), np.arange(3), indexing="ij")  # every pair once: independent
    assert oi.mutual_information(x.ravel(), y.ravel()) == pytest.approx(0.0, abs=1e-12)
    # one bit shared: y = x mod 2 with x uniform over 4 labels
    assert oi.mutual_information(labels, labels % 2) == pytest.approx(math.log(2))


def test_headings_are_compass_directions_of_the_displacement():
    steps = {0: (0.1, 0.02), 1: (-0.1, 0.0), 2: (0.01, 0.1), 3: (0.0, -0.2), 4: (0.001, 0.001)}
    for label, (dx, dy) in steps.items():
        xy = np.cumsum(np.tile([[dx, dy]], (12, 1)), axis=0)[None]  # one snippet moving steadily
        heads = oi.headings(xy, horizon=2)
        assert heads.shape == (1, 10) and (heads == label).all(), (label, heads)


def test_option_information_runs_on_a_dataset_and_respects_the_bounds(tmp_path, pointmaze_dataset_id):
    torch.manual_seed(0)
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], num_options=4, net_arch=(8,), state_layout="point")
    options.metadata = {"method": "mo2", "seed": 0, "dataset_id": pointmaze_dataset_id, "seq_len": 20, "num_steps": 0}
    path = tmp_path / "options.pt"
    options.save(path)
    out = tmp_path / "info.json"
    rows = oi.main(["--options", str(path), "--batches", "2", "--horizon", "5", "--json", str(out)])
    row = rows[0]
    assert row["steps_measured"] == 2 * 64 * (20 - 5)
    assert 0 <= row["mi_heading"] <= min(row["option_entropy"], row["heading_entropy"]) + 1e-9
    assert row["mi_cell"] <= row["mi_cell_heading"] + 1e-9  # more conditioning never loses information
    assert sum(row["usage"]) == pytest.approx(1.0, abs=1e-3)
    saved = json.loads(out.read_text())
    assert saved["rows"] == rows and saved["command"].startswith("python benchmarks/option_information.py")
    with pytest.raises(ValueError, match="horizon"):
        oi.option_information(str(path), n_batches=1, horizon=20)
