"""Loading Minari datasets (ours or the official D4RL ones a user has locally) into flat arrays, with clear errors."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_mo2.data.states import STATE_LAYOUTS, layout_for_env_id, state_from_obs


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
            "MINARI_DATASETS_PATH sets the folder); collect one with: "
            f"sb3-mo2 collect pointmaze-large --steps 1000000 --seed 0 --dataset-id {dataset_id}"
        )
    return minari.load_dataset(dataset_id)


@dataclass
class FlatEpisodes:
    """All episodes of a dataset as flat arrays: step ``i`` of episode ``e`` is row ``offsets[e] + i``.

    ``states`` and ``actions`` hold one row per action (the final observation of each episode, which has no action,
    is dropped).
    """

    states: np.ndarray  # float32 [N, D]
    actions: np.ndarray  # float32 [N, A]
    offsets: np.ndarray  # int64 [E]
    lengths: np.ndarray  # int64 [E]
    episode_ids: np.ndarray  # int64 [E], the Minari episode ids
    env_id: str | None
    state_layout: str


def _env_id_of(dataset: Any) -> str | None:
    spec = getattr(dataset, "env_spec", None) or getattr(getattr(dataset, "spec", None), "env_spec", None)
    return None if spec is None else spec.id


def _space_name(space: Any) -> str:
    shape = getattr(space, "shape", None)
    return f"{type(space).__name__}{tuple(shape) if shape else ''}"


def check_dataset_spaces(dataset: Any, layout: str) -> None:
    """Raise one clear error when a dataset's spaces do not fit a state layout (before any episode is read).

    The option state needs dict observations with Box entries (``"observation"``, and ``"achieved_goal"`` for the
    ant) and continuous (Box) actions: option policies are Gaussian.

    :param dataset: a ``minari.MinariDataset``
    :param layout: ``"point"`` or ``"ant"``
    """
    import gymnasium as gym

    name = getattr(dataset, "id", "?")
    obs_space, act_space = dataset.observation_space, dataset.action_space
    needed = _LAYOUT_KEYS[layout]
    if not isinstance(obs_space, gym.spaces.Dict) or any(key not in obs_space.spaces for key in needed):
        raise ValueError(
            f"dataset {name!r} has a {_space_name(obs_space)} observation space; the {layout!r} state layout needs a "
            f"Dict observation with {' and '.join(repr(k) for k in needed)} (a PointMaze / AntMaze dataset)"
        )
    for key in needed:
        if not isinstance(obs_space[key], gym.spaces.Box):
            raise ValueError(f"dataset {name!r}: observation {key!r} is {_space_name(obs_space[key])}, expected a Box")
    dims = sum(int(obs_space[key].shape[-1]) for key in needed)
    if dims != STATE_LAYOUTS[layout]:
        raise ValueError(
            f"dataset {name!r}: the {layout!r} state layout needs {STATE_LAYOUTS[layout]} state dims, "
            f"its observation gives {dims}"
        )
    if not isinstance(act_space, gym.spaces.Box):
        raise ValueError(
            f"dataset {name!r} has a {_space_name(act_space)} action space; option policies need continuous (Box) actions"
        )


def _layout_of(dataset: Any, env_id: str | None, state_layout: str | None) -> str:
    if state_layout is not None:
        if not isinstance(state_layout, str) or state_layout not in STATE_LAYOUTS:
            raise ValueError(f"unknown state layout {state_layout!r}; known: {sorted(STATE_LAYOUTS)}")
        return state_layout
    if env_id is not None:
        return layout_for_env_id(env_id)
    obs_space = dataset.observation_space
    if not hasattr(obs_space, "spaces") or "observation" not in obs_space.spaces:
        raise ValueError(
            f"dataset {dataset.id!r} names no env and has a {_space_name(obs_space)} observation space, "
            "not a maze observation dict"
        )
    obs_dim = obs_space["observation"].shape[0]
    guesses = {"point": 4, "ant": 27}
    for layout, dim in guesses.items():
        if obs_dim == dim:
            return layout
    raise ValueError(f"dataset {dataset.id!r} names no env and has a {obs_dim}-dim observation: pass state_layout")


def _check_finite(episode_id: int, dataset_id: str, **arrays: np.ndarray) -> None:
    for name, arr in arrays.items():
        bad = ~np.isfinite(arr)
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            raise ValueError(
                f"dataset {dataset_id!r}: episode {episode_id} has NaN or inf in {name} (first at step {step}); "
                "remove or repair that episode"
            )


_LAYOUT_KEYS = {"point": ("observation",), "ant": ("achieved_goal", "observation")}


def _raw_episodes(dataset: Any, layout: str) -> Any:
    """Yield (id, observation dict, actions) per episode, reading HDF5 directly where possible (much faster)."""
    storage = dataset.storage
    path = getattr(storage, "_file_path", None)
    if type(storage).__name__ == "HDF5Storage" and path is not None and not isinstance(dataset.action_space, dict):
        import h5py

        with h5py.File(path, "r") as f:
            for episode_id in dataset.episode_indices:
                group = f[f"episode_{int(episode_id)}"]
                obs_group = group["observations"]
                obs = {k: obs_group[k][()] for k in _LAYOUT_KEYS[layout]}
                yield int(episode_id), obs, group["actions"][()]
        return
    for episode in dataset.iterate_episodes():
        yield int(episode.id), episode.observations, episode.actions


def flatten_episodes(dataset: Any, state_layout: str | None = None, progress_bar: bool = False) -> FlatEpisodes:
    """Read every episode of a Minari dataset into flat state/action arrays (option states as in docs/design.md, no goal).

    :param dataset: a ``minari.MinariDataset``
    :param state_layout: ``"point"`` or ``"ant"``; inferred from the dataset's env id when omitted
    :param progress_bar: show a progress bar while reading
    """
    from tqdm.auto import tqdm

    env_id = _env_id_of(dataset)
    layout = _layout_of(dataset, env_id, state_layout)
    check_dataset_spaces(dataset, layout)
    states, actions, lengths, ids = [], [], [], []
    for episode_id, obs, act in tqdm(
        _raw_episodes(dataset, layout), total=dataset.total_episodes, desc=f"load {dataset.id}", disable=not progress_bar
    ):
        act = np.asarray(act, dtype=np.float32)
        if act.ndim == 1:
            act = act[:, None]
        n = act.shape[0]
        if n == 0:
            continue
        s = state_from_obs(obs, layout)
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
        state_layout=layout,
    )
