"""sb3_mo2.offline.run.OfflineRun: the one lifecycle of an offline run (build or resume, learn with a reporting hook,
save, evaluate) that train-options, the offline experiment and the sweeps share."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY_TRAINER

from sb3_mo2.offline.run import RUN_FILES, OfflineRun, ResumeMismatchError


@pytest.fixture
def config(pointmaze_dataset_id) -> dict:
    return {**TINY_TRAINER, "dataset": pointmaze_dataset_id, "method": "mo2", "alpha": 0.5, "total_steps": 6}


def test_a_run_learns_with_its_reporting_hook_saves_its_files_and_measures_itself(config, tmp_path):
    reported: list[int] = []
    run = OfflineRun.start(config, seed=2)
    assert run.total_steps == 6 and run.resumed_from is None
    run.learn(report=lambda trainer: reported.append(trainer.num_steps), report_interval=2)
    assert reported == [2, 4]  # every interval but the last step, which the final evaluation reports
    paths = run.save_files(tmp_path / "run")
    assert {p.name for p in (tmp_path / "run").iterdir()} == set(RUN_FILES.values()) == {p.name for p in paths.values()}
    evaluation = {"n_val_batches": 1, "batch_size": 8, "n_rollout_episodes": 0, "n_exploration_episodes": 0, "seed": 0}
    metrics = run.evaluate(evaluation, config="tiny.yml", note="x")
    assert (metrics["steps"], metrics["method"], metrics["alpha"], metrics["seed"]) == (6, "mo2", 0.5, 2)
    keys = list(metrics)
    assert keys[keys.index("seed") + 1] == "config" and keys[-1] == "note" and metrics["train_minutes"] > 0
    assert 0.0 <= metrics["switch_rate"] <= 1.0 and run.metrics(**evaluation)["bc"] == pytest.approx(metrics["bc"])


def test_a_resumed_run_refuses_settings_that_disagree_and_accepts_its_own_unresolved_ones(config, tmp_path):
    straight = OfflineRun.start(config, seed=2).learn()
    half = OfflineRun.start(config, seed=2).learn(3)
    checkpoint = half.trainer.save(tmp_path / "half.pt")
    with pytest.raises(ResumeMismatchError, match=r"alpha 0\.2 \(the checkpoint's: 0\.5\), seed 3") as error:
        OfflineRun.start(config, resume=checkpoint, alpha=0.2, seed=3)
    assert error.value.disagreements == {"alpha": (0.2, 0.5), "seed": (3, 2)} and "\n" not in str(error.value)
    with pytest.raises(ResumeMismatchError, match=r"n_components 2 \(the checkpoint's: 4\)"):
        OfflineRun.start({**config, "n_components": 2}, resume=checkpoint, seed=2)
    # the config as written (likelihood auto, eval_interval None, p~T's layers defaulting to the options') agrees with
    # what the trainer resolved it to; where the run writes may change
    own = {**config, "likelihood": "auto", "transition_net_arch": None, "mean_range": None}
    resumed = OfflineRun.start(own, resume=checkpoint, seed=2, tensorboard_log=str(tmp_path / "tb"), verbose=0)
    assert resumed.resumed_from == str(checkpoint) and resumed.trainer.num_steps == 3
    resumed.learn()
    for a, b in zip(straight.trainer.options.state_dict().values(), resumed.trainer.options.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
