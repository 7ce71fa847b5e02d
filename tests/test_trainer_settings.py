"""TrainerSettings: one frozen dataclass with every trainer setting, its default, its check and its stored form."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
from conftest import TINY_TRAINER

from sb3_mo2.offline.config import CONFIG_KEYS, build_trainer, load_trainer_config, validate_trainer_config
from sb3_mo2.offline.settings import SETTING_NAMES, TrainerSettings, yaml_kinds
from sb3_mo2.offline.trainer import HO2, MO2, OfflineOptionTrainer

PRETRAINED = sorted((Path(__file__).resolve().parents[1] / "sb3_mo2" / "options" / "pretrained").glob("*.pt"))


def test_settings_are_frozen_and_keyword_only():
    settings = TrainerSettings(batch_size=32)
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.batch_size = 64  # type: ignore[misc]
    with pytest.raises(TypeError):
        TrainerSettings("mo2")  # type: ignore[misc]
    assert settings.net_arch == (256, 256) and isinstance(TrainerSettings(net_arch=[8, 8]).net_arch, tuple)
    assert hash(settings.resolved()) == hash(TrainerSettings(batch_size=32).resolved())  # values all the way down


def test_the_paper_defaults_and_the_method_dependent_ones():
    mo2 = TrainerSettings().resolved()
    assert (mo2.method, mo2.alpha, mo2.max_switches, mo2.m) == ("mo2", 1.0, None, "auto")
    assert (mo2.num_options, mo2.batch_size, mo2.seq_len, mo2.learning_rate, mo2.net_arch) == (4, 256, 100, 3e-4, (256, 256))
    assert mo2.transition_net_arch == mo2.net_arch and mo2.tb_log_name == "mo2"
    assert mo2.likelihood == "auto" and mo2.mean_range is None  # these two wait for the data
    ho2 = TrainerSettings(method="ho2").resolved()
    assert (ho2.alpha, ho2.max_switches, ho2.tb_log_name) == (0.0, None, "ho2")
    lim = TrainerSettings(method="ho2-lim").resolved()
    assert (lim.alpha, lim.max_switches, lim.tb_log_name) == (0.0, 1, "ho2-lim")  # the paper's best N
    assert TrainerSettings(method="ho2-lim", max_switches=5).resolved().max_switches == 5
    assert TrainerSettings(method="HO2-lim").method == "ho2-lim"
    # defaults that follow other settings
    other = TrainerSettings(net_arch=(64,), checkpoint_interval=10, eval_interval=None, tb_log_name="run").resolved()
    assert (other.transition_net_arch, other.checkpoint_dir, other.eval_interval, other.tb_log_name) == (
        (64,),
        "checkpoints",
        0,
        "run",
    )
    assert TrainerSettings().resolved().checkpoint_dir is None  # no periodic checkpoints, no folder
    for settings in (mo2, ho2, lim, other):
        assert settings.resolved() == settings  # resolving twice changes nothing
    # unresolved settings keep "the method's default" open, so a method can be swapped before resolving
    assert dataclasses.replace(TrainerSettings(method="ho2"), method="mo2").resolved().alpha == 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "sac"}, "method must be one of"),
        ({"method": "ho2", "alpha": 0.5}, r"method 'ho2' trains on O_bc only \(alpha = 0\); use method='mo2'"),
        ({"method": "ho2", "max_switches": 2}, "method='ho2' has no switch cap; use method='ho2-lim'"),
        ({"method": "ho2-lim", "max_switches": -1}, "max_switches must be None or an int >= 0, got -1"),
        ({"alpha": float("nan")}, "alpha must be a finite number"),
        ({"alpha": -1.0}, "alpha must be >= 0"),
        ({"m": "huge"}, "m must be a number or 'auto'"),
        ({"seq_len": 2.5}, r"seq_len must be an integer, got 2\.5"),
        ({"batch_size": 0}, "batch_size must be >= 1"),
        ({"censored_targets": "keep"}, "censored_targets must be one of"),
        ({"likelihood": "tobit"}, "likelihood must be 'auto', 'categorical' or one of"),
        ({"low_level_torso": "tree"}, "low_level_torso must be one of"),
        ({"low_level_inputs": "xy"}, "low_level_inputs must be a list of state dims, None or 'no_xy'"),
        ({"heading_controller_weight": 1.0}, "act through the heading labels"),
        ({"pred_fraction": 0.0}, r"pred_fraction must be in \(0, 1\]"),
        ({"std_min": 0.5, "std_max": 0.1}, r"std_max \(0.1\) must be larger than std_min \(0.5\)"),
        ({"val_fraction": 1.0}, r"val_fraction must be in \[0, 1\)"),
        ({"net_arch": 16}, "net_arch must be a list of integers"),
        ({"transition_dims": []}, "transition_dims must name at least one state dimension"),
        ({"keep_checkpoints": 0}, "keep_checkpoints must be >= 1"),
    ],
)
def test_bad_values_are_refused_in_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        TrainerSettings(**kwargs)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=message):  # the trainer says the same, before it loads any data
        OfflineOptionTrainer("sb3_mo2_test/never-loaded-v0", **{**TINY_TRAINER, **kwargs})


def test_an_unknown_keyword_is_a_type_error_that_names_it():
    for make in (OfflineOptionTrainer, MO2, HO2):
        with pytest.raises(TypeError, match=r"\(\) got unknown setting\(s\) 'alpah' \(did you mean 'alpha'\?\)"):
            make("sb3_mo2_test/never-loaded-v0", alpah=0.2)  # before any data are loaded
    with pytest.raises(TypeError, match="'colour'"):
        OfflineOptionTrainer("sb3_mo2_test/never-loaded-v0", colour="red", batch_size=8)
    with pytest.raises(TypeError, match="settings must be a TrainerSettings, got dict"):
        OfflineOptionTrainer("sb3_mo2_test/never-loaded-v0", settings={"batch_size": 8})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="alpah"):
        TrainerSettings.from_config(TrainerSettings().to_config(), alpah=0.2)


def test_settings_and_keywords_build_the_same_trainer(pointmaze_dataset_id):
    by_keywords = MO2(pointmaze_dataset_id, alpha=0.2, seed=3, **TINY_TRAINER)
    settings = TrainerSettings(method="mo2", alpha=0.2, seed=3, **TINY_TRAINER)
    by_settings = OfflineOptionTrainer(pointmaze_dataset_id, settings=settings)
    assert by_settings.config() == by_keywords.config() and by_settings.settings == by_keywords.settings
    assert list(by_settings.config()) == list(by_keywords.config())  # the same key order in the files too
    state, reference = by_settings.options.state_dict(), by_keywords.options.state_dict()
    assert all(torch.equal(state[k], reference[k]) for k in reference)
    # the presets keep the settings' own method values; keywords replace the object's values
    assert MO2(by_keywords.dataset, settings=dataclasses.replace(settings, seq_len=None)).alpha == 0.2
    lim = HO2(by_keywords.dataset, settings=TrainerSettings(max_switches=3, seq_len=None, verbose=0))
    assert lim.method == "ho2-lim" and lim.max_switches == 3
    assert HO2(by_keywords.dataset, settings=TrainerSettings(method="ho2-lim", seq_len=None, verbose=0)).max_switches == 1
    assert OfflineOptionTrainer(by_keywords.dataset, settings=by_settings.settings, seed=4).seed == 4
    # the trainer's settings are resolved for the data, and read (and write, checked) as attributes
    fitted = by_keywords.settings
    assert fitted.likelihood == "censored" and fitted.mean_range == 5.0 and fitted.seq_len == 20
    assert by_keywords.net_arch == [16, 16] and by_keywords.batch_size == 8 and by_keywords.m == pytest.approx(11.98, abs=0.01)
    assert by_keywords.settings.m == "auto" and by_keywords.device == torch.device("cpu")
    by_keywords.eval_exploration_episodes = 2
    assert by_keywords.settings.eval_exploration_episodes == 2 and by_keywords.config()["eval_exploration_episodes"] == 2
    with pytest.raises(ValueError, match="eval_exploration_episodes must be >= 0"):
        by_keywords.eval_exploration_episodes = -1
    with pytest.raises(AttributeError, match="no attribute 'not_a_setting'"):
        by_keywords.not_a_setting  # noqa: B018


def test_data_dependent_settings_are_resolved_from_the_dataset(pointmaze_dataset_id):
    trainer = HO2(pointmaze_dataset_id, low_level_inputs="no_xy", likelihood="gaussian", **TINY_TRAINER)
    assert trainer.settings.low_level_inputs == (2, 3) and trainer.low_level_inputs == [2, 3]
    assert trainer.settings.mean_range == 1.0 and trainer.config()["low_level_inputs"] == [2, 3]
    with pytest.raises(ValueError, match=r"transition_dims \[0, 7\] name a dimension beyond the 4-dim state"):
        dataclasses.replace(trainer.settings, transition_dims=(0, 7)).for_dataset(trainer.dataset)
    with pytest.raises(ValueError, match="heading_frame' needs the ant maze state"):
        dataclasses.replace(trainer.settings, low_level_torso="heading_frame").for_dataset(trainer.dataset)


def test_the_config_keys_come_from_the_settings():
    assert SETTING_NAMES[0] == "method"
    assert CONFIG_KEYS == ("dataset", "method", "total_steps", *SETTING_NAMES[1:])  # noqa: SIM300
    assert "settings" not in CONFIG_KEYS
    kinds = yaml_kinds()
    assert {"batch_size", "seq_len", "max_switches", "checkpoint_interval"} <= kinds["int"]
    assert {"alpha", "learning_rate", "pred_fraction", "max_grad_norm"} <= kinds["float"]
    assert kinds["list"] == {"net_arch", "transition_net_arch", "transition_dims", "low_level_net_arch"}
    with pytest.raises(ValueError, match=r"'x\.yml': heading_horizon must be an integer, got 2\.5"):
        validate_trainer_config({"heading_horizon": 2.5}, source="'x.yml'")
    config = load_trainer_config("options_pointmaze_cpu")
    assert set(config) <= set(CONFIG_KEYS)


def test_build_trainer_goes_through_the_settings(pointmaze_dataset_id):
    config = {
        **load_trainer_config("options_pointmaze_cpu"),
        **TINY_TRAINER,
        "checkpoint_interval": None,
        "tensorboard_log": None,
    }
    trainer, total = build_trainer(config, dataset=pointmaze_dataset_id)
    keywords = MO2(pointmaze_dataset_id, **{k: v for k, v in config.items() if k not in ("dataset", "method", "total_steps")})
    assert total == 4000 and trainer.config() == keywords.config()


@pytest.mark.parametrize("path", PRETRAINED, ids=lambda p: p.stem)
def test_the_packaged_options_configs_read_back_unchanged(path):
    stored = torch.load(path, weights_only=True)["metadata"]["hyperparameters"]
    settings = TrainerSettings.from_config(stored)
    config = settings.resolved().to_config()
    assert {key: config[key] for key in stored} == stored  # settings the file predates take their defaults
    assert [key for key in config if key in stored] == list(stored)  # and the stored keys keep their order


def test_a_checkpoint_config_round_trips(pointmaze_dataset_id, tmp_path):
    trainer = HO2(pointmaze_dataset_id, max_switches=2, checkpoint_interval=5, checkpoint_dir=str(tmp_path), **TINY_TRAINER)
    assert TrainerSettings.from_config(trainer.config()) == trainer.settings
    resumed = OfflineOptionTrainer.resume(trainer.save(tmp_path / "run.pt"), verbose=0)
    assert resumed.settings == trainer.settings and resumed.config() == trainer.config()
    with pytest.raises(TypeError, match=r"got unknown setting\(s\) 'colour'"):
        OfflineOptionTrainer.resume(tmp_path / "run.pt", colour="red")


TRAINING_CONFIGS = sorted((Path(__file__).resolve().parents[1] / "zoo_configs").glob("options_*.yml"))


@pytest.mark.parametrize("path", TRAINING_CONFIGS, ids=lambda p: p.stem)
def test_every_packaged_training_config_is_valid_settings(path):
    config = load_trainer_config(path)
    settings = TrainerSettings(**{key: value for key, value in config.items() if key in SETTING_NAMES}).resolved()
    assert TrainerSettings.from_config(settings.to_config()) == settings
    assert config["total_steps"] >= 1 and config["dataset"].startswith("sb3_mo2/")
