"""MPO (sb3-contrib style): runs, OptionEnv value learning, save/load with the duals, determinism, exact updates."""

from __future__ import annotations

import copy
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from sb3_mo2.envs.option_env import OptionEnv
from sb3_mo2.mpo import MPO, MlpPolicy, MultiInputPolicy
from sb3_mo2.mpo.losses import MIN_LOG_DUAL, categorical_mpo_loss, dual_value, intra_option_target

TINY = {"net_arch": [16, 16]}
GAMMA = 0.95


class DictEnv(gym.Env):
    """Dict observations; reward 1 when the action equals [a_0 > 0]; 10 steps per episode."""

    def __init__(self) -> None:
        self.observation_space = spaces.Dict(
            {"a": spaces.Box(-1, 1, (2,), np.float32), "b": spaces.Box(-1, 1, (3,), np.float32)}
        )
        self.action_space = spaces.Discrete(2)
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._obs = self.observation_space.sample()
        return self._obs, {}

    def step(self, action):
        reward = float(int(action) == int(self._obs["a"][0] > 0))
        self._t += 1
        self._obs = {
            key: self.np_random.uniform(-1, 1, space.shape).astype(np.float32)
            for key, space in self.observation_space.spaces.items()
        }
        return self._obs, reward, False, self._t >= 10, {}


class LineEnv(gym.Env):
    """x in [-4, 4], x += 0.5 a; +1 and termination on reaching x >= 2; truncation after 40 steps."""

    def __init__(self) -> None:
        self.observation_space = spaces.Dict({"observation": spaces.Box(-4, 4, (1,), np.float32)})
        self.action_space = spaces.Box(-1, 1, (1,), np.float32)
        self._x, self._t = 0.0, 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._x, self._t = float(self.np_random.uniform(-1, 1)), 0
        return {"observation": np.array([self._x], np.float32)}, {}

    def step(self, action):
        self._x = float(np.clip(self._x + 0.5 * float(action[0]), -4, 4))
        self._t += 1
        done = self._x >= 2.0
        return {"observation": np.array([self._x], np.float32)}, float(done), done, self._t >= 40, {}


class LineOptions:
    """Option 0 walks left, option 1 right; beta(s, o) = 0.2 + 0.1 * |x| (state dependent, in (0, 1))."""

    num_options = 2
    observation_space = spaces.Box(-4, 4, (1,), np.float32)

    def state(self, obs):
        return obs["observation"]

    def act(self, state, option, deterministic=False):
        return np.array([-1.0 if option == 0 else 1.0], np.float32)

    def termination_prob(self, state, option):
        return 0.2 + 0.1 * abs(float(state[0]))


def option_env(gamma: float = GAMMA) -> OptionEnv:
    return OptionEnv(LineEnv(), LineOptions(), gamma=gamma, max_option_steps=6)


class InfoRecorder(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.infos: list[dict[str, Any]] = []
        self.dones: list[bool] = []

    def _on_step(self) -> bool:
        self.infos.extend(self.locals["infos"])
        self.dones.extend(bool(d) for d in self.locals["dones"])
        return True


def tiny_mpo(env, **kwargs) -> MPO:
    defaults: dict[str, Any] = {"learning_starts": 30, "batch_size": 16, "policy_kwargs": TINY, "seed": 0}
    defaults.update(kwargs)
    return MPO(defaults.pop("policy", "MlpPolicy"), env, **defaults)


@pytest.mark.parametrize(("policy", "env"), [("MlpPolicy", "CartPole-v1"), ("MultiInputPolicy", DictEnv())])
def test_run(policy, env):
    model = tiny_mpo(env, policy=policy)
    assert isinstance(model.policy, MultiInputPolicy if policy == "MultiInputPolicy" else MlpPolicy)
    model.learn(150)
    assert model._n_updates == 120
    assert np.isfinite(model.temperature) and np.isfinite(model.kl_dual)
    obs = model.env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,) and model.action_space.contains(int(action[0]))


