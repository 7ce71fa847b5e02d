"""Uniform sampling of fixed-length snippets from a Minari dataset, as batches of torch tensors.

Snippets never cross episode boundaries. Episodes shorter than ``seq_len`` yield no snippet: HO2/MO2 need every
snippet to have the same length (the posterior runs over a full [B, T] batch), and padding would put steps with no data
into the recursion. How many steps that leaves out is reported as :attr:`SequenceDataset.dropped_fraction` and warned
about when above 10 %. The train/validation split is by episode, among the episodes long enough to sample from.

Memory: states and actions are stored once as flat float32 arrays (a 4M-step Maze2D dataset is about 100 MB); a batch
is gathered by index, never copied per snippet ahead of time.
"""

from __future__ import annotations

import hashlib
import numbers
import os
import warnings
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import torch

from sb3_mo2.data.datasets import flatten_episodes, load_minari_dataset

if TYPE_CHECKING:
    from sb3_mo2.data.observation_spec import ObservationSpec


class SnippetBatch(NamedTuple):
    """A batch of B snippets of T steps.

    :param states: float32 [B, T, D] option states (docs/design.md; never the goal)
    :param actions: float32 [B, T, A] dataset actions (Discrete actions one-hot, A = n)
    :param episode_start: bool [B], the snippet starts at its episode's first step
    :param episode_index: int64 [B], position of the snippet's episode in the dataset (``SequenceDataset.episode_ids``)
    :param start_step: int64 [B], the snippet's first step within its episode
    """

    states: torch.Tensor
    actions: torch.Tensor
    episode_start: torch.Tensor
    episode_index: torch.Tensor
    start_step: torch.Tensor

    def to(self, device: torch.device | str) -> SnippetBatch:
        """The same batch on another device."""
        return SnippetBatch(*(t.to(device) for t in self))


