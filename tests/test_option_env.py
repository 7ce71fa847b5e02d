"""OptionEnv against the DESIGN.md contract, with a hand-made env and hand-made options."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.monitor import Monitor

from sb3_mo2.envs.option_env import DEFAULT_MAX_OPTION_STEPS, OptionEnv

GAMMA = 0.9


class CounterEnv(gym.Env):
    """obs = {"observation": [t], "goal": [7]}; reward at step t is t + 1; terminates / truncates at chosen steps."""

    metadata = {"render_modes": []}

    def __init__(self, terminate_at: int | None = None, truncate_at: int | None = None) -> None:
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32),
                "goal": spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32),
            }
        )
        self.action_space = spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float32)
        self.terminate_at, self.truncate_at = terminate_at, truncate_at
        self.t = 0
        self.actions: list[float] = []

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": np.array([self.t], dtype=np.float32), "goal": np.array([7.0], dtype=np.float32)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.t = int(self.np_random.integers(0, 1))  # draws from the inner generator (always 0)
        self.actions = []
        return self._obs(), {"reset_info": True}

    def step(self, action):
        self.actions.append(float(np.asarray(action).reshape(-1)[0]))
        reward = float(self.t + 1)
        self.t += 1
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        truncated = self.truncate_at is not None and self.t >= self.truncate_at
        return self._obs(), reward, terminated, truncated, {"t": self.t}


class ScriptedOptions:
    """Option o acts with a = o; beta is a per-option table (or a function of the state)."""

    def __init__(self, betas: dict[int, Any]) -> None:
        self.num_options = len(betas)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32)
        self.betas = betas
        self.termination_calls: list[tuple[float, int]] = []
        self.seeds: list[int | None] = []

    def state(self, obs):
        return obs["observation"]

    def act(self, state, option, deterministic=False):
        return np.array([float(option)], dtype=np.float32)

    def termination_prob(self, state, option):
        self.termination_calls.append((float(state[0]), option))
        beta = self.betas[option]
        return beta(state) if callable(beta) else beta

    def seed(self, seed):
        self.seeds.append(seed)


def make_env(betas=None, max_option_steps=50, record=False, **env_kwargs) -> OptionEnv:
    options = ScriptedOptions(betas if betas is not None else {0: 0.0, 1: 1.0, 2: 0.5})
    return OptionEnv(
        CounterEnv(**env_kwargs), options, gamma=GAMMA, max_option_steps=max_option_steps, record_transitions=record
    )


def discounted(rewards: list[float]) -> float:
    return sum(GAMMA**i * r for i, r in enumerate(rewards))


def test_spaces_and_reset():
    env = make_env()
    assert env.action_space == spaces.Discrete(3)
    assert env.observation_space is env.options.observation_space
    state, info = env.reset(seed=0)
    np.testing.assert_array_equal(state, [0.0])
    assert state.dtype == np.float32 and info == {"reset_info": True}


def test_duration_return_and_discount():
    env = make_env(max_option_steps=5)
    env.reset(seed=0)
    # beta = 1: terminates at the first new state
    state, reward, terminated, truncated, info = env.step(1)
    assert info["option_duration"] == 1 and info["discount"] == pytest.approx(GAMMA)
    assert reward == pytest.approx(1.0) and not terminated and not truncated
    np.testing.assert_array_equal(state, [1.0])
    assert env.unwrapped.actions == [1.0]
    # beta = 0: runs until max_option_steps, rewards t + 1 = 2..6 discounted from the option's start
    state, reward, terminated, truncated, info = env.step(0)
    assert info["option_duration"] == 5 and info["discount"] == pytest.approx(GAMMA**5)
    assert reward == pytest.approx(discounted([2, 3, 4, 5, 6]))
    assert not info["option_terminated"] and not terminated and not truncated
    assert info["t"] == 6  # the last inner info's keys are kept
    np.testing.assert_array_equal(state, [6.0])
    assert env.unwrapped.actions == [1.0] + [0.0] * 5


def test_termination_is_drawn_at_the_new_state():
    # beta(s, o) = 1 only at state 3: the option must stop right after reaching it
    env = make_env(betas={0: lambda s: float(s[0] == 3.0)}, max_option_steps=10)
    env.reset(seed=0)
    state, _, _, _, info = env.step(0)
    assert info["option_duration"] == 3 and info["option_terminated"]
    np.testing.assert_array_equal(state, [3.0])
    assert [s for s, _ in env.options.termination_calls] == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("option", [0, 2])
def test_inner_termination_passes_through(option):
    env = make_env(terminate_at=3, max_option_steps=10)
    env.reset(seed=0)
    durations, terminated = 0, False
    while not terminated:
        _, _, terminated, truncated, info = env.step(option)
        durations += info["option_duration"]
        assert not truncated
    assert durations == 3


def test_truncation_never_becomes_termination():
    env = make_env(truncate_at=4, max_option_steps=10)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(0)
    assert truncated and not terminated
    assert info["option_duration"] == 4 and reward == pytest.approx(discounted([1, 2, 3, 4]))


def test_monitor_episode_info_is_kept():
    env = OptionEnv(Monitor(CounterEnv(terminate_at=7)), ScriptedOptions({0: 0.0}), gamma=GAMMA, max_option_steps=3)
    env.reset(seed=0)
    infos = []
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(0)
        infos.append(info)
    assert [i["option_duration"] for i in infos] == [3, 3, 1]
    assert "episode" not in infos[0]
    # Monitor sits inside: undiscounted primitive return 1 + ... + 7 and 7 primitive steps
    assert infos[-1]["episode"]["r"] == pytest.approx(28.0) and infos[-1]["episode"]["l"] == 7


def test_default_max_option_steps():
    env = OptionEnv(CounterEnv(), ScriptedOptions({0: 0.0}))
    assert env.max_option_steps == DEFAULT_MAX_OPTION_STEPS == 100
    env.reset(seed=0)
    assert env.step(0)[4]["option_duration"] == 100


def _durations(env: OptionEnv, seed: int, n: int = 40) -> list[int]:
    env.reset(seed=seed)
    return [env.step(2)[4]["option_duration"] for _ in range(n)]


def test_seeding_uses_the_wrappers_own_generator():
    env = make_env()
    a, b, c = _durations(env, 3), _durations(env, 3), _durations(env, 4)
    assert a == b and a != c
    assert env.options.seeds[-1] == 4  # the options' own sampling is seeded too
    assert env.np_random is not env.unwrapped.np_random
    # the termination draws do not touch the inner env's generator
    env.reset(seed=5)
    inner_state = env.unwrapped.np_random.bit_generator.state
    for _ in range(10):
        env.step(2)
    assert env.unwrapped.np_random.bit_generator.state == inner_state
    # and they follow np_random: a generator seeded like reset(seed=5) predicts the durations
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    expected = []
    for _ in range(10):
        k = 1
        while rng.random() >= 0.5 and k < env.max_option_steps:
            k += 1
        expected.append(k)
    assert [env.step(2)[4]["option_duration"] for _ in range(10)] == expected


def test_termination_probability_gives_geometric_durations():
    env = make_env(max_option_steps=1000)
    env.reset(seed=0)
    durations = np.array([env.step(2)[4]["option_duration"] for _ in range(2000)])
    assert durations.min() == 1
    assert durations.mean() == pytest.approx(2.0, abs=0.1)  # geometric with p = 0.5


def test_action_validation():
    env = make_env()
    env.reset(seed=0)
    for valid in (1, np.int64(2), np.array(0), np.array([1])):
        env.step(valid)
    with pytest.raises(TypeError, match="integer option index"):
        env.step(1.5)
    with pytest.raises(TypeError, match="integer option index"):
        env.step(True)
    with pytest.raises(ValueError, match=r"out of range \[0, 3\)"):
        env.step(3)
    with pytest.raises(ValueError, match="out of range"):
        env.step(-1)


def test_step_before_reset_and_bad_arguments():
    with pytest.raises(gym.error.ResetNeeded):
        make_env().step(0)
    with pytest.raises(ValueError, match="max_option_steps"):
        make_env(max_option_steps=0)
    with pytest.raises(TypeError, match="lacks termination_prob"):

        class Incomplete:
            num_options = 2
            observation_space = spaces.Box(-1, 1, (1,))

            def state(self, obs):
                return obs["observation"]

            def act(self, state, option, deterministic=False):
                return np.zeros(1)

        OptionEnv(CounterEnv(), Incomplete())


def test_options_that_do_not_fit_the_env():
    options = ScriptedOptions({0: 0.0})
    options.observation_space = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
    with pytest.raises(ValueError, match=r"do not fit this env.*\(1,\).*\(3,\)"):
        OptionEnv(CounterEnv(), options)


def test_recorded_primitive_transitions():
    # beta = t / 4 at state t: varied values, and a sure termination by t = 4; the episode truncates at t = 6
    env = make_env(betas={0: lambda s: 0.25 * float(s[0])}, max_option_steps=3, record=True, truncate_at=6)
    state, _ = env.reset(seed=0)
    total, truncated = 0, False
    while not truncated:
        new_state, reward, terminated, truncated, info = env.step(0)
        assert not terminated
        tr = info["primitive_transitions"]
        k = info["option_duration"]
        assert tr["states"].shape == (k + 1, 1) and tr["rewards"].shape == (k,) and tr["betas"].shape == (k,)
        np.testing.assert_array_equal(tr["states"][0], state)
        np.testing.assert_array_equal(tr["states"][-1], new_state)
        np.testing.assert_allclose(tr["rewards"], state[0] + 1 + np.arange(k))
        assert reward == pytest.approx(discounted(list(tr["rewards"])))
        # beta at every state reached, also at the last one (a truncated episode still bootstraps)
        np.testing.assert_allclose(tr["betas"], 0.25 * tr["states"][1:, 0])
        np.testing.assert_array_equal(tr["actions"].reshape(-1), np.zeros(k))
        state, total = new_state, total + k
    assert total == 6
    env = make_env()
    env.reset(seed=0)
    assert "primitive_transitions" not in env.step(0)[4]
    env.set_record_transitions(True)
    assert "primitive_transitions" in env.step(0)[4]


def test_env_checkers_pass_on_the_hand_made_env():
    env = make_env(max_option_steps=5)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(make_env(max_option_steps=5), warn=False)


class MazeOptions:
    """Hand-made maze options: state = the observation's non-goal part, option o pushes along one axis."""

    def __init__(self, state_dim: int, action_dim: int, state_fn) -> None:
        self.num_options = 4
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(state_dim,), dtype=np.float32)
        self.action_dim = action_dim
        self.state_fn = state_fn

    def state(self, obs):
        return self.state_fn(obs)

    def act(self, state, option, deterministic=False):
        action = np.zeros(self.action_dim, dtype=np.float32)
        action[option % self.action_dim] = 1.0 if option < 2 else -1.0
        return action

    def termination_prob(self, state, option):
        return 0.2