def test_plain_env_uses_gamma_for_every_transition():
    model = tiny_mpo("CartPole-v1", learning_starts=1000, gamma=0.97)
    model.learn(100)
    np.testing.assert_allclose(model.replay_buffer.discounts[:100], 0.97)


def test_semi_mdp_stores_gamma_to_the_option_duration():
    model = tiny_mpo(option_env(), gamma=GAMMA)
    recorder = InfoRecorder()
    model.learn(200, callback=recorder)
    durations = np.array([info["option_duration"] for info in recorder.infos])
    assert durations.min() >= 1 and durations.max() <= 6 and len(set(durations.tolist())) > 1
    np.testing.assert_allclose(model.replay_buffer.discounts[:200, 0], GAMMA**durations, rtol=1e-6)
    assert model.primitive_steps == durations.sum()
    np.testing.assert_array_equal(model.replay_buffer.betas[:200], 1.0)


def test_mdp_stores_per_timestep_transitions_with_betas():
    model = tiny_mpo(option_env(), gamma=GAMMA, value_learning="mdp", buffer_size=100_000)
    recorder = InfoRecorder()
    model.learn(120, callback=recorder)
    buffer = model.replay_buffer
    rows = sum(info["option_duration"] for info in recorder.infos)
    assert buffer.pos == rows
    states = np.concatenate([info["primitive_transitions"]["states"][:-1] for info in recorder.infos])
    next_states = np.concatenate([info["primitive_transitions"]["states"][1:] for info in recorder.infos])
    np.testing.assert_array_equal(buffer.observations[:rows, 0], states)
    np.testing.assert_array_equal(buffer.next_observations[:rows, 0], next_states)
    np.testing.assert_allclose(buffer.betas[:rows, 0], 0.2 + 0.1 * np.abs(next_states[:, 0]), rtol=1e-6)
    np.testing.assert_allclose(buffer.discounts[:rows], GAMMA)
    # the option is stored with each of its timesteps; only an execution's last row can end the episode
    options = np.concatenate(
        [np.full(info["option_duration"], info["primitive_transitions"]["actions"][0][0] > 0) for info in recorder.infos]
    )
    np.testing.assert_array_equal(buffer.actions[:rows, 0, 0], options.astype(np.float32))
    last_rows = np.cumsum([info["option_duration"] for info in recorder.infos]) - 1
    ends = np.zeros(rows, bool)
    ends[last_rows] = [d and not info.get("TimeLimit.truncated", False) for d, info in zip(recorder.dones, recorder.infos)]
    np.testing.assert_array_equal(buffer.dones[:rows, 0].astype(bool) & ~buffer.timeouts[:rows, 0].astype(bool), ends)
    assert model._n_updates > 0


def test_mdp_needs_an_option_env_and_matching_gamma():
    with pytest.raises(ValueError, match="needs an OptionEnv"):
        tiny_mpo("CartPole-v1", value_learning="mdp")
    with pytest.raises(ValueError, match=r"gamma=0\.9 differs from the OptionEnv's gamma=0\.95"):
        tiny_mpo(option_env(GAMMA), gamma=0.9)
    with pytest.raises(ValueError, match="value_learning must be one of"):
        tiny_mpo("CartPole-v1", value_learning="semi")
    with pytest.raises(AssertionError, match="only supports"):
        tiny_mpo("Pendulum-v1")


