"""sb3_mo2.common.hyperparams: the one reader of rl-zoo3 entries (transfer harness, bench_mpo, notebooks)."""

from __future__ import annotations

import pickle

import pytest
import yaml
from torch import nn

from sb3_mo2.common.configs import CONFIG_DIR, available_configs, config_file, read_config
from sb3_mo2.common.hyperparams import ZOO_ONLY_KEYS, LinearSchedule, load_zoo_entry, parse_value, resolve_hyperparams


def test_lin_is_rl_zoo3s_linear_schedule():
    from rl_zoo3.utils import linear_schedule

    ours = resolve_hyperparams({"learning_rate": "lin_2e-3", "critic_learning_rate": "lin_1e-4"})
    theirs = linear_schedule(2e-3)
    for progress in (1.0, 0.75, 0.3, 0.0):
        assert ours["learning_rate"](progress) == theirs(progress)  # bitwise: progress_remaining * x
    assert ours["critic_learning_rate"](0.5) == pytest.approx(5e-5)
    assert repr(ours["learning_rate"]) == "lin_0.002" and pickle.loads(pickle.dumps(ours["learning_rate"])) == LinearSchedule(
        2e-3
    )
    with pytest.raises(ValueError, match="lin_<number>"):
        resolve_hyperparams({"learning_rate": "lin_fast"})
    assert resolve_hyperparams({"learning_rate": 1e-3, "epsilon": "lin_0.5"}) == {"learning_rate": 1e-3, "epsilon": "lin_0.5"}


def test_zoo_entries_split_the_experiment_from_the_algorithm():
    cartpole = load_zoo_entry("CartPole-v1")
    assert cartpole.n_timesteps == 50_000 and cartpole.policy == "MlpPolicy" and cartpole.option_env == {}
    assert not set(ZOO_ONLY_KEYS) & set(cartpole.hyperparams)
    kwargs = cartpole.kwargs()
    assert kwargs["policy_kwargs"] == {"net_arch": [256, 256], "activation_fn": nn.ReLU}
    assert isinstance(kwargs["learning_rate"], LinearSchedule) and cartpole.hyperparams["learning_rate"] == "lin_2e-3"
    point = load_zoo_entry("sb3_mo2/PointMazeTransfer-v0")
    assert point.option_env["options"] == "scripted:corridor" and point.env_kwargs == {"max_episode_steps": 5000}
    with pytest.raises(KeyError, match="no entry for 'Nowhere-v0'"):
        load_zoo_entry("Nowhere-v0")


def test_rl_zoo3s_own_files_read_the_same_way():
    from pathlib import Path

    import rl_zoo3

    dqn = load_zoo_entry("CartPole-v1", Path(rl_zoo3.__file__).parent / "hyperparams" / "dqn.yml")
    assert dqn.policy == "MlpPolicy" and dqn.kwargs()["policy_kwargs"] == {"net_arch": [256, 256]}


def test_values_typed_on_a_command_line():
    assert parse_value("0.5") == 0.5 and parse_value("[64, 64]") == [64, 64] and parse_value("True") is True
    assert parse_value("huber") == "huber" and parse_value("dict(a=1)") == "dict(a=1)"


def test_configs_by_name():
    names = available_configs()
    assert {"mpo", "options_pointmaze_cpu", "options_pointmaze_paper", "ant_walker"} <= set(names)
    assert (
        config_file("zoo_configs/options_pointmaze_cpu.yml")
        == config_file("options_pointmaze_cpu")
        == (CONFIG_DIR / "options_pointmaze_cpu.yml")
    )
    assert read_config("options_pointmaze_cpu") == yaml.safe_load(config_file("options_pointmaze_cpu").read_text())
    with pytest.raises(FileNotFoundError, match=r"packaged configs: .*mpo"):
        config_file("nowhere")


def test_every_config_reader_takes_a_name():
    from sb3_mo2.ant.train_walker import load_config
    from sb3_mo2.offline.config import load_trainer_config, trainer_settings

    assert load_config("ant_walker") == read_config("ant_walker")
    assert load_trainer_config("options_antmaze_cpu")["dataset"] == read_config("options_antmaze_cpu")["dataset"]
    cpu = trainer_settings("options_pointmaze_cpu")
    assert cpu["batch_size"] == 32 and cpu["net_arch"] == [128, 128]
    assert not {"dataset", "method", "total_steps", "alpha", "m", "seed", "checkpoint_dir", "tensorboard_log"} & set(cpu)
    assert load_zoo_entry("CartPole-v1", config_file("mpo")).n_timesteps == 50_000