class SequenceDataset:
    """Samples B x T snippets of (state, action) from any Minari dataset with Box or Discrete actions.

    :param dataset: a Minari dataset id (loaded from ``MINARI_DATASETS_PATH``) or a ``minari.MinariDataset``
    :param seq_len: snippet length T (paper: 100)
    :param val_fraction: share of the (long enough) episodes held out for validation; at least one when there are two or more
    :param seed: seeds the split and the sampling
    :param observation: how observations become option states
        (:class:`~sb3_mo2.data.observation_spec.ObservationSpec`): ``None`` (default) for the default spec of the
        dataset's observation space (a Dict: every key but the goal keys), a preset name (``"point"``, ``"ant"``), a
        mapping ``{keys: [...], position_dims: [...]}`` or a spec
    :param state_layout: the earlier name of ``observation`` for the two maze presets (``"point"`` / ``"ant"``)
    :param progress_bar: show a progress bar while reading the dataset
    """

    def __init__(
        self,
        dataset: str | Any,
        seq_len: int = 100,
        val_fraction: float = 0.05,
        seed: int = 0,
        observation: Any = None,
        progress_bar: bool = False,
        state_layout: str | None = None,
    ) -> None:
        if isinstance(seq_len, bool) or not isinstance(seq_len, numbers.Integral) or seq_len < 1:
            raise ValueError(f"seq_len must be an integer >= 1, got {seq_len!r}")
        if isinstance(val_fraction, bool) or not isinstance(val_fraction, numbers.Real) or not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must be a number in [0, 1), got {val_fraction!r}")
        if isinstance(dataset, os.PathLike):
            dataset = os.fspath(dataset)
        if not isinstance(dataset, str) and not hasattr(dataset, "iterate_episodes"):
            raise TypeError(
                f"dataset must be a Minari dataset id (str) or a minari.MinariDataset, got {type(dataset).__name__}"
            )
        self.minari_dataset: Any = load_minari_dataset(dataset) if isinstance(dataset, str) else dataset
        self.dataset_id: str = self.minari_dataset.id
        self.seq_len: int = int(seq_len)
        self.seed = int(seed)
        if state_layout is not None:
            if observation is not None and observation != state_layout:
                raise ValueError(f"give observation or state_layout, not both (got {observation!r} and {state_layout!r})")
            observation = state_layout
        flat = flatten_episodes(self.minari_dataset, observation=observation, progress_bar=progress_bar)
        self._flat = flat
        self.env_id: str | None = flat.env_id
        #: how the dataset's observations became option states (saved with the options trained on it)
        self.observation_spec: ObservationSpec = flat.observation_spec
        #: the dataset's action space (Box: actions as they are; Discrete: stored one-hot)
        self.action_space = flat.action_space
        self.episode_ids = flat.episode_ids
        self._states = torch.from_numpy(flat.states)
        self._actions = torch.from_numpy(flat.actions)

        long_enough = np.flatnonzero(flat.lengths >= self.seq_len)
        if long_enough.size == 0:
            raise ValueError(
                f"seq_len={self.seq_len} is longer than every episode of {self.dataset_id!r} "
                f"(longest: {int(flat.lengths.max())} steps); use seq_len <= {int(flat.lengths.max())}"
            )
        self.dropped_fraction = 1.0 - float(flat.lengths[long_enough].sum()) / float(flat.lengths.sum())
        if self.dropped_fraction > 0.10:
            warnings.warn(
                f"{self.dropped_fraction:.1%} of the steps of {self.dataset_id!r} lie in episodes shorter than "
                f"seq_len={self.seq_len} and are never sampled",
                stacklevel=2,
            )

        split_rng = np.random.default_rng(self.seed)
        order = split_rng.permutation(long_enough)
        n_val = round(val_fraction * order.size)
        if val_fraction > 0 and order.size >= 2:
            n_val = min(max(n_val, 1), order.size - 1)
        self.val_episodes = np.sort(order[:n_val])
        self.train_episodes = np.sort(order[n_val:])
        self._starts = {"train": self._valid_starts(self.train_episodes), "val": self._valid_starts(self.val_episodes)}
        self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, 1]))

        in_train = np.repeat(np.isin(np.arange(flat.lengths.size), self.train_episodes), flat.lengths)
        train_states = flat.states[in_train].astype(np.float64)
        self.state_mean = train_states.mean(axis=0).astype(np.float32)
        self.state_std = (train_states.std(axis=0) + 1e-6).astype(np.float32)
        space = self.minari_dataset.action_space
        if self.discrete_actions:  # one-hot rows: every column lies in [0, 1]
            self.action_low = np.zeros(self.action_dim, dtype=np.float32)
            self.action_high = np.ones(self.action_dim, dtype=np.float32)
        else:
            self.action_low = np.asarray(space.low, dtype=np.float32)
            self.action_high = np.asarray(space.high, dtype=np.float32)

    def _valid_starts(self, episodes: np.ndarray) -> np.ndarray:
        """Flat row indices at which a full snippet of ``seq_len`` steps fits inside one episode."""
        if episodes.size == 0:
            return np.empty(0, dtype=np.int64)
        parts = [
            np.arange(self._flat.offsets[e], self._flat.offsets[e] + self._flat.lengths[e] - self.seq_len + 1)
            for e in episodes
        ]
        return np.concatenate(parts).astype(np.int64)

    # ------------------------------------------------------------------------------------------------ info
    @property
    def state_layout(self) -> str | None:
        """The observation preset's name (``"point"``, ``"ant"``), ``None`` for a spec built from the space."""
        return self.observation_spec.name

    @property
    def discrete_actions(self) -> bool:
        """Whether the actions are Discrete (stored one-hot: :attr:`action_dim` is the number of actions)."""
        import gymnasium as gym

        return isinstance(self.action_space, gym.spaces.Discrete)

    @property
    def state_dim(self) -> int:
        """Dimension of the option state."""
        return int(self._states.shape[1])

    @property
    def action_dim(self) -> int:
        """Dimension of the action."""
        return int(self._actions.shape[1])

    @property
    def total_steps(self) -> int:
        """Steps (state-action pairs) in the dataset."""
        return int(self._states.shape[0])

    @property
    def num_episodes(self) -> int:
        """Non-empty episodes in the dataset."""
        return int(self._flat.lengths.size)

    def num_snippets(self, split: str = "train") -> int:
        """Number of distinct snippet start positions in a split."""
        return int(self._split_starts(split).size)

    def _split_starts(self, split: str) -> np.ndarray:
        if split not in self._starts:
            raise ValueError(f"split must be 'train' or 'val', got {split!r}")
        starts = self._starts[split]
        if starts.size == 0:
            raise ValueError(f"the {split!r} split of {self.dataset_id!r} is empty (val_fraction=0, or too few episodes)")
        return starts

    def train_state_sample(self, max_rows: int, seed: int = 0) -> torch.Tensor:
        """Up to ``max_rows`` states of the training split's episodes (all of them when there are fewer), unnormalised.

        :param max_rows: the most rows returned
        :param seed: seeds the choice of rows (none is drawn when all are returned)
        """
        lengths = self._flat.lengths
        in_train = np.repeat(np.isin(np.arange(lengths.size), self.train_episodes), lengths)
        rows = np.flatnonzero(in_train)
        if rows.size > max_rows:
            rows = np.sort(np.random.default_rng(seed).choice(rows, size=max_rows, replace=False))
        return self._states[torch.from_numpy(rows)]

    def clipped_action_fraction(self, split: str = "train", tolerance: float = 1e-6) -> float:
        """Share of a split's steps with at least one action dimension at a bound of the action space.

        Data recorded after clipping a behaviour policy's actions (D4RL's Maze2D PD controller plus noise) has many;
        the trainer's ``likelihood="auto"`` models such actions with the censored Gaussian. 0 for Discrete actions.

        :param split: ``"train"``, ``"val"`` or ``"all"``
        :param tolerance: an action within ``tolerance * (high - low)`` of a bound counts as at the bound
        """
        if self.discrete_actions:
            return 0.0
        if split == "all":
            actions = self._flat.actions
        else:
            if split not in self._starts:
                raise ValueError(f"split must be 'train', 'val' or 'all', got {split!r}")
            episodes = self.train_episodes if split == "train" else self.val_episodes
            if episodes.size == 0:
                return 0.0
            rows = np.isin(np.repeat(np.arange(self._flat.lengths.size), self._flat.lengths), episodes)
            actions = self._flat.actions[rows]
        if actions.shape[0] == 0:
            return 0.0
        margin = tolerance * (self.action_high - self.action_low)
        at_bound = (actions >= self.action_high - margin) | (actions <= self.action_low + margin)
        return float(at_bound.any(axis=1).mean())

    def episode(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """States and actions of the dataset's ``index``-th episode (as in :attr:`episode_ids`)."""
        o, n = int(self._flat.offsets[index]), int(self._flat.lengths[index])
        return self._flat.states[o : o + n], self._flat.actions[o : o + n]

    def fingerprint(self, sample_rows: int = 4096) -> dict[str, Any]:
        """What identifies the data (not the split): episode and step counts and a hash of a sample of the steps.

        A dataset re-collected under the same id (other seed, size or noise) gets a different fingerprint; trainer
        checkpoints store it so that a resume on other data is refused (see ``OfflineOptionTrainer.resume``).

        :param sample_rows: steps hashed (evenly spaced over the dataset), together with every episode length
        :return: ``{"dataset_id", "episodes", "steps", "sample_sha256"}``
        """
        n = self.total_steps
        rows = np.unique(np.linspace(0, n - 1, num=min(n, int(sample_rows))).astype(np.int64))
        digest = hashlib.sha256()
        digest.update(np.ascontiguousarray(self._flat.lengths, dtype=np.int64).tobytes())
        digest.update(np.ascontiguousarray(self._flat.states[rows]).tobytes())
        digest.update(np.ascontiguousarray(self._flat.actions[rows]).tobytes())
        return {
            "dataset_id": self.dataset_id,
            "episodes": self.num_episodes,
            "steps": n,
            "sample_sha256": digest.hexdigest(),
        }

    # -------------------------------------------------------------------------------------------- sampling
    def sample(self, batch_size: int, split: str = "train", generator: np.random.Generator | None = None) -> SnippetBatch:
        """B snippets drawn uniformly over the valid start positions of a split (with replacement).

        :param batch_size: number of snippets B
        :param split: ``"train"`` or ``"val"``
        :param generator: a numpy generator to draw with (default: the dataset's own, seeded by ``seed``)
        """
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        starts = self._split_starts(split)
        rng = self.rng if generator is None else generator
        rows = starts[rng.integers(starts.size, size=batch_size)]
        return self._gather(rows)

    def _gather(self, rows: np.ndarray) -> SnippetBatch:
        index = torch.from_numpy(rows)[:, None] + torch.arange(self.seq_len)
        episode = np.searchsorted(self._flat.offsets, rows, side="right") - 1
        start_step = rows - self._flat.offsets[episode]
        return SnippetBatch(
            states=self._states[index],
            actions=self._actions[index],
            episode_start=torch.from_numpy(start_step == 0),
            episode_index=torch.from_numpy(episode.astype(np.int64)),
            start_step=torch.from_numpy(start_step.astype(np.int64)),
        )

    def validation_batches(self, batch_size: int, n_batches: int, seed: int = 0) -> list[SnippetBatch]:
        """A fixed list of validation batches (the same for the same seed), for comparable metrics across runs."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 2, seed]))
        return [self.sample(batch_size, "val", generator=rng) for _ in range(n_batches)]

    # ---------------------------------------------------------------------------------- reproducibility
    def get_rng_state(self) -> dict[str, Any]:
        """State of the sampling generator (for checkpoints)."""
        return self.rng.bit_generator.state

    def set_rng_state(self, state: dict[str, Any]) -> None:
        """Restore the sampling generator from :meth:`get_rng_state`."""
        self.rng.bit_generator.state = state

    def __repr__(self) -> str:
        return (
            f"SequenceDataset({self.dataset_id!r}, env={self.env_id}, state={self.observation_spec.describe()}, "
            f"steps={self.total_steps}, "
            f"episodes={self.num_episodes}, seq_len={self.seq_len}, train/val episodes="
            f"{self.train_episodes.size}/{self.val_episodes.size})"
        )