def point_state(obs):
    return obs["observation"]


def ant_state(obs):
    return np.concatenate([obs["achieved_goal"], obs["observation"]])


@pytest.mark.parametrize(
    ("env_id", "kwargs", "state_dim", "action_dim", "state_fn"),
    [
        ("sb3_mo2/PointMazeTransfer-v0", {}, 4, 2, point_state),
        ("PointMaze_Large-v3", {}, 4, 2, point_state),
        ("sb3_mo2/AntMazeTransfer-v0", {}, 29, 8, ant_state),
        ("AntMaze_Large_Diverse_GR-v5", {"include_cfrc_ext_in_observation": False}, 29, 8, ant_state),
    ],
)
def test_maze_envs_pass_the_checkers(env_id, kwargs, state_dim, action_dim, state_fn, monkeypatch):
    import stable_baselines3.common.env_checker as sb3_checker

    from sb3_mo2.common.registration import make_maze_env

    def build() -> OptionEnv:
        return OptionEnv(make_maze_env(env_id, **kwargs), MazeOptions(state_dim, action_dim, state_fn), max_option_steps=10)

    env = build()
    gym_check_env(env, skip_render_check=True, skip_close_check=True)
    # SB3's checker calls any env whose *unwrapped* env has compute_reward (the gymnasium-robotics mazes do) a
    # GoalEnv and then demands Dict observations, which an option-level wrapper of a maze cannot have (the options
    # never see the goal). Every other SB3 check must pass.
    with pytest.raises(AssertionError, match="Goal conditioned envs"):
        sb3_check_env(build(), warn=False)
    monkeypatch.setattr(sb3_checker, "_is_goal_env", lambda env: False)
    sb3_check_env(build(), warn=False)
    state, _ = env.reset(seed=0)
    assert state.shape == (state_dim,)
    _, _, _, _, info = env.step(0)
    assert 1 <= info["option_duration"] <= 10


