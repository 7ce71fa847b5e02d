"""pi^L's settings beyond the paper (shared torso, input dims, std modes, mean execution), the heading labels and the
cheaper step's pieces: numpy protocol against torch, save / load, exact resume, bad settings, references."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from conftest import TINY_TRAINER

from sb3_mo2.offline.heading import heading_label_log_likelihood, heading_labels
from sb3_mo2.offline.objectives import compute_losses, pred_objective
from sb3_mo2.offline.trainer import MO2, OfflineOptionTrainer
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.reference import reference_expected_log_prob, reference_params
from sb3_mo2.options.transition_model import TransitionModel

D, A, M = 29, 8, 4
SETTINGS = list(
    itertools.product(["separate", "shared"], [None, list(range(2, D))], ["learned", "state_independent", "fixed"])
)
TINY = dict(TINY_TRAINER)


def make_policy(torso: str = "separate", inputs: list[int] | None = None, std: str = "learned", **kwargs) -> OptionPolicy:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    return OptionPolicy(
        D,
        A,
        [-1.0] * A,
        [1.0] * A,
        num_options=M,
        net_arch=(32, 32),
        controller_component_size=16,
        state_mean=rng.normal(size=D),
        state_std=rng.uniform(0.5, 1.5, size=D),
        state_layout="ant",
        low_level_torso=torso,
        low_level_inputs=inputs,
        low_level_std=std,
        **kwargs,
    )


@pytest.mark.parametrize(("torso", "inputs", "std"), SETTINGS)
def test_numpy_protocol_matches_the_torch_networks(torso, inputs, std):
    policy = make_policy(torso, inputs, std)
    state = np.random.default_rng(1).normal(size=D).astype(np.float32)
    with torch.no_grad():
        mean, log_std = policy.low_level(policy.normalizer(torch.as_tensor(state)[None]))
    for option in range(M):
        assert np.allclose(policy.act(state, option, deterministic=True), np.clip(mean[0, option].numpy(), -1, 1), atol=1e-5)
        noise = np.random.default_rng(7).standard_normal(A, dtype=np.float32)
        sampled = policy.act(state, option, rng=np.random.default_rng(7))
        expected = np.clip(mean[0, option].numpy() + np.exp(log_std[0, option].numpy()) * noise, -1, 1)
        assert np.allclose(sampled, expected, atol=1e-5)
        beta, action = policy.termination_prob_and_act(state, option, deterministic=True)
        assert beta == pytest.approx(policy.termination_prob(state, option))
        assert np.allclose(action, policy.act(state, option, deterministic=True))


@pytest.mark.parametrize(("torso", "inputs", "std"), SETTINGS)
def test_settings_round_trip_through_the_options_file(tmp_path, torso, inputs, std):
    policy = make_policy(torso, inputs, std, low_level_fixed_std=0.2, execute_mean=True, low_level_net_arch=(24, 24))
    policy.save(tmp_path / "options.pt")
    loaded = OptionPolicy.load(tmp_path / "options.pt")
    assert loaded.config() == policy.config()
    assert loaded.execute_mean and loaded.low_level.torso == torso and loaded.low_level.std_mode == std
    assert loaded.low_level.input_dims == inputs
    states = torch.randn(3, 5, D)
    actions = torch.rand(3, 5, A) * 2 - 1
    torch.testing.assert_close(loaded.evaluate(states, actions).log_pi_low, policy.evaluate(states, actions).log_pi_low)
    assert torch.load(tmp_path / "options.pt", weights_only=True)["format_version"] == 3


def test_paper_settings_keep_writing_the_oldest_format(tmp_path):
    make_policy().save(tmp_path / "paper.pt")
    payload = torch.load(tmp_path / "paper.pt", weights_only=True)
    assert payload["format_version"] == 1
    assert not {"low_level_torso", "low_level_inputs", "low_level_std", "execute_mean"} & set(payload["config"])


@pytest.mark.parametrize("torso", ["separate", "shared"])
def test_low_level_blind_to_xy_ignores_the_position(torso):
    policy = make_policy(torso, list(range(2, D)))
    states = torch.randn(4, 6, D)
    moved = states.clone()
    moved[..., :2] += 5.0
    actions = torch.rand(4, 6, A) * 2 - 1
    out, out_moved = policy.evaluate(states, actions), policy.evaluate(moved, actions)
    torch.testing.assert_close(out.log_pi_low, out_moved.log_pi_low)
    assert not torch.allclose(out.controller_logits, out_moved.controller_logits)  # pi^C still sees x, y
    state = states[0, 0].numpy()
    assert np.allclose(policy.act(state, 1, deterministic=True), policy.act(moved[0, 0].numpy(), 1, deterministic=True))


def test_fixed_std_likelihood_is_a_scaled_squared_error():
    policy = make_policy("shared", std="fixed", low_level_fixed_std=0.25)
    states, actions = torch.randn(2, 3, D), torch.rand(2, 3, A) * 2 - 1
    out = policy.evaluate(states, actions)
    expected = -0.5 * ((actions.unsqueeze(-2) - out.action_mean) / 0.25).pow(2).sum(-1) - A * math.log(
        0.25 * math.sqrt(2 * math.pi)
    )
    torch.testing.assert_close(out.log_pi_low, expected)


def test_option_env_executes_the_mean_when_the_options_say_so():
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.envs.option_env import OptionEnv

    env = make_maze_env("sb3_mo2/PointMazeTransfer-v0")
    torch.manual_seed(0)
    point = OptionPolicy(4, 2, [-1.0, -1.0], [1.0, 1.0], net_arch=(8,), controller_component_size=4, execute_mean=True)
    assert OptionEnv(env, point).deterministic_actions
    assert not OptionEnv(env, point, deterministic_actions=False).deterministic_actions
    point.execute_mean = False
    assert not OptionEnv(env, point).deterministic_actions
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"low_level_torso": "tree"}, "low-level torso must be one of"),
        ({"low_level_std": "wide"}, "low-level std mode must be one of"),
        ({"low_level_inputs": [0, 29]}, r"low-level inputs \[29\] are outside the 29-dim state"),
        ({"low_level_inputs": [3, 3]}, "name a dimension twice"),
        ({"low_level_inputs": []}, "at least one state dimension"),
        ({"low_level_std": "fixed", "low_level_fixed_std": 0.0}, "fixed_std must be a positive number"),
        ({"low_level_net_arch": []}, "low_level_net_arch must list at least one"),
    ],
)
def test_bad_low_level_settings_are_one_line_errors(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        make_policy(**{k: v for k, v in kwargs.items() if k not in ("low_level_torso", "low_level_inputs", "low_level_std")},
                    torso=kwargs.get("low_level_torso", "separate"), inputs=kwargs.get("low_level_inputs"),
                    std=kwargs.get("low_level_std", "learned"))  # fmt: skip
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------------------------------------- heading labels
def brute_force_sector(dx: float, dy: float, num_sectors: int) -> int:
    """The sector whose centre angle 2 pi k / M is nearest to the displacement's angle (ties: the lower k)."""
    angle = math.atan2(dy, dx)
    distances = [abs((angle - 2 * math.pi * k / num_sectors + math.pi) % (2 * math.pi) - math.pi) for k in range(num_sectors)]
    return int(np.argmin(distances))


