"""Loading Minari datasets (ours or the official D4RL ones a user has locally) into flat arrays, with clear errors."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_mo2.data.observation_spec import ObservationSpec


class DatasetNotFoundError(FileNotFoundError):
    """A Minari dataset id that is not in the local dataset root."""


def load_minari_dataset(dataset_id: str) -> Any:
    """``minari.load_dataset`` without downloading, with an error that lists the local datasets and the collect command.

    :param dataset_id: a Minari id such as ``"sb3_mo2/pointmaze-large-v0"`` or ``"D4RL/pointmaze/large-v2"``
    """
    import minari
    from minari.storage import get_dataset_path

    if not isinstance(dataset_id, str):
        raise TypeError(f"a Minari dataset id must be a string, got {type(dataset_id).__name__} {dataset_id!r}")
    local = sorted(minari.list_local_datasets())
    if dataset_id not in local:
        # Ids of the same namespace first, then by similarity, so that the intended id is listed in a crowded root.
        namespace = dataset_id.rsplit("/", 1)[0] if "/" in dataset_id else None
        similar = difflib.get_close_matches(dataset_id, local, n=max(1, len(local)), cutoff=0.0)
        nearest = sorted(similar, key=lambda name: namespace is None or not name.startswith(namespace + "/"))
        shown = 40
        listed = ", ".join(nearest[:shown]) if local else "none"
        if len(local) > shown:
            listed += f", ... ({len(local)} in all)"
        raise DatasetNotFoundError(
            f"Minari dataset {dataset_id!r} is not in {get_dataset_path()} (local datasets: {listed}; "
            "MINARI_DATASETS_PATH sets the folder); record your own (docs/your_own_data.md), or collect a maze "
            f"dataset with: sb3-mo2 collect pointmaze-large --steps 1000000 --seed 0 --dataset-id {dataset_id}"
        )
    return minari.load_dataset(dataset_id)


@dataclass
class FlatEpisodes:
    """All episodes of a dataset as flat arrays: step ``i`` of episode ``e`` is row ``offsets[e] + i``.

    ``states`` and ``actions`` hold one row per action (the final observation of each episode, which has no action,
    is dropped). Box actions are stored as they are; Discrete actions one-hot (``actions`` then has ``n`` columns and
    ``action_space`` says so).
    """

    states: np.ndarray  # float32 [N, D]
    actions: np.ndarray  # float32 [N, A] (Discrete: one-hot, A = n)
    offsets: np.ndarray  # int64 [E]
    lengths: np.ndarray  # int64 [E]
    episode_ids: np.ndarray  # int64 [E], the Minari episode ids
    env_id: str | None
    observation_spec: ObservationSpec
    action_space: Any

    @property
    def state_layout(self) -> str | None:
        """The observation preset's name (``"point"``, ``"ant"``), ``None`` for a spec built from the space."""
        return self.observation_spec.name


def _env_id_of(dataset: Any) -> str | None:
    spec = getattr(dataset, "env_spec", None) or getattr(getattr(dataset, "spec", None), "env_spec", None)
    return None if spec is None else spec.id


def _space_name(space: Any) -> str:
    shape = getattr(space, "shape", None)
    return f"{type(space).__name__}{tuple(shape) if shape else ''}"


def check_action_space(space: Any, where: str) -> None:
    """Raise one clear error when an action space is neither a ``Box`` nor a ``Discrete`` (what pi^L can model).

    :param space: the action space
    :param where: how the message names its owner (``"dataset 'x'"``)
    """
    import gymnasium as gym

    if isinstance(space, gym.spaces.Box):
        if len(space.shape) != 1:
            raise ValueError(f"{where} has a {_space_name(space)} action space; option policies need flat (1-d) Box actions")
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(
                f"{where} has Box actions with infinite bounds; pi^L's mean lies within the bounds: give the action "
                "space finite low / high"
            )
        return
    if isinstance(space, gym.spaces.Discrete):
        return
    raise ValueError(
        f"{where} has a {_space_name(space)} action space; option policies model Box (Gaussian) or Discrete "
        "(categorical) actions"
    )


def check_dataset_spaces(dataset: Any, observation: Any = None) -> ObservationSpec:
    """The dataset's observation spec, after one clear error where its spaces do not fit (before any episode is read).

    :param dataset: a ``minari.MinariDataset``
    :param observation: the spec setting (``None``: the default spec of the dataset's observation space; a preset
        name such as ``"point"`` / ``"ant"``; a mapping ``{keys: [...], position_dims: [...]}``; a spec)
    :return: the spec, fitted to the dataset's observation space
    """
    name = getattr(dataset, "id", "?")
    try:
        spec = ObservationSpec.resolve(observation, dataset.observation_space)
    except ValueError as exc:
        raise ValueError(f"dataset {name!r}: {exc}") from None
    check_action_space(dataset.action_space, f"dataset {name!r}")
    return spec


