"""The console script: quickstart on a small budget, train-options / evaluate-options, and the parser."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import TINY_TRAINER

from sb3_mo2.cli import QUICKSTART_TRAINER_SETTINGS, build_parser, main

REPO = Path(__file__).resolve().parents[1]


QUICKSTART_SMALL = ["--steps", "3000", "--train-steps", "4", "--dataset-id", "sb3_mo2_test/qs-v0", "--no-progress"]


def test_quickstart_small(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "qs"
    argv = [
        "quickstart",
        "--output-dir",
        str(out),
        *QUICKSTART_SMALL,
        "--transfer-decisions",
        "40",
        "--transfer-episodes",
        "1",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "switch_rate" in printed and "junction_lift" in printed and "ce" in printed
    verdicts = [line for line in printed.splitlines() if line.startswith("verdict: ")]
    assert len(verdicts) == 1, printed  # 4 gradient steps: the verdict says what fell short, and what to do
    assert verdicts[0].startswith("verdict: not there yet: ") and "--train-steps" in verdicts[0]
    assert "of 1 greedy episodes reach the goal" in verdicts[0]
    assert any(
        line.startswith("what to expect at this compute (4 gradient steps x 32 snippets") for line in printed.splitlines()
    )
    for name in ("dataset.png", "option_switches.png", "transfer.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert "docs/" not in printed and "benchmarks/" not in printed  # a wheel install has neither
    from sb3_mo2.options.policy import OptionPolicy

    assert OptionPolicy.load(out / "options_mo2.pt").num_options == 4
    assert not (out / "checkpoints").exists()  # no periodic checkpoints to leave behind

    # a rerun reuses the dataset and says with which parameters; files of the earlier run that this one does not
    # write again are removed (here: the transfer picture, and what earlier releases wrote)
    (out / "option_rollout.png").write_bytes(b"an earlier release's picture")
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "mo2_checkpoint_1000_steps.pt").write_bytes(b"an earlier release's checkpoint")
    assert main(["quickstart", "--output-dir", str(out), *QUICKSTART_SMALL, "--no-transfer"]) == 0
    printed = capsys.readouterr().out
    assert "[1/5] reusing sb3_mo2_test/qs-v0" in printed and "3000 steps, seed 0, collected earlier" in printed
    assert "removed from an earlier quickstart run" in printed and "transfer.png" in printed
    assert not (out / "transfer.png").exists() and not (out / "transfer_mpo.zip").exists()
    assert not (out / "option_rollout.png").exists()
    assert not (out / "checkpoints").exists()
    assert "[5/5] transfer: skipped (--no-transfer)" in printed


def test_quickstart_dataset_is_keyed_by_its_parameters(pointmaze_dataset_id, capsys):
    import argparse

    from sb3_mo2.cli.quickstart import _quickstart_dataset
    from sb3_mo2.data.collect import validate_dataset_id
    from sb3_mo2.quickstart import quickstart_dataset_id

    ids = {quickstart_dataset_id(steps, seed) for steps in (100_000, 20_000, 12_345) for seed in (0, 3, -1)}
    assert len(ids) == 9 and quickstart_dataset_id(100_000, 0) == "sb3_mo2/pointmaze-large-quickstart-100k-seed0-v0"
    for dataset_id in ids:
        validate_dataset_id(dataset_id)
    # an explicit --dataset-id of other parameters is reused, and the command says so
    args = argparse.Namespace(dataset_id=pointmaze_dataset_id, steps=5000, seed=3, no_progress=True)
    assert _quickstart_dataset(args).total_steps == 20_000
    printed = capsys.readouterr().out
    assert f"reusing {pointmaze_dataset_id}" in printed and "20000 steps, seed 0" in printed
    assert "not collected with --steps 5000 --seed 3" in printed


def test_quickstart_verdict_says_what_worked_and_what_did_not():
    from sb3_mo2.quickstart import TransferResult, expectation_line, quickstart_verdict

    untrained = {"bc": -16.7, "switch_rate": 0.49}
    trained = {"bc": -1.4, "switch_rate": 0.03}
    trips = [{"options": [0] * 30 + [1] * 30, "switches": [30]}]  # 60 steps in 2 segments
    solved = TransferResult(decisions=4000, primitive_steps=200_000, successes=10, episodes=10)
    passed, line = quickstart_verdict(untrained, trained, trips, solved)
    assert passed and line.startswith("verdict: it worked: ") and "\n" not in line
    assert "-16.70 untrained -> -1.40" in line and "runs 30 steps" in line and "10 of 10 greedy episodes" in line
    unsolved = TransferResult(decisions=40, primitive_steps=2000, successes=0, episodes=10)
    choppy = [{"options": [0, 1] * 10, "switches": list(range(1, 20))}]
    passed, line = quickstart_verdict(untrained, {"bc": -16.6, "switch_rate": 0.45}, choppy, unsolved)
    assert not passed and line.startswith("verdict: not there yet: ")
    assert "--train-steps" in line and "switch every 1.0 steps" in line and "--transfer-decisions" in line
    passed, line = quickstart_verdict(untrained, trained)  # no trips, no transfer: the switch rate decides
    assert passed and "switch rate 0.030" in line
    assert "4000 gradient steps x 32 snippets, 0.05% of the paper's" in expectation_line(4000, 32)


def test_most_likely_options_is_the_best_option_sequence():
    import itertools

    import numpy as np

    from sb3_mo2.quickstart import most_likely_options

    rng = np.random.default_rng(0)
    steps, m = 6, 3
    log_pi_low, controller, termination = (rng.normal(size=(steps, m)) * 2 for _ in range(3))
    log_pi_c = controller - np.logaddexp.reduce(controller, axis=1, keepdims=True)
    log_beta, log_stay = -np.logaddexp(0, -termination), -np.logaddexp(0, termination)

    def log_joint(path):  # HO2's model: o_0 ~ pi^C; at s_t terminate with beta(s_t, o_{t-1}), then pi^C picks
        total = log_pi_c[0, path[0]] + log_pi_low[0, path[0]]
        for t in range(1, steps):
            prev, o = path[t - 1], path[t]
            switch = log_beta[t, prev] + log_pi_c[t, o]
            total += (np.logaddexp(log_stay[t, prev], switch) if o == prev else switch) + log_pi_low[t, o]
        return total

    best = max(itertools.product(range(m), repeat=steps), key=log_joint)
    assert most_likely_options(log_pi_low, controller, termination).tolist() == list(best)


def test_quickstart_reads_the_cpu_setting_from_the_zoo_config_by_name():
    from sb3_mo2.cli import QUICKSTART_CONFIG, quickstart_trainer_settings

    config = yaml.safe_load((REPO / "zoo_configs" / f"{QUICKSTART_CONFIG}.yml").read_text())
    assert quickstart_trainer_settings() == QUICKSTART_TRAINER_SETTINGS
    # the config's learning settings, without where the run logs (the quickstart writes into its own folder)
    assert {k: config[k] for k in QUICKSTART_TRAINER_SETTINGS} == QUICKSTART_TRAINER_SETTINGS
    assert QUICKSTART_TRAINER_SETTINGS["batch_size"] == 32 and QUICKSTART_TRAINER_SETTINGS["total_steps"] == 4000
    assert not {"dataset", "checkpoint_dir", "tensorboard_log", "device", "seed"} & set(QUICKSTART_TRAINER_SETTINGS)
    assert build_parser().parse_args(["quickstart"]).train_steps == config["total_steps"]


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
    assert f"{save}: pi^L: separate torsos" in table  # the options' low-level settings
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


# ------------------------------------------------------------------------------------------ resuming a run
TINY_RUN = {"method": "mo2", **TINY_TRAINER}


@pytest.fixture
def tiny_run_config(pointmaze_dataset_id, tmp_path) -> Path:
    path = tmp_path / "tiny.yml"
    path.write_text(yaml.safe_dump({**TINY_RUN, "dataset": pointmaze_dataset_id, "total_steps": 6}))
    return path


def _printed_command(text: str, prefix: str = "sb3-mo2 train-options ") -> list[str]:
    """The ``sb3-mo2 train-options ...`` command in a message, as the arguments of ``main``."""
    import shlex

    command = text[text.index(prefix) :].split(";")[0]
    return shlex.split(command)[1:]


@pytest.mark.usefixtures("restore_torch_threads")
def test_ctrl_c_prints_a_resume_command_that_keeps_every_flag(tiny_run_config, tmp_path, monkeypatch, capsys):
    import os
    import signal

    from sb3_mo2.offline.trainer import OfflineOptionTrainer
    from sb3_mo2.options.policy import OptionPolicy

    monkeypatch.chdir(tmp_path)
    flags = ["--save-path", "runs/int.pt", "--tensorboard-log", "tb dir", "--num-threads", "2", "--no-eval", "--no-progress"]
    real_step = OfflineOptionTrainer.train_step

    def step_then_ctrl_c(self):
        stats = real_step(self)
        if self.num_steps == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return stats

    monkeypatch.setattr(OfflineOptionTrainer, "train_step", step_then_ctrl_c)
    assert main(["train-options", "--config", str(tiny_run_config), *flags]) == 130
    err = capsys.readouterr().err
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    resume = _printed_command(err)
    assert resume[:4] == ["train-options", "--resume", "runs/int_trainer.pt", "--steps"] and resume[4] == "6"
    for flag in ("--save-path", "runs/int.pt", "--tensorboard-log", "tb dir", "--num-threads", "2", "--no-eval"):
        assert flag in resume, flag
    assert main(resume) == 0  # the printed command, as printed
    assert OptionPolicy.load(tmp_path / "runs" / "int.pt").metadata["num_steps"] == 6
    assert not list(tmp_path.glob("options_mo2*.pt"))  # nothing written where the first run did not write
    # without --save-path a resume from <stem>_trainer.pt writes <stem>.pt, the run's own options file
    assert main(["train-options", "--resume", "runs/int_trainer.pt", "--steps", "7", "--no-eval", "--no-progress"]) == 0
    assert OptionPolicy.load(tmp_path / "runs" / "int.pt").metadata["num_steps"] == 7
    assert not list(tmp_path.glob("options_mo2*.pt"))


@pytest.mark.usefixtures("restore_torch_threads")
def test_after_a_crash_the_rerun_points_to_the_latest_periodic_checkpoint(tiny_run_config, tmp_path, monkeypatch, capsys):
    import torch

    from sb3_mo2.offline.trainer import OfflineOptionTrainer
    from sb3_mo2.options.policy import OptionPolicy

    monkeypatch.chdir(tmp_path)
    config = yaml.safe_load(tiny_run_config.read_text())
    periodic = tmp_path / "periodic.yml"
    periodic.write_text(yaml.safe_dump({**config, "checkpoint_interval": 2, "checkpoint_dir": "ckpt"}))
    argv = ["train-options", "--config", str(periodic), "--save-path", "run.pt", "--no-eval", "--no-progress"]
    assert main([*argv, "--save-path", "straight.pt", "--checkpoint-dir", "straight_ckpt"]) == 0

    real_step = OfflineOptionTrainer.train_step

    def crash_at_step_five(self):
        if self.num_steps == 4:
            raise RuntimeError("killed")  # as a kill -9: only the periodic checkpoints of steps 2 and 4 remain
        return real_step(self)

    monkeypatch.setattr(OfflineOptionTrainer, "train_step", crash_at_step_five)
    with pytest.raises(RuntimeError, match="killed"):
        main(argv)
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["mo2_checkpoint_2_steps.pt", "mo2_checkpoint_4_steps.pt"]
    capsys.readouterr()
    assert main(argv) == 1  # the original command again: refused, with the way on
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert "latest at step 4" in err and "--overwrite" in err
    resume = _printed_command(err)
    assert resume[:5] == ["train-options", "--resume", "ckpt/mo2_checkpoint_4_steps.pt", "--steps", "6"]
    assert "run.pt" in resume
    assert main(resume) == 0
    straight = OptionPolicy.load(tmp_path / "straight.pt").state_dict()
    resumed = OptionPolicy.load(tmp_path / "run.pt").state_dict()
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)  # the run continued exactly

    # the same command once more: the run is complete; the message says how to train it further
    assert main(argv) == 1
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert "'run_trainer.pt' exists already (an earlier run's result, at step 6)" in err and "--overwrite" in err
    assert "--resume run_trainer.pt --steps <more than 6> --save-path run.pt" in err


@pytest.mark.usefixtures("restore_torch_threads")
def test_resume_refuses_flags_and_config_values_that_disagree_with_the_checkpoint(
    tiny_run_config, tmp_path, monkeypatch, capsys
):
    import torch

    from sb3_mo2.options.policy import OptionPolicy

    monkeypatch.chdir(tmp_path)
    quiet = ["--no-eval", "--no-progress"]
    first = ["train-options", "--config", str(tiny_run_config), "--alpha", "0.5", "--seed", "1", *quiet]
    assert main([*first, "--steps", "3", "--save-path", "a.pt"]) == 0
    assert main([*first, "--save-path", "straight.pt"]) == 0  # the same run without a break (6 steps)
    other = tmp_path / "other.yml"
    other.write_text(yaml.safe_dump({**yaml.safe_load(tiny_run_config.read_text()), "batch_size": 4}))
    resume = ["train-options", "--resume", "a_trainer.pt", "--steps", "6", *quiet]
    for flags, named in [
        (["--alpha", "0.2"], "--alpha 0.2 (the checkpoint's: 0.5) disagree"),
        (["--method", "ho2", "--seed", "2"], "--method 'ho2' (the checkpoint's: 'mo2'), --seed 2 (the checkpoint's: 1)"),
        (["--config", str(other)], "--config's batch_size 4 (the checkpoint's: 8)"),
    ]:
        capsys.readouterr()
        assert main([*resume, *flags]) == 1
        (err,) = capsys.readouterr().err.strip().splitlines()
        assert named in err and err.startswith("error: a_trainer.pt: a resumed run keeps its checkpoint's settings"), err
    assert OptionPolicy.load(tmp_path / "a.pt").metadata["num_steps"] == 3  # refused before anything was trained
    # the run's own config and flags agree (its likelihood "auto", eval_interval None as the trainer resolved them;
    # the device may change), and the resumed run ends bitwise where the uninterrupted one did
    assert main([*resume, "--config", str(tiny_run_config), "--alpha", "0.5", "--seed", "1", "--device", "cpu"]) == 0
    straight = OptionPolicy.load(tmp_path / "straight.pt").state_dict()
    resumed = OptionPolicy.load(tmp_path / "a.pt").state_dict()
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)


@pytest.mark.usefixtures("restore_torch_threads")
def test_keep_checkpoints_prunes_the_older_periodic_checkpoints(tiny_run_config, tmp_path, monkeypatch):
    from sb3_mo2.offline.trainer import OfflineOptionTrainer

    monkeypatch.chdir(tmp_path)
    config = yaml.safe_load(tiny_run_config.read_text())
    periodic = tmp_path / "periodic.yml"
    periodic.write_text(yaml.safe_dump({**config, "checkpoint_interval": 1, "checkpoint_dir": "ckpt"}))
    argv = ["train-options", "--config", str(periodic), "--no-eval", "--no-progress", "--keep-checkpoints", "2"]
    assert main(argv) == 0
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["mo2_checkpoint_5_steps.pt", "mo2_checkpoint_6_steps.pt"]
    # the setting is part of the run: a resume keeps pruning
    trainer = OfflineOptionTrainer.resume(tmp_path / "options_mo2_trainer.pt")
    assert trainer.keep_checkpoints == 2
    trainer.learn(8, progress_bar=False)
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["mo2_checkpoint_7_steps.pt", "mo2_checkpoint_8_steps.pt"]
    # a longer earlier run's checkpoints beyond the current step are not this run's to delete
    (tmp_path / "ckpt" / "mo2_checkpoint_100_steps.pt").write_bytes(b"x")
    trainer.learn(9, progress_bar=False)
    names = sorted(p.name for p in (tmp_path / "ckpt").iterdir())
    assert names == ["mo2_checkpoint_100_steps.pt", "mo2_checkpoint_8_steps.pt", "mo2_checkpoint_9_steps.pt"]


def test_help_texts_point_only_at_what_an_installed_package_has():
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, sub in subparsers.choices.items():
        texts = [sub.description or "", *(action.help or "" for action in sub._actions)]
        for text in texts:
            for folder in ("docs/", "benchmarks/", "notebooks/"):  # not in a wheel
                assert folder not in text, f"{name}: {text}"


@pytest.mark.usefixtures("restore_torch_threads")
def test_evaluate_options_takes_packaged_options(pointmaze_dataset_id, capsys):
    argv = ["evaluate-options", "pretrained:pointmaze_ho2-lim", "--dataset", pointmaze_dataset_id, "--val-batches", "1"]
    assert main([*argv, "--exploration-episodes", "0", "--stall-resets", "0"]) == 0
    printed = capsys.readouterr().out
    assert "pretrained:pointmaze_ho2-lim holds no p~T" in printed and "switch_rate" in printed
    assert main(["evaluate-options", "pretrained:nothing"]) == 1
    assert "no packaged options named 'nothing'; available: " in capsys.readouterr().err
