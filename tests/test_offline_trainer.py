"""OfflineOptionTrainer / MO2 / HO2: presets, determinism, exact resume, checkpoints, logging, callbacks, configs."""

from __future__ import annotations

import glob
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY_TRAINER
from stable_baselines3.common.callbacks import BaseCallback

from sb3_mo2.offline.config import build_trainer, load_trainer_config
from sb3_mo2.offline.trainer import HO2, MO2, OfflineOptionTrainer
from sb3_mo2.options.policy import OptionPolicy

TINY = dict(TINY_TRAINER)
ZOO = Path(__file__).resolve().parents[1] / "zoo_configs"


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def record_losses(store: list):
    def callback(locals_, globals_):
        store.append(dict(locals_["stats"]))
        return True

    return callback


def test_presets(pointmaze_dataset_id):
    mo2 = MO2(pointmaze_dataset_id, **TINY)
    assert mo2.method == "mo2" and mo2.alpha == 1.0 and mo2.max_switches is None
    assert mo2.m == pytest.approx(mo2.transition_model.max_log_prob)
    ho2 = HO2(mo2.dataset, seq_len=None, **{k: v for k, v in TINY.items() if k != "seq_len"})
    assert ho2.method == "ho2" and ho2.alpha == 0.0 and ho2.max_switches is None
    lim = HO2(mo2.dataset, max_switches=5, seq_len=None, **{k: v for k, v in TINY.items() if k != "seq_len"})
    assert lim.method == "ho2-lim" and lim.max_switches == 5
    assert OfflineOptionTrainer(mo2.dataset, "ho2-lim", seq_len=None, verbose=0).max_switches == 1
    assert MO2(mo2.dataset, alpha=0.2, m=13, seq_len=None, verbose=0).m == 13.0
    assert mo2.options.env_id == "PointMaze_Large-v3" and mo2.options.state_layout == "point"


def test_bad_arguments(pointmaze_dataset_id):
    with pytest.raises(ValueError, match="method must be one of"):
        OfflineOptionTrainer(pointmaze_dataset_id, "sac")
    with pytest.raises(ValueError, match="use method='mo2'"):
        OfflineOptionTrainer(pointmaze_dataset_id, "ho2", alpha=0.5)
    with pytest.raises(ValueError, match="ho2-lim"):
        OfflineOptionTrainer(pointmaze_dataset_id, "ho2", max_switches=2)
    with pytest.raises(ValueError, match="max_switches"):
        HO2(pointmaze_dataset_id, max_switches=-1)
    with pytest.raises(ValueError, match="censored_targets"):
        MO2(pointmaze_dataset_id, censored_targets="keep")
    with pytest.raises(TypeError, match="dataset must be"):
        MO2(12345)


def test_seeded_runs_are_identical_and_learn(pointmaze_dataset_id):
    runs = []
    for _ in range(2):
        losses: list = []
        trainer = MO2(pointmaze_dataset_id, alpha=0.2, seed=3, **TINY)
        before = trainer.validate()
        trainer.learn(25, progress_bar=False, callback=record_losses(losses))
        runs.append((losses, trainer))
    assert runs[0][0] == runs[1][0]
    other: list = []
    MO2(pointmaze_dataset_id, alpha=0.2, seed=4, **TINY).learn(3, progress_bar=False, callback=record_losses(other))
    assert other != runs[0][0][:3]  # the seed matters
    after = runs[0][1].validate()
    assert after["bc"] > before["bc"]  # behaviour cloning improves
    for key in ("switch_rate", "bc", "tran_nll", "junction_lift"):
        assert np.isfinite(after[key])
    assert runs[0][1].options.metadata["num_steps"] == 25