def _check_finite(episode_id: int, dataset_id: str, **arrays: np.ndarray) -> None:
    for name, arr in arrays.items():
        bad = ~np.isfinite(arr)
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            raise ValueError(
                f"dataset {dataset_id!r}: episode {episode_id} has NaN or inf in {name} (first at step {step}); "
                "remove or repair that episode"
            )


def _raw_episodes(dataset: Any, spec: ObservationSpec) -> Any:
    """Yield (id, observations, actions) per episode, reading HDF5 directly where possible (much faster): the
    observations as an array (non-Dict spaces) or a dict of the spec's keys."""
    import gymnasium as gym

    storage = dataset.storage
    path = getattr(storage, "_file_path", None)
    plain = isinstance(dataset.observation_space, (gym.spaces.Box, gym.spaces.Dict, gym.spaces.Discrete))
    if type(storage).__name__ == "HDF5Storage" and path is not None and plain and not isinstance(dataset.action_space, dict):
        import h5py

        keys = [k for k in dict.fromkeys(spec.keys) if k is not None]
        with h5py.File(path, "r") as f:
            for episode_id in dataset.episode_indices:
                group = f[f"episode_{int(episode_id)}"]
                obs_node = group["observations"]
                if isinstance(obs_node, h5py.Group):
                    obs: Any = {k: obs_node[k][()] for k in keys}
                else:
                    obs = obs_node[()]
                yield int(episode_id), obs, group["actions"][()]
        return
    for episode in dataset.iterate_episodes():
        yield int(episode.id), episode.observations, episode.actions


def encode_actions(actions: Any, space: Any, where: str = "actions") -> np.ndarray:
    """Dataset actions as float32 rows: Box actions ``[N, A]`` as they are, Discrete ones one-hot ``[N, n]``.

    :param actions: the episode's actions
    :param space: the action space
    :param where: how errors name the actions
    :raises ValueError: a Discrete action that is not an integer of the space
    """
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        index = np.asarray(actions).reshape(-1)
        if index.dtype.kind == "f" and (not np.all(np.isfinite(index)) or np.any(index != np.round(index))):
            raise ValueError(f"{where}: Discrete actions must be integers")
        index = index.astype(np.int64) - int(space.start)
        if index.size and (index.min() < 0 or index.max() >= int(space.n)):
            bad = np.unique(index[(index < 0) | (index >= int(space.n))] + int(space.start))[:5].tolist()
            raise ValueError(
                f"{where}: actions {bad} lie outside the action space Discrete({int(space.n)}, start={int(space.start)})"
            )
        return np.eye(int(space.n), dtype=np.float32)[index]
    act = np.asarray(actions, dtype=np.float32)
    if act.ndim == 1:
        act = act[:, None]
    return act


def flatten_episodes(dataset: Any, observation: Any = None, progress_bar: bool = False) -> FlatEpisodes:
    """Read every episode of a Minari dataset into flat state / action arrays (the option states of an observation
    spec: never the goal).

    :param dataset: a ``minari.MinariDataset``
    :param observation: the observation spec setting (see :func:`check_dataset_spaces`; ``None``: the default spec
        of the dataset's observation space)
    :param progress_bar: show a progress bar while reading
    """
    from tqdm.auto import tqdm

    env_id = _env_id_of(dataset)
    spec = check_dataset_spaces(dataset, observation)
    action_space = dataset.action_space
    states, actions, lengths, ids = [], [], [], []
    for episode_id, obs, act in tqdm(
        _raw_episodes(dataset, spec), total=dataset.total_episodes, desc=f"load {dataset.id}", disable=not progress_bar
    ):
        act = encode_actions(act, action_space, f"dataset {dataset.id!r}: episode {episode_id}")
        n = act.shape[0]
        if n == 0:
            continue
        try:
            s = spec(obs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"dataset {dataset.id!r}: episode {episode_id}: {exc}") from None
        if s.shape[0] != n + 1:
            raise ValueError(
                f"dataset {dataset.id!r}: episode {episode_id} has {s.shape[0]} observations for {n} actions (expected n + 1)"
            )
        _check_finite(episode_id, dataset.id, states=s[:n], actions=act)
        states.append(s[:n])
        actions.append(act)
        lengths.append(n)
        ids.append(episode_id)
    if not lengths:
        raise ValueError(f"dataset {dataset.id!r} has no non-empty episodes")
    lengths_arr = np.asarray(lengths, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths_arr)[:-1]]).astype(np.int64)
    return FlatEpisodes(
        states=np.concatenate(states).astype(np.float32, copy=False),
        actions=np.concatenate(actions).astype(np.float32, copy=False),
        offsets=offsets,
        lengths=lengths_arr,
        episode_ids=np.asarray(ids, dtype=np.int64),
        env_id=env_id,
        observation_spec=spec,
        action_space=action_space,
    )