@pytest.mark.parametrize("num_sectors", [2, 4, 6])
def test_heading_labels_against_brute_force(num_sectors):
    rng = np.random.default_rng(num_sectors)
    xy = torch.as_tensor(np.cumsum(rng.normal(size=(3, 40, 2)) * 0.1, axis=1))
    horizon = 5
    labels = heading_labels(xy, horizon, num_sectors, still_distance=0.05)
    for b, t in itertools.product(range(3), range(40)):
        if t + horizon >= 40:
            assert labels[b, t] == -1
            continue
        d = (xy[b, t + horizon] - xy[b, t]).numpy()
        expected = -1 if np.hypot(*d) < 0.05 else brute_force_sector(float(d[0]), float(d[1]), num_sectors)
        assert labels[b, t] == expected, (b, t, d)


def test_heading_labels_name_the_compass_directions():
    steps = torch.arange(10, dtype=torch.float64)
    zeros = torch.zeros(10, dtype=torch.float64)
    east, north = torch.stack([steps, zeros], -1), torch.stack([zeros, steps], -1)
    west, south = -east, -north
    labels = heading_labels(torch.stack([east, north, west, south]), horizon=3, num_sectors=4)
    assert labels[:, 0].tolist() == [0, 1, 2, 3]
    still = heading_labels(torch.zeros(1, 10, 2), horizon=3, num_sectors=4)
    assert (still == -1).all()


