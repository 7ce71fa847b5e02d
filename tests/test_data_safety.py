"""Nothing lost, nothing silent: failing saves, --overwrite, --steps, clashing runs, re-collected
datasets, Ctrl-C. (Packaging: test_packaging.py; the README: test_readme.py; pictures: test_figures.py.)"""

from __future__ import annotations

import importlib
import os
import signal
from pathlib import Path

import minari
import numpy as np
import pytest
import torch
import yaml
from conftest import TINY_TRAINER

from sb3_mo2.cli import main
from sb3_mo2.common.outputs import OutputError, atomic_torch_save, check_free_space
from sb3_mo2.offline.trainer import DatasetMismatchError, OfflineOptionTrainer
from sb3_mo2.options.policy import OptionPolicy

REPO = Path(__file__).resolve().parents[1]

TINY = {"method": "mo2", "total_steps": 3, **TINY_TRAINER}


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


@pytest.fixture
def tiny_config(pointmaze_dataset_id, tmp_path) -> Path:
    path = tmp_path / "tiny.yml"
    path.write_text(yaml.safe_dump({**TINY, "dataset": pointmaze_dataset_id}))
    return path


def train_argv(config: Path, *extra: str) -> list[str]:
    return ["train-options", "--config", str(config), "--no-progress", "--no-eval", *extra]


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1, err
    return err


def leftovers(directory: Path) -> list[str]:
    return sorted(str(p) for p in directory.rglob("*.tmp*"))


# ------------------------------------------------------------------------------------ 1. a failing final save
def test_unwritable_save_path_fails_before_training(tiny_config, tmp_path, capsys):
    assert main(train_argv(tiny_config, "--save-path", "/proc/opts.pt")) == 1
    captured = capsys.readouterr()
    assert "/proc" in captured.err and "training" not in captured.out  # refused before the dataset was loaded
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(train_argv(tiny_config, "--save-path", str(blocker / "opts.pt"))) == 1
    assert "is a file" in one_line_error(capsys)


def _failing_save(monkeypatch, fail_when: str) -> None:
    """torch.save that writes a few bytes and then fails like a full disk for targets containing ``fail_when``."""
    real_save = torch.save

    def save(obj, f, *args, **kwargs):
        if fail_when in os.fspath(f):
            with open(f, "wb") as handle:
                handle.write(b"partial")
            raise OSError(28, "No space left on device")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save)


def test_failing_options_file_keeps_the_checkpoint(tiny_config, tmp_path, monkeypatch, capsys):
    save = tmp_path / "run" / "opts.pt"
    _failing_save(monkeypatch, "opts.pt.tmp")
    assert main(train_argv(tiny_config, "--save-path", str(save))) == 1
    err = one_line_error(capsys)
    checkpoint = tmp_path / "run" / "opts_trainer.pt"
    assert "No space left on device" in err and str(save) in err and str(checkpoint) in err
    assert OptionPolicy.load(checkpoint).metadata["num_steps"] == 3  # the options are in the checkpoint
    assert not save.exists() and leftovers(tmp_path) == []


def test_failing_checkpoint_falls_back_and_names_the_resume(tiny_config, tmp_path, monkeypatch, capsys):
    import tempfile

    fallback_dir = tmp_path / "fallback"
    fallback_dir.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(fallback_dir))
    _failing_save(monkeypatch, "opts_trainer.pt.tmp")
    assert main(train_argv(tiny_config, "--save-path", str(tmp_path / "opts.pt"))) == 1
    err = one_line_error(capsys)
    (fallback,) = fallback_dir.glob("sb3_mo2_mo2_3_steps_*.pt")
    assert "opts_trainer.pt" in err and str(fallback) in err and "--resume" in err
    assert OfflineOptionTrainer.resume(fallback).num_steps == 3
    assert leftovers(tmp_path) == []


def test_atomic_save_cleans_up_and_says_what_failed(tmp_path, monkeypatch):
    def broken(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"x")
        raise RuntimeError("[enforce fail at inline_container.cc:747] . PytorchStreamWriter failed\nmore detail")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OutputError, match=r"could not write the trainer checkpoint .*PytorchStreamWriter failed$"):
        atomic_torch_save({"a": 1}, tmp_path / "c.pt", what="trainer checkpoint")
    assert list(tmp_path.iterdir()) == []


def test_too_little_free_space_is_reported_before_training(tmp_path):
    with pytest.raises(OutputError, match="not enough free space"):
        check_free_space(tmp_path, 10**18, "trainer checkpoint")