def test_save_load_restores_networks_duals_and_optimizer(tmp_path):
    model = tiny_mpo("CartPole-v1", dual_learning_rate=0.05)
    model.learn(200)
    assert model.temperature != pytest.approx(1.0) and model.kl_dual != pytest.approx(1.0)
    model.save(tmp_path / "mpo.zip")
    loaded = MPO.load(tmp_path / "mpo.zip", env=model.env)
    assert th.equal(loaded.log_temperature, model.log_temperature) and th.equal(loaded.log_kl_dual, model.log_kl_dual)
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for a, b in zip(getattr(model, name).parameters(), getattr(loaded, name).parameters(), strict=True):
            assert th.equal(a, b)
    old_state, new_state = model.policy.optimizer.state_dict(), loaded.policy.optimizer.state_dict()
    assert [g["lr"] for g in old_state["param_groups"]] == [g["lr"] for g in new_state["param_groups"]]
    for key, state in old_state["state"].items():
        for field in ("exp_avg", "exp_avg_sq", "step"):
            assert th.equal(state[field], new_state["state"][key][field])
    obs = model.env.reset()
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    # the loaded model trains: its gradients still reach the module parameters and the duals move
    before = [p.detach().clone() for p in loaded.actor.parameters()]
    raw_before = loaded.log_temperature.detach().clone()
    loaded.replay_buffer = model.replay_buffer
    loaded.learn(5, reset_num_timesteps=False)
    assert any(not th.equal(a, b) for a, b in zip(before, loaded.actor.parameters(), strict=True))
    assert not th.equal(raw_before, loaded.log_temperature)


def test_seeded_runs_are_identical():
    params = []
    for _ in range(2):
        model = tiny_mpo("CartPole-v1", seed=3)
        model.learn(120)
        params.append(th.cat([p.detach().reshape(-1) for p in model.policy.parameters()]))
    assert th.equal(params[0], params[1])
    other = tiny_mpo("CartPole-v1", seed=4)
    other.learn(120)
    assert not th.equal(params[0], th.cat([p.detach().reshape(-1) for p in other.policy.parameters()]))


def test_a_longer_budget_repeats_the_shorter_run_first():
    """The training budget does not change the first steps: 120 steps of a 240-step run are the 120-step run, so a
    longer run extends a shorter one (the transfer experiment's 60k-decision runs repeat its 30k ones)."""
    short = tiny_mpo("CartPole-v1", seed=3)
    short.learn(120)
    long = tiny_mpo("CartPole-v1", seed=3)  # built after the first run: seeding sets torch's global generator
    long.learn(240)
    rows = short.replay_buffer.pos
    assert rows == 120 and long.replay_buffer.pos == 240
    for name in ("observations", "actions", "rewards", "dones"):
        assert np.array_equal(getattr(short.replay_buffer, name)[:rows], getattr(long.replay_buffer, name)[:rows]), name


def _slice_samples(data: Any, rows: slice) -> Any:
    return type(data)(
        *({k: v[rows] for k, v in x.items()} if isinstance(x, dict) else None if x is None else x[rows] for x in data)
    )