def test_label_log_likelihood_picks_the_labelled_option():
    log_pi_low = torch.arange(24, dtype=torch.float32).reshape(2, 3, 4)
    labels = torch.tensor([[0, 3, -1], [-1, -1, 2]])
    assert heading_label_log_likelihood(log_pi_low, labels).item() == pytest.approx((0 + 7 + 22) / 3)
    assert heading_label_log_likelihood(log_pi_low, torch.full((2, 3), -1)).item() == 0.0


def test_warm_start_trains_only_the_labelled_low_level_heads():
    policy = make_policy("shared")
    model = TransitionModel(D, A, M, net_arch=(16,))
    states = torch.cumsum(torch.randn(2, 30, D) * 0.1, dim=1)
    actions = torch.rand(2, 30, A) * 2 - 1
    labels = heading_labels(states[..., :2], 5, M, still_distance=0.0)
    losses = compute_losses(
        policy, model, states, actions, torch.zeros(2, dtype=torch.bool), alpha=0.2, m=model.max_log_prob,
        heading_labels=labels, warm_start=True,
    )  # fmt: skip
    losses.options_loss.backward()
    assert all(p.grad is None or not p.grad.any() for p in policy.controller.parameters())
    assert all(p.grad is None or not p.grad.any() for p in policy.termination.parameters())
    assert policy.low_level.heads.weight.grad.abs().sum() > 0
    assert "pred" not in losses.stats  # O_pred is skipped in the warm start
    assert losses.options_loss.item() == pytest.approx(-losses.stats["heading_bc"])


# -------------------------------------------------------------------------------------------- the cheaper step
def test_transition_model_fast_paths_match_the_concatenated_reference():
    torch.manual_seed(0)
    model = TransitionModel(D, A, M, net_arch=(32, 32), state_mean=torch.randn(D), state_std=torch.rand(D) + 0.5).double()
    states = torch.randn(5, 7, 1, D, dtype=torch.float64)
    actions = torch.randn(5, 7, M, A, dtype=torch.float64, requires_grad=True)
    eye = torch.eye(M, dtype=torch.float64)
    for fast, reference in zip(model._params(states, eye, actions), reference_params(model, states, eye, actions)):
        torch.testing.assert_close(fast, reference, rtol=1e-12, atol=1e-12)
    # an independent reference of the first layer: the concatenated input, every option's row materialised
    x = torch.cat([model.normalizer(states.expand(-1, -1, M, -1)), eye.expand(5, 7, M, M), actions], dim=-1)
    torch.testing.assert_close(model.net(x)[..., : model.n_components], model._params(states, eye, actions)[0])
    # the written-out expectation against MixtureSameFamily with the same draws, values and gradients
    new = model.expected_log_prob(states, eye, actions, generator=torch.Generator().manual_seed(3), detach_params=True)
    ref = reference_expected_log_prob(
        model, states, eye, actions, generator=torch.Generator().manual_seed(3), detach_params=True
    )
    torch.testing.assert_close(new, ref, rtol=1e-12, atol=1e-12)
    (grad_new,) = torch.autograd.grad(new.sum(), actions)
    (grad_ref,) = torch.autograd.grad(ref.sum(), actions)
    torch.testing.assert_close(grad_new, grad_ref, rtol=1e-10, atol=1e-10)