def test_options_from_a_saved_file(tmp_path):
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.options.policy import OptionPolicy

    options = OptionPolicy(
        state_dim=4,
        action_dim=2,
        action_low=[-1, -1],
        action_high=[1, 1],
        num_options=3,
        net_arch=(16, 16),
        controller_component_size=4,
        env_id="PointMaze_Large-v3",
    )
    path = tmp_path / "options.pt"
    options.save(path)
    env = OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), str(path), max_option_steps=5)
    assert env.action_space == spaces.Discrete(3) and env.observation_space.shape == (4,)
    gym_check_env(env, skip_render_check=True)  # seeded: OptionPolicy.seed is called; env.spec rebuilds the wrapper
    assert isinstance(env.spec.make(), OptionEnv)
    with pytest.raises(ValueError, match="options"):
        OptionEnv(make_maze_env("sb3_mo2/AntMazeTransfer-v0"), path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), tmp_path / "missing.pt")


class _ProtocolOnly:
    """The same options seen through the protocol without its optional one-call method."""

    def __init__(self, options) -> None:
        self.num_options, self.observation_space = options.num_options, options.observation_space
        self.state, self.act, self.termination_prob = options.state, options.act, options.termination_prob
        self.seed = options.seed  # optional protocol method: reset(seed=...) seeds the action noise