@pytest.mark.parametrize("make_env", [lambda: "CartPole-v1", DictEnv])
def test_multi_step_train_matches_single_steps_across_target_updates(make_env):
    """train(n) draws the minibatches up to each target update at once; it must equal n calls of train(1)."""
    policy = "MultiInputPolicy" if make_env is DictEnv else "MlpPolicy"
    models = [tiny_mpo(make_env(), policy=policy, learning_starts=10_000, target_update_interval=7) for _ in range(2)]
    for model in models:
        model.learn(60)
    steps, batch = 20, 16
    stream = models[0].replay_buffer.sample(steps * batch)
    drawn: list[list[int]] = [[], []]
    for model, sizes in zip(models, drawn, strict=True):

        def sample(n: int, env: Any = None, sizes: list[int] = sizes) -> Any:
            start = sum(sizes)
            sizes.append(n)
            return _slice_samples(stream, slice(start, start + n))

        model.replay_buffer.sample = sample  # type: ignore[method-assign]
    initial_target = copy.deepcopy(list(models[0].actor_target.parameters()))
    models[0].train(steps, batch)
    for _ in range(steps):
        models[1].train(1, batch)
    assert max(drawn[0]) > batch and sum(drawn[0]) == sum(drawn[1]) == steps * batch
    assert models[0]._n_updates == models[1]._n_updates == steps
    assert any(not th.equal(a, b) for a, b in zip(initial_target, models[0].actor_target.parameters(), strict=True))
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for a, b in zip(getattr(models[0], name).parameters(), getattr(models[1], name).parameters(), strict=True):
            th.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)
    th.testing.assert_close(models[0].log_temperature, models[1].log_temperature, atol=1e-6, rtol=1e-5)
    th.testing.assert_close(models[0].log_kl_dual, models[1].log_kl_dual, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize(("value_learning", "critic_loss"), [("smdp", "mse"), ("mdp", "huber")])
def test_one_update_matches_a_reference_implementation(value_learning, critic_loss):
    model = tiny_mpo(
        option_env(),
        gamma=GAMMA,
        value_learning=value_learning,
        critic_loss=critic_loss,
        learning_starts=10_000,
        learning_rate=3e-3,
        critic_learning_rate=1e-3,
        dual_learning_rate=0.05,
        max_grad_norm=0.5,
        epsilon=0.2,
        epsilon_kl=0.05,
        init_temperature=2.0,
        init_kl_dual=0.5,
    )
    model.learn(80)
    data = model.replay_buffer.sample(32)
    model.replay_buffer.sample = lambda *args, **kwargs: data  # type: ignore[method-assign]

    actor, critic = copy.deepcopy(model.actor), copy.deepcopy(model.critic)
    actor_target, critic_target = copy.deepcopy(model.actor_target), copy.deepcopy(model.critic_target)
    raw = [
        model.log_temperature.detach().clone().requires_grad_(True),
        model.log_kl_dual.detach().clone().requires_grad_(True),
    ]
    optimizer = th.optim.Adam(
        [
            {"params": list(actor.parameters()), "lr": 3e-3},
            {"params": list(critic.parameters()), "lr": 1e-3},
            {"params": raw, "lr": 0.05},
        ],
        foreach=False,
    )
    actions = data.actions.long()
    with th.no_grad():
        target = intra_option_target(
            data.rewards,
            data.dones,
            data.discounts,
            critic_target(data.next_observations),
            actor_target(data.next_observations),
            actions,
            data.betas if value_learning == "mdp" else None,
        )
    q_taken = critic(data.observations).gather(1, actions)
    critic_loss_value = 0.5 * F.mse_loss(q_taken, target) if critic_loss == "mse" else F.smooth_l1_loss(q_taken, target)
    with th.no_grad():
        target_logits, target_q = actor_target(data.observations), critic_target(data.observations)
    mpo = categorical_mpo_loss(
        actor(data.observations), target_logits, target_q, dual_value(raw[0])[0], dual_value(raw[1])[0], 0.2, 0.05
    )
    (critic_loss_value + mpo.total).backward()
    th.nn.utils.clip_grad_norm_([*critic.parameters(), *actor.parameters()], 0.5)
    optimizer.step()
    with th.no_grad():
        for r in raw:
            r.clamp_(min=MIN_LOG_DUAL)

    model.train(1, 32)
    for ours, ref in ((model.actor, actor), (model.critic, critic)):
        for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
            th.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)
    th.testing.assert_close(model.log_temperature, raw[0].detach(), atol=1e-6, rtol=1e-5)
    th.testing.assert_close(model.log_kl_dual, raw[1].detach(), atol=1e-6, rtol=1e-5)