def test_pred_fraction_is_an_unbiased_estimate_of_o_pred():
    policy = make_policy("shared").double()
    model = TransitionModel(D, A, M, net_arch=(16,)).double()
    states = torch.randn(4, 12, D, dtype=torch.float64)
    actions = torch.rand(4, 12, A, dtype=torch.float64) * 2 - 1
    start = torch.tensor([True, False, False, True])
    with torch.no_grad():
        posterior, outputs = policy.posterior(states, actions)
        outputs = outputs._replace(action_log_std=outputs.action_log_std - 30.0)  # deterministic actions: exact means
        model.sigma_min = 1e-3

        def estimate(fraction: float, seed: int) -> float:
            gen = torch.Generator().manual_seed(seed)
            return pred_objective(posterior, outputs, states, start, model, 1.0, 0.0, gen, fraction=fraction)[0].item()

        full = np.mean([estimate(1.0, s) for s in range(20)])
        quarter = np.mean([estimate(0.25, s) for s in range(400)])
    assert quarter == pytest.approx(full, rel=0.05)


# ---------------------------------------------------------------------------------------------------- trainer
HEADING_SETTINGS = {
    "heading_controller_weight": 0.5,
    "heading_termination_weight": 0.5,
    "low_level_torso": "shared",
    "low_level_inputs": "no_xy",
    "low_level_std": "fixed",
    "low_level_net_arch": (24, 24),
    "execute_mean": True,
    "heading_warm_start_steps": 3,
    "heading_weight": 1.0,
    "heading_decay_steps": 4,
    "heading_horizon": 5,
    "pred_fraction": 0.5,
}


def test_heading_trainer_resumes_exactly_and_saves_its_settings(pointmaze_dataset_id, tmp_path):
    straight = MO2(pointmaze_dataset_id, alpha=0.2, seed=1, **TINY, **HEADING_SETTINGS)
    straight.learn(8, progress_bar=False)
    first = MO2(pointmaze_dataset_id, alpha=0.2, seed=1, **TINY, **HEADING_SETTINGS)
    first.learn(4, progress_bar=False)  # warm start done, the label term decaying
    first.save(tmp_path / "ckpt.pt")
    resumed = OfflineOptionTrainer.resume(tmp_path / "ckpt.pt")
    assert resumed.low_level_inputs == [2, 3] and resumed.heading_weight_at(4) == pytest.approx(0.75)
    resumed.learn(8, progress_bar=False)
    for a, b in zip(straight.options.state_dict().values(), resumed.options.state_dict().values()):
        assert torch.equal(a, b)
    straight.save_options(tmp_path / "options.pt")
    options = OptionPolicy.load(tmp_path / "options.pt")
    assert options.execute_mean and options.low_level.input_dims == [2, 3] and options.low_level.torso == "shared"


