"""SequenceDataset: exact contiguous single-episode snippets, uniform starts, episode split, seeding and errors."""

from __future__ import annotations

from collections import Counter

import minari
import numpy as np
import pytest
import torch

from sb3_mo2.data.datasets import DatasetNotFoundError
from sb3_mo2.data.sequences import SequenceDataset


def _episode(n, start=0.0, obs_dim=4, goal_dim=2):
    """A hand-made episode whose every entry encodes (episode start value, step)."""
    t = np.arange(n + 1, dtype=np.float64)[:, None]
    return {
        "observation": start + t + np.arange(obs_dim) / 100.0,
        "achieved_goal": start + t + 0.5 + np.arange(goal_dim) / 100.0,
        "actions": (start + t[:-1] + np.arange(2) / 10.0) / 1e4,
    }


def test_snippets_are_exact_contiguous_slices(pointmaze_dataset_id):
    ds = SequenceDataset(pointmaze_dataset_id, seq_len=50, val_fraction=0.1, seed=0, observation="point")
    raw = {int(e.id): e for e in minari.load_dataset(pointmaze_dataset_id).iterate_episodes()}
    for split in ("train", "val"):
        batch = ds.sample(64, split)
        assert batch.states.shape == (64, 50, 4) and batch.actions.shape == (64, 50, 2)
        assert batch.states.dtype == torch.float32
        for b in range(64):
            episode = raw[int(ds.episode_ids[int(batch.episode_index[b])])]
            k = int(batch.start_step[b])
            assert k + 50 <= len(episode)  # never crosses the episode's end
            expected = episode.observations["observation"][k : k + 50].astype(np.float32)
            np.testing.assert_array_equal(batch.states[b].numpy(), expected)
            np.testing.assert_array_equal(batch.actions[b].numpy(), episode.actions[k : k + 50])
            assert bool(batch.episode_start[b]) == (k == 0)


def test_uniform_over_valid_starts_and_short_episodes(minari_writer):
    # lengths 5 (shorter than T: never sampled), 12 and 30 -> 3 + 21 valid starts
    minari_writer("sb3_mo2_test/uniform-v0", [_episode(5, 0), _episode(12, 1000), _episode(30, 2000)])
    with pytest.warns(UserWarning, match="shorter than"):
        pass_through = SequenceDataset("sb3_mo2_test/uniform-v0", seq_len=10, val_fraction=0.0, seed=0, observation="point")
    ds = pass_through
    assert ds.num_snippets("train") == 24
    assert ds.dropped_fraction == pytest.approx(5 / 47)
    batch = ds.sample(48_000)
    first = batch.states[:, 0, 0].numpy()
    assert not np.any(first < 1000)  # the short episode never appears
    counts = Counter(np.round(first).astype(int).tolist())
    assert len(counts) == 24
    freq = np.array(list(counts.values())) / 48_000
    np.testing.assert_allclose(freq, 1 / 24, atol=0.004)  # ~ 5 sigma of a multinomial with n = 48000
    # episode starts flagged exactly at step 0
    np.testing.assert_array_equal(batch.episode_start.numpy(), np.isin(np.round(first), [1000, 2000]))


def test_split_is_by_episode_and_sampling_is_seeded(pointmaze_dataset_id):
    ds = SequenceDataset(pointmaze_dataset_id, seq_len=50, val_fraction=0.2, seed=3, observation="point")
    assert set(ds.train_episodes).isdisjoint(ds.val_episodes) and ds.val_episodes.size >= 1
    val = ds.sample(256, "val")
    assert set(val.episode_index.tolist()) <= set(ds.val_episodes.tolist())
    train = ds.sample(256, "train")
    assert set(train.episode_index.tolist()) <= set(ds.train_episodes.tolist())
    again = SequenceDataset(pointmaze_dataset_id, seq_len=50, val_fraction=0.2, seed=3, observation="point")
    np.testing.assert_array_equal(again.val_episodes, ds.val_episodes)
    a, b = (
        SequenceDataset(pointmaze_dataset_id, seq_len=50, seed=5, observation="point"),
        SequenceDataset(pointmaze_dataset_id, seq_len=50, seed=5, observation="point"),
    )
    for _ in range(3):
        torch.testing.assert_close(a.sample(8).states, b.sample(8).states)
    state = a.get_rng_state()
    x = a.sample(8).states
    a.set_rng_state(state)
    torch.testing.assert_close(a.sample(8).states, x)
    v1, v2 = ds.validation_batches(16, 2, seed=1), ds.validation_batches(16, 2, seed=1)
    torch.testing.assert_close(v1[1].states, v2[1].states)


def test_ant_layout_is_xy_then_proprioception(minari_writer):
    episodes = [_episode(20, 0, obs_dim=27), _episode(20, 100, obs_dim=27)]
    minari_writer("sb3_mo2_test/ant-v0", episodes, obs_dims=(27, 2), act_dim=2)
    ds = SequenceDataset("sb3_mo2_test/ant-v0", seq_len=10, val_fraction=0.0, observation="ant")
    assert ds.state_layout == "ant" and ds.state_dim == 29
    batch = ds.sample(4)
    s = batch.states[0, 0].numpy()
    step = s[2] - 0.0  # observation[0] = start + t
    np.testing.assert_allclose(s[:2], step + 0.5 + np.arange(2) / 100.0, rtol=1e-6)


def test_a_missing_dataset_in_an_empty_root_is_named_with_the_command_that_makes_it(tmp_path, monkeypatch):
    from sb3_mo2.data.datasets import load_minari_dataset

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))  # a fresh machine: no dataset at all
    with pytest.raises(DatasetNotFoundError) as info:
        load_minari_dataset("nobody/missing-v0")
    message = str(info.value)
    assert "'nobody/missing-v0'" in message and "local datasets: none" in message
    assert "sb3-mo2 collect pointmaze-large --steps 1000000 --seed 0 --dataset-id nobody/missing-v0" in message


def test_errors_name_the_problem(pointmaze_dataset_id, minari_writer):
    with pytest.raises(DatasetNotFoundError) as info:
        SequenceDataset("sb3_mo2_test/missing-v0")
    message = str(info.value)
    assert pointmaze_dataset_id in message and "sb3-mo2 collect pointmaze-large" in message
    with pytest.raises(ValueError, match=r"longer than every episode .*longest: \d+ steps"):
        SequenceDataset(pointmaze_dataset_id, seq_len=100_000, observation="point")
    bad = _episode(10, 0)
    bad["observation"][4, 1] = np.nan
    minari_writer("sb3_mo2_test/nan-v0", [_episode(10, 0), _episode(10, 50), bad])
    with pytest.raises(ValueError, match="episode 2 has NaN or inf in states"):
        SequenceDataset("sb3_mo2_test/nan-v0", seq_len=5)
    with pytest.raises(ValueError, match="split"):
        SequenceDataset(pointmaze_dataset_id, seq_len=10, observation="point").sample(2, split="test")