def test_resume_reproduces_the_uninterrupted_run(pointmaze_dataset_id, tmp_path):
    kwargs = dict(TINY, checkpoint_interval=3, checkpoint_dir=str(tmp_path / "ckpt"), seed=1)
    full: list = []
    trainer = MO2(pointmaze_dataset_id, alpha=0.5, **kwargs)
    trainer.learn(7, progress_bar=False, callback=record_losses(full))
    files = sorted(os.path.basename(f) for f in glob.glob(str(tmp_path / "ckpt" / "*")))
    assert files == ["mo2_checkpoint_3_steps.pt", "mo2_checkpoint_6_steps.pt"]  # written atomically: no temp files left

    resumed_losses: list = []
    resumed = OfflineOptionTrainer.resume(tmp_path / "ckpt" / "mo2_checkpoint_3_steps.pt", checkpoint_interval=None)
    assert resumed.num_steps == 3 and resumed.alpha == 0.5 and resumed.seed == 1
    resumed.learn(7, progress_bar=False, callback=record_losses(resumed_losses))
    assert resumed_losses == full[3:]
    for a, b in zip(trainer.options.state_dict().values(), resumed.options.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    for a, b in zip(trainer.transition_model.state_dict().values(), resumed.transition_model.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    # a checkpoint also loads as options, and the trainer's own save() is resumable
    options = OptionPolicy.load(tmp_path / "ckpt" / "mo2_checkpoint_6_steps.pt")
    assert options.metadata["method"] == "mo2" and options.metadata["num_steps"] == 6
    path = trainer.save(tmp_path / "final.pt")
    assert OfflineOptionTrainer.load(path).num_steps == 7


def test_resume_rejects_other_files(tmp_path):
    options = OptionPolicy(4, 2, [-1, -1], [1, 1], net_arch=(8,))
    options.save(tmp_path / "opts.pt")
    with pytest.raises(ValueError, match="not an sb3-mo2 trainer checkpoint"):
        OfflineOptionTrainer.resume(tmp_path / "opts.pt")


def test_callbacks_stop_training(pointmaze_dataset_id):
    trainer = HO2(pointmaze_dataset_id, **TINY)
    trainer.learn(10, progress_bar=False, callback=lambda locals_, globals_: locals_["self"].num_steps < 2)
    assert trainer.num_steps == 2

    class StopAfterThree(BaseCallback):
        def _on_step(self) -> bool:
            assert "stats" in self.locals
            return self.n_calls < 3

    callback = StopAfterThree()
    trainer.learn(10, progress_bar=False, callback=callback)
    assert callback.n_calls == 3 and trainer.num_steps == 5 and callback.num_timesteps == 5


def test_sb3_checkpoint_and_progress_bar_callbacks_work_with_learn(pointmaze_dataset_id, tmp_path, capsys):
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, ConvertCallback, ProgressBarCallback

    trainer = MO2(pointmaze_dataset_id, alpha=0.2, seed=3, **TINY)
    checkpoints = CheckpointCallback(save_freq=2, save_path=str(tmp_path / "sb3"), name_prefix="mo2")
    bar = ProgressBarCallback()
    seen: list[int] = []
    record = ConvertCallback(lambda locals_, _: seen.append(locals_["self"].num_steps))
    trainer.learn(4, progress_bar=False, callback=CallbackList([checkpoints, bar, record]))
    assert seen == [1, 2, 3, 4]  # a callable returning None keeps going, as the trainer's callbacks always did
    assert bar.pbar.n == 4 and trainer.get_env().num_envs == 1
    saved = sorted(p.name for p in (tmp_path / "sb3").iterdir())
    assert saved == ["mo2_2_steps.zip", "mo2_4_steps.zip"]
    resumed = OfflineOptionTrainer.resume(tmp_path / "sb3" / "mo2_2_steps.zip")
    assert resumed.num_steps == 2 and resumed.method == "mo2"
    resumed.learn(4, progress_bar=False)  # the resumed run continues the same run exactly
    state, reference = resumed.options.state_dict(), trainer.options.state_dict()
    assert all(torch.equal(state[k], reference[k]) for k in reference)
    # a list is converted as SB3 converts it, and the trainer's own periodic checkpoints run as callbacks too
    periodic = HO2(pointmaze_dataset_id, checkpoint_interval=2, checkpoint_dir=str(tmp_path / "own"), **TINY)
    periodic.learn(4, progress_bar=False, callback=[checkpoints, lambda locals_, _: None])  # None: keep going
    assert sorted(p.name for p in (tmp_path / "own").iterdir()) == ["ho2_checkpoint_2_steps.pt", "ho2_checkpoint_4_steps.pt"]
    with pytest.raises(TypeError, match="callback must be a BaseCallback"):
        periodic.learn(6, progress_bar=False, callback=42)


def test_tensorboard_logging_and_validation(pointmaze_dataset_id, tmp_path):
    trainer = HO2(pointmaze_dataset_id, max_switches=1, tensorboard_log=str(tmp_path / "tb"), **dict(TINY, eval_interval=2))
    trainer.learn(4, progress_bar=False)
    events = glob.glob(str(tmp_path / "tb" / "ho2-lim_1" / "events.out.tfevents.*"))
    assert events
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = EventAccumulator(events[0]).Reload().Tags()["scalars"]
    for tag in (
        "train/bc",
        "train/switch_rate",
        "train/tran_log_prob",
        "train/censored_frac",
        "val/switch_rate",
        "val/bc",
        "val/bc_capped",
        "val/tran_nll",
        "val/junction_lift",
    ):
        assert tag in tags, tag
    assert "train/pred" not in tags  # HO2-lim has no O_pred


def test_trainer_accepts_minari_dataset_objects(pointmaze_dataset_id):
    import minari

    trainer = HO2(minari.load_dataset(pointmaze_dataset_id), **TINY)
    trainer.learn(1, progress_bar=False)
    assert trainer.dataset_id == pointmaze_dataset_id
    with pytest.raises(ValueError, match="seq_len"):
        HO2(trainer.dataset, seq_len=50)


def test_zoo_configs_load_and_build(pointmaze_dataset_id):
    names = ("options_pointmaze_paper", "options_pointmaze_cpu", "options_pointmaze_cpu_long", "options_antmaze_paper")
    for name in (*names, "options_antmaze_cpu", "options_antmaze_cpu_long"):
        config = load_trainer_config(ZOO / f"{name}.yml")
        assert config["method"] == "mo2" and config["total_steps"] > 0
    paper = load_trainer_config(ZOO / "options_pointmaze_paper.yml")
    assert (paper["batch_size"], paper["seq_len"], paper["alpha"], paper["m"], paper["learning_rate"]) == (
        256,
        100,
        1.0,
        13,
        3e-4,
    )
    ant = load_trainer_config(ZOO / "options_antmaze_paper.yml")
    assert (ant["batch_size"], ant["alpha"], ant["m"]) == (128, 0.2, 103)
    cpu = load_trainer_config(ZOO / "options_pointmaze_cpu.yml")
    trainer, total = build_trainer(
        cpu, dataset=pointmaze_dataset_id, seq_len=20, tensorboard_log=None, checkpoint_interval=None, verbose=0
    )
    assert total == 4000 and trainer.batch_size == 32 and trainer.net_arch == [128, 128]
    # the CPU-long setting is the CPU setting with 3x the gradient steps (its logging and output paths aside)
    long = load_trainer_config(ZOO / "options_pointmaze_cpu_long.yml")
    paths = ("total_steps", "eval_interval", "checkpoint_dir", "tensorboard_log")
    assert long["total_steps"] == 3 * cpu["total_steps"]
    assert {k: v for k, v in long.items() if k not in paths} == {k: v for k, v in cpu.items() if k not in paths}
    # the same for the ant, with 5x the steps
    ant_cpu = load_trainer_config(ZOO / "options_antmaze_cpu.yml")
    ant_long = load_trainer_config(ZOO / "options_antmaze_cpu_long.yml")
    assert ant_long["total_steps"] == 5 * ant_cpu["total_steps"] == 20_000
    assert {k: v for k, v in ant_long.items() if k not in paths} == {k: v for k, v in ant_cpu.items() if k not in paths}


def test_config_rejects_unknown_keys(tmp_path):
    bad = tmp_path / "bad.yml"
    bad.write_text("dataset: x\nmethod: mo2\nalpah: 0.2\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['alpah'\]"):
        load_trainer_config(bad)
    bad.write_text("batch_size: big\n")
    with pytest.raises(ValueError, match="batch_size must be an integer"):
        load_trainer_config(bad)
    bad.write_text("method: ppo\n")
    with pytest.raises(ValueError, match="method must be one of"):
        load_trainer_config(bad)


def test_likelihood_is_chosen_from_the_data_and_recorded(pointmaze_dataset_id, tmp_path):
    # the collector clips PD actions + noise at the bounds, as D4RL: most steps have a dimension at +-1
    trainer = MO2(pointmaze_dataset_id, **TINY)
    assert trainer.clipped_action_fraction > 0.5
    assert trainer.likelihood == "censored" and trainer.options.likelihood == "censored"
    assert trainer.options.mean_range == 5.0
    meta = trainer.options.metadata
    assert meta["likelihood"] == "censored"
    assert meta["clipped_action_fraction"] == pytest.approx(trainer.clipped_action_fraction)
    trainer.learn(2)
    path = trainer.save_options(tmp_path / "options.pt")
    assert OptionPolicy.load(path).likelihood == "censored"
    # an explicit choice wins, and resuming keeps it
    gaussian = MO2(trainer.dataset, seq_len=None, likelihood="gaussian", **{k: v for k, v in TINY.items() if k != "seq_len"})
    assert gaussian.options.likelihood == "gaussian" and gaussian.options.mean_range == 1.0
    gaussian.learn(2)
    checkpoint = gaussian.save(tmp_path / "ckpt.pt")
    assert OfflineOptionTrainer.resume(checkpoint).likelihood == "gaussian"
    with pytest.raises(ValueError, match="likelihood"):
        MO2(trainer.dataset, seq_len=None, likelihood="tobit", verbose=0)


def test_checkpoints_from_before_the_censored_likelihood_resume_as_gaussian(pointmaze_dataset_id, tmp_path):
    trainer = HO2(pointmaze_dataset_id, likelihood="gaussian", **TINY)
    trainer.learn(2)
    path = trainer.save(tmp_path / "old.pt")
    payload = torch.load(path, weights_only=True)
    for key in ("likelihood", "mean_range"):
        del payload["trainer_config"][key]
    torch.save(payload, path)
    resumed = OfflineOptionTrainer.resume(path)
    assert resumed.likelihood == "gaussian" and resumed.num_steps == 2


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_training_on_cuda_matches_the_cpu_math(pointmaze_dataset_id, tmp_path):
    trainer = MO2(pointmaze_dataset_id, device="cuda", **TINY)
    assert next(trainer.options.parameters()).is_cuda and next(trainer.transition_model.parameters()).is_cuda
    trainer.learn(3)
    assert trainer.num_steps == 3
    path = trainer.save_options(tmp_path / "options.pt")
    options = OptionPolicy.load(path)  # loads on the CPU
    batch = trainer.dataset.sample(4, "val")
    cpu = options.posterior(batch.states, batch.actions)[0].log_likelihood
    gpu = trainer.options.posterior(batch.states.cuda(), batch.actions.cuda())[0].log_likelihood.cpu()
    torch.testing.assert_close(cpu, gpu, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("batch_size", [8, 64])
def test_a_run_that_will_take_hours_warns_at_start_up(pointmaze_dataset_id, monkeypatch, batch_size):
    import types

    import sb3_mo2.offline.trainer as trainer_module

    clock = iter(range(0, 10**6, 3))  # 3 s per call of time.time()
    monkeypatch.setattr(trainer_module, "time", types.SimpleNamespace(time=lambda: float(next(clock))))
    settings = dict(TINY)
    trainer = OfflineOptionTrainer(pointmaze_dataset_id, "mo2", **{**settings, "batch_size": batch_size})
    with pytest.warns(UserWarning, match=r"s per gradient step .*the remaining 9994 steps take about .* h") as record:
        trainer.learn(10_000, progress_bar=False, callback=lambda *_: trainer.num_steps < 7)
    message = next(str(w.message) for w in record if "per gradient step" in str(w.message))
    # the CPU-setting hint only where it would help: not for a run already at the CPU setting's batch and width
    assert ("on a CPU use the CPU setting" in message) == (batch_size > 32)


def test_a_slow_first_step_such_as_a_compile_does_not_make_the_run_look_slow(pointmaze_dataset_id, monkeypatch):
    import types
    import warnings

    import sb3_mo2.offline.trainer as trainer_module

    now = [0.0]
    monkeypatch.setattr(trainer_module, "time", types.SimpleNamespace(time=lambda: now[0]))
    trainer = OfflineOptionTrainer(pointmaze_dataset_id, "mo2", **TINY)
    step = trainer.train_step

    def timed_step() -> dict[str, float]:
        now[0] += 100.0 if trainer.num_steps == 0 else 0.01  # the first step compiles: 100 s, then 0.01 s a step
        return step()

    monkeypatch.setattr(trainer, "train_step", timed_step)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # 10,000 steps of 0.01 s are not hours
        trainer.learn(10_000, progress_bar=False, callback=lambda *_: trainer.num_steps < 8)
    assert trainer.num_steps == 8


def test_the_checkpoint_file_has_its_own_module(pointmaze_dataset_id, tmp_path):
    from sb3_mo2.offline import checkpoints

    trainer = HO2(pointmaze_dataset_id, seed=4, **TINY)
    trainer.learn(2, progress_bar=False)
    path = trainer.save(tmp_path / "run.pt")
    payload = checkpoints.read_checkpoint(path)
    assert payload["num_steps"] == 2 and payload["format_version"] == checkpoints.CHECKPOINT_FORMAT_VERSION
    assert set(payload) == set(checkpoints.checkpoint_payload(trainer))
    fingerprint = payload["dataset_fingerprint"]
    checkpoints.check_dataset_fingerprint(fingerprint, trainer.dataset_fingerprint(), path)  # the same data: fine
    checkpoints.check_dataset_fingerprint(None, fingerprint, path)  # an older checkpoint without one: nothing to check
    with pytest.raises(checkpoints.DatasetMismatchError, match=r"steps .* -> .*allow_dataset_change"):
        checkpoints.check_dataset_fingerprint(fingerprint, {**fingerprint, "steps": -1}, path)
    trainer.save_options(tmp_path / "options.pt")
    with pytest.raises(ValueError, match="is not an sb3-mo2 trainer checkpoint"):
        checkpoints.read_checkpoint(tmp_path / "options.pt")
    fresh = HO2(pointmaze_dataset_id, seed=4, **TINY)
    checkpoints.restore(fresh, payload)
    assert fresh.num_steps == 2
    state, reference = fresh.options.state_dict(), trainer.options.state_dict()
    assert all(torch.equal(state[k], reference[k]) for k in reference)


def test_pred_warmup_trains_as_ho2_then_adds_o_pred(pointmaze_dataset_id):
    """MO2 with ``pred_warmup_steps=N`` is HO2 for its first N steps (the same parameters, bit for bit), then O_pred."""
    mo2 = MO2(pointmaze_dataset_id, alpha=0.5, pred_warmup_steps=3, seed=2, **TINY)
    ho2 = HO2(mo2.dataset, seed=2, seq_len=None, **{k: v for k, v in TINY.items() if k != "seq_len"})
    assert "pred" not in mo2.train_step()  # step 0 of the warm-up (train_step does not count steps; learn does)
    mo2 = MO2(pointmaze_dataset_id, alpha=0.5, pred_warmup_steps=3, seed=2, **TINY)
    mo2.learn(3, progress_bar=False)
    ho2.learn(3, progress_bar=False)
    for (name, a), (_, b) in zip(mo2.options.state_dict().items(), ho2.options.state_dict().items()):
        assert torch.equal(a, b), name
    assert "pred" in mo2.train_step()  # after the warm-up, O_pred joins the loss
    assert mo2.config()["pred_warmup_steps"] == 3 and "pred_warmup_steps" not in ho2.config()
