"""Bad inputs get one clear line that names the problem, and nothing already written is lost."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch
import yaml

from sb3_mo2.cli import DEFAULT_POINTMAZE_DATASET_ID, build_parser, main
from sb3_mo2.data.sequences import SequenceDataset
from sb3_mo2.offline.config import load_trainer_config
from sb3_mo2.offline.trainer import OfflineOptionTrainer

TINY = {
    "seq_len": 20,
    "batch_size": 8,
    "net_arch": [16, 16],
    "controller_component_size": 8,
    "transition_net_arch": [16, 16],
    "eval_interval": None,
    "verbose": 0,
}


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


@pytest.fixture
def workdir(tmp_path, monkeypatch) -> Path:
    """A working directory that already holds an earlier run's results (they must survive every bad call)."""
    monkeypatch.chdir(tmp_path)
    for name in ("options_mo2.pt", "options_mo2_trainer.pt", "notes.txt"):
        (tmp_path / name).write_bytes(b"earlier result " + name.encode())
    return tmp_path


def assert_nothing_lost(directory: Path) -> None:
    for name in ("options_mo2.pt", "options_mo2_trainer.pt", "notes.txt"):
        assert (directory / name).read_bytes() == b"earlier result " + name.encode(), name
    assert not list(directory.rglob("*.tmp*"))


def cli_error(capsys, argv: list[str], code: int = 1) -> str:
    """Run the CLI and return its one-line error (argparse errors: the ``error:`` line)."""
    if code == 2:
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        lines = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    else:
        assert main(argv) == code
        lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def write_config(directory: Path, text: str, name: str = "config.yml") -> Path:
    path = directory / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------------ configs
CONFIG_CASES = [
    ("dataset: x\nmethod: [mo2\n", r"not valid YAML at line \d+, column \d+"),
    ("- dataset\n- method\n", "must be a mapping"),
    ("dataset: x\nalpah: 0.2\n", r"unknown key\(s\) \['alpah'\]"),
    ("dataset: x\nseq_len: 2.5\n", "seq_len must be an integer"),
    ("dataset: x\nlearning_rate: fast\n", "learning_rate must be a number"),
    ("dataset: x\nnet_arch: 256\n", "net_arch must be a list of integers"),
    ("dataset: x\nm: huge\n", "m must be a number or 'auto'"),
    ("", "is empty"),
]


@pytest.mark.parametrize(("text", "message"), CONFIG_CASES)
def test_bad_configs(workdir, capsys, text, message):
    config = write_config(workdir, text)
    err = cli_error(capsys, ["train-options", "--config", str(config), "--steps", "2", "--no-progress"])
    assert err.startswith("error: ") and "config.yml" in err
    assert re.search(message, err), err
    assert_nothing_lost(workdir)


def test_config_that_is_not_text(workdir, capsys):
    config = workdir / "config.yml"
    config.write_bytes(b"\xff\xfe\x00binary")
    assert "not a text (UTF-8) YAML file" in cli_error(capsys, ["train-options", "--config", str(config), "--steps", "2"])
    assert_nothing_lost(workdir)


def test_missing_config(workdir, capsys):
    err = cli_error(capsys, ["train-options", "--config", "nowhere.yml", "--steps", "2"])
    assert "config 'nowhere.yml' not found" in err and "options_pointmaze_cpu" in err


# ----------------------------------------------------------------------------------------- trainer arguments
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha": float("nan")}, "alpha must be a finite number"),
        ({"alpha": -1.0}, "alpha must be >= 0"),
        ({"m": float("inf")}, "m must be a finite number"),
        ({"seq_len": 2.5}, r"seq_len must be an integer, got 2\.5"),
        ({"batch_size": 0}, "batch_size must be >= 1"),
        ({"num_options": "4"}, "num_options must be an integer"),
        ({"learning_rate": 0.0}, "learning_rate must be > 0"),
        ({"transition_learning_rate": float("nan")}, "transition_learning_rate must be a finite number"),
        ({"sigma_min": -1e-3}, "sigma_min must be > 0"),
        ({"std_min": 0.5, "std_max": 0.1}, r"std_max \(0.1\) must be larger than std_min \(0.5\)"),
        ({"val_fraction": 1.0}, r"val_fraction must be in \[0, 1\)"),
        ({"net_arch": [16, -1]}, "net_arch entry must be >= 1"),
        ({"net_arch": 16}, "net_arch must be a list of integers"),
        ({"max_grad_norm": 0.0}, "max_grad_norm must be > 0"),
        ({"checkpoint_interval": 0}, "checkpoint_interval must be >= 1"),
        ({"keep_checkpoints": 0}, "keep_checkpoints must be >= 1"),
        ({"keep_checkpoints": 1.5}, r"keep_checkpoints must be an integer, got 1\.5"),
        ({"device": "tpu9"}, "device 'tpu9' is not a torch device"),
    ],
)
def test_bad_trainer_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        OfflineOptionTrainer("sb3_mo2_test/never-loaded-v0", "mo2", **{**TINY, **kwargs})


