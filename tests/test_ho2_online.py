"""HO2Online (sb3-contrib style): a run on Pendulum with tensorboard and the progress bar, save / load, determinism by
seed, call-and-return acting, the snippet replay buffer (masks, save / load) and the transfer harness's ``--algo ho2``."""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_mo2 import HO2Online
from sb3_mo2.ho2_online import OptionStateObservation, SnippetReplayBuffer, policies
from sb3_mo2.ho2_online.policies import NO_OPTION, paper_option_heads

TINY = {
    "learning_starts": 50,
    "batch_size": 4,
    "trajectory_length": 4,
    "action_samples": 2,
    "target_update_interval": 20,
    "policy_kwargs": {"num_options": 3, "net_arch": [16, 16], "controller_component_size": 8},
}


def tiny_model(seed: int = 0, **kwargs) -> HO2Online:
    return HO2Online("MlpPolicy", gym.make("Pendulum-v1"), seed=seed, **{**TINY, **kwargs})


def _parameters(model: HO2Online) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.state_dict().values()] + [d.detach().clone() for d in model._duals]


def test_learns_a_few_hundred_steps_with_tensorboard_and_progress_bar(tmp_path):
    model = tiny_model(tensorboard_log=str(tmp_path))
    model.learn(150, progress_bar=True)
    assert model.num_timesteps == 150 and model._n_updates == (150 - 50) // 2  # a gradient step every 2 env steps
    logged = model.logger.name_to_value
    for key in ("train/critic_loss", "train/eta", "train/kl_q", "train/kl_options", "train/termination_prob"):
        assert np.isfinite(logged[key]), key
    assert list(tmp_path.glob("HO2Online_1/events.out.tfevents.*"))
    assert all(th.isfinite(p).all() for p in _parameters(model))


def test_save_load_round_trip_predicts_the_same(tmp_path):
    model = tiny_model()
    model.learn(150)
    model.save(tmp_path / "ho2.zip")
    loaded = HO2Online.load(tmp_path / "ho2.zip", env=gym.make("Pendulum-v1"))
    for a, b in zip(_parameters(model), _parameters(loaded), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)
    assert loaded.temperature == model.temperature and loaded.trajectory_length == model.trajectory_length
    opt_a, opt_b = model.policy.optimizer.state_dict(), loaded.policy.optimizer.state_dict()
    th.testing.assert_close(opt_a["state"][0]["exp_avg"], opt_b["state"][0]["exp_avg"])
    obs = np.stack([gym.make("Pendulum-v1").reset(seed=i)[0] for i in range(4)])
    state = (np.array([0, 1, 2, NO_OPTION]),)
    for deterministic in (True, False):
        np.random.seed(3)
        a1, s1 = model.predict(obs, state=state, deterministic=deterministic)
        np.random.seed(3)
        a2, s2 = loaded.predict(obs, state=state, deterministic=deterministic)
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(s1[0], s2[0])
    loaded.learn(20, reset_num_timesteps=False)  # training goes on from the loaded optimizers and duals


def test_same_seed_same_run_other_seed_other_run():
    runs = []
    for seed in (0, 0, 1):
        model = tiny_model(seed=seed)
        model.learn(90)
        runs.append(_parameters(model))
    for a, b in zip(runs[0], runs[1], strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)
    assert any(not th.equal(a, b) for a, b in zip(runs[0], runs[2], strict=True))


def _set_termination_bias(model: HO2Online, value: float) -> None:
    last = model.policy.options.termination.net[-1]
    with th.no_grad():
        last.weight.zero_()
        last.bias.fill_(value)


