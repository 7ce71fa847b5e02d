"""The ant walker: its training task, resumable training, exported weights, and the AntMaze waypoint controller."""

from __future__ import annotations

import fcntl
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from sb3_mo2.ant.controller import AntWaypointController
from sb3_mo2.ant.frames import heading_frame_observation, rotate_xy, yaw_from_quat
from sb3_mo2.ant.train_walker import export_weights, latest_checkpoint, rng_state, set_rng_state, train
from sb3_mo2.ant.walker import AntWalker
from sb3_mo2.ant.walker_env import AntDirectionEnv
from sb3_mo2.common.registration import make_maze_env
from sb3_mo2.data.maze import MazeGraph

ANT_MAZE_ID = "AntMaze_Large_Diverse_GR-v5"


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


@pytest.fixture(scope="module")
def ant_maze():
    env = make_maze_env(ANT_MAZE_ID, continuing_task=False)  # the 27-dim proprioception (make_maze_env's default)
    yield env
    env.close()


# ------------------------------------------------------------------------------------------------- the task
def test_reward_is_velocity_along_commanded_direction() -> None:
    env = AntDirectionEnv(healthy_reward=0.0, ctrl_cost_weight=0.0, direction_resample_steps=7)
    obs, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    xy = info["xy"]
    directions = [info["direction"]]
    for _ in range(30):
        commanded = env.direction
        obs, reward, terminated, _, info = env.step(rng.uniform(-1, 1, size=8))
        new_xy = env.ant.data.qpos[:2].copy()
        finite_difference = (new_xy - xy) / 0.05  # AntMaze's ant: frame_skip 5 x timestep 0.01
        assert reward == pytest.approx(float(finite_difference @ commanded), abs=1e-9)
        assert np.allclose(info["direction"], commanded)
        xy = new_xy
        directions.append(env.direction)
        # the observation's last two dims are the (next) command, in the ant's heading frame
        yaw = yaw_from_quat(env.ant.data.qpos[3:7])
        assert np.allclose(rotate_xy(obs[-2:].astype(np.float64), yaw), env.direction, atol=1e-5)
        if terminated:
            break
    changes = [t for t in range(1, len(directions)) if not np.allclose(directions[t], directions[t - 1])]
    assert changes[:3] == [7, 14, 21]

    shaped = AntDirectionEnv(healthy_reward=1.0, ctrl_cost_weight=0.5)
    shaped.reset(seed=0)
    action = np.full(8, 0.3)
    _, reward, _, _, info = shaped.step(action)
    assert reward == pytest.approx(info["velocity_along_direction"] + 1.0 - 0.5 * 8 * 0.09, abs=1e-9)


def test_fall_terminates_when_flipped() -> None:
    env = AntDirectionEnv()
    env.reset(seed=0)
    qpos, qvel = env.ant.data.qpos.copy(), env.ant.data.qvel.copy()
    qpos[2] = 0.5
    qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # rolled 180 degrees about x: upside down, torso still above z = 0.2
    env.ant.set_state(qpos, qvel)
    _, reward, terminated, truncated, info = env.step(np.zeros(8))
    assert terminated and info["fell"] and not truncated
    assert reward == pytest.approx(info["velocity_along_direction"])  # no healthy reward once fallen


def test_walker_env_uses_the_antmaze_ant(ant_maze) -> None:
    """Same MuJoCo ant, same frame skip, same observation layout and the same dynamics away from the walls."""
    walker_env = AntDirectionEnv(reset_noise_scale=0.0)
    walker_env.reset(seed=0)
    maze_ant = ant_maze.unwrapped.ant_env
    a, b = walker_env.ant, maze_ant
    assert a.frame_skip == b.frame_skip == 5 and a.dt == pytest.approx(b.dt)
    assert a.model.opt.timestep == b.model.opt.timestep and a.model.opt.integrator == b.model.opt.integrator
    assert (a.model.nq, a.model.nv, a.model.nu) == (b.model.nq, b.model.nv, b.model.nu) == (15, 14, 8)
    for field in (
        "body_mass",
        "body_inertia",
        "dof_damping",
        "dof_armature",
        "jnt_range",
        "actuator_gear",
        "actuator_ctrlrange",
    ):
        assert np.array_equal(getattr(a.model, field), getattr(b.model, field)), field
    assert np.array_equal(a.action_space.low, b.action_space.low) and np.array_equal(a.action_space.high, b.action_space.high)

    obs, _ = ant_maze.reset(seed=1)
    walker_env.ant.set_state(maze_ant.data.qpos.copy(), maze_ant.data.qvel.copy())
    assert np.array_equal(walker_env.proprio(), obs["observation"])
    assert np.array_equal(walker_env.xy(), obs["achieved_goal"])
    rng = np.random.default_rng(1)
    for _ in range(10):  # 0.5 s from a cell centre: no wall contact yet
        action = rng.uniform(-1, 1, size=8)
        obs, *_ = ant_maze.step(action)
        walker_env.step(action)
        assert np.allclose(walker_env.proprio(), obs["observation"], atol=1e-8)
        assert np.allclose(walker_env.xy(), obs["achieved_goal"], atol=1e-8)


