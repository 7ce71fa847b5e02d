"""Options over Discrete actions: the categorical pi^L in the posterior (against brute force), O_pred's exact expectation,
execution in OptionEnv (gymnasium's and SB3's checkers, MPO over it), save / load, and the trainer end to end."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from sb3_mo2.data.observation_spec import ObservationSpec
from sb3_mo2.options.policy import OptionPolicy

STATE_DIM, N_ACTIONS, M = 3, 4, 2


def _policy(**kwargs) -> OptionPolicy:
    torch.manual_seed(0)
    spec = ObservationSpec.resolve(None, gym.spaces.Box(-1, 1, (STATE_DIM,)))
    defaults = {"num_options": M, "net_arch": (8,), "controller_component_size": 4, "action_type": "discrete"}
    defaults["observation_spec"] = spec
    defaults.update(kwargs)
    return OptionPolicy(STATE_DIM, N_ACTIONS, [0] * N_ACTIONS, [1] * N_ACTIONS, **defaults)


def _brute_force_log_likelihood(pi_c, beta, pi_l, actions):
    """log p(a_0, ..., a_{T-1} | s) summed over every option sequence and termination pattern (call-and-return)."""
    seq_len = len(actions)
    total = 0.0
    for options in itertools.product(range(M), repeat=seq_len):
        for z in itertools.product((0, 1), repeat=seq_len - 1):
            weight = pi_c[0, options[0]] * pi_l[0, options[0], actions[0]]
            for k in range(1, seq_len):
                b = beta[k, options[k - 1]]
                if z[k - 1]:
                    weight *= b * pi_c[k, options[k]]
                elif options[k] == options[k - 1]:
                    weight *= 1.0 - b
                else:
                    weight = 0.0
                    break
                weight *= pi_l[k, options[k], actions[k]]
            total += weight
    return math.log(total)


def test_the_categorical_posterior_matches_brute_force_enumeration():
    policy = _policy().double()
    rng = np.random.default_rng(1)
    seq_len = 5
    states = torch.as_tensor(rng.normal(size=(1, seq_len, STATE_DIM)))
    actions = rng.integers(N_ACTIONS, size=seq_len)
    onehot = torch.nn.functional.one_hot(torch.as_tensor(actions), N_ACTIONS).double().unsqueeze(0)
    with torch.no_grad():
        posterior, outputs = policy.posterior(states, onehot)
        # an independent reading of the networks: raw logits through torch.distributions
        x = policy.normalizer(states)[0]
        low = policy.low_level
        h = torch.nn.functional.elu(low.first(x)).reshape(seq_len, M, -1).transpose(0, 1)
        logits = low.out(h).transpose(0, 1)  # [T, M, n]
        pi_l = torch.distributions.Categorical(logits=logits).probs.numpy()
        pi_c = torch.softmax(policy.controller(x), -1).numpy()
        beta = torch.sigmoid(policy.termination(x)).numpy()
    expected = _brute_force_log_likelihood(pi_c, beta, pi_l, actions)
    assert float(posterior.log_likelihood.sum()) == pytest.approx(expected, abs=1e-9)
    np.testing.assert_allclose(
        outputs.log_pi_low[0].numpy(), np.log(pi_l[np.arange(seq_len), :, actions]), atol=1e-12
    )  # log pi^L(a_t | s_t, o) of the dataset action, every option
    torch.testing.assert_close(outputs.action_log_probs.exp().sum(-1), torch.ones(1, seq_len, M, dtype=torch.float64))


def test_o_pred_takes_the_expectation_over_the_actions_exactly():
    from sb3_mo2.offline.objectives import pred_objective
    from sb3_mo2.options.transition_model import TransitionModel

    policy = _policy().double()
    model = TransitionModel(STATE_DIM, N_ACTIONS, M, net_arch=(8,), n_components=1, target_dims=(0, 1)).double()
    states = torch.randn(2, 3, STATE_DIM, dtype=torch.float64)
    onehot = torch.nn.functional.one_hot(torch.randint(N_ACTIONS, (2, 3)), N_ACTIONS).double()
    posterior, outputs = policy.posterior(states, onehot)
    episode_start = torch.tensor([True, False])
    gen = torch.Generator().manual_seed(0)
    o_pred, _ = pred_objective(posterior, outputs, states, episode_start, model, 1.0, 0.0, generator=gen)
    # by hand: with one mixture component and its draw's noise from the same generator, the expectation over s_f is
    # the same estimator; enumerate the actions and the options explicitly
    gen = torch.Generator().manual_seed(0)
    eye_o, eye_a = torch.eye(M, dtype=torch.float64), torch.eye(N_ACTIONS, dtype=torch.float64)
    log_p_each = model.expected_log_prob(states[..., None, None, :], eye_o.unsqueeze(-2), eye_a, generator=gen)
    probs = outputs.action_log_probs.exp()
    mask = torch.tensor([[1.0, 1, 1], [0, 1, 1]], dtype=torch.float64)
    total = 0.0
    for b, t in itertools.product(range(2), range(3)):
        inner = sum(
            posterior.log_prior[b, t, o].exp() * sum(probs[b, t, o, a] * log_p_each[b, t, o, a] for a in range(N_ACTIONS))
            for o in range(M)
        )
        total = total + mask[b, t] * posterior.init_prob[b, t] * inner
    torch.testing.assert_close(o_pred, total / mask.sum())
    o_pred.backward()  # the options get O_pred's gradient through pi^L's probabilities
    assert policy.low_level.out.weight.grad is not None and policy.low_level.out.weight.grad.abs().sum() > 0


def test_acting_samples_pi_l_and_the_mean_is_the_most_probable_action():
    policy = _policy(action_start=1)
    state = np.array([0.3, -0.2, 0.5], dtype=np.float32)
    with torch.no_grad():
        probs = policy.low_level(policy.normalizer(torch.as_tensor(state)[None]))[0, 1].exp().numpy()
    assert policy.act(state, 1, deterministic=True) == int(np.argmax(probs)) + 1  # Discrete(n, start=1)
    rng = np.random.default_rng(0)
    draws = np.array([policy.act(state, 1, rng=rng) for _ in range(4000)]) - 1
    np.testing.assert_allclose(np.bincount(draws, minlength=N_ACTIONS) / 4000, probs, atol=0.03)
    assert policy.action_space == gym.spaces.Discrete(N_ACTIONS, start=1)


def test_save_and_load_round_trip(tmp_path):
    policy = _policy(low_level_torso="shared")
    path = tmp_path / "options.pt"
    policy.save(path)
    loaded = OptionPolicy.load(path)
    assert loaded.discrete_actions and loaded.config() == policy.config() and loaded.to_payload()["format_version"] == 4
    states = torch.randn(4, STATE_DIM)
    torch.testing.assert_close(loaded.low_level(states), policy.low_level(states))
    state = np.zeros(STATE_DIM, dtype=np.float32)
    assert loaded.act(state, 0, deterministic=True) == policy.act(state, 0, deterministic=True)
    with pytest.raises(ValueError, match="has no likelihood, low_level_std setting"):
        _policy(likelihood="censored", low_level_std="fixed")


class _Lever(gym.Env):
    """A tiny Discrete-action env with Box observations: reward for the action that matches the sign of x."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (STATE_DIM,), np.float32)
        self.action_space = gym.spaces.Discrete(N_ACTIONS)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.x = self.np_random.uniform(-1, 1, STATE_DIM).astype(np.float32)
        return self.x, {}

    def step(self, action):
        reward = float(int(action) == int(self.x[0] > 0))
        self.t += 1
        self.x = self.np_random.uniform(-1, 1, STATE_DIM).astype(np.float32)
        return self.x, reward, False, self.t >= 20, {}


def test_option_env_over_a_discrete_env_passes_the_checkers_and_mpo_trains_over_it():
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from sb3_mo2 import MPO, OptionEnv

    env = OptionEnv(_Lever(), _policy(), max_option_steps=5)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env)
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)
    assert 1 <= info["option_duration"] <= 5
    model = MPO("MlpPolicy", env, learning_starts=20, batch_size=16, policy_kwargs={"net_arch": [16]}, seed=0)
    model.learn(60)
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(int(action))
    # options of Discrete actions refuse other action spaces, in one line
    with pytest.raises(
        ValueError, match=r"OptionEnv: options act in Discrete\(4, start=0\), the env's action space is Discrete\(3"
    ):
        OptionEnv(_with_actions(gym.spaces.Discrete(3)), _policy())
    with pytest.raises(ValueError, match="OptionEnv: options act in Discrete\\(4\\), the env's action space is Box"):
        OptionEnv(_with_actions(gym.spaces.Box(-1, 1, (4,))), _policy())


def _with_actions(space: gym.Space) -> gym.Env:
    env = _Lever()
    env.action_space = space
    return env
