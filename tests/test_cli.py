"""The console script: quickstart on a small budget, train-options / evaluate-options, and the parser."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sb3_mo2.cli import QUICKSTART_TRAINER_SETTINGS, build_parser, main

REPO = Path(__file__).resolve().parents[1]


def test_quickstart_small(tmp_path, capsys):
    out = tmp_path / "qs"
    argv = [
        "quickstart",
        "--output-dir",
        str(out),
        "--steps",
        "3000",
        "--train-steps",
        "4",
        "--dataset-id",
        "sb3_mo2_test/qs-v0",
        "--no-progress",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "switch_rate" in printed and "junction_lift" in printed and "ce" in printed
    for name in ("dataset.png", "option_rollout.png"):
        assert (out / name).stat().st_size > 10_000
    from sb3_mo2.options.policy import OptionPolicy

    assert OptionPolicy.load(out / "options_mo2.pt").num_options == 4
    # a second run reuses the dataset instead of failing on the existing id
    assert main(argv) == 0
    assert "exists already" in capsys.readouterr().out


def test_quickstart_uses_the_cpu_setting_of_the_zoo_config():
    config = yaml.safe_load((REPO / "zoo_configs" / "options_pointmaze_cpu.yml").read_text())
    for key, value in QUICKSTART_TRAINER_SETTINGS.items():
        assert config[key] == value, key


def test_train_then_evaluate_options(pointmaze_dataset_id, tmp_path, capsys):
    save = tmp_path / "opts.pt"
    argv = [
        "train-options",
        "--method",
        "ho2",
        "--dataset",
        pointmaze_dataset_id,
        "--config",
        str(REPO / "zoo_configs" / "options_pointmaze_cpu.yml"),
        "--steps",
        "3",
        "--save-path",
        str(save),
        "--no-progress",
        "--no-eval",
        "--tensorboard-log",
        str(tmp_path / "tb"),
    ]
    assert main(argv) == 0
    assert save.is_file() and (tmp_path / "opts_trainer.pt").is_file()
    capsys.readouterr()
    exploration = ["--exploration-episodes", "1", "--exploration-steps", "100", "--stall-resets", "1"]
    assert main(["evaluate-options", str(save), "--val-batches", "1", "--rollouts", "1", *exploration]) == 0
    table = capsys.readouterr().out
    assert "switch_rate" in table and "ce" in table
    assert "turn_lift" in table and "exploration_depth" in table and "stalled_options" in table
    # resuming continues the count
    assert (
        main(
            [
                "train-options",
                "--resume",
                str(tmp_path / "opts_trainer.pt"),
                "--steps",
                "5",
                "--save-path",
                str(tmp_path / "opts2.pt"),
                "--no-progress",
                "--no-eval",
            ]
        )
        == 0
    )
    from sb3_mo2.options.policy import OptionPolicy

    assert OptionPolicy.load(tmp_path / "opts2.pt").metadata["num_steps"] == 5


def test_cli_errors_are_clear(tmp_path, capsys):
    assert main(["train-options", "--method", "mo2", "--steps", "3"]) == 1
    assert "name a dataset" in capsys.readouterr().err
    not_options = tmp_path / "x.pt"
    not_options.write_bytes(b"not a torch file")
    assert main(["evaluate-options", str(not_options)]) == 1
    assert "is not an sb3-mo2 file" in capsys.readouterr().err


def test_parser_defaults():
    args = build_parser().parse_args(["collect", "pointmaze-large"])
    assert args.steps == 1_000_000 and args.noise is None and args.dataset_id is None  # None: the collector's default
    import inspect

    from sb3_mo2.ant.collect import collect_antmaze_dataset
    from sb3_mo2.data.collect import collect_pointmaze_dataset

    assert inspect.signature(collect_pointmaze_dataset).parameters["noise"].default == 0.5  # D4RL's noisy Maze2D
    assert inspect.signature(collect_antmaze_dataset).parameters["noise"].default == 0.1
    with pytest.raises(SystemExit):
        build_parser().parse_args([])