def test_logs_and_progress_bar(tmp_path):
    model = tiny_mpo(option_env(), gamma=GAMMA, tensorboard_log=str(tmp_path / "tb"))
    model.learn(120, progress_bar=True, log_interval=1)
    assert list((tmp_path / "tb").rglob("events.out.tfevents*"))
    model.set_logger(configure(str(tmp_path / "csv"), ["csv"]))
    model.learn(120, log_interval=1, reset_num_timesteps=False)
    header = (tmp_path / "csv" / "progress.csv").read_text().splitlines()[0].split(",")
    for key in (
        "train/eta",
        "train/kl_dual",
        "train/actor_loss",
        "train/loss_kl_dual",
        "train/kl",
        "train/kl_q",
        "train/entropy_q",
        "train/entropy_pi",
        "train/critic_loss",
        "train/q_mean",
        "rollout/option_duration_mean",
    ):
        assert key in header


def _tiny_options_file(tmp_path, layout: str) -> str:
    from sb3_mo2.options.policy import OptionPolicy

    dims = {"point": (4, 2, "PointMaze_Large-v3"), "ant": (29, 8, "AntMaze_Large_Diverse_GR-v5")}[layout]
    options = OptionPolicy(
        state_dim=dims[0],
        action_dim=dims[1],
        action_low=[-1] * dims[1],
        action_high=[1] * dims[1],
        net_arch=(8, 8),
        controller_component_size=4,
        state_layout=layout,
        env_id=dims[2],
    )
    path = tmp_path / f"{layout}_options.pt"
    options.save(path)
    return str(path)


def test_zoo_config_entries_build_models(tmp_path):
    import yaml
    from rl_zoo3.utils import get_wrapper_class

    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.zoo import DEFAULT_CONFIG

    config = yaml.safe_load(DEFAULT_CONFIG.read_text())
    assert {"CartPole-v1", "sb3_mo2/PointMazeTransfer-v0", "sb3_mo2/AntMazeTransfer-v0"} <= set(config)
    for env_id, entry in config.items():
        entry = dict(entry)
        assert entry.pop("n_timesteps") <= 1e6
        policy = entry.pop("policy")
        policy_kwargs = eval(entry.pop("policy_kwargs"), {"nn": th.nn})
        if isinstance(entry.get("learning_rate"), str):
            initial = float(entry["learning_rate"].split("_")[1])
            entry["learning_rate"] = lambda progress, initial=initial: progress * initial
        env_kwargs = entry.pop("env_kwargs", {})
        if "env_wrapper" in entry:
            # the OptionEnv spec is the last wrapper (e.g. after FlipTermination, which it then wraps)
            wrapper_spec = entry["env_wrapper"][-1]
            (wrapper_kwargs,) = wrapper_spec.values()
            named = str(wrapper_kwargs["options"])
            if named.startswith("pretrained:"):  # the packaged options an entry names must exist, and run as shipped
                from sb3_mo2.options.pretrained import resolve_options_path

                assert resolve_options_path(named).is_file()
            elif not named.startswith("scripted:"):  # scripted options are cheap; other files are replaced by tiny ones
                wrapper_kwargs["options"] = _tiny_options_file(tmp_path, "ant" if "Ant" in env_id else "point")
            wrapper = get_wrapper_class(entry)
            del entry["env_wrapper"]
            env = wrapper(make_maze_env(env_id, **env_kwargs))
            assert isinstance(env, OptionEnv)
            assert env.gamma == entry["gamma"]
        else:
            env = gym.make(env_id)
        entry["buffer_size"] = 1000
        model = MPO(policy, env, policy_kwargs=policy_kwargs, **entry)
        model.learn(3)
        assert model.num_timesteps >= 3 and model.replay_buffer.pos > 0


def test_zoo_launcher_trains_and_enjoys_mpo(tmp_path, capsys):
    import rl_zoo3.utils

    from sb3_mo2 import zoo

    with pytest.raises(SystemExit, match="usage"):
        zoo.main(["bogus"])
    logs = str(tmp_path / "logs")
    zoo.main(
        ["train", "--env", "CartPole-v1", "-n", "300", "--seed", "0", "-f", logs, "--eval-freq", "-1", "--num-threads", "1"]
    )
    assert rl_zoo3.utils.ALGOS["mpo"] is MPO
    model_path = tmp_path / "logs" / "mpo" / "CartPole-v1_1" / "CartPole-v1.zip"
    assert MPO.load(model_path).num_timesteps >= 300  # whole train_freq rollouts of 256 steps
    zoo.main(["enjoy", "--env", "CartPole-v1", "-f", logs, "--no-render", "-n", "50", "--deterministic"])
    assert "Loading" in capsys.readouterr().out