def test_call_and_return_acting_keeps_the_option_until_beta_terminates():
    model = tiny_model(learning_starts=1000)  # acting only below: beta stays as set
    obs = np.stack([gym.make("Pendulum-v1").reset(seed=i)[0] for i in range(64)])
    _set_termination_bias(model, -40.0)  # beta ~ 0: the option runs on
    _, (options,) = model.predict(obs, episode_start=np.ones(64, dtype=bool))
    for _ in range(5):
        _, (again,) = model.predict(obs)  # no state: the model's own from the last call
        np.testing.assert_array_equal(again, options)
    _, (restarted,) = model.predict(obs, state=(options,), episode_start=np.ones(64, dtype=bool))
    assert (restarted != options).any()  # a new episode chooses again with pi^C
    _set_termination_bias(model, 40.0)  # beta ~ 1: a new choice at every step
    _, (switched,) = model.predict(obs, state=(options,))
    assert (switched != options).any()
    # training-time acting: with beta ~ 0 every stored episode runs one option, the first step's
    _set_termination_bias(model, -40.0)
    model.learn(450)
    buffer = model.replay_buffer
    options_run, starts = buffer.options[:450, 0], buffer.episode_starts[:450, 0]
    assert starts[[0, 200, 400]].all() and starts.sum() == 3  # Pendulum's 200-step episodes
    for first, stop in ((0, 200), (200, 400)):
        assert (options_run[first:stop] == options_run[first]).mean() > 0.95


def test_snippet_masks_stop_at_episode_starts_and_the_write_pointer():
    space = gym.spaces.Box(-1, 1, (1,), np.float32)
    buffer = SnippetReplayBuffer(6, space, space, device="cpu", n_envs=1)
    dones = [0, 0, 1, 0, 0, 0, 0, 1, 0]  # episodes: steps 0-2, 3-7, 8-
    for t, done in enumerate(dones):
        buffer.set_pending_options(np.array([t % 3]))
        buffer.add(np.array([[t]]), np.array([[t + 1]]), np.array([[0.0]]), np.array([0.0]), np.array([done]), [{}])
    # 9 steps into 6 rows: rows hold steps 6, 7, 8 | 3, 4, 5 (pos = 3); the oldest stored step is 3
    assert buffer.full and buffer.pos == 3
    np.testing.assert_array_equal(buffer.observations[:, 0, 0], [6, 7, 8, 3, 4, 5])
    np.testing.assert_array_equal(buffer.episode_starts[:, 0], [False, False, True, True, False, False])
    np.random.seed(0)
    batch = buffer.sample_snippets(200, 4)
    obs, mask = batch.observations[..., 0].numpy(), batch.mask.numpy()
    for row, valid in zip(obs, mask, strict=True):
        first, n = int(row[0]), int(valid.sum())
        expected = {3: 4, 4: 4, 5: 3, 6: 2, 7: 1, 8: 1}[first]  # to the episode's end or the newest step (8)
        assert n == expected and valid[:n].all() and not valid[n:].any()
        np.testing.assert_array_equal(row[:n], np.arange(first, first + n))
    np.testing.assert_array_equal(batch.options.numpy()[:, 0], obs[:, 0].astype(int) % 3)


def test_replay_buffer_survives_save_and_load(tmp_path):
    model = tiny_model(learning_starts=1000)
    model.learn(260)  # an episode end at 200 and one under way
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = tiny_model(seed=5, learning_starts=280)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    a, b = model.replay_buffer, other.replay_buffer
    assert isinstance(b, SnippetReplayBuffer) and b.pos == a.pos == 260
    for name in ("observations", "actions", "next_observations", "options", "episode_starts", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a._next_is_start, b._next_is_start)
    np.random.seed(1)
    first = a.sample_snippets(16, 5)
    np.random.seed(1)
    second = b.sample_snippets(16, 5)
    for x, y in zip(first, second, strict=True):
        th.testing.assert_close(x, y)
    other.learn(40)  # a fresh env reset: the next stored step starts an episode
    assert other.replay_buffer.episode_starts[260, 0]


def test_transfer_harness_runs_ho2_from_scratch(tmp_path):
    from sb3_mo2.experiments import transfer as te

    env = OptionStateObservation(gym.make("sb3_mo2/PointMazeTransfer-v0"), observation="point")
    assert env.observation_space.shape == (4,) and env.reset(seed=0)[0].shape == (4,)
    hyperparams = ["batch_size=4", "trajectory_length=4", "action_samples=1"]
    hyperparams.append("policy_kwargs=dict(net_arch=[16, 16], controller_component_size=8)")
    argv = ["flat", "--algo", "ho2", "--env", "point", "--steps", "120", "--eval-freq", "60", "--eval-episodes", "1"]
    te.main(
        [*argv, "--train-time-limit", "100", "--learning-starts", "50", "--hyperparams", *hyperparams, "--out", str(tmp_path)]
    )
    run = tmp_path / "point_flat-ho2_seed0"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["algo"] == "ho2" and summary["primitive_steps"] == 120 and summary["n_evaluations"] == 2
    assert summary["final_eta"] is not None and Path(run / "model.zip").exists()
    assert len(te.read_curve(run / "curve.csv")["success_greedy"]) == 2


