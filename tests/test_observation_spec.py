"""Observation specs: option states from any observation space, the two maze presets exactly as before, one-line errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_mo2.data.observation_spec import ObservationSpec, observation_presets

BOX = gym.spaces.Box(-np.inf, np.inf, (105,), np.float64)
MAZE = gym.spaces.Dict(
    {
        "achieved_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
        "desired_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
        "observation": BOX,
    }
)


def test_a_box_is_taken_as_it_is_and_other_spaces_are_flattened():
    rng = np.random.default_rng(0)
    flat = ObservationSpec.resolve(None, gym.spaces.Box(-1, 1, (8,)))
    obs = rng.standard_normal(8).astype(np.float32)
    np.testing.assert_array_equal(flat(obs), obs)
    image = ObservationSpec.resolve(None, gym.spaces.Box(0, 1, (3, 4, 2)))
    batch = rng.random((5, 3, 4, 2))
    assert image.dim == 24 and image(batch).shape == (5, 24)
    np.testing.assert_allclose(image(batch[2]), batch[2].reshape(-1))  # one observation = one row of the batch
    discrete = ObservationSpec.resolve(None, gym.spaces.Discrete(4, start=-1))
    np.testing.assert_array_equal(discrete(np.array([-1, 2])), np.eye(4, dtype=np.float32)[[0, 3]])
    multi = ObservationSpec.resolve(None, gym.spaces.MultiDiscrete([2, 3]))
    np.testing.assert_array_equal(multi(np.array([1, 2])), [0, 1, 0, 0, 1])
    bits = ObservationSpec.resolve(None, gym.spaces.MultiBinary(3))
    assert bits(np.array([1, 0, 1], dtype=np.int8)).dtype == np.float32


def test_a_dict_takes_every_key_but_the_goal_keys_unless_keys_are_named():
    spec = ObservationSpec.resolve(None, MAZE)
    assert spec.keys == ("achieved_goal", "observation") and spec.dim == 107
    obs = MAZE.sample()
    np.testing.assert_allclose(spec(obs), np.concatenate([obs["achieved_goal"], obs["observation"]]).astype(np.float32))
    named = ObservationSpec.resolve(["observation[0:4]", "achieved_goal"], MAZE)
    np.testing.assert_allclose(named(obs), np.concatenate([obs["observation"][:4], obs["achieved_goal"]]).astype(np.float32))
    minigrid_like = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (2, 2), np.uint8), "mission": gym.spaces.Text(10)})
    assert ObservationSpec.resolve(None, minigrid_like).keys == ("image",)  # Text entries cannot be a state


def test_the_maze_presets_give_the_states_of_before_and_the_ant_fits_antmaze_v5():
    assert {"point", "ant"} <= set(observation_presets())
    obs = MAZE.sample()
    np.testing.assert_array_equal(
        ObservationSpec.preset("ant")(obs), np.concatenate([obs["achieved_goal"], obs["observation"][:27]]).astype(np.float32)
    )
    v4 = {**obs, "observation": obs["observation"][:27]}  # the D4RL / v4 layout: 27 proprioceptive dims
    np.testing.assert_array_equal(ObservationSpec.preset("ant")(v4), ObservationSpec.preset("ant")(obs))
    point = {**obs, "observation": obs["observation"][:4]}
    np.testing.assert_array_equal(ObservationSpec.preset("point")(point), point["observation"].astype(np.float32))
    assert ObservationSpec.preset("point").position_dims == (0, 1) == ObservationSpec.preset("ant").position_dims


@pytest.mark.parametrize(
    ("value", "space", "message"),
    [
        (["nope"], MAZE, "unknown key 'nope'; the observation's keys: achieved_goal, desired_goal, observation"),
        (["desired_goal"], MAZE, "'desired_goal' is a goal key, which options never see"),
        (["observation[0:200]"], MAZE, "has 105 dims, the slice \\[0:200\\] goes beyond them"),
        (["observation[5:2]"], MAZE, "the slice of 'observation\\[5:2\\]' is empty"),
        ("point", MAZE, "key 'observation' has 105 dims, the observation spec expects 4; name a slice"),
        ("maze3d", MAZE, "unknown observation preset 'maze3d'"),
        (None, gym.spaces.Tuple([gym.spaces.Discrete(2)]), "Tuple.* cannot be an option state"),
        (["observation"], gym.spaces.Box(-1, 1, (3,)), "name Dict keys, but the observation space is Box"),
        ({"keys": ["observation"], "position_dims": [0, 200]}, MAZE, "position_dims must be two dims of the 105-dim state"),
    ],
)
def test_bad_specs_are_refused_in_one_line(value, space, message):
    with pytest.raises(ValueError, match=message) as info:
        ObservationSpec.resolve(value, space)
    assert "\n" not in str(info.value)


def test_a_spec_checks_the_spaces_it_is_applied_to_and_round_trips_through_its_dict():
    spec = ObservationSpec.resolve({"keys": ["achieved_goal", "observation"], "position_dims": [0, 1]}, MAZE)
    assert ObservationSpec.from_dict(spec.to_dict()) == spec
    spec.check_space(MAZE)
    smaller = gym.spaces.Dict({**MAZE.spaces, "observation": gym.spaces.Box(-np.inf, np.inf, (27,))})
    with pytest.raises(ValueError, match="key 'observation' has 27 dims, the observation spec expects 105"):
        spec.check_space(smaller)
    with pytest.raises(ValueError, match="has no key 'achieved_goal'"):
        spec.check_space(gym.spaces.Dict({"observation": BOX}))
    with pytest.raises(ValueError, match=r"is Box.*made of Dict keys"):
        spec.check_space(BOX)
    discrete = ObservationSpec.resolve(None, gym.spaces.Discrete(5))
    with pytest.raises(ValueError, match="Discrete\\(6, start=0\\), the observation spec expects Discrete\\(5"):
        discrete.check_space(gym.spaces.Discrete(6))
    with pytest.raises(ValueError, match="Discrete\\(5\\) value out of range"):
        discrete(np.array([5]))


def test_the_packaged_options_files_keep_their_format_and_state():
    import torch

    from sb3_mo2.options.policy import OptionPolicy, load_torch_file
    from sb3_mo2.options.pretrained import list_pretrained, resolve_options_path

    for name in list_pretrained():
        path = resolve_options_path(f"pretrained:{name}")
        stored = load_torch_file(path)
        options = OptionPolicy.load(path)
        rewritten = options.to_payload()
        assert rewritten["config"] == stored["config"], name  # a file written again is the file it was
        assert rewritten["format_version"] == stored["format_version"] <= 3, name
        assert options.observation_spec.name == stored["config"]["state_layout"], name
        for key, value in stored["state_dict"].items():
            torch.testing.assert_close(rewritten["state_dict"][key], value, rtol=0, atol=0)