class MaskedLineOptions(LineOptions):
    """LineOptions with initiation sets: walking left is unavailable at x < -0.5; records every execution start."""

    def __init__(self) -> None:
        self.starts: list[tuple[float, int]] = []

    def available(self, state):
        return np.array([float(state[0]) >= -0.5, True])

    def start(self, state, option):
        self.starts.append((float(state[0]), int(option)))


def masked_option_env(gamma: float = GAMMA) -> OptionEnv:
    return OptionEnv(LineEnv(), MaskedLineOptions(), gamma=gamma, max_option_steps=6)


@pytest.mark.parametrize("value_learning", ["smdp", "mdp"])
def test_unavailable_options_are_never_executed_and_masks_are_stored(value_learning):
    env = masked_option_env()
    model = tiny_mpo(env, gamma=GAMMA, value_learning=value_learning, buffer_size=100_000)
    assert model.use_action_masks
    model.learn(300)  # 30 warm-up decisions, then the policy acts
    starts = env.options.starts
    assert len(starts) == 300 and any(x < -0.5 for x, _ in starts)
    assert all(option == 1 for x, option in starts if x < -0.5)
    buffer = model.replay_buffer
    rows = buffer.pos if not buffer.full else buffer.buffer_size
    obs, next_obs = buffer.observations[:rows, 0, 0], buffer.next_observations[:rows, 0, 0]
    np.testing.assert_array_equal(buffer.action_masks[:rows, 0, 0], obs >= -0.5)
    np.testing.assert_array_equal(buffer.next_action_masks[:rows, 0, 0], next_obs >= -0.5)
    np.testing.assert_array_equal(buffer.action_masks[:rows, 0, 1], True)
    sample = buffer.sample(32)
    assert sample.action_masks.dtype == th.bool and sample.action_masks.shape == (32, 2)


def test_predict_masks_from_the_options_by_default_and_after_load(tmp_path):
    model = tiny_mpo(masked_option_env(), gamma=GAMMA)
    with th.no_grad():  # make the policy prefer option 0 everywhere
        last = model.policy.actor.logits_net[-1]
        last.weight.zero_()
        last.bias.copy_(th.tensor([5.0, -5.0]))
    left = np.array([[-1.0]], dtype=np.float32)
    right = np.array([[1.0]], dtype=np.float32)
    assert model.predict(left, deterministic=True)[0].tolist() == [1]  # option 0 unavailable at x = -1
    assert model.predict(right, deterministic=True)[0].tolist() == [0]
    assert set(model.predict(np.repeat(left, 50, 0), deterministic=False)[0].tolist()) == {1}
    # explicit masks win; without masks (use_action_masks=False) the raw policy acts
    assert model.predict(right, deterministic=True, action_masks=np.array([[False, True]]))[0].tolist() == [1]
    model.save(tmp_path / "masked")
    loaded = MPO.load(tmp_path / "masked", env=masked_option_env())
    assert loaded.use_action_masks
    assert loaded.predict(left, deterministic=True)[0].tolist() == [1]
    with pytest.raises(ValueError, match="at least one available action"):
        model.predict(right, action_masks=np.array([[False, False]]))
    without_env = MPO.load(tmp_path / "masked")
    with pytest.warns(UserWarning, match="no OptionEnv with available"):
        assert without_env.predict(left, deterministic=True)[0].tolist() == [0]  # unmasked: the raw policy's choice
    assert without_env.predict(left, deterministic=True, action_masks=np.array([[False, True]]))[0].tolist() == [1]