@pytest.mark.parametrize("space", [gym.spaces.Discrete(3), gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)])
def test_refuses_actions_it_cannot_model(space):
    class Env(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        action_space = space

    with pytest.raises((ValueError, AssertionError), match=r"Box|bound"):  # SB3's own checks assert
        HO2Online("MlpPolicy", Env())


def test_numpy_acting_equals_the_torch_networks():
    model = tiny_model(
        policy_kwargs={
            "num_options": 3,
            "net_arch": [16, 16],
            "controller_component_size": 8,
            "state_mean": [0.1, 0.2, 0.3],
            "state_std": [1.0, 2.0, 3.0],
        }
    )
    obs = np.stack([gym.make("Pendulum-v1").reset(seed=i)[0] for i in range(6)])
    current = np.array([0, 1, 2, 0, NO_OPTION, 1])
    for _ in range(2):  # the initial weights, then after updates (the optimisers write the weights in place)
        torch_out = model.policy.act(th.as_tensor(obs), current, deterministic=True)
        numpy_out = model.policy.act_numpy(obs, current, deterministic=True)
        np.testing.assert_allclose(numpy_out[0], torch_out[0], atol=1e-5)
        for a, b in zip(numpy_out[1:], torch_out[1:], strict=True):
            np.testing.assert_array_equal(a, b)
        # the options' numpy protocol (OptionEnv's) follows the updates too
        _, _, mean, _ = model.policy.heads(model.policy.options, th.as_tensor(obs[:1]))
        option_action = model.policy.options.act(obs[0], 1, deterministic=True)
        np.testing.assert_allclose(option_action, mean[0, 1].detach().numpy(), atol=1e-5)
        model.learn(60)
    # the sampled actions of one option: pi^L's mean and std
    _set_termination_bias(model, -40.0)
    many = np.repeat(obs[:1], 20_000, axis=0)
    actions, options, _ = model.policy.act_numpy(many, np.zeros(20_000, dtype=np.int64))
    _, _, mean, log_std = model.policy.heads(model.policy.options, th.as_tensor(obs[:1]))
    assert (options == 0).all()
    std = float(log_std[0, 0, 0].detach().exp())
    # within 4 standard errors of the sample mean (std / sqrt(n)) and of the sample std (~ std / sqrt(2 n))
    assert abs(actions.mean() - float(mean[0, 0, 0].detach())) < 4 * std / np.sqrt(20_000)
    assert abs(actions.std() / std - 1) < 4 / np.sqrt(2 * 20_000)


def test_n_step_targets_match_a_direct_sum_and_the_initial_std_is_set():
    model = tiny_model(n_steps=3, gamma=0.9, policy_kwargs={**TINY["policy_kwargs"], "init_std": 0.3})
    g = th.Generator().manual_seed(0)
    rewards, one_step = th.randn(4, 6, generator=g), th.randn(4, 6, generator=g)
    last = th.tensor([5, 2, 0, 3])
    targets = model._n_step_targets(one_step, rewards, last)
    for b in range(4):
        for t in range(int(last[b]) + 1):
            h = min(3, int(last[b]) - t + 1)
            expected = sum(0.9**i * rewards[b, t + i] for i in range(h - 1)) + 0.9 ** (h - 1) * one_step[b, t + h - 1]
            assert abs(float(targets[b, t] - expected)) < 1e-5
    obs = th.as_tensor(np.stack([gym.make("Pendulum-v1").reset(seed=i)[0] for i in range(8)]))
    _, _, _, log_std = model.policy.heads(model.policy.options, obs)
    np.testing.assert_allclose(log_std.detach().exp().numpy(), 0.3 * 2.0, rtol=0.1)  # Pendulum's half-width is 2


def test_batched_networks_are_the_modules_function(monkeypatch):
    """The update's batched forward of the options and of the critic over sampled actions equals the modules' forward
    (float64, so that the comparison sees the math rather than float32 rounding), values and gradients."""
    model = tiny_model(policy_kwargs={**TINY["policy_kwargs"], "state_mean": [0.1, 0.2, 0.3], "state_std": [1.0, 2.0, 3.0]})
    options = copy.deepcopy(model.policy.options).double()
    g = th.Generator().manual_seed(0)
    states = th.randn(2, 5, 3, generator=g, dtype=th.float64)
    x = options.normalizer(states)
    reference = (options.controller(x), options.termination(x), *options.low_level(x))
    batched = paper_option_heads(options, states)
    weights = [th.randn(r.shape, generator=g, dtype=th.float64) for r in reference]
    grads = []
    for outputs in (reference, batched):
        options.zero_grad()
        sum((w * out).sum() for w, out in zip(weights, outputs, strict=True)).backward()
        grads.append([p.grad.clone() for p in options.parameters()])
    for a, b in zip(reference, batched, strict=True):
        th.testing.assert_close(b, a, rtol=1e-12, atol=1e-12)
    for a, b in zip(*grads, strict=True):
        th.testing.assert_close(b, a, rtol=1e-10, atol=1e-12)
    # the critic over K sampled actions per option, in chunks of 7 rows (3 options x 2 samples: one state per chunk)
    critic = copy.deepcopy(model.policy.critic).double()
    monkeypatch.setattr(policies, "CRITIC_CHUNK_ROWS", 7)
    actions = th.randn(2, 5, 3, 2, 1, generator=g, dtype=th.float64)  # [B, T, M, K, A]
    values = critic.option_values(states, actions)
    expanded = states.unsqueeze(-2).unsqueeze(-2).expand(2, 5, 3, 2, 3)
    direct = critic(expanded, actions)  # [B, T, M, K, M]: Q(s, a_{o,k}, .)
    for o in range(3):
        th.testing.assert_close(values[:, :, o], direct[:, :, o, :, o], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("alias", ["MultiInputPolicy", "CnnPolicy"])
def test_policy_aliases(alias):
    from sb3_mo2.ho2_online import MlpPolicy

    model = HO2Online(
        "MlpPolicy", "Pendulum-v1", learning_starts=10, **{k: v for k, v in TINY.items() if k != "learning_starts"}
    )
    assert isinstance(model.policy, policies.HO2Policy) and HO2Online.policy_aliases["MlpPolicy"] is MlpPolicy
    with pytest.raises(ValueError, match=r"OptionStateObservation|flat Box"):
        HO2Online(alias, "Pendulum-v1")


def test_compiled_update_is_the_eager_update_and_saves_plain_weights(tmp_path):
    # one update each, from identical replays and weights (constructing a model seeds the global generators)
    eager = tiny_model(seed=3)
    eager.learn(52)
    fast = tiny_model(seed=3, torch_compile=True)
    fast.learn(52)
    assert fast.compile_seconds is not None and fast.compile_seconds > 0 and eager.compile_seconds is None
    # that update's losses, statistics and gradients (Adam's steps would amplify rounding in near-zero gradients)
    for key in ("train/critic_loss", "train/actor_loss", "train/kl_q", "train/kl_options", "train/termination_prob"):
        assert fast.logger.name_to_value[key] == pytest.approx(eager.logger.name_to_value[key], rel=1e-4, abs=1e-6), key
    for net in ("options", "critic"):
        params = [(a, b) for a, b in zip(getattr(eager.policy, net).parameters(), getattr(fast.policy, net).parameters())]
        assert len(params) > 3
        for a, b in params:
            th.testing.assert_close(b.grad, a.grad, rtol=1e-4, atol=1e-6)
    fast.save(tmp_path / "compiled.zip")
    loaded = HO2Online.load(tmp_path / "compiled.zip", env=gym.make("Pendulum-v1"))
    assert loaded.torch_compile and loaded._compile_pending
    for a, b in zip(_parameters(fast), _parameters(loaded), strict=True):
        th.testing.assert_close(b, a, rtol=0, atol=0)


def test_a_compiler_failure_falls_back_to_the_eager_update(monkeypatch):
    eager = tiny_model(seed=4)
    eager.learn(56)

    def broken_compile(fn, **kwargs):
        def fail(*args, **kwargs):
            raise RuntimeError("no C++ compiler on this machine")

        return fail

    monkeypatch.setattr(policies.th, "compile", broken_compile)
    model = tiny_model(seed=4, torch_compile=True)
    with pytest.warns(UserWarning, match=r"first compiled update failed .*no C\+\+ compiler.*training eagerly"):
        model.learn(56)
    assert model.compile_seconds is None and model.policy._compiled is None
    # the retried update drew what the failed one drew: the run is the eager run
    for a, b in zip(_parameters(eager), _parameters(model), strict=True):
        th.testing.assert_close(b, a, rtol=0, atol=0)


def test_the_earlier_keyword_n_step_works_and_warns():
    with pytest.warns(FutureWarning, match="HO2Online: n_step is deprecated, use n_steps"):
        model = tiny_model(n_step=2)
    assert model.n_steps == 2
    with pytest.warns(FutureWarning, match=r"HO2Online\.n_step is deprecated, use HO2Online\.n_steps"):
        assert model.n_step == 2
    with pytest.raises(ValueError, match="HO2Online: n_steps must be >= 1, got 0"):
        tiny_model(n_steps=0)


def test_a_model_saved_before_n_steps_had_its_name_loads(tmp_path):
    # saved by the code before the rename: HO2Online("MlpPolicy", "Pendulum-v1", n_step=3, learning_starts=20,
    # batch_size=2, trajectory_length=3, buffer_size=100, policy_kwargs={"num_options": 2, "net_arch": [4],
    # "controller_component_size": 2}, seed=0).learn(30), then save
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = HO2Online.load(Path(__file__).parent / "data" / "ho2online_saved_with_n_step.zip", env=gym.make("Pendulum-v1"))
    assert model.n_steps == 3 and model.num_timesteps == 30 and model.temperature == 9.950004577636719
    model.learn(10, reset_num_timesteps=False)
    model.save(tmp_path / "again.zip")
    assert HO2Online.load(tmp_path / "again.zip").n_steps == 3


def test_zoo_config_entries_build_models():
    import yaml

    from sb3_mo2.common.configs import config_file

    config = yaml.safe_load(config_file("ho2online").read_text())
    assert "Pendulum-v1" in config
    for env_id, entry in config.items():
        entry = dict(entry)
        assert entry.pop("n_timesteps") <= 1e6 and entry.pop("policy") == "MlpPolicy"
        policy_kwargs = eval(entry.pop("policy_kwargs"))
        model = HO2Online("MlpPolicy", env_id, policy_kwargs={**policy_kwargs, "net_arch": [8]}, **entry)
        assert model.n_steps == entry["n_steps"] and model.batch_size == entry["batch_size"]


def test_zoo_launcher_trains_and_enjoys_ho2online(tmp_path, capsys):
    import rl_zoo3.utils

    from sb3_mo2 import zoo

    logs = str(tmp_path / "logs")
    tiny = ["learning_starts:60", "batch_size:4", "trajectory_length:4", "policy_kwargs:dict(num_options=2,net_arch=[16])"]
    train = ["train", "--algo", "ho2online", "--env", "Pendulum-v1", "-n", "120", "--seed", "0", "-f", logs]
    zoo.main([*train, "--eval-freq", "-1", "--num-threads", "1", "-params", *tiny])
    assert rl_zoo3.utils.ALGOS["ho2online"] is HO2Online
    out = capsys.readouterr().out
    assert "Loading hyperparameters from:" in out and "ho2online.yml" in out  # the default --conf-file of ho2online
    model = HO2Online.load(tmp_path / "logs" / "ho2online" / "Pendulum-v1_1" / "Pendulum-v1.zip")
    assert model.num_timesteps == 120 and model.batch_size == 4 and model.n_steps == 5
    zoo.main(
        ["enjoy", "--algo", "ho2online", "--env", "Pendulum-v1", "-f", logs, "--no-render", "-n", "50", "--deterministic"]
    )
    assert "Loading" in capsys.readouterr().out
