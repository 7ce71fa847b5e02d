"""The small JSON result files the benchmarks write: rows plus the exact command that reproduces them."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

from sb3_mo2.common.result_files import write_result_rows


def test_result_file_holds_the_rows_and_a_command_that_splits_back(tmp_path: Path) -> None:
    argv = ["--options", "pretrained:antmaze_mo2", "--json", "out dir/rows.json"]
    rows = [{"option": 0, "flipped": 3}, {"option": 1, "flipped": None}]
    path = write_result_rows(tmp_path / "nested" / "rows.json", "benchmarks/ant_option_flips.py", argv, rows)
    assert path == tmp_path / "nested" / "rows.json"
    data = json.loads(path.read_text())
    assert data["rows"] == rows
    # a path with a space survives: the recorded command re-runs the same arguments
    assert shlex.split(data["command"]) == ["python", "benchmarks/ant_option_flips.py", *argv]


def test_without_argv_the_command_is_this_processs_arguments(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr("sys.argv", ["exploration_depth.py", "--env", "ant", "--episodes", "3"])
    path = write_result_rows(tmp_path / "rows.json", "benchmarks/exploration_depth.py", None, [])
    assert json.loads(path.read_text())["command"] == "python benchmarks/exploration_depth.py --env ant --episodes 3"
