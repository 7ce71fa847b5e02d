"""Four rooms: the fixed layout and its doorways, the envs, shortest-path data, and the doorway lifts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_mo2  # noqa: F401 (registers the envs)
from sb3_mo2.fourrooms.collect import ShortestPathPlanner
from sb3_mo2.fourrooms.layout import DOORWAYS, FourRoomsGeometry, room_of


def test_the_layout_has_four_rooms_joined_by_one_cell_doorways():
    g = FourRoomsGeometry()
    assert len(g.free_cells) == 104
    assert [room_of(d) for d in DOORWAYS] == [-1, -1, -1, -1]
    rooms = {room_of(c) for c in g.free_cells} - {-1}
    assert rooms == {0, 1, 2, 3}
    # every shortest path between cells of two different rooms crosses a doorway: removing the doorways disconnects them
    blocked = FourRoomsGeometry(layout=_without_doorways(), doorways=[(1, 1)])
    a, b = (1, 1), (11, 11)
    assert g.cell_distance(a, b) == 20
    with pytest.raises(KeyError):
        blocked.cell_distance((6, 3), b)  # a doorway is no cell of the blocked map
    assert blocked._distances[blocked._index[a], blocked._index[b]] == -1  # no path at all without them
    # the doorway zone: the 4 doorways and their 8 room neighbours
    assert g.doorway_zone.sum() == 12 and bool(g.in_bottleneck(np.array([6.0, 3.0]))) and not g.in_bottleneck([3.0, 3.0])


def _without_doorways():
    from sb3_mo2.fourrooms.layout import FOUR_ROOMS

    rows = [list(r) for r in FOUR_ROOMS]
    for x, y in DOORWAYS:
        rows[y][x] = "#"
    return ["".join(r) for r in rows]


def test_the_envs_are_registered_with_three_actions_and_an_option_state_without_the_goal():
    from sb3_mo2.data.observation_spec import ObservationSpec

    env = gym.make("sb3_mo2/FourRoomsTransfer-v0")
    obs, _ = env.reset(seed=0)
    assert env.action_space == gym.spaces.Discrete(3)
    assert obs["position"].tolist() == [1.0, 1.0] and obs["direction"] == 0 and obs["desired_goal"].tolist() == [11, 11]
    spec = ObservationSpec.resolve("fourrooms", env.observation_space)
    np.testing.assert_array_equal(spec(obs), [1, 1, 1, 0, 0, 0])  # x, y, the direction one-hot; no goal
    assert env.unwrapped.grid.get(6, 3) is None and env.unwrapped.grid.get(6, 2).type == "wall"  # minigrid's grid
    assert env.spec.max_episode_steps is None and env.unwrapped.max_steps == 200
    # the planner's path reaches the goal with reward 1 and terminates there
    planner = ShortestPathPlanner()
    steps, reward, terminated = 0, 0.0, False
    while not terminated:
        core = env.unwrapped
        action = planner.best_actions(*core.agent_pos, core.agent_dir, core.goal_pos)[0]
        obs, reward, terminated, _, info = env.step(action)
        steps += 1
    assert reward == 1.0 and info["is_success"] and steps == planner.distances((11, 11))[1, 1, 0]
    random_env = gym.make("sb3_mo2/FourRooms-v0")
    starts = {tuple(random_env.reset(seed=s)[0]["position"]) for s in range(20)}
    assert len(starts) > 10  # random starts (and goals) for the data


def test_the_planner_is_shortest_in_primitive_actions():
    planner = ShortestPathPlanner()
    g = planner.geometry
    table = planner.distances((11, 11))
    rng = np.random.default_rng(0)
    for _ in range(30):
        x, y = g.free_cells[int(rng.integers(len(g.free_cells)))]
        d = int(rng.integers(4))
        # brute force: breadth-first over action sequences from (x, y, d)
        frontier, seen, depth = {(x, y, d)}, {(x, y, d)}, 0
        while not any((s[0], s[1]) == (11, 11) for s in frontier):
            frontier = {planner.next_state(*s, a) for s in frontier for a in range(3)} - seen
            seen |= frontier
            depth += 1
        assert table[y, x, d] == depth
        assert all(
            table[planner._index(planner.next_state(x, y, d, a))] == depth - 1
            for a in planner.best_actions(x, y, d, (11, 11))
            if depth
        )


def test_the_collector_writes_goal_after_goal_shortest_paths(minari_root):
    from sb3_mo2.data.sequences import SequenceDataset
    from sb3_mo2.fourrooms.collect import collect_fourrooms_dataset

    data = collect_fourrooms_dataset("sb3_mo2_test/fourrooms-tiny-v0", n_steps=3000, seed=0, noise=0.0, progress_bar=False)
    assert data.total_steps == 3000 and data.total_episodes == 3
    assert "goals reached" in data.storage.metadata["description"] and data.action_space == gym.spaces.Discrete(3)
    seq = SequenceDataset("sb3_mo2_test/fourrooms-tiny-v0", seq_len=50, observation="fourrooms")
    assert seq.state_dim == 6 and seq.discrete_actions and seq.observation_spec.position_dims == (0, 1)
    episode = next(iter(data.iterate_episodes()))
    assert episode.rewards.sum() >= 10  # trips chained within one episode
    again = collect_fourrooms_dataset("sb3_mo2_test/fourrooms-tiny2-v0", n_steps=3000, seed=0, noise=0.0, progress_bar=False)
    np.testing.assert_array_equal(next(iter(again.iterate_episodes())).actions, episode.actions)  # seeded


def test_the_execution_lift_counts_where_options_end(minari_root):
    from sb3_mo2.envs.exploration import execution_bottleneck_lift

    env = gym.make("sb3_mo2/FourRooms-v0", continuing_task=True, max_steps=60)
    doorway_options = _DoorwayOptions()
    result = execution_bottleneck_lift(doorway_options, env, n_episodes=3, seed=0)
    # these options end exactly when they step into the doorway zone: every end lies there
    assert result["doorway_end_share"] == 1.0 and result["doorway_lift_execution"] > 1.0
    assert result["primitive_steps"] == 180 and 0 < result["doorway_step_share"] < 1


class _DoorwayOptions:
    """Two options (forward, turn right) that terminate where the agent enters the doorway zone."""

    num_options = 2
    observation_space = gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)

    def __init__(self):
        from sb3_mo2.data.observation_spec import ObservationSpec

        self.observation_spec = ObservationSpec.preset("fourrooms")
        self.zone = FourRoomsGeometry()

    def state(self, obs):
        return self.observation_spec(obs)

    def act(self, state, option, deterministic=False):
        return 2 if option == 0 else 1

    def termination_prob(self, state, option):
        return float(self.zone.in_bottleneck(state[:2]))


def test_doorway_metrics_heat_maps_and_executions_of_trained_options(minari_root):
    from sb3_mo2.experiments.fourrooms import doorway_metrics, option_executions, switch_map
    from sb3_mo2.fourrooms.collect import collect_fourrooms_dataset
    from sb3_mo2.offline.trainer import HO2

    collect_fourrooms_dataset("sb3_mo2_test/fourrooms-small-v0", n_steps=4000, seed=1, progress_bar=False)
    trainer = HO2(
        "sb3_mo2_test/fourrooms-small-v0",
        observation="fourrooms",
        seq_len=20,
        batch_size=8,
        net_arch=(16,),
        controller_component_size=4,
        eval_interval=None,
        verbose=0,
    )
    trainer.learn(3)
    assert trainer.options.discrete_actions and trainer.options.observation_spec.name == "fourrooms"
    metrics = doorway_metrics(trainer.options, trainer.dataset, n_val_batches=1, n_execution_episodes=1)
    assert {"doorway_lift", "doorway_lift_execution", "switch_rate", "bc", "exploration_depth"} <= set(metrics)
    assert "junction_lift" not in metrics  # the grid names its bottlenecks
    maps = switch_map(trainer.options, trainer.dataset, n_batches=1)
    assert maps["visits"].sum() == 64 * 19 and np.isnan(maps["rate"][0, 0])  # a wall cell is never visited
    assert maps["switches"].sum() == pytest.approx(
        float(trainer.options.posterior(*trainer.dataset.validation_batches(64, 1)[0][:2])[0].init_prob[:, 1:].sum()), rel=1e-5
    )
    (episode,) = option_executions(trainer.options, n_episodes=1, max_steps=30)
    assert len(episode["xy"]) == len(episode["option"]) + 1 <= 31 and set(episode["option"]) <= {0, 1, 2, 3}
