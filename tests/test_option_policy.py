"""OptionPolicy: network outputs, the numpy options protocol, save / load and env checks."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from sb3_mo2.options.policy import OptionPolicy

STATE_MEAN = np.array([1.0, -0.5, 0.0, 0.0], dtype=np.float32)
STATE_STD = np.array([2.0, 1.5, 0.5, 0.5], dtype=np.float32)


def make_policy(**kwargs) -> OptionPolicy:
    torch.manual_seed(0)
    defaults = {
        "state_dim": 4,
        "action_dim": 2,
        "action_low": [-1, -1],
        "action_high": [1, 1],
        "num_options": 3,
        "net_arch": (32, 32),
        "controller_component_size": 8,
        "state_mean": STATE_MEAN,
        "state_std": STATE_STD,
        "env_id": "PointMaze_Large-v3",
    }
    defaults.update(kwargs)
    return OptionPolicy(**defaults)


def test_evaluate_shapes_bounds_and_log_prob():
    policy = make_policy(action_low=[-1, -2], action_high=[1, 0.5])
    states = torch.randn(5, 7, 4) * 3
    actions = torch.rand(5, 7, 2) * torch.tensor([2.0, 2.5]) + torch.tensor([-1.0, -2.0])
    out = policy.evaluate(states, actions)
    assert out.log_pi_low.shape == out.controller_logits.shape == out.termination_logits.shape == (5, 7, 3)
    assert out.action_mean.shape == out.action_log_std.shape == (5, 7, 3, 2)
    low, high = torch.tensor([-1.0, -2.0]), torch.tensor([1.0, 0.5])
    assert ((out.action_mean >= low) & (out.action_mean <= high)).all()
    std = out.action_log_std.exp()
    assert (std >= 0.01 - 1e-6).all() and (std <= 2.0 + 1e-6).all()
    # independent reference: torch.distributions, option by option
    for o in range(3):
        dist = torch.distributions.Normal(out.action_mean[..., o, :], std[..., o, :])
        torch.testing.assert_close(out.log_pi_low[..., o], dist.log_prob(actions).sum(-1))


def test_controller_has_a_component_layer_per_option():
    policy = make_policy(num_options=4, controller_component_size=128, net_arch=(256, 256))
    assert policy.controller.components.out_features == 4 * 128
    assert policy.controller.head_weight.shape == (4, 128)
    # pi^L: one independent torso per option, batched (no weights shared between options)
    assert policy.low_level.hidden[0].weight.shape == (4, 256, 256)


def test_options_do_not_share_low_level_weights():
    policy = make_policy()
    states, actions = torch.randn(4, 4), torch.zeros(4, 2)
    with torch.no_grad():
        policy.low_level.hidden[0].weight[1].add_(1.0)  # perturb option 1 only
    before = make_policy().evaluate(states, actions).action_mean
    after = policy.evaluate(states, actions).action_mean
    torch.testing.assert_close(after[:, [0, 2]], before[:, [0, 2]])
    assert not torch.allclose(after[:, 1], before[:, 1])


def test_numpy_protocol_matches_torch():
    policy = make_policy()
    rng = np.random.default_rng(0)
    for _ in range(3):
        state = rng.normal(size=4).astype(np.float32) * 2
        with torch.no_grad():
            out = policy.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2))
        for o in range(3):
            np.testing.assert_allclose(policy.act(state, o, deterministic=True), out.action_mean[0, o].numpy(), atol=1e-5)
            assert policy.termination_prob(state, o) == pytest.approx(
                torch.sigmoid(out.termination_logits[0, o]).item(), abs=1e-5
            )
        np.testing.assert_allclose(
            policy.controller_probs(state), torch.softmax(out.controller_logits[0], -1).numpy(), atol=1e-5
        )
        assert policy.controller_probs(state).sum() == pytest.approx(1.0)


@pytest.mark.parametrize("net_arch", [(32,), (32, 16, 8)])
def test_termination_prob_and_act_matches_the_separate_calls(net_arch):
    # OptionEnv's one-call path: beta(s, o), and pi^L's action unless the termination draw fires.
    policy = make_policy(net_arch=net_arch)
    rng = np.random.default_rng(1)
    for _ in range(3):
        state = rng.normal(size=4).astype(np.float32) * 2
        with torch.no_grad():
            out = policy.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2))
        for o in range(3):
            beta, action = policy.termination_prob_and_act(state, o, deterministic=True)
            assert beta == pytest.approx(torch.sigmoid(out.termination_logits[0, o]).item(), abs=1e-5)
            assert beta == policy.termination_prob(state, o)
            np.testing.assert_allclose(action, out.action_mean[0, o].numpy(), atol=1e-5)
            assert action.dtype == np.float32
            assert policy.termination_prob_and_act(state, o, draw=beta * 0.999)[1] is None  # fires: no action
            policy.seed(3)
            kept = policy.termination_prob_and_act(state, o, draw=min(1.0, beta * 1.001 + 1e-9))[1]
            policy.seed(3)
            np.testing.assert_array_equal(kept, policy.act(state, o))  # same noise draw as act


def test_termination_prob_is_finite_for_extreme_logits():
    policy = make_policy()
    with torch.no_grad():
        policy.termination.net[-1].bias.copy_(torch.tensor([1e4, -1e4, 0.0]))
    state = np.zeros(4, dtype=np.float32)
    assert policy.termination_prob(state, 0) == pytest.approx(1.0)
    assert policy.termination_prob(state, 1) == pytest.approx(0.0, abs=1e-30)
    assert 0.0 < policy.termination_prob(state, 2) < 1.0


def test_act_noise_is_gaussian_seeded_and_clipped():
    policy = make_policy(action_low=[-50, -50], action_high=[50, 50])
    state = np.array([0.5, 0.2, 0.1, -0.1], dtype=np.float32)
    with torch.no_grad():
        out = policy.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2))
    policy.seed(1)
    samples = np.stack([policy.act(state, 2) for _ in range(4000)])
    np.testing.assert_allclose(samples.mean(0), out.action_mean[0, 2].numpy(), atol=0.05)
    np.testing.assert_allclose(samples.std(0), out.action_log_std[0, 2].exp().numpy(), rtol=0.06)
    policy.seed(1)
    np.testing.assert_array_equal(policy.act(state, 2), samples[0])
    narrow = make_policy(action_low=[-0.01, -0.01], action_high=[0.01, 0.01])
    acts = np.stack([narrow.act(state, 0) for _ in range(50)])
    assert acts.dtype == np.float32 and (np.abs(acts) <= 0.01 + 1e-7).all()


def test_numpy_cache_follows_parameter_updates():
    policy = make_policy()
    state = np.zeros(4, dtype=np.float32)
    before = policy.termination_prob(state, 0)
    optimiser = torch.optim.SGD(policy.parameters(), lr=1.0)
    loss = -policy.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2)).termination_logits[0, 0]
    loss.backward()
    optimiser.step()
    after = policy.termination_prob(state, 0)
    assert after > before
    with torch.no_grad():
        assert after == pytest.approx(
            torch.sigmoid(policy.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2)).termination_logits[0, 0]).item(),
            abs=1e-5,
        )


@pytest.mark.parametrize("optimizer_kwargs", [{}, {"foreach": True}, {"fused": True}])
def test_numpy_acting_follows_optimiser_steps_fused_ones_too(optimizer_kwargs):
    """Fused Adam writes the parameters without bumping their version counters: the numpy copies follow anyway."""
    try:
        torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], **optimizer_kwargs)
    except (RuntimeError, ValueError):
        pytest.skip(f"torch has no Adam with {optimizer_kwargs} here")
    policy = make_policy()
    other = torch.nn.Linear(2, 2)  # another module's optimiser leaves the options' copies alone
    optimiser = torch.optim.Adam(policy.parameters(), lr=0.05, **optimizer_kwargs)
    other_optimiser = torch.optim.Adam(other.parameters(), lr=0.05, **optimizer_kwargs)
    rng = np.random.default_rng(0)
    states = rng.normal(size=(5, 4)).astype(np.float32) * 2
    current = np.array([0, 1, 2, -1, 1])
    batch = torch.as_tensor(states)
    for _ in range(3):
        with torch.no_grad():
            out = policy.evaluate(batch, torch.zeros(5, 2))
        for i, state in enumerate(states):
            np.testing.assert_allclose(policy.act(state, 1, deterministic=True), out.action_mean[i, 1].numpy(), atol=1e-5)
            beta = torch.sigmoid(out.termination_logits[i, 2]).item()
            assert policy.termination_prob(state, 2) == pytest.approx(beta, abs=1e-5)
        actions, options, new = policy.call_and_return_numpy(states, current, deterministic=True)
        beta = torch.sigmoid(out.termination_logits[torch.arange(5), torch.as_tensor(current).clamp(min=0)])
        chosen = out.controller_logits.argmax(-1)
        expected = torch.where((torch.as_tensor(current) < 0) | (beta >= 0.5), chosen, torch.as_tensor(current))
        np.testing.assert_array_equal(options, expected.numpy())
        np.testing.assert_allclose(actions, out.action_mean[torch.arange(5), expected].numpy(), atol=1e-5)
        assert new[3]
        loss = (
            -policy.evaluate(batch, torch.zeros(5, 2)).termination_logits.sum()
            - policy.evaluate(batch, torch.zeros(5, 2)).action_mean.sum()
        )
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        cache = policy._np_cache
        other(torch.ones(1, 2)).sum().backward()
        other_optimiser.step()
        assert cache is None or policy._np_cache is cache


def test_a_deep_copy_watches_its_own_weights():
    import copy

    policy = make_policy()
    state = np.zeros(4, dtype=np.float32)
    policy.termination_prob(state, 0)  # the original's numpy copies exist
    twin = copy.deepcopy(policy)
    optimiser = torch.optim.Adam(twin.parameters(), lr=0.5, **({"fused": True} if _has_fused_adam() else {}))
    assert twin.termination_prob(state, 0) == policy.termination_prob(state, 0)
    (-twin.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2)).termination_logits[0, 0]).backward()
    optimiser.step()
    with torch.no_grad():
        beta = torch.sigmoid(twin.evaluate(torch.as_tensor(state)[None], torch.zeros(1, 2)).termination_logits[0, 0])
    assert twin.termination_prob(state, 0) == pytest.approx(beta.item(), abs=1e-5)
    assert twin.termination_prob(state, 0) != policy.termination_prob(state, 0)


def _has_fused_adam() -> bool:
    try:
        torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], fused=True)
    except (RuntimeError, ValueError):
        return False
    return True


def test_call_and_return_numpy_refuses_other_low_level_networks():
    policy = make_policy(low_level_torso="shared")
    with pytest.raises(ValueError, match="supports the paper's pi"):
        policy.call_and_return_numpy(np.zeros((2, 4), dtype=np.float32), np.array([0, -1]))


def test_protocol_attributes_and_state():
    policy = make_policy()
    assert policy.num_options == 3
    assert isinstance(policy.observation_space, gym.spaces.Box) and policy.observation_space.shape == (4,)
    obs = {"observation": np.arange(4.0), "achieved_goal": np.arange(2.0), "desired_goal": np.array([9.0, 9.0])}
    np.testing.assert_array_equal(policy.state(obs), np.arange(4.0, dtype=np.float32))
    with pytest.raises(ValueError, match="option must be an integer"):
        policy.act(np.zeros(4), 3)
    with pytest.raises(ValueError, match="single option state"):
        policy.termination_prob(np.zeros(5), 0)


def test_save_load_round_trip(tmp_path):
    policy = make_policy(metadata={"method": "mo2", "alpha": np.float64(0.2), "net": (1, 2)})
    path = tmp_path / "opts.pt"
    policy.save(path)
    assert not list(tmp_path.glob("*.tmp*"))
    payload = torch.load(path, weights_only=True)  # a plain, weights_only-safe dict
    assert payload["format"] == "sb3_mo2.options" and "sb3_mo2_version" in payload
    loaded = OptionPolicy.load(path)
    assert loaded.metadata["method"] == "mo2" and loaded.metadata["alpha"] == 0.2
    assert loaded.config() == policy.config()
    states, actions = torch.randn(3, 5, 4), torch.randn(3, 5, 2)
    with torch.no_grad():
        for a, b in zip(policy.evaluate(states, actions), loaded.evaluate(states, actions)):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
    state = np.ones(4, dtype=np.float32)
    assert loaded.termination_prob(state, 1) == policy.termination_prob(state, 1)


def test_failed_save_keeps_the_earlier_file(tmp_path, monkeypatch):
    from sb3_mo2.common.outputs import OutputError

    path = tmp_path / "opts.pt"
    make_policy(metadata={"version": "old"}).save(path)
    real_save = torch.save

    def disk_full(obj, f, *args, **kwargs):
        with open(f, "wb") as handle:
            handle.write(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(OutputError, match=r"could not write the options file .*opts\.pt.*No space left on device"):
        make_policy(metadata={"version": "new"}).save(path)
    monkeypatch.setattr(torch, "save", real_save)
    assert OptionPolicy.load(path).metadata["version"] == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["opts.pt"]


def test_load_rejects_other_files(tmp_path):
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(ValueError, match="not an sb3-mo2 options file"):
        OptionPolicy.load(other)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"definitely not a torch file")
    with pytest.raises(ValueError, match="not an sb3-mo2 file"):
        OptionPolicy.load(garbage)
    with pytest.raises(FileNotFoundError):
        OptionPolicy.load(tmp_path / "missing.pt")


class _FakeMazeEnv(gym.Env):
    def __init__(self, obs_dim=4, act_dim=2, high=1.0, env_id="PointMaze_Large-v3"):
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64),
                "achieved_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
                "desired_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
            }
        )
        self.action_space = gym.spaces.Box(-high, high, (act_dim,), np.float32)
        self.spec = gym.envs.registration.EnvSpec(env_id, entry_point="x:y")


def test_check_env():
    policy = make_policy()
    policy.check_env(_FakeMazeEnv())
    policy.check_env(_FakeMazeEnv(env_id="sb3_mo2/PointMazeTransfer-v0"))  # transfer env of the same family
    with pytest.raises(ValueError, match="trained on"):
        policy.check_env(_FakeMazeEnv(env_id="sb3_mo2/PointMazeTransfer-v0"), strict_env_id=True)
    # the spaces decide, not the id's text: an env of another name whose spaces fit is accepted
    policy.check_env(_FakeMazeEnv(env_id="MyRobotArm-v0"))
    with pytest.raises(ValueError, match="2-dim Box actions"):
        policy.check_env(_FakeMazeEnv(act_dim=8))
    with pytest.raises(ValueError, match="action bounds"):
        policy.check_env(_FakeMazeEnv(high=2.0))
    with pytest.raises(ValueError, match="key 'observation' has 6 dims, the observation spec expects 4"):
        policy.check_env(_FakeMazeEnv(obs_dim=6))


def test_check_env_real_point_maze():
    from sb3_mo2.common.registration import make_maze_env

    env = make_maze_env("PointMaze_Large-v3")
    try:
        make_policy().check_env(env)
        obs, _ = env.reset(seed=0)
        policy = make_policy()
        assert policy.state(obs).shape == (4,)
        action = policy.act(policy.state(obs), 0)
        assert env.action_space.contains(action)
        assert 0.0 <= policy.termination_prob(policy.state(obs), 1) <= 1.0
    finally:
        env.close()


def test_std_floor_keeps_likelihood_finite():
    policy = make_policy()
    with torch.no_grad():
        policy.low_level.out.bias[..., 2:] = -1e4  # log-std head pushed far below the floor
    out = policy.evaluate(torch.zeros(1, 1, 4), torch.ones(1, 1, 2))
    assert torch.isfinite(out.log_pi_low).all()
    assert out.action_log_std.min().item() == pytest.approx(math.log(0.01), abs=1e-5)


def test_sample_option_follows_the_controller():
    policy = make_policy()
    state = np.array([0.3, -0.2, 0.0, 0.1], dtype=np.float32)
    rng = np.random.default_rng(0)
    draws = np.bincount([policy.sample_option(state, rng) for _ in range(6000)], minlength=3) / 6000
    np.testing.assert_allclose(draws, policy.controller_probs(state), atol=0.02)


def test_option_policy_is_split_by_concern_and_keeps_its_names():
    from sb3_mo2.options import file_format, numpy_forward, policy

    # the numpy protocol and the file format live in their own modules; the old import paths keep working
    assert policy.OptionPolicy.act is numpy_forward.NumpyForward.act
    assert policy.OptionPolicy.controller_probs is numpy_forward.NumpyForward.controller_probs
    for name in ("OPTIONS_FORMAT", "OPTIONS_FORMAT_VERSION", "CHECKPOINT_FORMAT", "load_torch_file", "to_safe_metadata"):
        assert getattr(policy, name) is getattr(file_format, name), name
    assert not hasattr(numpy_forward.NumpyForward, "save") and not hasattr(file_format, "OptionPolicy")