def test_heading_weight_schedule(pointmaze_dataset_id):
    trainer = MO2(
        pointmaze_dataset_id, **TINY, heading_warm_start_steps=10, heading_weight=2.0, heading_decay_steps=4, heading_horizon=5
    )
    assert [trainer.heading_weight_at(s) for s in (0, 9, 10, 11, 13, 14, 100)] == [0.0, 0.0, 2.0, 1.5, 0.5, 0.0, 0.0]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"low_level_torso": "tree"}, "low_level_torso must be one of"),
        ({"low_level_inputs": [0, 4]}, r"low-level inputs \[4\] are outside the 4-dim state"),
        ({"low_level_inputs": "no_z"}, "low_level_inputs must be a list of state dims, None or 'no_xy'"),
        ({"pred_fraction": 0.0}, r"pred_fraction must be in \(0, 1\]"),
        ({"heading_controller_weight": 1.0}, "act through the heading labels"),
        ({"heading_weight": -1.0}, "heading_weight"),
        ({"heading_warm_start_steps": 10, "heading_horizon": 20}, r"heading_horizon \(20\) must be shorter"),
    ],
)
def test_bad_trainer_settings_are_one_line_errors(pointmaze_dataset_id, kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        MO2(pointmaze_dataset_id, **TINY | kwargs)
    assert "\n" not in str(info.value)


def test_heading_labels_on_data_without_moving_xy_are_refused(minari_writer):
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(4):
        obs = np.zeros((31, 4))
        obs[:, 2:] = rng.normal(size=(31, 2))  # velocities move, x, y never do
        episodes.append({"observation": obs, "achieved_goal": obs[:, :2], "actions": rng.uniform(-1, 1, (30, 2))})
    minari_writer("sb3_mo2/still-xy-v0", episodes)
    with pytest.raises(ValueError, match="heading labels need moving x, y") as info:
        MO2("sb3_mo2/still-xy-v0", **TINY | {"seq_len": 10}, heading_warm_start_steps=5, heading_horizon=3)
    assert "\n" not in str(info.value)


def test_controller_and_termination_label_terms_against_a_direct_computation():
    from sb3_mo2.offline.heading import heading_controller_log_likelihood, heading_termination_log_likelihood

    torch.manual_seed(0)
    logits = torch.randn(2, 5, 3)
    labels = torch.tensor([[0, 0, 2, -1, 1], [1, 1, 1, 0, 0]])
    expected_c = np.mean(
        [torch.log_softmax(logits[b, t], -1)[labels[b, t]].item() for b in range(2) for t in range(5) if labels[b, t] >= 0]
    )
    assert heading_controller_log_likelihood(logits, labels).item() == pytest.approx(expected_c, rel=1e-6)
    terms = []
    for b, t in itertools.product(range(2), range(1, 5)):
        prev, cur = labels[b, t - 1].item(), labels[b, t].item()
        if prev < 0 or cur < 0:
            continue
        p = torch.sigmoid(logits[b, t, prev]).item()
        terms.append(math.log(p) if cur != prev else math.log(1 - p))
    assert heading_termination_log_likelihood(logits, labels).item() == pytest.approx(np.mean(terms), rel=1e-6)


def test_low_level_summary_names_the_settings():
    paper = make_policy()
    assert paper.low_level_summary() == (
        "pi^L: separate torsos (32, 32), all 29 state dims, learned std, gaussian likelihood; executed with sampled actions"
    )
    blind = make_policy("shared", list(range(2, D)), "fixed", execute_mean=True)
    assert blind.low_level_summary() == (
        "pi^L: one shared torso (32, 32), 27 of 29 state dims (not [0, 1]), fixed std 0.1, gaussian likelihood; "
        "executed with the mean action"
    )


def ant_states(n: int, seed: int = 0) -> np.ndarray:
    """Random ant option states with unit torso quaternions (x, y, z, then the quaternion at dims 3-6)."""
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(n, D))
    states[:, 3:7] /= np.linalg.norm(states[:, 3:7], axis=1, keepdims=True)
    return states


def test_heading_frame_low_level_matches_the_walker_observation_and_the_numpy_protocol():
    from sb3_mo2.ant.frames import heading_frame_observation

    policy = make_policy("heading_frame", std="fixed")
    data = ant_states(300)
    policy.low_level.set_frame_statistics(torch.as_tensor(data))
    state = data[0].astype(np.float32)
    with torch.no_grad():
        mean, _ = policy.low_level(torch.as_tensor(state)[None])
    low = policy.low_level
    for option in range(M):
        # an independent forward: the walker's observation with option k's compass direction, through the trunk
        angle = 2 * math.pi * option / M
        features = heading_frame_observation(state[2:], np.array([math.cos(angle), math.sin(angle)]))
        features[:-2] = (features[:-2] - low.frame_mean.numpy()) / low.frame_std.numpy()
        with torch.no_grad():
            reference = low.heads(low.trunk(torch.as_tensor(features)[None]))[0, :A]
        expected = torch.tanh(reference) * low.action_scale + low.action_bias
        torch.testing.assert_close(mean[0, option], expected, rtol=1e-5, atol=1e-5)
        assert np.allclose(policy.act(state, option, deterministic=True), np.clip(expected.numpy(), -1, 1), atol=1e-5)
    beta, action = policy.termination_prob_and_act(state, 2, deterministic=True, draw=1.0)
    assert beta == pytest.approx(policy.termination_prob(state, 2)) and np.allclose(action, policy.act(state, 2, True))