def test_transition_dims_beyond_the_state(pointmaze_dataset_id):
    with pytest.raises(ValueError, match=r"transition_dims \[0, 7\] name a dimension beyond the 4-dim state"):
        OfflineOptionTrainer(pointmaze_dataset_id, "mo2", transition_dims=[0, 7], observation="point", **TINY)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_device_without_cuda(workdir, capsys):
    with pytest.raises(ValueError, match="'cuda' was requested but CUDA is not available"):
        OfflineOptionTrainer("sb3_mo2_test/never-loaded-v0", "mo2", device="cuda", **TINY)
    err = cli_error(capsys, ["train-options", "--dataset", "x/y-v0", "--device", "cuda", "--steps", "2"])
    assert "CUDA is not available" in err and "cpu" in err
    assert_nothing_lost(workdir)


@pytest.mark.parametrize("dataset", [5, 2.5, None, ["sb3_mo2/pointmaze-large-v0"]])
def test_dataset_of_the_wrong_type(dataset):
    with pytest.raises(TypeError, match="dataset must be a Minari dataset id"):
        OfflineOptionTrainer(dataset, "mo2", **TINY)
    with pytest.raises(TypeError, match="dataset must be a Minari dataset id"):
        SequenceDataset(dataset)


def test_dataset_that_is_not_local(workdir, capsys):
    err = cli_error(capsys, ["train-options", "--dataset", "nobody/nothing-v0", "--steps", "2", "--save-path", "new.pt"])
    assert "'nobody/nothing-v0' is not in" in err
    assert_nothing_lost(workdir)


# ------------------------------------------------------------------------------------------------ datasets
def _write_dataset(dataset_id: str, observation_space: gym.Space, action_space: gym.Space) -> None:
    from minari.data_collector import EpisodeBuffer

    n = 30
    observations = (
        {k: np.stack([s.sample() for _ in range(n + 1)]) for k, s in observation_space.spaces.items()}
        if isinstance(observation_space, gym.spaces.Dict)
        else np.stack([observation_space.sample() for _ in range(n + 1)])
    )
    truncations = np.zeros(n, dtype=bool)
    truncations[-1] = True
    buffer = EpisodeBuffer(
        id=0,
        observations=observations,
        actions=np.stack([action_space.sample() for _ in range(n)]),
        rewards=np.zeros(n),
        terminations=np.zeros(n, dtype=bool),
        truncations=truncations,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            dataset_id, [buffer], observation_space=observation_space, action_space=action_space, algorithm_name="test"
        )


def test_observation_specs_and_action_spaces_that_do_not_fit_a_dataset():
    maze_obs = gym.spaces.Dict(
        {
            "achieved_goal": gym.spaces.Box(-5, 5, (2,), np.float64),
            "desired_goal": gym.spaces.Box(-5, 5, (2,), np.float64),
            "observation": gym.spaces.Box(-5, 5, (4,), np.float64),
        }
    )
    _write_dataset("sb3_mo2_test/discrete-actions-v0", maze_obs, gym.spaces.Discrete(4))
    data = SequenceDataset("sb3_mo2_test/discrete-actions-v0", seq_len=10, observation="point")
    assert data.discrete_actions and data.action_dim == 4 and data.state_dim == 4  # a categorical pi^L's data
    _write_dataset("sb3_mo2_test/discrete-obs-v0", gym.spaces.Discrete(16), gym.spaces.Box(-1, 1, (2,), np.float32))
    assert SequenceDataset("sb3_mo2_test/discrete-obs-v0", seq_len=10).state_dim == 16  # one-hot
    with pytest.raises(ValueError, match=r"'sb3_mo2_test/discrete-obs-v0': the observation space is Discrete\(16\), but"):
        SequenceDataset("sb3_mo2_test/discrete-obs-v0", seq_len=10, observation="point")
    with pytest.raises(ValueError, match=r"key 'observation' has 4 dims, the observation spec takes observation\[0:27\]"):
        SequenceDataset("sb3_mo2_test/discrete-actions-v0", seq_len=10, observation="ant")
    with pytest.raises(ValueError, match="unknown observation preset 'humanoid'"):
        SequenceDataset("sb3_mo2_test/discrete-actions-v0", seq_len=10, observation="humanoid")
    _write_dataset("sb3_mo2_test/multi-actions-v0", maze_obs, gym.spaces.MultiDiscrete([2, 2]))
    with pytest.raises(ValueError, match=r"has a MultiDiscrete\(2,\) action space; option policies model Box"):
        SequenceDataset("sb3_mo2_test/multi-actions-v0", seq_len=10)