def test_masks_are_off_without_availability_and_required_when_asked_for():
    model = tiny_mpo("CartPole-v1")
    assert not model.use_action_masks and model.replay_buffer.action_masks is None
    model = tiny_mpo(option_env(), gamma=GAMMA)  # options without available(state)
    assert not model.use_action_masks
    with pytest.raises(ValueError, match="use_action_masks=True needs an env that reports masks"):
        tiny_mpo("CartPole-v1", use_action_masks=True)


class InstantOptions(LineOptions):
    """Every execution ends after one primitive step (beta = 1 everywhere)."""

    def termination_prob(self, state, option):
        return 1.0


def test_warns_once_when_most_option_executions_do_nothing():
    env = OptionEnv(LineEnv(), InstantOptions(), gamma=GAMMA, max_option_steps=6)
    model = tiny_mpo(env, gamma=GAMMA, learning_starts=1000)
    with pytest.warns(
        UserWarning, match=r"100% of the 200 option executions so far lasted fewer than 2 primitive steps"
    ) as record:
        model.learn(450)
    assert sum("option executions" in str(w.message) for w in record) == 1
    model = tiny_mpo(option_env(), gamma=GAMMA, learning_starts=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(250)  # LineOptions run 1-6 steps: mostly not short, no warning


@pytest.mark.parametrize(("ratio", "schedule"), [(50, (50, 1)), (5000, (5000, 1)), (1, (1, 1)), (0.25, (1, 4))])
def test_data_grad_ratio_sets_the_training_schedule(ratio, schedule):
    assert MPO.ratio_to_schedule(ratio) == schedule
    model = tiny_mpo("CartPole-v1", data_grad_ratio=ratio)
    assert (model.train_freq.frequency, model.gradient_steps) == schedule
    assert model.data_grad_ratio == ratio
    with pytest.raises(ValueError, match="data_grad_ratio must be a finite number > 0"):
        tiny_mpo("CartPole-v1", data_grad_ratio=0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"batch_size": 0}, "MPO: batch_size must be >= 1, got 0"),
        ({"batch_size": 2.5}, r"MPO: batch_size must be an integer, got 2\.5"),
        ({"buffer_size": 0}, "MPO: buffer_size must be >= 1, got 0"),
        ({"learning_starts": -1}, "MPO: learning_starts must be >= 0, got -1"),
    ],
)
def test_bad_sizes_are_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        tiny_mpo("CartPole-v1", **kwargs)


@pytest.mark.parametrize("verbose", [0, 1])
def test_learning_without_a_log_folder_leaves_no_empty_sb3_folders(tmp_path, monkeypatch, capsys, verbose):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3's configure() makes its SB3-<time> folders
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    model = tiny_mpo("CartPole-v1", learning_starts=10, verbose=verbose)
    model.learn(64, log_interval=1)
    model.learn(32, reset_num_timesteps=False, log_interval=1)
    assert not list(tmp_path.glob("SB3-*"))
    assert ("n_updates" in capsys.readouterr().out) == (verbose == 1)  # the logger still prints at verbose=1
    # with a folder (tensorboard) SB3's own logger setup is used unchanged
    model = tiny_mpo("CartPole-v1", learning_starts=10, tensorboard_log=str(tmp_path / "tb"))
    model.learn(32)
    assert list((tmp_path / "tb").glob("MPO_1/events.out.tfevents.*"))