def test_heading_frame_options_are_rotation_equivariant():
    """Turning the ant by a quarter turn about z and asking option k+1 gives option k's action (M = 4)."""
    policy = make_policy("heading_frame")
    policy.low_level.set_frame_statistics(torch.as_tensor(ant_states(300)))
    state = ant_states(1, seed=3)[0]
    turned = state.copy()
    half = math.pi / 4  # a quarter turn: q_z(pi / 2) * q
    w, x, y, z = state[3:7]
    cw, sz = math.cos(half), math.sin(half)
    turned[3:7] = [cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w]
    turned[15], turned[16] = -state[16], state[15]  # the world-frame velocity turns with the ant
    for option in range(M):
        a = policy.act(state.astype(np.float32), option, deterministic=True)
        b = policy.act(turned.astype(np.float32), (option + 1) % M, deterministic=True)
        assert np.allclose(a, b, atol=1e-4)


def test_heading_frame_needs_ant_states():
    with pytest.raises(ValueError, match="needs ant states"):
        OptionPolicy(4, 2, [-1.0] * 2, [1.0] * 2, net_arch=(8,), low_level_torso="heading_frame")
    with pytest.raises(ValueError, match="leave low-level inputs unset"):
        make_policy("heading_frame", list(range(2, D)))


def test_heading_frame_trainer_is_refused_on_point_data(pointmaze_dataset_id):
    with pytest.raises(ValueError, match="low_level_torso='heading_frame' needs the ant maze state") as info:
        MO2(pointmaze_dataset_id, **TINY, low_level_torso="heading_frame")
    assert "\n" not in str(info.value)


def test_trainer_without_tensorboard_leaves_no_sb3_folders(pointmaze_dataset_id, tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for verbose in (0, 1):
        MO2(pointmaze_dataset_id, **TINY | {"verbose": verbose}).learn(2, progress_bar=False)
    assert not list(tmp_path.glob("SB3-*"))


class _LineOptions:
    """Two options on a line: option 0 moves +x, option 1 moves -x; option 0 is available only for x < 3."""

    num_options = 2

    def __init__(self) -> None:
        import gymnasium as gym

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def state(self, obs):
        return np.asarray(obs["observation"], dtype=np.float32)

    def act(self, state, option, deterministic=False):
        return np.array([1.0 if option == 0 else -1.0, 0.0], dtype=np.float32)

    def termination_prob(self, state, option):
        return 0.0

    def available(self, state):
        return np.array([state[0] < 3.0, True])


def test_terminate_unavailable_ends_an_execution_that_leaves_its_initiation_set():
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.envs.option_env import OptionEnv
    from sb3_mo2.options.availability import with_unavailable_termination

    options = _LineOptions()
    env = OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), options, max_option_steps=200, terminate_unavailable=True)
    env.reset(seed=0)
    wrapped = env.options
    state = np.array([2.0, 0.0, 0.0, 0.0], dtype=np.float32)
    assert wrapped.termination_prob(state, 0) == 0.0
    assert wrapped.termination_prob(np.array([3.5, 0.0, 0.0, 0.0], dtype=np.float32), 0) == 1.0
    assert wrapped.termination_prob_and_act(np.array([3.5, 0.0, 0.0, 0.0], dtype=np.float32), 0, draw=0.99) == (1.0, None)
    beta, action = wrapped.termination_prob_and_act(state, 0, draw=0.99)
    assert beta == 0.0 and action[0] == 1.0
    plain = OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), _LineOptions(), max_option_steps=200)
    assert plain.options.termination_prob(np.array([3.5, 0.0, 0.0, 0.0], dtype=np.float32), 0) == 0.0
    with pytest.raises(ValueError, match="needs options with available"):
        with_unavailable_termination(make_policy())
    env.close()
    plain.close()