# ----------------------------------------------------------------------------------------------- the CLI
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train-options", "--steps", "-5"], "--steps: must be an integer >= 1"),
        (["train-options", "--steps", "0"], "--steps: must be an integer >= 1"),
        (["train-options", "--alpha", "nan"], "--alpha: must be a finite number"),
        (["train-options", "--max-switches", "-1"], "--max-switches: must be an integer >= 0"),
        (["train-options", "--num-threads", "0"], "--num-threads: must be an integer >= 1"),
        (["collect", "pointmaze-large", "--steps", "0"], "--steps: must be an integer >= 1"),
        (["collect", "pointmaze-large", "--noise", "inf"], "--noise: must be a finite number"),
        (["collect", "pointmaze-large", "--max-episode-steps", "0"], "--max-episode-steps: must be an integer >= 1"),
        (["quickstart", "--train-steps", "0"], "--train-steps: must be an integer >= 1"),
        (["quickstart", "--transfer-decisions", "0"], "--transfer-decisions: must be an integer >= 1"),
        (["quickstart", "--transfer-episodes", "-1"], "--transfer-episodes: must be an integer >= 1"),
        (["train-options", "--keep-checkpoints", "0"], "--keep-checkpoints: must be an integer >= 1"),
        (["evaluate-options", "x.pt", "--val-batches", "0"], "--val-batches: must be an integer >= 1"),
        (["evaluate-options", "x.pt", "--rollouts", "-1"], "--rollouts: must be an integer >= 0"),
    ],
)
def test_bad_numbers_are_parser_errors(workdir, capsys, argv, message):
    assert message in cli_error(capsys, argv, code=2)
    assert_nothing_lost(workdir)


def test_cli_resume_errors(workdir, capsys):
    assert "--resume needs --steps" in cli_error(capsys, ["train-options", "--resume", "options_mo2_trainer.pt"])
    err = cli_error(capsys, ["train-options", "--resume", "gone_trainer.pt", "--steps", "5"])
    assert "no such file: 'gone_trainer.pt'" in err
    err = cli_error(capsys, ["train-options", "--resume", "options_mo2_trainer.pt", "--steps", "5"])
    assert "'options_mo2_trainer.pt' is not an sb3-mo2 file" in err
    err = cli_error(capsys, ["train-options", "--dataset", "x/y-v0", "--allow-dataset-change", "--steps", "2"])
    assert "--allow-dataset-change only applies with --resume" in err
    assert_nothing_lost(workdir)


def test_cli_save_path_problems(workdir, capsys, pointmaze_dataset_id):
    base = ["train-options", "--dataset", pointmaze_dataset_id, "--steps", "2", "--no-progress", "--no-eval"]
    (workdir / "folder").mkdir()
    assert "'folder' is a directory, not a file" in cli_error(capsys, [*base, "--save-path", "folder"])
    err = cli_error(capsys, [*base, "--save-path", "notes.txt/opts.pt"])
    assert "'notes.txt' is a file" in err
    err = cli_error(capsys, [*base, "--save-path", "/proc/opts.pt"])
    assert "'/proc/opts_trainer.pt' cannot be written" in err
    err = cli_error(capsys, base)  # the earlier run's files are there
    assert "'options_mo2_trainer.pt' exists already" in err and "--overwrite" in err
    assert_nothing_lost(workdir)


def test_quickstart_output_dir_under_a_file(workdir, capsys):
    err = cli_error(capsys, ["quickstart", "--output-dir", "notes.txt/out", "--steps", "10", "--no-progress"])
    assert "--output-dir 'notes.txt/out' cannot be created: 'notes.txt' is a file" in err
    assert not [d for d in minari.list_local_datasets() if "quickstart" in d]  # nothing collected
    assert_nothing_lost(workdir)


def test_quickstart_bad_dataset_id_is_refused_before_anything_is_written(workdir, capsys):
    err = cli_error(capsys, ["quickstart", "--output-dir", "out", "--dataset-id", "no version", "--no-progress"])
    assert "'no version' is not a valid Minari dataset id" in err
    assert not list((workdir / "out").iterdir())  # only the (checked) output directory exists
    assert_nothing_lost(workdir)