# ----------------------------------------------------------------- 2. collect --overwrite keeps the old dataset
def test_overwrite_keeps_the_old_dataset_until_the_new_one_is_written(monkeypatch, capsys, minari_root):
    from sb3_mo2.data.controllers import WaypointController

    collect_module = importlib.import_module("sb3_mo2.data.collect")

    dataset_id = "sb3_mo2_test/overwrite-v0"
    argv = ["collect", "pointmaze-large", "--steps", "1000", "--dataset-id", dataset_id, "--no-progress"]
    assert main(argv) == 0
    real_act = WaypointController.act
    calls = {"n": 0}

    def act_then_kill(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 500:
            raise KeyboardInterrupt  # a kill mid-collection
        return real_act(self, *args, **kwargs)

    monkeypatch.setattr(WaypointController, "act", act_then_kill)
    assert main([*argv[:3], "1500", *argv[4:], "--overwrite"]) == 130
    assert minari.load_dataset(dataset_id).total_steps == 1000  # the old one is still there
    monkeypatch.setattr(WaypointController, "act", real_act)

    def failing_write(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(collect_module, "_create_dataset", failing_write)
    assert main([*argv[:3], "1500", *argv[4:], "--overwrite"]) == 1
    assert "No space left" in capsys.readouterr().err
    assert minari.load_dataset(dataset_id).total_steps == 1000
    monkeypatch.undo()

    assert main([*argv[:3], "1500", *argv[4:], "--overwrite"]) == 0
    assert minari.load_dataset(dataset_id).total_steps == 1500
    assert minari.load_dataset(dataset_id).id == dataset_id
    assert [p.name for p in Path(minari_root).iterdir() if p.name.startswith(".")] == []  # no staging folders left


# ------------------------------------------------------------------------------------ 3. --steps means one thing
@pytest.mark.parametrize("steps", ["-5", "0", "2.5", "many"])
def test_non_positive_steps_are_rejected(tiny_config, tmp_path, monkeypatch, capsys, steps):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(train_argv(tiny_config, "--steps", steps))
    assert exit_info.value.code == 2
    assert "--steps: must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "options_mo2.pt").exists()


def test_config_total_steps_zero_and_resume_below_the_count_are_errors(tiny_config, tmp_path, capsys):
    config = yaml.safe_load(tiny_config.read_text())
    zero = tmp_path / "zero.yml"
    zero.write_text(yaml.safe_dump({**config, "total_steps": 0}))
    assert main(train_argv(zero, "--save-path", str(tmp_path / "z.pt"))) == 1
    assert "total_steps must be >= 1" in one_line_error(capsys)
    assert main(train_argv(tiny_config, "--save-path", str(tmp_path / "a.pt"))) == 0
    before = (tmp_path / "a_trainer.pt").read_bytes()
    capsys.readouterr()
    resume = ["train-options", "--resume", str(tmp_path / "a_trainer.pt"), "--save-path", str(tmp_path / "a.pt")]
    assert main([*resume, "--steps", "3", "--no-progress", "--no-eval"]) == 1
    assert "at step 3 already" in one_line_error(capsys)
    assert (tmp_path / "a_trainer.pt").read_bytes() == before


# ------------------------------------------------------------------------- 4. results are not overwritten silently
def test_a_second_run_in_the_same_folder_is_refused(tiny_config, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(train_argv(tiny_config)) == 0
    first = (tmp_path / "options_mo2.pt").read_bytes()
    capsys.readouterr()
    assert main(train_argv(tiny_config, "--seed", "1")) == 1
    err = one_line_error(capsys)
    assert "options_mo2_trainer.pt" in err and "exists already" in err and "--overwrite" in err
    assert (tmp_path / "options_mo2.pt").read_bytes() == first
    assert main(train_argv(tiny_config, "--seed", "1", "--overwrite")) == 0
    assert (tmp_path / "options_mo2.pt").read_bytes() != first
    # resuming a run may replace that run's own files
    assert main(["train-options", "--resume", "options_mo2_trainer.pt", "--steps", "4", "--no-progress", "--no-eval"]) == 0
    assert OptionPolicy.load(tmp_path / "options_mo2.pt").metadata["num_steps"] == 4


def test_periodic_checkpoints_of_an_earlier_run_are_not_overwritten(tiny_config, tmp_path, capsys):
    config = yaml.safe_load(tiny_config.read_text())
    periodic = tmp_path / "periodic.yml"
    periodic.write_text(yaml.safe_dump({**config, "checkpoint_interval": 2, "checkpoint_dir": str(tmp_path / "ckpt")}))
    assert main(train_argv(periodic, "--save-path", str(tmp_path / "a.pt"))) == 0
    assert (tmp_path / "ckpt" / "mo2_checkpoint_2_steps.pt").is_file()
    capsys.readouterr()
    assert main(train_argv(periodic, "--save-path", str(tmp_path / "b.pt"))) == 1
    err = one_line_error(capsys)
    assert "ckpt" in err and "mo2_checkpoint_2_steps.pt" in err and "--overwrite" in err
    assert not (tmp_path / "b.pt").exists()
    assert main(train_argv(periodic, "--save-path", str(tmp_path / "b.pt"), "--checkpoint-dir", str(tmp_path / "c2"))) == 0


# ------------------------------------------------------------------ 5. resume refuses a re-collected dataset
def _write_random_dataset(writer, dataset_id: str, seed: int, n_episodes: int = 4) -> None:
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        xy = np.cumsum(rng.normal(0, 0.05, size=(31, 2)), axis=0)
        episodes.append(
            {
                "observation": np.concatenate([xy, rng.normal(size=(31, 2))], axis=1),
                "achieved_goal": xy,
                "actions": rng.uniform(-1, 1, size=(30, 2)),
            }
        )
    writer(dataset_id, episodes)


def test_resume_refuses_a_dataset_recollected_under_the_same_id(minari_writer, tmp_path, capsys):
    dataset_id = "sb3_mo2_test/fingerprint-v0"
    _write_random_dataset(minari_writer, dataset_id, seed=0)
    settings = {k: v for k, v in TINY.items() if k not in ("method", "total_steps")}
    trainer = OfflineOptionTrainer(dataset_id, "mo2", **settings)
    trainer.learn(2, progress_bar=False)
    checkpoint = trainer.save(tmp_path / "run_trainer.pt")
    fingerprint = torch.load(checkpoint, weights_only=False)["dataset_fingerprint"]
    assert fingerprint["episodes"] == 4 and fingerprint["steps"] == 120 and len(fingerprint["sample_sha256"]) == 64
    assert OfflineOptionTrainer.resume(checkpoint).num_steps == 2  # the same data: fine

    minari.delete_dataset(dataset_id)
    _write_random_dataset(minari_writer, dataset_id, seed=1)  # re-collected: same id, same size, other data
    with pytest.raises(DatasetMismatchError, match=r"sample_sha256 .* allow_dataset_change=True"):
        OfflineOptionTrainer.resume(checkpoint)
    argv = ["train-options", "--resume", checkpoint, "--steps", "3", "--no-progress", "--no-eval"]
    assert main([*argv, "--save-path", str(tmp_path / "run.pt")]) == 1
    assert "--allow-dataset-change" in one_line_error(capsys)
    assert not (tmp_path / "run.pt").exists()
    assert main([*argv, "--save-path", str(tmp_path / "run.pt"), "--allow-dataset-change"]) == 0
    assert OptionPolicy.load(tmp_path / "run.pt").metadata["num_steps"] == 3


# ------------------------------------------------------------------------------- 6. Ctrl-C saves a checkpoint
def test_ctrl_c_saves_a_checkpoint_and_prints_the_resume_command(tiny_config, tmp_path, monkeypatch, capsys):
    handler_before = signal.getsignal(signal.SIGINT)
    config = yaml.safe_load(tiny_config.read_text())
    five = tmp_path / "five.yml"
    five.write_text(yaml.safe_dump({**config, "total_steps": 5}))
    assert main(train_argv(five, "--save-path", str(tmp_path / "straight.pt"))) == 0

    real_step = OfflineOptionTrainer.train_step

    def step_then_ctrl_c(self):
        stats = real_step(self)
        if self.num_steps == 2:  # during the third step
            os.kill(os.getpid(), signal.SIGINT)
        return stats

    monkeypatch.setattr(OfflineOptionTrainer, "train_step", step_then_ctrl_c)
    capsys.readouterr()
    assert main(train_argv(five, "--save-path", str(tmp_path / "cut.pt"))) == 130
    err = one_line_error(capsys)
    checkpoint = tmp_path / "cut_trainer.pt"
    assert "interrupted at step 3 of 5" in err and f"--resume {checkpoint} --steps 5" in err
    assert OptionPolicy.load(checkpoint).metadata["num_steps"] == 3
    monkeypatch.undo()
    resume = ["train-options", "--resume", str(checkpoint), "--steps", "5", "--save-path", str(tmp_path / "cut.pt")]
    assert main([*resume, "--no-progress", "--no-eval"]) == 0
    straight = OptionPolicy.load(tmp_path / "straight.pt").state_dict()
    resumed = OptionPolicy.load(tmp_path / "cut.pt").state_dict()
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)  # bitwise the same run
    assert signal.getsignal(signal.SIGINT) is handler_before  # the handler is restored
