"""How far options carry a uniformly random controller through a maze: the exploration argument of the paper.

``random_controller_depth`` runs episodes of an ``OptionEnv`` over a gymnasium-robotics maze with a controller that
picks uniformly among the available options (all of them when the options define no ``available``) and measures, per
episode, the deepest shortest-path (BFS) cell distance from the spawn cell that the agent reached. Options that move
through corridors to the next decision point carry a random controller deep; options that stall at the spawn or undo
each other do not. On ``sb3_mo2/PointMazeTransfer-v0`` the goal is 19 cells from the spawn, on
``sb3_mo2/AntMazeTransfer-v0`` 11.

``option_stall_metrics`` runs each option alone from the spawn and counts the executions that *stall*: the agent moves
less than a few centimetres over many primitive steps while the option does not terminate (typically an option pushing
into a wall with beta close to 0), which wastes a controller's time. ``exploration_metrics`` bundles both on the
transfer task of the options' observation preset (:func:`default_exploration_env_id`; the two transfer mazes, and any
task registered with :func:`register_exploration_task`), the ``exploration_depth`` / ``stall`` columns of
``docs/metrics.md``. Any env with a grid geometry (:func:`sb3_mo2.data.geometry.geometry_of`) works; the agent's
position is read from the option state's ``position_dims``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_mo2.common.registration import (
    ANT_MAZE_TRANSFER_ID,
    FOUR_ROOMS_TRANSFER_ID,
    POINT_MAZE_TRANSFER_ID,
    make_maze_env,
)
from sb3_mo2.data.geometry import geometry_of
from sb3_mo2.envs.option_env import DEFAULT_MAX_OPTION_STEPS, OptionEnv
from sb3_mo2.options.stall import DEFAULT_STALL

#: The transfer task of each observation preset (the options' state layout), the default env of the exploration
#: metrics; :func:`register_exploration_task` adds more.
TRANSFER_ENV_IDS: dict[str, str] = {
    "point": POINT_MAZE_TRANSFER_ID,
    "ant": ANT_MAZE_TRANSFER_ID,
    "fourrooms": FOUR_ROOMS_TRANSFER_ID,
}

#: Stall defaults: an execution stalls when the agent moves less than ``STALL_DISTANCE`` (env xy units: metres) over
#: ``STALL_WINDOW`` consecutive primitive steps without the option terminating (the rule ``sb3_mo2.options.stall``'s
#: stall termination applies with the same numbers).
STALL_WINDOW, STALL_DISTANCE = DEFAULT_STALL

#: Default random-controller episodes and stall resets of :func:`exploration_metrics` per maze family: an ant episode
#: of 1000 steps takes about 2 s on one CPU core with learnt options (5 s with the scripted corridor options), a point
#: episode of 800 steps about 0.4 s.
DEFAULT_EXPLORATION_EPISODES: dict[str, int] = {"point": 10, "ant": 3, "fourrooms": 20}
DEFAULT_STALL_RESETS: dict[str, int] = {"point": 5, "ant": 2, "fourrooms": 5}
#: the counts of an exploration env that no preset names
OTHER_EXPLORATION_EPISODES, OTHER_STALL_RESETS = 10, 5


def register_exploration_task(preset: str, env_id: str, n_episodes: int = 10, n_stall_resets: int = 5) -> None:
    """Name the transfer task on which the exploration metrics of options of an observation preset run by default.

    :param preset: the observation preset's name (:func:`sb3_mo2.data.observation_spec.register_observation_preset`)
    :param env_id: a registered env id with a grid geometry and a fixed spawn
    :param n_episodes: default random-controller episodes
    :param n_stall_resets: default spawn resets of the stall count
    """
    TRANSFER_ENV_IDS[preset] = env_id
    DEFAULT_EXPLORATION_EPISODES[preset] = int(n_episodes)
    DEFAULT_STALL_RESETS[preset] = int(n_stall_resets)


def _options_position_dims(options: Any) -> tuple[int, int]:
    spec = getattr(options, "observation_spec", None)
    dims = None if spec is None else spec.position_dims
    return (0, 1) if dims is None else (int(dims[0]), int(dims[1]))


def random_controller_depth(
    env: Any, n_episodes: int = 50, seed: int = 0, position_dims: tuple[int, int] | None = None
) -> dict[str, float]:
    """Deepest BFS cell distance from the spawn reached by a uniformly random controller over the available options.

    :param env: an ``OptionEnv`` over an env with a grid geometry (a maze, :func:`sb3_mo2.data.geometry.geometry_of`)
    :param n_episodes: episodes to run (reset seeds ``seed``, ``seed + 1``, ...)
    :param seed: seed of the reset sequence and of the controller's draws
    :param position_dims: the option-state dims of the agent's position (default: the options' observation spec's,
        else the first two)
    :return: ``depth_mean``, ``depth_max``, ``success_rate`` (episodes that terminated with a reward > 0),
        ``short_execution_fraction`` (executions under 2 primitive steps), ``available_mean`` (options available per
        decision), ``decisions_mean`` and ``steps_mean`` (primitive steps per episode); in ant mazes also
        ``flip_fraction`` (episodes in which the ant flipped over: it almost never gets up again, so the rest of the
        episode explores nothing) and ``flip_steps_median`` (primitive steps before the flip, over those episodes;
        NaN if none), checked at every decision
    """
    if n_episodes < 1:
        raise ValueError(f"random_controller_depth: n_episodes must be >= 1, got {n_episodes}")
    maze = geometry_of(env)
    if maze is None:
        raise ValueError(f"random_controller_depth: {env.unwrapped!r} offers no grid geometry (a maze, or option_geometry())")
    px, py = position_dims if position_dims is not None else _options_position_dims(getattr(env, "options", None))
    ant = hasattr(env.unwrapped, "ant_env")
    rng = np.random.default_rng(seed)
    flip_steps: list[int] = []
    num_options = int(env.action_space.n)
    depths, successes, decisions, steps = [], [], [], []
    short = total = 0
    available: list[int] = []
    for episode in range(n_episodes):
        state, info = env.reset(seed=seed + episode)
        start = maze.xy_to_cell(state[[px, py]])
        deepest, n_decisions, n_steps, success, flipped = 0, 0, 0, False, False
        while True:
            mask = np.asarray(info.get("action_mask", np.ones(num_options, dtype=bool)), dtype=bool)
            available.append(int(mask.sum()))
            state, reward, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(mask))))
            n_decisions += 1
            n_steps += int(info["option_duration"])
            short += int(info["option_duration"]) < 2
            total += 1
            cell = maze.xy_to_cell(state[[px, py]])
            if maze.is_free(cell):
                deepest = max(deepest, maze.distance(start, cell))
            success = success or (terminated and float(reward) > 0)
            if ant and not flipped and (info.get("flipped", False) or _ant_flipped(state)):
                flipped = True
                flip_steps.append(n_steps)
            if terminated or truncated:
                break
        depths.append(deepest)
        successes.append(success)
        decisions.append(n_decisions)
        steps.append(n_steps)
    result = {
        "depth_mean": float(np.mean(depths)),
        "depth_max": float(np.max(depths)),
        "success_rate": float(np.mean(successes)),
        "short_execution_fraction": short / max(1, total),
        "available_mean": float(np.mean(available)),
        "decisions_mean": float(np.mean(decisions)),
        "steps_mean": float(np.mean(steps)),
    }
    if ant:
        result["flip_fraction"] = len(flip_steps) / n_episodes
        result["flip_steps_median"] = float(np.median(flip_steps)) if flip_steps else float("nan")
    return result


def execution_bottleneck_lift(
    options: Any,
    env: Any,
    n_episodes: int = 20,
    seed: int = 0,
    max_option_steps: int = DEFAULT_MAX_OPTION_STEPS,
    position_dims: tuple[int, int] | None = None,
) -> dict[str, float]:
    """Where options end when they run: the bottleneck lift in execution, under a uniformly random controller.

    A controller that picks uniformly among the available options runs ``n_episodes`` episodes of an ``OptionEnv``;
    every primitive step's state and every state where an option's termination fired (not the step cap, not the
    episode's end) is kept. The lift is (share of those option ends in the geometry's bottleneck zone, e.g. at a
    doorway) / (share of the primitive steps' states there): above 1, options hand back control at the bottlenecks more
    often than the time spent there explains.

    :param options: the options (anything ``OptionEnv`` takes)
    :param env: an env with a grid geometry (:func:`sb3_mo2.data.geometry.geometry_of`), or its id (made, and closed
        again); random starts give the measure coverage
    :param n_episodes: episodes (reset seeds ``seed``, ``seed + 1``, ...)
    :param seed: seeds the resets, the controller and the executions
    :param max_option_steps: cap on one execution
    :param position_dims: the option-state dims of the position (default: the options' observation spec's, else 0, 1)
    :return: ``<name>_lift_execution``, ``<name>_end_share``, ``<name>_step_share`` (``<name>`` the geometry's
        ``bottleneck_name``), ``option_ends`` (terminations that fired), ``primitive_steps``, ``execution_mean``
        (primitive steps per execution)
    """
    owned = isinstance(env, str)
    base = make_maze_env(env) if owned else env
    try:
        option_env = OptionEnv(base, options, max_option_steps=max_option_steps, record_transitions=True)
        geometry = geometry_of(option_env)
        if geometry is None:
            raise ValueError(f"execution_bottleneck_lift: {base.unwrapped!r} offers no grid geometry")
        px, py = position_dims if position_dims is not None else _options_position_dims(option_env.options)
        rng = np.random.default_rng(seed)
        num_options = int(option_env.action_space.n)
        step_states, end_states, executions = [], [], 0
        for episode in range(n_episodes):
            _, info = option_env.reset(seed=seed + episode)
            done = False
            while not done:
                mask = np.asarray(info.get("action_mask", np.ones(num_options, dtype=bool)), dtype=bool)
                _, _, terminated, truncated, info = option_env.step(int(rng.choice(np.flatnonzero(mask))))
                states = np.asarray(info["primitive_transitions"]["states"], dtype=np.float64)
                step_states.append(states[1:, [px, py]])
                executions += 1
                done = terminated or truncated
                if info["option_terminated"] and not done:
                    end_states.append(states[-1, [px, py]])
    finally:
        if owned:
            base.close()
    name = str(getattr(geometry, "bottleneck_name", "bottleneck"))
    steps = np.concatenate(step_states) if step_states else np.zeros((0, 2))
    ends = np.asarray(end_states).reshape(-1, 2)
    step_share = float(np.mean(geometry.in_bottleneck(steps))) if len(steps) else float("nan")
    end_share = float(np.mean(geometry.in_bottleneck(ends))) if len(ends) else float("nan")
    return {
        f"{name}_lift_execution": end_share / step_share if step_share > 0 else float("nan"),
        f"{name}_end_share": end_share,
        f"{name}_step_share": step_share,
        "option_ends": float(len(ends)),
        "primitive_steps": float(len(steps)),
        "execution_mean": float(len(steps) / max(executions, 1)),
    }


def _ant_flipped(state: np.ndarray) -> bool:
    """Whether an ant option state (xy, then the 27-dim proprioception) shows the ant flipped over."""
    from sb3_mo2.ant.frames import PROPRIO_DIM, is_flipped

    state = np.asarray(state)
    return state.shape[-1] == 2 + PROPRIO_DIM and is_flipped(state[2:])


def default_exploration_env_id(options: Any) -> str | None:
    """The transfer task the exploration metrics of these options run on by default: the one registered for their
    observation preset (:data:`TRANSFER_ENV_IDS`), ``None`` when none is.

    :param options: an options object with ``state_layout`` (``OptionPolicy``: its observation preset's name) or
        ``layout`` (``CorridorOptions``)
    """
    layout = getattr(options, "state_layout", None) or getattr(options, "layout", None)
    return TRANSFER_ENV_IDS.get(layout) if isinstance(layout, str) else None


def transfer_env_id(options: Any) -> str:
    """:func:`default_exploration_env_id`, with a one-line error when no task is known.

    :param options: the options
    :return: the transfer env id
    """
    env_id = default_exploration_env_id(options)
    if env_id is None:
        raise ValueError(
            f"no transfer task is registered for the observation preset of {type(options).__name__} "
            f"({getattr(options, 'state_layout', None)!r}); name the env, e.g. one of {sorted(TRANSFER_ENV_IDS.values())}"
        )
    return env_id


def _stalls(xy: np.ndarray, window: int, distance: float, fired: bool) -> bool:
    """Whether an execution's positions ``[k + 1, 2]`` (s_0 ... s_k) moved less than ``distance`` between some s_t and
    s_{t + window} while the option kept running: a window that ends at s_k counts only if the execution ended there
    for another reason than its termination firing (``fired``: the step cap or the episode's end)."""
    last = len(xy) - 1 - window - int(fired)  # the last window start t that counts
    if last < 0:
        return False
    moved = np.linalg.norm(xy[window : window + last + 1] - xy[: last + 1], axis=-1)
    return bool((moved < distance).any())


def option_stall_metrics(
    env: Any,
    options: Any,
    n_resets: int = 5,
    max_steps: int = 300,
    window: int = STALL_WINDOW,
    distance: float = STALL_DISTANCE,
    seed: int = 0,
    deterministic: bool | None = None,
    position_dims: tuple[int, int] = (0, 1),
) -> dict[str, float]:
    """How many options stall when executed alone from the env's spawn.

    For each reset (seeds ``seed``, ``seed + 1``, ...; the spawn has the env's reset noise) every option is executed
    once from the reset state, call-and-return as in ``OptionEnv``: until a termination drawn with beta fires (each
    execution has its own seeded termination draws), the inner episode ends, or ``max_steps`` primitive steps. The
    execution *stalls* if over ``window`` consecutive primitive steps the agent's xy (the option state's first two
    dims) moves less than ``distance`` (from the window's first state to its last) and the termination does not fire
    in them: the option neither moves nor hands control back (typically it pushes into a wall with beta close to 0).
    A window that ends in a termination does not count, so options wrapped in ``sb3_mo2.options.stall``'s stall
    termination with the same window and distance count no stalls. When the options define ``available`` (initiation
    sets, e.g. the scripted corridor options), only the options available at the reset state are executed: an
    unavailable option is never started by a controller that respects the mask.

    :param env: a maze env id (made with ``make_maze_env`` and closed again) or a gymnasium maze env with primitive actions
    :param options: the options (an object of the ``OptionEnv`` protocol, or a spec ``OptionEnv`` loads, e.g.
        ``"pretrained:pointmaze_mo2"`` or ``"scripted:corridor"``)
    :param n_resets: resets (spawn states) to execute every option from
    :param max_steps: cap on the primitive steps of one execution (>= ``window``)
    :param window: primitive steps without moving that make a stall (default 50)
    :param distance: how far (env xy units; metres in both mazes) the agent may get in the window and still stall
        (default 0.05)
    :param seed: seeds the resets, the termination draws and the options' action noise
    :param deterministic: execute pi^L's mean actions (``None``: the options' own ``execute_mean``)
    :param position_dims: the option-state dims of the agent's position
    :return: ``stalled_options`` (mean over resets of the number of options that stalled), ``stall_fraction`` (share
        of all executions that stalled), ``options_executed`` (mean options executed per reset: all, or the available
        ones) and ``execution_steps_mean`` (primitive steps per execution)
    """
    if n_resets < 1:
        raise ValueError(f"option_stall_metrics: n_resets must be >= 1, got {n_resets}")
    if window < 1 or distance <= 0:
        raise ValueError(f"option_stall_metrics: window must be >= 1 and distance > 0, got {window} and {distance}")
    if max_steps < window:
        raise ValueError(f"option_stall_metrics: max_steps ({max_steps}) < window ({window}): no execution could stall")
    owned = isinstance(env, str)
    base = make_maze_env(env) if owned else env
    try:
        option_env = OptionEnv(
            base, options, max_option_steps=max_steps, record_transitions=True, deterministic_actions=deterministic
        )
        num_options = option_env.num_options
        stalled_per_reset, executed_per_reset, durations = [], [], []
        for reset in range(n_resets):
            stalled = executed = 0
            _, info = option_env.reset(seed=seed + reset)
            mask = np.asarray(info.get("action_mask", np.ones(num_options, dtype=bool)), dtype=bool)
            for option in np.flatnonzero(mask):
                if executed:  # the same spawn state for every option (the first one starts from the reset above)
                    option_env.reset(seed=seed + reset)
                option_env.np_random = np.random.default_rng([seed, reset, int(option)])
                _, _, _, _, info = option_env.step(int(option))
                xy = np.asarray(info["primitive_transitions"]["states"], dtype=np.float64)[:, list(position_dims)]
                stalled += _stalls(xy, window, distance, fired=bool(info["option_terminated"]))
                executed += 1
                durations.append(int(info["option_duration"]))
            stalled_per_reset.append(stalled)
            executed_per_reset.append(executed)
    finally:
        if owned:
            base.close()
    return {
        "stalled_options": float(np.mean(stalled_per_reset)),
        "stall_fraction": float(np.sum(stalled_per_reset) / max(1, np.sum(executed_per_reset))),
        "options_executed": float(np.mean(executed_per_reset)),
        "execution_steps_mean": float(np.mean(durations)),
    }


def exploration_metrics(
    options: Any,
    env_id: str | None = None,
    n_episodes: int | None = None,
    episode_steps: int | None = None,
    n_stall_resets: int | None = None,
    seed: int = 0,
    max_option_steps: int = DEFAULT_MAX_OPTION_STEPS,
) -> dict[str, float]:
    """The exploration columns of ``docs/metrics.md`` for a set of options, on a maze with a fixed spawn.

    - ``exploration_depth`` / ``exploration_depth_max``: :func:`random_controller_depth` over ``n_episodes`` episodes
      of an ``OptionEnv`` (options run until beta fires, at most ``max_option_steps`` steps), and on ant mazes
      ``exploration_flip_fraction``, the share of those episodes in which the ant flipped over;
    - ``stalled_options`` / ``stall_fraction``: :func:`option_stall_metrics` from ``n_stall_resets`` resets.

    :param options: the options (``OptionPolicy``, ``CorridorOptions`` or any object of the ``OptionEnv`` protocol)
    :param env_id: the maze (default: the transfer maze of the options' family, :func:`transfer_env_id`)
    :param n_episodes: random-controller episodes (0: no depth columns; default: 10 in point mazes, 3 in ant mazes,
        :data:`DEFAULT_EXPLORATION_EPISODES`)
    :param episode_steps: primitive steps per episode (default: the env's registered limit, 800 on
        PointMazeTransfer and 1000 on AntMazeTransfer; the reference values of ``docs/metrics.md`` use it)
    :param n_stall_resets: resets for the stall count (0: no stall columns; default: 5 in point mazes, 2 in ant
        mazes, :data:`DEFAULT_STALL_RESETS`)
    :param seed: seeds the episodes, the controller and the stall executions
    :param max_option_steps: cap on one execution in the depth episodes
    :return: a flat dict of floats (empty when both counts are 0)
    """
    if (n_episodes is not None and n_episodes < 0) or (n_stall_resets is not None and n_stall_resets < 0):
        raise ValueError(f"exploration_metrics: counts must be >= 0, got {n_episodes} and {n_stall_resets}")
    result: dict[str, float] = {}
    if n_episodes == 0 and n_stall_resets == 0:
        return result
    env_id = env_id or transfer_env_id(options)
    preset = next((name for name, task in TRANSFER_ENV_IDS.items() if task == env_id), None)
    default_episodes = (
        DEFAULT_EXPLORATION_EPISODES.get(preset, OTHER_EXPLORATION_EPISODES) if preset else OTHER_EXPLORATION_EPISODES
    )
    default_resets = DEFAULT_STALL_RESETS.get(preset, OTHER_STALL_RESETS) if preset else OTHER_STALL_RESETS
    n_episodes = default_episodes if n_episodes is None else int(n_episodes)
    n_stall_resets = default_resets if n_stall_resets is None else int(n_stall_resets)
    position = _options_position_dims(options)
    if n_episodes > 0:
        env = OptionEnv(make_maze_env(env_id, max_episode_steps=episode_steps), options, max_option_steps=max_option_steps)
        try:
            depth = random_controller_depth(env, n_episodes=n_episodes, seed=seed, position_dims=position)
        finally:
            env.close()
        result["exploration_depth"] = depth["depth_mean"]
        result["exploration_depth_max"] = depth["depth_max"]
        if "flip_fraction" in depth:
            result["exploration_flip_fraction"] = depth["flip_fraction"]
    if n_stall_resets > 0:
        stalls = option_stall_metrics(env_id, options, n_resets=n_stall_resets, seed=seed, position_dims=position)
        result["stalled_options"] = stalls["stalled_options"]
        result["stall_fraction"] = stalls["stall_fraction"]
    return result


__all__ = [
    "DEFAULT_EXPLORATION_EPISODES",
    "DEFAULT_STALL_RESETS",
    "STALL_DISTANCE",
    "STALL_WINDOW",
    "TRANSFER_ENV_IDS",
    "default_exploration_env_id",
    "execution_bottleneck_lift",
    "exploration_metrics",
    "option_stall_metrics",
    "random_controller_depth",
    "register_exploration_task",
    "transfer_env_id",
]
