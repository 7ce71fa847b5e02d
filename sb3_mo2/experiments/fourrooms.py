"""The four-rooms experiment: where options switch (the doorway lift, two ways) and the pictures of it.

``doorway_metrics(options, dataset)`` measures a set of options:

- **on held-out data** (the posterior's view): ``doorway_lift`` = (share of the posterior's switch probability at
  states in or next to a doorway cell) / (share of held-out steps there), with switch rate and BC
  (:func:`sb3_mo2.offline.metrics.evaluate_options`);
- **in execution** (the options' own view): ``doorway_lift_execution`` = (share of option ends in or next to a doorway
  under a uniformly random controller) / (share of primitive steps there), from random starts in
  ``sb3_mo2/FourRooms-v0`` (:func:`sb3_mo2.envs.exploration.execution_bottleneck_lift`).

``switch_map`` gives the per-cell switch probability on held-out data (the heat maps of notebook 03), and
``option_executions`` the cells a uniformly random controller visits, with the option that ran (the coloured
rollouts). Doorway cells are the bottlenecks: every shortest path between two rooms crosses one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["EXECUTION_ENV_KWARGS", "doorway_metrics", "option_executions", "switch_map"]

#: the env of the lift in execution: the data's source, random starts, no goal to stop at, 500-step episodes
EXECUTION_ENV_KWARGS = {"continuing_task": True, "max_steps": 500}


def _options(options: Any) -> Any:
    from sb3_mo2.options.policy import OptionPolicy

    return OptionPolicy.load(options) if not hasattr(options, "posterior") else options


def doorway_metrics(
    options: Any,
    dataset: Any,
    transition_model: Any = None,
    n_val_batches: int = 16,
    n_execution_episodes: int = 20,
    seed: int = 0,
) -> dict[str, float]:
    """The doorway lift on held-out data and in execution, with the posterior's switch rate and BC.

    :param options: options (an ``OptionPolicy``, a file, ``pretrained:<name>``)
    :param dataset: their four-rooms dataset (a Minari id or a ``SequenceDataset``)
    :param transition_model: p~T (for ``tran_nll`` and CE; ``None``: left out)
    :param n_val_batches: held-out batches of 64 snippets
    :param n_execution_episodes: random-controller episodes of the execution lift
    :param seed: seeds the batches, the rollouts and the executions
    :return: a flat dict of floats
    """
    import gymnasium as gym

    from sb3_mo2.common.registration import FOUR_ROOMS_ID, register_envs
    from sb3_mo2.envs.exploration import execution_bottleneck_lift
    from sb3_mo2.offline.metrics import evaluate_options

    register_envs()
    policy = _options(options)
    metrics = evaluate_options(
        policy,
        transition_model,
        dataset,
        n_val_batches=n_val_batches,
        n_rollout_episodes=2 if transition_model is not None else 0,
        seed=seed,
        n_exploration_episodes=n_execution_episodes,
        n_stall_resets=5,
    )
    env = gym.make(FOUR_ROOMS_ID, **EXECUTION_ENV_KWARGS)
    try:
        metrics.update(execution_bottleneck_lift(policy, env, n_episodes=n_execution_episodes, seed=seed))
    finally:
        env.close()
    return metrics


def switch_map(options: Any, dataset: Any, n_batches: int = 16, seed: int = 0) -> dict[str, np.ndarray]:
    """Per cell of the grid, on held-out snippets: the steps there and the posterior's switch probability there.

    :param options: the options
    :param dataset: their dataset (a Minari id or a ``SequenceDataset``)
    :param n_batches: held-out batches of 64 snippets
    :param seed: seeds the batches
    :return: ``visits`` and ``switches`` ``[height, width]`` (switch probability summed per cell), ``rate``
        (their ratio, NaN where unvisited)
    """
    import torch

    from sb3_mo2.data.sequences import SequenceDataset
    from sb3_mo2.fourrooms.layout import FourRoomsGeometry
    from sb3_mo2.offline.metrics import held_out_dataset

    policy = _options(options)
    data = dataset if isinstance(dataset, SequenceDataset) else held_out_dataset(policy, dataset)
    geometry = FourRoomsGeometry()
    visits = np.zeros((geometry.height, geometry.width))
    switches = np.zeros_like(visits)
    px, py = policy.observation_spec.position_dims
    try:
        batches = data.validation_batches(64, n_batches, seed=seed)
    except ValueError:  # no held-out episodes
        rng = np.random.default_rng(seed)
        batches = [data.sample(64, "train", generator=rng) for _ in range(n_batches)]
    with torch.no_grad():
        for batch in batches:
            posterior, _ = policy.posterior(batch.states, batch.actions)
            init = posterior.init_prob[:, 1:].reshape(-1).double().numpy()
            xy = batch.states[:, 1:][..., [px, py]].reshape(-1, 2).numpy()
            x, y = np.rint(xy[:, 0]).astype(int), np.rint(xy[:, 1]).astype(int)
            np.add.at(visits, (y, x), 1.0)
            np.add.at(switches, (y, x), init)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(visits > 0, switches / np.maximum(visits, 1), np.nan)
    return {"visits": visits, "switches": switches, "rate": rate}


def option_executions(
    options: Any, n_episodes: int = 3, seed: int = 0, env_id: str | None = None, max_steps: int = 200
) -> list[dict[str, Any]]:
    """Episodes of a uniformly random controller over the options: the cells visited, with the option running there.

    :param options: the options
    :param n_episodes: episodes
    :param seed: seeds the resets, the controller and the options
    :param env_id: the env (default: ``sb3_mo2/FourRoomsTransfer-v0``)
    :param max_steps: primitive steps per episode
    :return: per episode, ``xy`` ``[n + 1, 2]``, ``option`` ``[n]`` (the option that took each step) and ``ends``
        (indices of the states where an option's termination fired)
    """
    import gymnasium as gym

    from sb3_mo2.common.registration import FOUR_ROOMS_TRANSFER_ID, register_envs
    from sb3_mo2.envs.option_env import OptionEnv

    register_envs()
    policy = _options(options)
    env = OptionEnv(gym.make(env_id or FOUR_ROOMS_TRANSFER_ID, max_steps=max_steps), policy, record_transitions=True)
    px, py = policy.observation_spec.position_dims
    rng = np.random.default_rng(seed)
    episodes = []
    try:
        for episode in range(n_episodes):
            state, _ = env.reset(seed=seed + episode)
            xy: list[Sequence[float]] = [state[[px, py]]]
            chosen: list[int] = []
            ends: list[int] = []
            done = False
            while not done:
                option = int(rng.integers(env.action_space.n))
                _, _, terminated, truncated, info = env.step(option)
                states = np.asarray(info["primitive_transitions"]["states"])
                xy.extend(states[1:, [px, py]])
                chosen.extend([option] * (len(states) - 1))
                done = terminated or truncated
                if info["option_terminated"] and not done:
                    ends.append(len(xy) - 1)
            episodes.append({"xy": np.asarray(xy), "option": np.asarray(chosen), "ends": np.asarray(ends, dtype=int)})
    finally:
        env.close()
    return episodes