@pytest.mark.parametrize(
    "name", ["antmaze_mo2_heading", "antmaze_mo2_heading_fast", "antmaze_ho2_heading", "antmaze_ho2-lim_heading"]
)
def test_packaged_heading_options_pass_the_checkers_and_walk_their_heading(name):
    from gymnasium.utils.env_checker import check_env

    from sb3_mo2.ant.walker_env import AntDirectionEnv
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.envs.option_env import OptionEnv

    env = OptionEnv(
        make_maze_env("sb3_mo2/AntMazeTransfer-v0"),
        f"pretrained:{name}",
        max_option_steps=20,
        availability="support+controller:0.1",
        terminate_unavailable=True,
    )
    options = OptionPolicy.load(f"pretrained:{name}")
    assert options.low_level.torso == "heading_frame" and options.execute_mean and env.deterministic_actions
    assert options.position_support is not None and options.position_support.counts.sum() > 900_000
    check_env(env, skip_render_check=True)
    # on the open floor, option k walks towards compass heading 2 pi k / 4 (E, N, W, S) from the maze's spawn
    maze = make_maze_env("sb3_mo2/AntMazeTransfer-v0")
    for option in range(4):
        maze.reset(seed=0)
        floor = AntDirectionEnv()
        floor.reset(seed=0)
        ant = maze.unwrapped.ant_env
        floor.ant.set_state(ant.data.qpos.copy(), ant.data.qvel.copy())
        start = floor.xy().copy()
        for _ in range(100):
            state = options.state({"observation": floor.proprio(), "achieved_goal": floor.xy()})
            floor.ant.step(options.act(state, option, deterministic=True))
        moved = floor.xy() - start
        angle = math.degrees(math.atan2(moved[1], moved[0]))
        assert np.hypot(*moved) > 3.0
        assert abs((angle - 90 * option + 180) % 360 - 180) < 30, (option, angle)
        floor.close()
    maze.close()
    env.close()


def test_pred_fraction_on_snippets_with_nothing_counted_gives_zero():
    policy = make_policy("shared")
    model = TransitionModel(D, A, M, net_arch=(8,))
    states, actions = torch.randn(3, 1, D), torch.rand(3, 1, A) * 2 - 1
    posterior, outputs = policy.posterior(states, actions)
    o_pred, logged = pred_objective(
        posterior, outputs, states, torch.zeros(3, dtype=torch.bool), model, 1.0, 0.0, fraction=0.5
    )
    assert o_pred.item() == 0.0 and logged.item() == 0.0


def test_learned_headings_are_trained_parameters_that_save_and_load(tmp_path):
    torch.manual_seed(0)
    policy = OptionPolicy(
        29, 8, [-1.0] * 8, [1.0] * 8, net_arch=(8,), state_layout="ant", low_level_torso="heading_frame",
        low_level_std="fixed", low_level_headings="learned",
    )  # fmt: skip
    headings = policy.option_headings
    assert not np.allclose(headings, 2 * np.pi * np.arange(4) / 4)  # not the given compass directions
    states, actions = torch.randn(5, 29), torch.randn(5, 8).clamp(-1, 1)
    policy.evaluate(states, actions).log_pi_low.sum().backward()
    assert policy.low_level.option_angles.grad is not None and policy.low_level.option_angles.grad.abs().sum() > 0
    policy.save(tmp_path / "h.pt")
    loaded = OptionPolicy.load(tmp_path / "h.pt")
    np.testing.assert_allclose(loaded.option_headings, headings)
    assert loaded.to_payload()["format_version"] == 4 and loaded.low_level.headings == "learned"
    with pytest.raises(ValueError, match="learned low-level headings belong to the 'heading_frame' torso"):
        OptionPolicy(4, 2, [-1.0] * 2, [1.0] * 2, net_arch=(8,), low_level_headings="learned")
    from sb3_mo2.offline.settings import TrainerSettings

    with pytest.raises(ValueError, match="low_level_headings='learned' needs low_level_torso='heading_frame'"):
        TrainerSettings(low_level_headings="learned")