@pytest.mark.parametrize(
    ("plot", "message"),
    [
        ("notes.txt/data.png", "'notes.txt' is a file"),
        ("/proc/data.png", "'/proc' is not writable"),
        ("data.txt", "needs a picture suffix"),
    ],
)
def test_collect_plot_path_is_checked_before_collecting(workdir, capsys, plot, message):
    dataset_id = "sb3_mo2_test/plot-check-v0"
    argv = ["collect", "pointmaze-large", "--steps", "200", "--dataset-id", dataset_id, "--no-progress", "--plot", plot]
    assert message in cli_error(capsys, argv)
    assert dataset_id not in minari.list_local_datasets()
    assert_nothing_lost(workdir)


def test_collect_bad_dataset_id_and_existing_dataset(workdir, capsys, pointmaze_dataset_id):
    argv = ["collect", "pointmaze-large", "--steps", "200", "--no-progress", "--dataset-id"]
    assert "is not a valid Minari dataset id" in cli_error(capsys, [*argv, "no-version"])
    assert "already exists" in cli_error(capsys, [*argv, pointmaze_dataset_id])
    assert minari.load_dataset(pointmaze_dataset_id).total_steps == 20_000


def test_evaluate_missing_file(workdir, capsys):
    err = cli_error(capsys, ["evaluate-options", "options_mo2.pt", "missing.pt"])
    assert "options file 'missing.pt' does not exist" in err
    assert_nothing_lost(workdir)


def test_resume_into_its_own_checkpoint_name(workdir, capsys, pointmaze_dataset_id):
    err = cli_error(
        capsys,
        ["train-options", "--resume", "options_mo2_trainer.pt", "--steps", "5", "--save-path", "options_mo2_trainer.pt"],
    )
    assert "not an sb3-mo2 file" in err  # the checkpoint is read first; a real one is refused as below
    from sb3_mo2.cli.train_options import _check_result_files

    with pytest.raises(ValueError, match="would overwrite the trainer checkpoint"):
        _check_result_files(Path("a_trainer.pt"), Path("a_trainer_trainer.pt"), False, "a_trainer.pt")


# ------------------------------------------------------------------------------------------------ the parser
def test_every_option_has_help_and_defaults_are_shown():
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, sub in subparsers.choices.items():
        for action in sub._actions:
            assert action.help, f"{name} {action.option_strings or action.dest} has no help text"
        text = sub.format_help()
        assert "(default: " in text or "default" in text, name
    assert "(default: 0)" in subparsers.choices["collect"].format_help().replace("\n", " ").replace("  ", " ")


def test_building_the_parser_does_not_import_torch():
    code = "import sys, sb3_mo2.cli as c; c.build_parser(); print('torch' in sys.modules, 'minari' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert result.stdout.split() == ["False", "False"]


def test_default_dataset_id_is_the_collectors():
    from sb3_mo2.data.collect import DEFAULT_POINTMAZE_DATASET_ID as collectors

    assert collectors == DEFAULT_POINTMAZE_DATASET_ID


def test_config_loader_names_the_yaml_problem(tmp_path):
    bad = write_config(tmp_path, "dataset: x\n  method: mo2\n")
    with pytest.raises(ValueError, match=r"is not valid YAML at line 2, column \d+: .*") as info:
        load_trainer_config(bad)
    assert "\n" not in str(info.value)
    bad = write_config(tmp_path, yaml.safe_dump({"dataset": "x", "alpha": "high"}))
    with pytest.raises(ValueError, match="alpha must be a number"):
        load_trainer_config(bad)


# ------------------------------------------------------------------------------------- files that are not ours
def _unsafe_pickle(path: Path) -> None:
    torch.save({"payload": Path("x")}, path)  # a Python object that weights_only loading refuses


def _truncated_torch_file(path: Path) -> None:
    torch.save({"weights": torch.zeros(2000)}, path)
    path.write_bytes(path.read_bytes()[:600])


CORRUPT_FILES = [
    (lambda p: p.write_bytes(b""), "the file is empty"),
    (lambda p: p.write_text("model weights, one per line\n0.1\n0.2\n"), "it is a text file, not a torch file"),
    (lambda p: p.write_bytes(np.random.default_rng(0).bytes(3000)), "it is not a torch file (3000 bytes"),
    (_truncated_torch_file, "it is a torch file (zip archive) that is truncated or corrupted"),
    (_unsafe_pickle, "it holds a Python object of type pathlib"),
    (lambda p: torch.save([1, 2, 3], p), "it holds a list, not a dict"),
]


