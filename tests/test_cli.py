"""The console script: `sb3-mo2 quickstart` on a small budget, and its parser."""

from __future__ import annotations

import pytest

from sb3_mo2.cli import build_parser, main


def test_quickstart_small(tmp_path):
    out = tmp_path / "qs"
    assert main(["quickstart", "--output-dir", str(out), "--steps", "3000", "--dataset-id", "sb3_mo2_test/qs-v0"]) == 0
    assert (out / "dataset.png").stat().st_size > 10_000
    # a second run reuses the dataset instead of failing on the existing id
    assert main(["quickstart", "--output-dir", str(out), "--steps", "3000", "--dataset-id", "sb3_mo2_test/qs-v0"]) == 0


def test_parser_defaults():
    args = build_parser().parse_args(["collect", "pointmaze-large"])
    assert args.steps == 1_000_000 and args.noise == 0.5 and args.dataset_id is None
    with pytest.raises(SystemExit):
        build_parser().parse_args([])