def test_heading_frame_is_rotation_invariant() -> None:
    env = AntDirectionEnv()
    env.reset(seed=5)
    for _ in range(20):
        env.step(env.action_space.sample())
    proprio = env.proprio()
    direction = np.array([0.3, -0.8])
    base = heading_frame_observation(proprio, direction)
    for theta in (0.7, -2.5, np.pi):
        rotated = proprio.copy()
        rotated[1:5] = _quat_mul(np.array([np.cos(theta / 2), 0, 0, np.sin(theta / 2)]), proprio[1:5])
        rotated[13:16] = rotate_xy(proprio[13:16], theta)  # world-frame linear velocity turns with the ant
        # angular velocity (body frame) and joints are unchanged
        assert np.allclose(heading_frame_observation(rotated, rotate_xy(direction, theta)), base, atol=1e-5)
    with pytest.raises(ValueError, match="27 dims"):
        heading_frame_observation(proprio[:20], direction)
    with pytest.raises(ValueError, match="non-zero"):
        heading_frame_observation(proprio, np.zeros(2))


# ---------------------------------------------------------------------------------------- resumable training
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    run_dir = tmp_path_factory.mktemp("walker_run")
    config = {
        "seed": 0,
        "device": "cpu",
        "total_timesteps": 300,
        "checkpoint_freq": 100,
        "keep_checkpoints": 2,
        "export_freq": 0,
        "env": {"direction_resample_steps": 50, "max_episode_steps": 120},
        "sac": {"buffer_size": 1000, "learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [32, 32]}},
    }
    config_path = run_dir / "cfg.yml"
    config_path.write_text(yaml.safe_dump(config))
    first = train(config_path, run_dir / "run", total_timesteps=200, progress_bar=False)
    after_first = {
        "num_timesteps": first.num_timesteps,
        "buffer_size": first.replay_buffer.size(),
        "checkpoints": sorted(p.name for p in (run_dir / "run" / "checkpoints").glob("step_*")),
        "latest": latest_checkpoint(run_dir / "run"),
    }
    second = train(config_path, run_dir / "run", progress_bar=False)  # same command again: resumes
    return {"run_dir": run_dir / "run", "first": after_first, "model": second, "config": config}


def test_checkpoint_and_resume_bookkeeping(tiny_run: dict) -> None:
    run_dir: Path = tiny_run["run_dir"]
    first = tiny_run["first"]
    assert first["num_timesteps"] == 200 and first["buffer_size"] == 200
    assert first["checkpoints"] == ["step_100", "step_200"]
    assert first["latest"][1] == 200
    model = tiny_run["model"]
    assert model.num_timesteps == 300
    assert model.replay_buffer.size() == 300  # the resumed run kept the first 200 transitions and added 100
    assert sorted(p.name for p in (run_dir / "checkpoints").glob("step_*")) == ["step_200", "step_300"]  # keep 2
    assert json.loads((run_dir / "checkpoints" / "latest.json").read_text()) == {"dir": "step_300", "num_timesteps": 300}
    meta = json.loads((run_dir / "checkpoints" / "step_300" / "meta.json").read_text())
    assert meta["num_timesteps"] == 300
    assert (run_dir / "exports" / "walker_step300.pt").exists()
    assert torch.load(run_dir / "exports" / "walker_step300.pt", weights_only=True)["final"] is True
    # an interrupted write (no meta.json yet) is never taken as the latest checkpoint
    (run_dir / "checkpoints" / "step_400").mkdir()
    (run_dir / "checkpoints" / "latest.json").unlink()
    assert latest_checkpoint(run_dir)[1] == 300
    # a third run with the same command has nothing left to do
    again = train(None, run_dir, progress_bar=False)
    assert again.num_timesteps == 300
    # while one trainer holds the run directory, a second one refuses to start
    with open(run_dir / "train.lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(RuntimeError, match="already being trained"):
            train(None, run_dir, progress_bar=False)


def test_rng_state_round_trip(tiny_run: dict) -> None:
    venv = tiny_run["model"].get_env()
    state = rng_state(venv)
    a = (np.random.rand(), torch.rand(1).item(), venv.envs[0].unwrapped.np_random.random())
    set_rng_state(state, venv)
    b = (np.random.rand(), torch.rand(1).item(), venv.envs[0].unwrapped.np_random.random())
    assert a == b


def test_exported_walker_matches_sb3_actor(tiny_run: dict, tmp_path: Path) -> None:
    model = tiny_run["model"]
    path = export_weights(model, tiny_run["config"]["env"], tmp_path / "walker_step300.pt")
    walker = AntWalker.load(path)
    assert walker.num_timesteps == 300
    obs = np.random.default_rng(0).normal(size=(64, 29)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    assert np.allclose(walker.act_from_observation(obs), expected, atol=1e-6)
    assert np.allclose(walker.act_from_observation(obs[0]), expected[0], atol=1e-6)
    assert np.allclose(walker.act_from_observation(obs, action_scale=0.5), 0.5 * expected, atol=1e-6)  # bounds [-1, 1]
    with pytest.raises(ValueError, match="action_scale"):
        walker.act_from_observation(obs, action_scale=1.5)
    # from raw ant proprioception and a world direction
    env = AntDirectionEnv()
    walker_obs, _ = env.reset(seed=0)
    expected_one, _ = model.predict(walker_obs, deterministic=True)
    assert np.allclose(walker.act(env.proprio(), env.direction), expected_one, atol=1e-6)
    sampled = walker.act_from_observation(obs, deterministic=False, rng=np.random.default_rng(1))
    assert sampled.shape == (64, 8) and np.all(np.abs(sampled) <= 1.0) and not np.allclose(sampled, expected)

    bad = tmp_path / "bad.pt"
    torch.save({"format": "something else"}, bad)
    with pytest.raises(ValueError, match="not an ant walker weights file"):
        AntWalker.load(bad)


# ---------------------------------------------------------------------------------------------- controller
def _walk(controller: AntWaypointController, start: np.ndarray, speed: float = 0.1, steps: int = 3000) -> list:
    """A kinematic stand-in for the ant: moves ``speed`` metres per step along the controller's direction."""
    xy = np.array(start, dtype=np.float64)
    cells = [controller.maze.xy_to_cell(xy)]
    for _ in range(steps):
        xy = xy + speed * controller.direction(xy)
        cell = controller.maze.xy_to_cell(xy)
        assert controller.maze.is_free(cell), f"walked into wall cell {cell}"
        if cell != cells[-1]:
            cells.append(cell)
        if np.linalg.norm(xy - controller.goal_xy) < 0.2:
            break
    return cells, xy


def test_controller_waypoints_follow_the_bfs_path(ant_maze) -> None:
    maze = MazeGraph.from_env(ant_maze)
    assert maze.cell_size == 4.0
    controller = AntWaypointController(maze, walker=None)
    rng = np.random.default_rng(0)
    for _ in range(20):
        i, j = rng.choice(len(maze.free_cells), size=2, replace=False)
        start_cell, goal_cell = maze.free_cells[i], maze.free_cells[j]
        start = maze.cell_to_xy(start_cell) + rng.uniform(-1, 1, size=2)
        goal = maze.cell_to_xy(goal_cell) + rng.uniform(-1, 1, size=2)
        controller.set_goal(goal, start)
        bfs = maze.shortest_path(start_cell, goal_cell)
        assert controller.path == bfs
        expected_wps = [maze.cell_to_xy(c) for c in bfs[1:-1]] + [goal]
        first_wps = controller.waypoints()
        assert all(np.allclose(a, b) for a, b in zip(first_wps[-len(expected_wps) :], expected_wps, strict=True))
        cells, end = _walk(controller, start)
        assert cells == bfs  # visits exactly the shortest path's cells, in order, never entering a wall
        assert np.linalg.norm(end - goal) < 0.2
        assert controller.replans == 0


def test_controller_replans_when_pushed_off_the_path(ant_maze) -> None:
    maze = MazeGraph.from_env(ant_maze)
    controller = AntWaypointController(maze, walker=None)
    start_cell, goal_cell = (1, 1), (7, 10)
    controller.set_goal(maze.cell_to_xy(goal_cell), maze.cell_to_xy(start_cell))
    off_path = next(c for c in maze.free_cells if c not in controller.path and maze.distance(c, goal_cell) > 0)
    wp = controller.waypoint(maze.cell_to_xy(off_path))
    assert controller.replans == 1
    assert controller.path == maze.shortest_path(off_path, goal_cell)
    assert np.allclose(wp, maze.cell_to_xy(controller.path[1]))  # at the cell centre: head for the next cell


def test_controller_act_in_antmaze(ant_maze, tiny_run: dict, tmp_path: Path) -> None:
    walker = AntWalker.load(export_weights(tiny_run["model"], tiny_run["config"]["env"], tmp_path / "w.pt"))
    maze = MazeGraph.from_env(ant_maze)
    obs, _ = ant_maze.reset(seed=0)
    quiet = AntWaypointController(maze, walker, action_scale=1.0)
    noisy = AntWaypointController(maze, walker, noise_std=0.5, seed=0, action_scale=1.0)
    calm = AntWaypointController(maze, walker)  # default gait scale 0.5: half the walker's action (bounds [-1, 1])
    for c in (quiet, noisy, calm):
        c.set_goal(obs["desired_goal"], obs["achieved_goal"])
    a = quiet.act(obs)
    direction = quiet.direction(obs["achieved_goal"])
    assert np.allclose(a, walker.act(obs["observation"], direction))
    assert calm.action_scale == 0.5 and np.allclose(calm.act(obs), 0.5 * a)
    with pytest.raises(ValueError, match="action_scale"):
        AntWaypointController(maze, walker, action_scale=0.0)
    b = noisy.act(obs)
    assert a.shape == b.shape == (8,) and np.all(np.abs(b) <= 1.0) and not np.allclose(a, b)
    with pytest.raises(ValueError, match="wall"):
        quiet.set_goal(maze.cell_to_xy((0, 0)), obs["achieved_goal"])
