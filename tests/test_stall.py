"""Stall termination (sb3_mo2.options.stall): executions that stop moving end; moving ones are untouched."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.envs.option_env import OptionEnv
from sb3_mo2.options.stall import WithStallTermination, with_stall_termination


class ConstantOptions:
    """Option 0 pushes with zero force (stands still), option 1 pushes east at full force; beta is always 0."""

    num_options = 2
    observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)

    def __init__(self) -> None:
        self.starts: list[int] = []

    def state(self, obs):
        return np.concatenate([obs["achieved_goal"], obs["observation"][2:4]]).astype(np.float32)

    def act(self, state, option, deterministic=False):
        return np.array([0.0, 0.0] if option == 0 else [1.0, 0.0], dtype=np.float32)

    def termination_prob(self, state, option):
        return 0.0

    def start(self, state, option):
        self.starts.append(option)


def make(stall, record=False):
    return OptionEnv(
        make_maze_env("PointMaze_Open-v3", continuing_task=True),
        ConstantOptions(),
        max_option_steps=100,
        stall_termination=stall,
        record_transitions=record,
    )


@pytest.mark.parametrize("record", [False, True])
def test_a_standing_option_terminates_after_the_window(record):
    env = make((10, 0.05), record)
    env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    # the first state has no history 10 steps back: the rule can fire at the 10th state reached, not before
    assert info["option_duration"] == 10 and info["option_terminated"]
    assert env.options.stall_terminations == 1
    assert env.options.options.starts == [0]  # start() is forwarded to the wrapped options


def test_without_stall_termination_the_option_runs_to_the_cap():
    env = make(None)
    env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert info["option_duration"] == 100 and not info["option_terminated"]


def test_a_moving_option_is_not_cut_until_it_reaches_a_wall():
    env = make((10, 0.05))
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)
    # it accelerates east across the open maze, then rests against the east wall and stalls there
    assert 10 < info["option_duration"] < 100 and info["option_terminated"]
    state = env.action_masks()  # the wrapper keeps OptionEnv's mask interface (all available here)
    assert state.all()


def test_history_restarts_at_every_execution():
    env = make((10, 0.05))
    env.reset(seed=0)
    durations = [env.step(0)[4]["option_duration"] for _ in range(3)]
    assert durations == [10, 10, 10]


def test_bad_stall_settings_are_clear_errors():
    with pytest.raises(ValueError, match="window"):
        WithStallTermination(ConstantOptions(), window=0)
    with pytest.raises(ValueError, match="min_distance"):
        WithStallTermination(ConstantOptions(), window=5, min_distance=-1.0)
    with pytest.raises(ValueError, match="window, min_distance"):
        with_stall_termination(ConstantOptions(), (5,))
    options = ConstantOptions()
    assert with_stall_termination(options, None) is options


def test_parse_stall_termination_flag():
    from sb3_mo2.options.stall import parse_stall_termination

    assert parse_stall_termination("50,0.05") == (50, 0.05)
    with pytest.raises(ValueError, match=r"must be WINDOW,DISTANCE \(e\.g\. 50,0\.05\), got '50'"):
        parse_stall_termination("50")