@pytest.mark.parametrize("deterministic", [True, False])
def test_fused_and_plain_execution_agree(deterministic):
    # OptionPolicy's termination_prob_and_act takes OptionEnv's one-call path; both paths must produce the same
    # executions for the same seed (one termination draw per non-final step, an action only when continuing).
    import torch

    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.options.policy import OptionPolicy

    torch.manual_seed(0)
    options = OptionPolicy(
        state_dim=4, action_dim=2, action_low=[-1, -1], action_high=[1, 1], net_arch=(16, 16), env_id="PointMaze_Large-v3"
    )
    runs = []
    for wrapped in (options, _ProtocolOnly(options)):
        inner = make_maze_env("sb3_mo2/PointMazeTransfer-v0")
        env = OptionEnv(inner, wrapped, max_option_steps=20, deterministic_actions=deterministic)
        env.reset(seed=5)
        runs.append([env.step(o % 4) for o in range(12)])
    for fused, plain in zip(*runs, strict=True):
        np.testing.assert_array_equal(fused[0], plain[0])
        assert fused[1] == plain[1] and fused[4]["option_duration"] == plain[4]["option_duration"]
        assert fused[4]["option_terminated"] == plain[4]["option_terminated"]
    assert len({run[4]["option_duration"] for run in runs[0]}) > 1  # the draws did vary the durations


@pytest.mark.parametrize("method", ["mo2", "ho2", "ho2-lim"])
@pytest.mark.parametrize(
    ("prefix", "env_id", "state_dim"),
    [
        ("pointmaze", "sb3_mo2/PointMazeTransfer-v0", 4),
        ("pointmaze", "PointMaze_Large-v3", 4),
        ("antmaze", "sb3_mo2/AntMazeTransfer-v0", 29),
        ("antmaze", "AntMaze_Large_Diverse_GR-v5", 29),
    ],
)
def test_packaged_trained_options_pass_the_checkers(method, prefix, env_id, state_dim, monkeypatch):
    import stable_baselines3.common.env_checker as sb3_checker

    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.options.pretrained import list_pretrained

    name = f"{prefix}_{method}"
    assert name in list_pretrained()
    env = OptionEnv(make_maze_env(env_id), f"pretrained:{name}", max_option_steps=20)
    assert env.options.metadata["method"] == method and env.action_space == spaces.Discrete(4)
    gym_check_env(env, skip_render_check=True)
    monkeypatch.setattr(sb3_checker, "_is_goal_env", lambda env: False)  # see test_maze_envs_pass_the_checkers
    sb3_check_env(OptionEnv(make_maze_env(env_id), f"pretrained:{name}", max_option_steps=20), warn=False)
    state, _ = env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert state.shape == (state_dim,) and 1 <= info["option_duration"] <= 20


def test_unknown_packaged_options_name():
    from sb3_mo2.common.registration import make_maze_env

    with pytest.raises(FileNotFoundError, match="pointmaze_mo2"):  # the message lists what exists
        OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), "pretrained:no-such-options")


def test_inconsistent_one_call_method_is_a_clear_error():
    class Broken(_ProtocolOnly):
        def termination_prob_and_act(self, state, option, deterministic=False, draw=None):
            return 0.0, None  # never terminates, yet gives no action

    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.options.policy import OptionPolicy

    options = OptionPolicy(state_dim=4, action_dim=2, action_low=[-1, -1], action_high=[1, 1], net_arch=(8,))
    env = OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), Broken(options), max_option_steps=5)
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="returned no action"):
        env.step(0)


