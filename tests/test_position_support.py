"""The data's position support and the ``"support"`` availability rule: counts against brute force, save / load,
the rule's choices on a known corridor, rule combination, clear errors, and the trainer saving the grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import TINY_TRAINER

from sb3_mo2.ant.collect import collect_antmaze_dataset
from sb3_mo2.ant.walker import AntWalker
from sb3_mo2.offline.trainer import MO2
from sb3_mo2.options.availability import with_availability, with_unavailable_termination
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.support import PositionSupport, heading_support, option_headings

D, A, M = 29, 8, 4
ANT_DATASET_ID = "sb3_mo2_test/ant-support-v0"


def heading_policy(support: PositionSupport | None = None) -> OptionPolicy:
    torch.manual_seed(0)
    policy = OptionPolicy(
        D,
        A,
        [-1.0] * A,
        [1.0] * A,
        num_options=M,
        net_arch=(16,),
        controller_component_size=8,
        state_layout="ant",
        low_level_torso="heading_frame",
        low_level_std="fixed",
    )
    policy.position_support = support
    return policy


def corridor_support() -> PositionSupport:
    """Positions filling the strip 0 <= x <= 10, -0.5 <= y <= 0.5 (a corridor along x), 0.25 cells."""
    xs, ys = np.meshgrid(np.linspace(0.01, 9.99, 200), np.linspace(-0.49, 0.49, 20))
    return PositionSupport.from_positions(np.stack([xs.ravel(), ys.ravel()], axis=1), resolution=0.25)


def state_at(x: float, y: float) -> np.ndarray:
    state = np.zeros(D, dtype=np.float32)
    state[:2] = x, y
    state[3] = 1.0  # upright unit quaternion
    return state


def test_counts_match_a_brute_force_count():
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(500, 2)) * [3.0, 1.0] + [5.0, -2.0]
    support = PositionSupport.from_positions(xy, resolution=0.5)
    assert support.counts.sum() == len(xy)
    origin = np.asarray(support.origin)
    for i, j in [(5, 3), (10, 4), (0, 0), *map(tuple, np.floor((xy[:20] - origin) / 0.5).astype(int))]:
        low = origin + 0.5 * np.array([i, j])
        inside = ((xy >= low) & (xy < low + 0.5)).all(axis=1).sum()
        assert support.counts[i, j] == inside
    # count_at agrees with the grid at every data point, is vectorised, and is 0 off the grid
    index = np.floor((xy - origin) / 0.5).astype(int)
    np.testing.assert_array_equal(support.count_at(xy), support.counts[index[:, 0], index[:, 1]])
    assert support.count_at(np.array([[1e6, 0.0], [-1e6, -1e6]])).tolist() == [0, 0]
    # the default resolution puts DEFAULT_SUPPORT_BINS cells along the longer side
    auto = PositionSupport.from_positions(xy)
    assert math.isclose(auto.resolution, float(np.ptp(xy, axis=0).max()) / 160)


def test_support_round_trips_through_the_options_file(tmp_path):
    support = corridor_support()
    policy = heading_policy(support)
    path = tmp_path / "options.pt"
    policy.save(path)
    loaded = OptionPolicy.load(path)
    assert loaded.position_support is not None
    np.testing.assert_array_equal(loaded.position_support.counts, support.counts)
    assert loaded.position_support.origin == support.origin and loaded.position_support.resolution == support.resolution
    # a file without one loads with none
    heading_policy(None).save(tmp_path / "plain.pt")
    assert OptionPolicy.load(tmp_path / "plain.pt").position_support is None


def test_support_rule_allows_only_headings_that_stay_in_the_corridor():
    policy = heading_policy(corridor_support())
    np.testing.assert_allclose(option_headings(policy), [0, math.pi / 2, math.pi, 3 * math.pi / 2])
    available = heading_support(policy, lookahead=1.0)
    # E, N, W, S: in the middle of the corridor only east and west stay inside it
    assert available(state_at(5.0, 0.0)).tolist() == [True, False, True, False]
    # at the east end, only west
    assert available(state_at(9.5, 0.0)).tolist() == [False, False, True, False]
    # off the data everywhere: the option whose look-ahead cell the data visited most (north, back into the corridor)
    assert available(state_at(5.0, -1.2)).tolist() == [False, True, False, False]
    far = available(state_at(100.0, 100.0))
    assert far.sum() == 1


def test_support_rule_terminates_an_execution_before_the_corridor_ends():
    options = with_unavailable_termination(with_availability(heading_policy(corridor_support()), "support:1.0"))
    own_beta = heading_policy().termination_prob
    # heading east in the corridor's middle, the option's own beta decides; 0.5 from the end, it stops
    assert options.termination_prob(state_at(7.0, 0.0), 0) == pytest.approx(float(own_beta(state_at(7.0, 0.0), 0)))
    assert options.termination_prob(state_at(9.5, 0.0), 0) == 1.0
    assert options.termination_prob(state_at(9.5, 0.0), 2) == pytest.approx(float(own_beta(state_at(9.5, 0.0), 2)))


def test_rules_combine_with_plus():
    policy = heading_policy(corridor_support())
    combined = with_availability(policy, "support:1.0+controller:0.2")
    assert combined.availability_rule == "support:1:0.05+controller:0.2"
    for state in (state_at(5.0, 0.0), state_at(9.5, 0.0)):
        support_only = with_availability(policy, "support:1.0").available(state)
        both = support_only & with_availability(policy, "controller:0.2").available(state)
        assert both.any() and combined.available(state).tolist() == both.tolist()
    # an empty intersection falls back on the first rule's choice
    strict = with_availability(policy, "support:1.0+controller:1.0")  # the controller rule: its argmax only
    for state in (state_at(5.0, 0.0), state_at(5.0, 0.2), state_at(2.0, 0.1)):
        best = int(np.argmax(policy.controller_probs(state)))
        expected = np.eye(M, dtype=bool)[best] if best in (0, 2) else np.array([True, False, True, False])
        assert strict.available(state).tolist() == expected.tolist()


@pytest.mark.parametrize(
    ("policy_kwargs", "rule", "message"),
    [
        ({"torso": "separate"}, "support", "needs options that walk a heading"),
        ({"support": None}, "support", "lacks"),
        ({}, "support:0", "look-ahead > 0"),
        ({}, "support:1:-1", "min_share >= 0"),
        ({}, "support:a", "expected support:<lookahead>"),
        ({}, "support:1:2:3", "expected support:<lookahead>"),
        ({}, "suport", "unknown availability rule"),
    ],
)
def test_bad_support_rules_are_one_line_errors(policy_kwargs, rule, message):
    if policy_kwargs.get("torso") == "separate":
        policy = OptionPolicy(D, A, [-1.0] * A, [1.0] * A, num_options=M, net_arch=(8,), state_layout="ant")
    else:
        policy = heading_policy(policy_kwargs.get("support", corridor_support()))
    with pytest.raises(ValueError, match=message) as info:
        with_availability(policy, rule)
    assert "\n" not in str(info.value)


def test_bad_positions_are_refused():
    with pytest.raises(ValueError, match="shape"):
        PositionSupport.from_positions(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        PositionSupport.from_positions(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="do not move"):
        PositionSupport.from_positions(np.ones((5, 2)))


@pytest.fixture(scope="module")
def ant_dataset_id(minari_root: str) -> str:
    collect_antmaze_dataset(
        ANT_DATASET_ID, n_steps=1200, seed=3, noise=0.1, max_episode_steps=300, walker=AntWalker.load(), progress_bar=False
    )
    return ANT_DATASET_ID


def test_trainer_saves_the_training_split_support_with_heading_frame_options(ant_dataset_id, tmp_path):
    settings = dict(TINY_TRAINER, seq_len=20, observation="ant")
    trainer = MO2(ant_dataset_id, **settings, low_level_torso="heading_frame", low_level_std="fixed")
    support = trainer.options.position_support
    assert support is not None
    train_xy = trainer.dataset.train_state_sample(trainer.dataset.total_steps)[:, :2].double().numpy()
    assert support.counts.sum() == len(train_xy) < trainer.dataset.total_steps  # the training split only
    assert (support.count_at(train_xy) > 0).all()
    trainer.learn(2)
    path = trainer.save_options(tmp_path / "options.pt")
    np.testing.assert_array_equal(OptionPolicy.load(path).position_support.counts, support.counts)
    # the paper's pi^L gets none (its options walk no declared heading)
    assert MO2(ant_dataset_id, **settings).options.position_support is None
