"""FlipTermination: AntMaze episodes end, with V = 0 semantics, at the first flipped observation, and only then."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_mo2
from sb3_mo2.ant.flip_termination import FlipTermination
from sb3_mo2.ant.frames import is_flipped
from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.envs.option_env import OptionEnv

ANT_ID = "sb3_mo2/AntMazeTransfer-v0"


def _turn_over(env) -> None:
    """Put the ant upside down where it stands (rolled 180 degrees about x, torso clear of the floor)."""
    ant = env.unwrapped.ant_env
    qpos, qvel = ant.data.qpos.copy(), ant.data.qvel.copy()
    qpos[2] = 0.5
    qpos[3:7] = [0.0, 1.0, 0.0, 0.0]
    ant.set_state(qpos, np.zeros_like(qvel))


def test_upright_steps_do_not_terminate_and_match_the_plain_env() -> None:
    plain, wrapped = make_maze_env(ANT_ID), FlipTermination(make_maze_env(ANT_ID))
    plain.reset(seed=3)
    wrapped.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = rng.uniform(-0.3, 0.3, size=8)
        a, ra, ta, tra, _ = plain.step(action)
        b, rb, tb, trb, info = wrapped.step(action)
        assert np.array_equal(a["observation"], b["observation"]) and ra == rb and (ta, tra) == (tb, trb)
        assert not tb and "flipped" not in info
    assert wrapped.flips == 0


def test_a_flipped_ant_terminates_the_episode_with_zero_reward() -> None:
    env = FlipTermination(make_maze_env(ANT_ID))
    env.reset(seed=0)
    _turn_over(env)
    obs, reward, terminated, truncated, info = env.step(np.zeros(8))
    assert is_flipped(obs["observation"])
    assert terminated and not truncated and info["flipped"] and reward == 0.0
    assert env.flips == 1
    # the plain env keeps the flipped ant's episode running
    plain = make_maze_env(ANT_ID)
    plain.reset(seed=0)
    _turn_over(plain)
    _, _, terminated, truncated, _ = plain.step(np.zeros(8))
    assert not terminated and not truncated


def test_option_env_ends_the_execution_and_the_episode_at_a_flip() -> None:
    """Inside OptionEnv a flip mid-execution ends both, reported as terminated (no bootstrapping from it)."""
    env = OptionEnv(FlipTermination(make_maze_env(ANT_ID)), "scripted:corridor", max_option_steps=50)
    _, info = env.reset(seed=0)
    _turn_over(env.env)
    option = int(np.flatnonzero(info["action_mask"])[0])
    _, reward, terminated, truncated, step_info = env.step(option)
    assert terminated and not truncated and reward == 0.0
    assert step_info["option_duration"] == 1


def test_point_mazes_are_refused_with_a_clear_error() -> None:
    assert sb3_mo2.FlipTermination is FlipTermination
    with pytest.raises(ValueError, match="27-dim ant proprioception"):
        FlipTermination(make_maze_env("sb3_mo2/PointMazeTransfer-v0"))


class _TurnOverAt(gym.Wrapper):
    """Turns the ant over just before its ``at``-th step of every episode."""

    def __init__(self, env: gym.Env, at: int) -> None:
        super().__init__(env)
        self.at, self._t = at, 0

    def reset(self, **kwargs):
        self._t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        self._t += 1
        if self._t == self.at:
            _turn_over(self.env)
        return self.env.step(action)


class _StandStill:
    """Two ant options that apply zero torque for one step each (beta = 1)."""

    num_options = 2
    observation_space = gym.spaces.Box(-np.inf, np.inf, (29,), np.float64)

    def state(self, obs):
        return np.concatenate([obs["achieved_goal"], obs["observation"]])

    def act(self, state, option, deterministic=False):
        return np.zeros(8)

    def termination_prob(self, state, option):
        return 1.0


def test_random_controller_depth_reports_how_often_and_when_the_ant_flips() -> None:
    from sb3_mo2.envs.exploration import random_controller_depth

    env = OptionEnv(_TurnOverAt(make_maze_env(ANT_ID, max_episode_steps=60), at=30), _StandStill())
    result = random_controller_depth(env, n_episodes=2, seed=0)
    assert result["flip_fraction"] == 1.0 and result["flip_steps_median"] == 30.0
    upright = random_controller_depth(OptionEnv(make_maze_env(ANT_ID, max_episode_steps=30), _StandStill()), n_episodes=1)
    assert upright["flip_fraction"] == 0.0 and np.isnan(upright["flip_steps_median"])
    point = random_controller_depth(OptionEnv(make_maze_env("sb3_mo2/PointMazeTransfer-v0"), "scripted:corridor"), 1)
    assert "flip_fraction" not in point


def test_ant_option_flips_script_runs_every_option_in_both_places(tmp_path) -> None:
    import json

    import sb3_mo2.experiments.ant_flips as script
    from sb3_mo2.options.pretrained import resolve_options_path

    out = tmp_path / "flips.json"
    rows = script.main(["--options", "pretrained:antmaze_mo2", "--episodes", "1", "--steps", "15", "--json", str(out)])
    assert [(r["option"], r["where"]) for r in rows] == [(o, w) for o in range(4) for w in ("maze", "open floor")]
    assert all(0 <= r["recovered"] <= r["flipped"] <= 1 and r["distance_median"] >= 0 for r in rows)
    assert json.loads(out.read_text())["rows"] == json.loads(json.dumps(rows))
    again = script.run_alone(sb3_mo2.OptionPolicy.load(resolve_options_path("pretrained:antmaze_mo2")), 0, "open floor", 1, 15)
    assert again["distance_median"] == rows[1]["distance_median"]  # seeded: the same numbers on a rerun