class HookedOptions(ScriptedOptions):
    """ScriptedOptions with a start hook (records every call) and availability (option 0 only at even states)."""

    def __init__(self, betas) -> None:
        super().__init__(betas)
        self.events: list[tuple[str, float, int]] = []

    def start(self, state, option):
        self.events.append(("start", float(state[0]), option))

    def act(self, state, option, deterministic=False):
        self.events.append(("act", float(state[0]), option))
        return super().act(state, option, deterministic)

    def available(self, state):
        return np.array([int(state[0]) % 2 == 0, True, True])


@pytest.mark.parametrize("record", [False, True])
def test_start_hook_runs_once_per_execution_before_its_first_action(record):
    options = HookedOptions({0: 0.0, 1: 1.0, 2: 0.5})
    env = OptionEnv(CounterEnv(), options, gamma=GAMMA, max_option_steps=3, record_transitions=record)
    env.reset(seed=0)
    for option in (1, 0, 2, 2):
        state_before = float(env.unwrapped.t)
        n_before = len(options.events)
        _, _, _, _, info = env.step(option)
        events = options.events[n_before:]
        assert events[0] == ("start", state_before, option)  # once, at the state where the execution starts
        assert [e[0] for e in events[1:]] == ["act"] * info["option_duration"]
        assert all(e[2] == option for e in events)


@pytest.mark.parametrize("record", [False, True])
def test_availability_is_reported_in_info_and_by_action_masks(record):
    env = OptionEnv(CounterEnv(), HookedOptions({0: 0.0, 1: 1.0, 2: 1.0}), gamma=GAMMA, record_transitions=record)
    assert env.has_availability
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["action_mask"], [True, True, True])  # state 0 is even
    np.testing.assert_array_equal(env.action_masks(), info["action_mask"])
    _, _, _, _, info = env.step(1)  # one step to state 1
    np.testing.assert_array_equal(info["action_mask"], [False, True, True])
    np.testing.assert_array_equal(env.action_masks(), [False, True, True])
    if record:
        masks = info["primitive_transitions"]["action_masks"]
        np.testing.assert_array_equal(masks, [[True, True, True], [False, True, True]])  # at s_t and at s_{t+1}


def test_without_availability_every_option_is_available():
    env = make_env()
    assert not env.has_availability and env.availability_fn is None
    _, info = env.reset(seed=0)
    assert "action_mask" not in info
    np.testing.assert_array_equal(env.action_masks(), [True, True, True])
    _, _, _, _, info = env.step(1)
    assert "action_mask" not in info


def test_bad_availability_is_a_clear_error():
    class NoneAvailable(ScriptedOptions):
        def available(self, state):
            return np.zeros(3, dtype=bool)

    class WrongShape(ScriptedOptions):
        def available(self, state):
            return np.ones(2, dtype=bool)

    env = OptionEnv(CounterEnv(), NoneAvailable({0: 0.0, 1: 1.0, 2: 1.0}))
    with pytest.raises(ValueError, match="no option is available at state"):
        env.reset(seed=0)
    env = OptionEnv(CounterEnv(), WrongShape({0: 0.0, 1: 1.0, 2: 1.0}))
    with pytest.raises(ValueError, match=r"must return 3 booleans, got shape \(2,\)"):
        env.reset(seed=0)
    with pytest.raises(gym.error.ResetNeeded):
        OptionEnv(CounterEnv(), HookedOptions({0: 0.0, 1: 1.0, 2: 1.0})).action_masks()


def test_controller_availability_rule_for_learnt_options():
    from sb3_mo2.options.availability import WithAvailability

    env = OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "pretrained:pointmaze_mo2", availability="controller:0.2")
    assert isinstance(env.options, WithAvailability) and env.has_availability
    state, info = env.reset(seed=0)
    probs = env.options.controller_probs(state)
    expected = probs >= 0.2
    expected[np.argmax(probs)] = True
    np.testing.assert_array_equal(info["action_mask"], expected)
    # everything else is the wrapped options': executions are those of the plain options with the same seed
    plain = OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "pretrained:pointmaze_mo2")
    plain.reset(seed=0)
    for option in (0, 1, 2, 3):
        a, b = env.step(option), plain.step(option)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[4]["option_duration"] == b[4]["option_duration"]
    with pytest.raises(ValueError, match="unknown availability rule 'suport'"):
        OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "pretrained:pointmaze_mo2", availability="suport")
    with pytest.raises(ValueError, match="needs options that walk a heading"):
        OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "pretrained:pointmaze_mo2", availability="support")
    with pytest.raises(TypeError, match="needs options with controller_probs"):
        OptionEnv(CounterEnv(), ScriptedOptions({0: 0.0}), availability="controller")


