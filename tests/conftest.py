"""Shared fixtures: every test writes Minari datasets into a private temporary root, never the user's."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

TINY_DATASET_ID = "sb3_mo2_test/pointmaze-tiny-v0"
#: trainer settings small enough for a gradient step in milliseconds (lists, so they also serve as YAML config values),
#: with the point maze's state (the tiny dataset's): x, y, vx, vy
TINY_TRAINER = {
    "observation": "point",
    "seq_len": 20,
    "batch_size": 8,
    "net_arch": [16, 16],
    "controller_component_size": 8,
    "transition_net_arch": [16, 16],
    "eval_interval": None,
    "log_interval": 2,
    "verbose": 0,
}


@pytest.fixture(scope="session")
def minari_root(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A temporary MINARI_DATASETS_PATH for the whole test session."""
    root = str(tmp_path_factory.mktemp("minari_datasets"))
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = root
    yield root
    if old is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = old


@pytest.fixture
def restore_torch_threads() -> Iterator[None]:
    """Give back torch's thread count after a test that changes it (e.g. through ``--num-threads``)."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture(autouse=True)
def _isolated_minari_root(minari_root: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", minari_root)


@pytest.fixture(scope="session")
def pointmaze_dataset_id(minari_root: str) -> str:
    """A small (20k-step, seed 0, noise 0.5) goal-to-goal PointMaze-large dataset, collected once per session."""
    from sb3_mo2.data.collect import collect_pointmaze_dataset

    collect_pointmaze_dataset(TINY_DATASET_ID, n_steps=20_000, seed=0, noise=0.5, progress_bar=False)
    return TINY_DATASET_ID


def write_minari_dataset(dataset_id: str, episodes: list[dict], obs_dims: tuple[int, int] = (4, 2), act_dim: int = 2) -> None:
    """Write hand-made episodes as a Minari dataset of maze-shaped dict observations.

    :param dataset_id: the Minari id
    :param episodes: dicts with ``observation`` [n+1, obs_dims[0]], ``achieved_goal`` [n+1, obs_dims[1]] and
        ``actions`` [n, act_dim] (``desired_goal`` defaults to zeros)
    """
    import gymnasium as gym
    import minari
    import numpy as np
    from minari.data_collector import EpisodeBuffer

    obs_space = gym.spaces.Dict(
        {
            "achieved_goal": gym.spaces.Box(-np.inf, np.inf, (obs_dims[1],), np.float64),
            "desired_goal": gym.spaces.Box(-np.inf, np.inf, (obs_dims[1],), np.float64),
            "observation": gym.spaces.Box(-np.inf, np.inf, (obs_dims[0],), np.float64),
        }
    )
    act_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    buffers = []
    for i, ep in enumerate(episodes):
        n = len(ep["actions"])
        truncations = np.zeros(n, dtype=bool)
        truncations[-1] = True
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations={
                    "achieved_goal": np.asarray(ep["achieved_goal"], dtype=np.float64),
                    "desired_goal": np.asarray(ep.get("desired_goal", np.zeros((n + 1, obs_dims[1]))), dtype=np.float64),
                    "observation": np.asarray(ep["observation"], dtype=np.float64),
                },
                actions=np.asarray(ep["actions"], dtype=np.float32),
                rewards=np.zeros(n),
                terminations=np.zeros(n, dtype=bool),
                truncations=truncations,
            )
        )
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            observation_space=obs_space,
            action_space=act_space,
            algorithm_name="hand-made",
            data_format="hdf5",
        )


@pytest.fixture
def minari_writer():
    """The :func:`write_minari_dataset` helper, as a fixture."""
    return write_minari_dataset