@pytest.mark.parametrize(("write", "problem"), CORRUPT_FILES)
def test_corrupt_files_get_one_line_naming_the_file_and_the_problem(tmp_path, capsys, write, problem):
    from sb3_mo2.options.policy import OptionPolicy

    path = tmp_path / "opts.pt"
    write(path)
    with pytest.raises(ValueError) as info:
        OptionPolicy.load(path)
    message = str(info.value)
    assert message.startswith(f"{str(path)!r} is not an sb3-mo2 file: ") and problem in message, message
    assert "\n" not in message and "weights_only" not in message and "issue" not in message
    for argv in (["evaluate-options", str(path)], ["train-options", "--resume", str(path), "--steps", "5"]):
        err = cli_error(capsys, argv)
        assert err == f"error: {message}", err


# ------------------------------------------------------------------------------------------- MPO settings
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gamma": 1.5}, r"MPO: gamma must be in \(0, 1\], got 1\.5"),
        ({"gamma": 0.0}, r"MPO: gamma must be in \(0, 1\], got 0\.0"),
        ({"gamma": float("nan")}, "MPO: gamma must be a finite number, got nan"),
        ({"gamma": "0.99"}, "MPO: gamma must be a number, got '0.99'"),
        ({"tau": 0.0}, r"MPO: tau must be in \(0, 1\], got 0\.0"),
        ({"tau": 1.01}, r"MPO: tau must be in \(0, 1\], got 1\.01"),
        ({"epsilon": 0.0}, "MPO: epsilon must be > 0, got 0.0"),
        ({"epsilon_kl": -0.01}, "MPO: epsilon_kl must be > 0, got -0.01"),
        ({"epsilon": float("inf")}, "MPO: epsilon must be a finite number, got inf"),
        ({"learning_rate": 0.0}, "MPO: learning_rate must be > 0, got 0.0"),
        ({"learning_rate": lambda progress: -1e-4}, "MPO: learning_rate \\(the schedule's value at the start\\) must be > 0"),
        ({"critic_learning_rate": float("nan")}, "MPO: critic_learning_rate must be a finite number, got nan"),
        ({"dual_learning_rate": -1.0}, "MPO: dual_learning_rate must be > 0, got -1.0"),
        ({"init_temperature": 0.0}, "MPO: init_temperature must be > 0"),
        ({"init_alpha": float("inf")}, "MPO: init_alpha must be a finite number"),
        ({"max_grad_norm": 0.0}, "MPO: max_grad_norm must be > 0"),
        ({"target_update_interval": 0}, "MPO: target_update_interval must be >= 1, got 0"),
        ({"target_update_interval": 2.5}, r"MPO: target_update_interval must be an integer, got 2\.5"),
        ({"data_grad_ratio": 0}, "MPO: data_grad_ratio must be a finite number > 0, got 0"),
        ({"data_grad_ratio": float("inf")}, "MPO: data_grad_ratio must be a finite number > 0, got inf"),
        ({"data_grad_ratio": "fast"}, "MPO: data_grad_ratio must be a finite number > 0, got 'fast'"),
        ({"n_steps": 0}, "MPO: n_steps must be >= 1, got 0"),
        ({"n_steps": 1.5}, r"MPO: n_steps must be an integer, got 1\.5"),
        ({"gradient_steps": 0}, r"MPO: gradient_steps must be an integer >= 1, or -1 .*got 0"),
        ({"train_freq": 0}, "MPO: train_freq must be >= 1, got 0"),
        ({"stats_window_size": 0}, "MPO: stats_window_size must be >= 1, got 0"),
    ],
)
def test_bad_mpo_settings_are_refused_in_one_line(kwargs, message):
    from sb3_mo2 import MPO

    with pytest.raises(ValueError, match=message) as info:
        MPO("MlpPolicy", "CartPole-v1", **kwargs)
    assert "\n" not in str(info.value)


def test_mpo_accepts_the_edges_of_every_range():
    from sb3_mo2 import MPO

    model = MPO(
        "MlpPolicy",
        "CartPole-v1",
        gamma=1.0,
        tau=1.0,
        learning_rate=lambda progress: 1e-3 * progress,  # a schedule: checked at its start
        critic_learning_rate=1e-3,
        gradient_steps=-1,
        train_freq=(1, "episode"),
        target_update_interval=1,
        n_steps=3,
    )
    assert model.gamma == 1.0 and model.gradient_steps == -1 and model.n_steps == 3