def test_continuation_availability_rule_masks_options_that_would_stop_at_once():
    # beta per option: 0 (runs on), 0.3, 0.7, 1 (stops at once) -> threshold 0.5 keeps options 0 and 1
    env = OptionEnv(CounterEnv(), ScriptedOptions({0: 0.0, 1: 0.3, 2: 0.7, 3: 1.0}), availability="continuation")
    assert env.has_availability and env.options.availability_rule == "continuation:0.5"
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["action_mask"], [True, True, False, False])
    np.testing.assert_array_equal(env.action_masks(), [True, True, False, False])
    strict = OptionEnv(CounterEnv(), ScriptedOptions({0: 0.6, 1: 0.3, 2: 0.7, 3: 1.0}), availability="continuation:0.2")
    _, info = strict.reset(seed=0)
    np.testing.assert_array_equal(info["action_mask"], [False, True, False, False])  # none below 0.2: the lowest beta
    # learnt options: the mask is beta(s, o) < 0.5 at the state, executions are the plain options'
    learnt = OptionEnv(gym.make("sb3_mo2/PointMazeTransfer-v0"), "pretrained:pointmaze_ho2-lim", availability="continuation")
    state, info = learnt.reset(seed=0)
    betas = np.array([learnt.options.termination_prob(state, o) for o in range(4)])
    np.testing.assert_array_equal(info["action_mask"], (betas < 0.5) | (betas == betas.min()))
    with pytest.raises(ValueError, match=r"needs 0 < max_beta <= 1, got 1\.5"):
        OptionEnv(CounterEnv(), ScriptedOptions({0: 0.0}), availability="continuation:1.5")
    with pytest.raises(ValueError, match="'continuation:x': 'x' is not a probability"):
        OptionEnv(CounterEnv(), ScriptedOptions({0: 0.0}), availability="continuation:x")


@pytest.mark.parametrize("record", [False, True])
def test_decision_cost_is_paid_once_per_execution(record):
    # the same executions with and without the cost: G - c per execution, r_0 - c in the recorded rewards
    cost = 0.25
    plain = make_env(max_option_steps=4, record=record)
    costly = OptionEnv(
        CounterEnv(),
        ScriptedOptions({0: 0.0, 1: 1.0, 2: 0.5}),
        gamma=GAMMA,
        max_option_steps=4,
        record_transitions=record,
        decision_cost=cost,
    )
    plain.reset(seed=3)
    costly.reset(seed=3)
    for option in [0, 1, 2, 2, 0]:
        _, reward, _, _, info = plain.step(option)
        _, costly_reward, _, _, costly_info = costly.step(option)
        assert costly_info["option_duration"] == info["option_duration"]
        assert costly_reward == pytest.approx(reward - cost)
        assert costly_info["decision_cost"] == cost and info["decision_cost"] == 0.0
        if record:
            expected = info["primitive_transitions"]["rewards"].copy()
            expected[0] -= cost
            recorded = costly_info["primitive_transitions"]["rewards"]
            np.testing.assert_allclose(recorded, expected)
            assert costly_reward == pytest.approx(discounted(list(recorded)))  # semi-MDP and MDP see the same cost


def test_decision_cost_leaves_monitor_returns_alone():
    from stable_baselines3.common.monitor import Monitor

    env = OptionEnv(Monitor(CounterEnv(truncate_at=3)), ScriptedOptions({0: 1.0}), gamma=GAMMA, decision_cost=1.0)
    env.reset(seed=0)
    total = 0.0
    for _ in range(3):
        _, reward, _, truncated, info = env.step(0)
        total += reward
    assert truncated and total == pytest.approx(1 + 2 + 3 - 3 * 1.0)
    assert info["episode"]["r"] == pytest.approx(6.0)  # what success and the learning curves are read from


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), True, "0.1"])
def test_bad_decision_cost_is_a_clear_error(bad):
    with pytest.raises((ValueError, TypeError), match="decision_cost"):
        OptionEnv(CounterEnv(), ScriptedOptions({0: 1.0}), decision_cost=bad)
