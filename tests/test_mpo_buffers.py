"""The option replay buffers' n-step targets against a step-by-step reference, and MPO's n_steps setting."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_mo2.mpo import MPO
from sb3_mo2.mpo.buffers import OptionDictReplayBuffer, OptionReplayBuffer

DATA = Path(__file__).parent / "data"
GAMMA = 0.9
N_ENVS = 2
N_ACTIONS = 3


def _filled_buffer(buffer_cls: type, n_steps: int, size: int = 7, adds: int = 11, seed: int = 0):
    """A buffer after ``adds`` steps of two envs (it wraps when adds > size), with random ends, truncations and k."""
    rng = np.random.default_rng(seed)
    if buffer_cls is OptionDictReplayBuffer:
        obs_space = spaces.Dict({"a": spaces.Box(-1, 1, (2,), np.float32), "b": spaces.Box(-1, 1, (1,), np.float32)})
    else:
        obs_space = spaces.Box(-1, 1, (2,), np.float32)
    buffer = buffer_cls(
        size,
        obs_space,
        spaces.Discrete(N_ACTIONS),
        device="cpu",
        n_envs=N_ENVS,
        gamma=GAMMA,
        action_masks=True,
        n_steps=n_steps,
    )

    def draw():
        if isinstance(obs_space, spaces.Dict):
            return {key: rng.uniform(-1, 1, (N_ENVS, *space.shape)).astype(np.float32) for key, space in obs_space.items()}
        return rng.uniform(-1, 1, (N_ENVS, 2)).astype(np.float32)

    for _ in range(adds):
        done = rng.random(N_ENVS) < 0.3
        truncated = done & (rng.random(N_ENVS) < 0.5)
        infos = [{"discount": GAMMA ** int(rng.integers(1, 6)), "TimeLimit.truncated": bool(t)} for t in truncated]
        buffer.set_action_masks(rng.random((N_ENVS, N_ACTIONS)) < 0.7, rng.random((N_ENVS, N_ACTIONS)) < 0.7)
        buffer.add(draw(), draw(), rng.integers(0, N_ACTIONS, (N_ENVS, 1)), rng.normal(size=N_ENVS), done, infos)
    return buffer


def _reference(buffer, row: int, env: int, n_steps: int) -> tuple[float, float, int]:
    """Walk the decisions after ``row`` one by one: the return, the bootstrap discount and the last row used."""
    newest = (buffer.pos - 1) % buffer.buffer_size
    ret, discount = 0.0, 1.0
    for step in range(n_steps):
        ret += discount * float(buffer.rewards[row, env])
        discount *= float(buffer.discounts[row, env])
        if buffer.dones[row, env] or row == newest or step == n_steps - 1:
            break
        row = (row + 1) % buffer.buffer_size
    return ret, discount, row


@pytest.mark.parametrize("buffer_cls", [OptionReplayBuffer, OptionDictReplayBuffer])
@pytest.mark.parametrize(("n_steps", "adds"), [(3, 11), (4, 5), (10, 11)])
def test_n_step_samples_match_a_step_by_step_reference(buffer_cls, n_steps, adds):
    buffer = _filled_buffer(buffer_cls, n_steps, adds=adds)
    rows = np.arange(buffer.buffer_size if buffer.full else buffer.pos).repeat(4)
    np.random.seed(1)
    samples = buffer._get_samples(rows)
    np.random.seed(1)
    envs = np.random.randint(0, N_ENVS, size=len(rows))
    stopped_early = 0
    for i, (row, env) in enumerate(zip(rows, envs, strict=True)):
        ret, discount, last = _reference(buffer, int(row), int(env), n_steps)
        stopped_early += last != (row + n_steps - 1) % buffer.buffer_size
        assert samples.rewards[i, 0].item() == pytest.approx(ret, rel=1e-5, abs=1e-6)
        assert samples.discounts[i, 0].item() == pytest.approx(discount, rel=1e-5)
        terminal = buffer.dones[last, env] * (1 - buffer.timeouts[last, env])
        assert samples.dones[i, 0].item() == terminal
        np.testing.assert_array_equal(samples.action_masks[i].numpy(), buffer.action_masks[row, env])
        np.testing.assert_array_equal(samples.next_action_masks[i].numpy(), buffer.next_action_masks[last, env])
        if isinstance(samples.observations, dict):
            for key in samples.observations:
                np.testing.assert_array_equal(samples.observations[key][i].numpy(), buffer.observations[key][row, env])
                next_obs = buffer.next_observations[key][last, env]
                np.testing.assert_array_equal(samples.next_observations[key][i].numpy(), next_obs)
        else:
            np.testing.assert_array_equal(samples.observations[i].numpy(), buffer.observations[row, env])
            np.testing.assert_array_equal(samples.next_observations[i].numpy(), buffer.next_observations[last, env])
    assert stopped_early > 0  # episode ends and the newest row cut some returns short


@pytest.mark.parametrize("buffer_cls", [OptionReplayBuffer, OptionDictReplayBuffer])
def test_one_step_is_the_stored_transition(buffer_cls):
    one = _filled_buffer(buffer_cls, 1)
    rows = np.arange(one.buffer_size)
    np.random.seed(2)
    samples = one._get_samples(rows)
    np.random.seed(2)
    envs = np.random.randint(0, N_ENVS, size=len(rows))
    np.testing.assert_allclose(samples.rewards[:, 0].numpy(), one.rewards[rows, envs], rtol=1e-6)
    np.testing.assert_allclose(samples.discounts[:, 0].numpy(), one.discounts[rows, envs], rtol=1e-6)


def test_n_steps_needs_semi_mdp_and_a_positive_integer():
    box = spaces.Box(-1, 1, (2,), np.float32)
    with pytest.raises(ValueError, match="n_steps=3 needs value_learning='smdp'"):
        OptionReplayBuffer(10, box, spaces.Discrete(2), value_learning="mdp", n_steps=3)
    with pytest.raises(ValueError, match="n_steps must be >= 1, got 0"):
        OptionReplayBuffer(10, box, spaces.Discrete(2), n_steps=0)
    with pytest.raises(ValueError, match="MPO: n_steps=2 needs value_learning='smdp'"):
        MPO("MlpPolicy", "CartPole-v1", value_learning="mdp", n_steps=2)
    with pytest.raises(ValueError, match=r"MPO: n_steps must be an integer, got 1\.5"):
        MPO("MlpPolicy", "CartPole-v1", n_steps=1.5)


def test_mpo_trains_with_n_step_targets_and_keeps_them_after_load(tmp_path):
    tiny = {"net_arch": [16]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3's warning that a custom buffer ignores n_steps included
        model = MPO("MlpPolicy", "CartPole-v1", n_steps=3, learning_starts=50, batch_size=16, policy_kwargs=tiny, seed=0)
    assert model.replay_buffer.n_steps == 3
    model.learn(120)
    assert model._n_updates == 70
    samples = model.replay_buffer.sample(64)
    # CartPole: reward 1 per step, so a 3-step return is 1 + g + g^2 unless the episode ended sooner.
    gamma = model.gamma
    full = np.isclose(samples.discounts.numpy(), gamma**3)
    assert full.any()
    np.testing.assert_allclose(samples.rewards.numpy()[full], 1 + gamma + gamma**2, rtol=1e-6)
    model.save(tmp_path / "mpo.zip")
    loaded = MPO.load(tmp_path / "mpo.zip", env=model.env)
    assert loaded.n_steps == 3 and loaded.replay_buffer_kwargs["n_steps"] == 3 and loaded.replay_buffer.n_steps == 3


def test_the_earlier_keyword_n_step_works_and_warns():
    box = spaces.Box(-1, 1, (2,), np.float32)
    with pytest.warns(FutureWarning, match="n_step is deprecated, use n_steps"):
        buffer = OptionReplayBuffer(10, box, spaces.Discrete(2), n_step=3)
    assert buffer.n_steps == 3
    with pytest.warns(FutureWarning, match=r"OptionReplayBuffer\.n_step is deprecated, use OptionReplayBuffer\.n_steps"):
        assert buffer.n_step == 3
    with pytest.raises(ValueError, match="MPO: n_step must be >= 1, got 0"):
        MPO("MlpPolicy", "CartPole-v1", n_step=0)
    with pytest.warns(FutureWarning, match="MPO: n_step is deprecated, use n_steps"):
        model = MPO("MlpPolicy", "CartPole-v1", n_step=2, learning_starts=10, policy_kwargs={"net_arch": [8]})
    assert model.n_steps == 2 and model.replay_buffer.n_steps == 2
    with pytest.warns(FutureWarning, match=r"MPO\.n_step is deprecated, use MPO\.n_steps"):
        assert model.n_step == 2


def test_a_model_saved_before_the_renames_loads(tmp_path):
    # saved by the code before n_steps, log_kl_dual and grad_kl_dual had their names: MPO("MlpPolicy", "CartPole-v1",
    # n_step=2, learning_starts=20, batch_size=8, buffer_size=100, init_kl_dual=0.5, policy_kwargs={"net_arch": [4]},
    # seed=0).learn(40), then save (its replay_buffer_kwargs hold "n_step", its pytorch variables "log_alpha")
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        model = MPO.load(DATA / "mpo_saved_with_n_step.zip", env=gym.make("CartPole-v1"))
    assert model.n_steps == 2 and model.replay_buffer.n_steps == 2 and "n_step" not in model.replay_buffer_kwargs
    assert model.kl_dual == 0.4265395402908325 and model.temperature == 0.8803505301475525
    assert model.num_timesteps == 40 and model.init_kl_dual == 0.5
    obs = np.stack([gym.make("CartPole-v1").reset(seed=i)[0] for i in range(3)])
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], [1, 1, 1])
    model.learn(20, reset_num_timesteps=False)  # the optimizer state (duals' group included) loaded too
    model.save(tmp_path / "again.zip")
    assert MPO.load(tmp_path / "again.zip").n_steps == 2