def test_cnn_policy_alias_and_the_m_step_dual_under_its_own_name(tmp_path):
    from sb3_mo2.mpo import CnnPolicy

    assert MPO.policy_aliases["CnnPolicy"] is CnnPolicy
    image_space = spaces.Box(0, 255, (3, 36, 36), np.uint8)  # NatureCNN's smallest input is 36 x 36
    policy = CnnPolicy(image_space, spaces.Discrete(2), lambda _: 1e-3)
    obs = th.as_tensor(image_space.sample()[None]).float()
    assert policy.actor(obs).shape == (1, 2)
    with pytest.warns(FutureWarning, match="init_alpha is deprecated, use init_kl_dual"):
        model = tiny_mpo(option_env(), init_alpha=0.25, gamma=GAMMA)
    assert model.kl_dual == pytest.approx(0.25, rel=1e-4)
    with pytest.warns(FutureWarning, match="MPO.alpha is deprecated"):
        assert model.alpha == model.kl_dual
    with pytest.warns(FutureWarning, match=r"MPO\.log_alpha is deprecated, use MPO\.log_kl_dual"):
        assert model.log_alpha is model.log_kl_dual
    model.save(tmp_path / "mpo.zip")
    assert MPO.load(tmp_path / "mpo.zip").init_kl_dual == pytest.approx(0.25)


class SpeaksTheProtocols(gym.Env):
    """Not an OptionEnv, nor a wrapper of one: an env that speaks the protocols MPO reads
    (sb3_mo2.common.env_protocols), here by forwarding them to an OptionEnv it holds."""

    def __init__(self, inner: OptionEnv, declare: bool = True) -> None:
        self._inner = inner
        self.observation_space, self.action_space = inner.observation_space, inner.action_space
        if declare:  # the optional attributes
            self.has_availability = inner.has_availability
            self.availability_fn = inner.availability_fn
            self.option_gamma = inner.gamma

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        return self._inner.reset(seed=seed, options=options)

    def step(self, action):
        return self._inner.step(action)

    def action_masks(self) -> np.ndarray:
        return self._inner.action_masks()

    def set_record_transitions(self, enabled: bool = True) -> None:
        self._inner.set_record_transitions(enabled)


def _learnt(model: MPO) -> list[th.Tensor]:
    return [*model.policy.state_dict().values(), model.log_temperature, model.log_kl_dual]


@pytest.mark.parametrize(
    ("make_env", "value_learning"), [(masked_option_env, "smdp"), (masked_option_env, "mdp"), (option_env, "smdp")]
)
def test_any_env_that_speaks_the_protocols_learns_as_the_option_env_does(make_env, value_learning):
    runs = []
    for env in (make_env(), SpeaksTheProtocols(make_env())):
        model = tiny_mpo(env, gamma=GAMMA, value_learning=value_learning, buffer_size=20_000)
        model.learn(150)
        runs.append((model, _learnt(model)))
    (option_model, option_run), (protocol_model, protocol_run) = runs
    assert not protocol_model.env.env_is_wrapped(OptionEnv)[0]
    assert protocol_model.use_action_masks == option_model.use_action_masks == (make_env is masked_option_env)
    for a, b in zip(option_run, protocol_run, strict=True):
        assert th.equal(a, b)
    if option_model.use_action_masks:  # predict masks from observations with the env's availability_fn
        obs = np.array([[-1.0], [1.0]], np.float32)
        np.testing.assert_array_equal(
            protocol_model.predict(obs, deterministic=True)[0], option_model.predict(obs, deterministic=True)[0]
        )
        np.testing.assert_array_equal(protocol_model._masks_from_observations(obs), [[False, True], [True, True]])


def test_the_protocols_are_read_not_the_env_class():
    env = SpeaksTheProtocols(masked_option_env(), declare=False)  # action_masks() alone: masks, from the env
    model = tiny_mpo(env, gamma=0.9)  # no option_gamma to disagree with
    assert model.use_action_masks and model._mask_fn is None
    with pytest.raises(ValueError, match=r"gamma=0\.9 differs from the OptionEnv's gamma=0\.95"):
        tiny_mpo(SpeaksTheProtocols(masked_option_env()), gamma=0.9)
    with pytest.raises(ValueError, match="value_learning='mdp' needs an OptionEnv, or another env"):
        tiny_mpo("CartPole-v1", value_learning="mdp")
