"""Record a Minari dataset from any policy in any Gymnasium env (an SB3 agent, a random policy, a callable).

``record_dataset(env, policy, dataset_id, n_steps)`` runs whole episodes of ``policy`` in ``env`` until ``n_steps``
steps are recorded and writes them as a local Minari dataset that ``sb3-mo2 train-options --dataset ID`` trains on
(``sb3-mo2 record`` on the command line). Written here because Minari's own ``DataCollector`` wrapper needs the
``minari[create]`` extra (jax); this uses ``minari.create_dataset_from_buffers`` with ``EpisodeBuffer``, which does not.

Observations of any space Minari stores (Box, Discrete, Dict of those, ...) and Box or Discrete actions are recorded
as the env gives them; each episode ends where the env terminates or truncates it (its time limit).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["EXPLORATION_KINDS", "load_policy", "record_dataset"]

#: how ``noise`` perturbs the policy's actions: Box actions get Gaussian noise of std ``noise`` times the bounds'
#: half-width (then clipped), Discrete actions are replaced by a uniformly random one with probability ``noise``
EXPLORATION_KINDS = {"box": "gaussian, std = noise x half-width, clipped", "discrete": "epsilon-random, epsilon = noise"}


def load_policy(policy: str, env: gym.Env, algo: str | None = None, device: str = "cpu") -> Any:
    """A policy by name: ``"random"`` (the action space's samples), or an SB3 / sb3-contrib model file.

    :param policy: ``"random"`` or a ``.zip`` saved by ``model.save``
    :param env: the env (a random policy samples its action space)
    :param algo: the model's algorithm (``ppo``, ``sac``, ``dqn``, ``tqc``, ...; default: read from the file name's
        first part, e.g. ``ppo_lunarlander.zip``)
    :param device: torch device of the loaded model
    :return: an object with ``predict(obs, deterministic)`` or the string ``"random"``
    """
    if policy == "random":
        return "random"
    if not os.path.isfile(policy):
        raise FileNotFoundError(f"policy {policy!r} is neither 'random' nor a model file")
    import sb3_contrib
    import stable_baselines3

    name = (algo or os.path.basename(policy).split("_")[0].split(".")[0]).upper()
    cls = getattr(stable_baselines3, name, None) or getattr(sb3_contrib, name, None)
    if cls is None:
        raise ValueError(f"unknown algorithm {name!r} for {policy!r}: pass algo= (ppo, a2c, dqn, sac, td3, tqc, ...)")
    return cls.load(policy, device=device)


def _act(policy: Any, obs: Any, env: gym.Env, deterministic: bool) -> Any:
    if isinstance(policy, str) and policy == "random":
        return env.action_space.sample()
    if hasattr(policy, "predict"):
        action, _ = policy.predict(obs, deterministic=deterministic)
        return action
    return policy(obs)


def _explore(action: Any, space: gym.Space, noise: float, rng: np.random.Generator) -> Any:
    if noise <= 0:
        return action
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start + rng.integers(space.n)) if rng.random() < noise else action
    if isinstance(space, gym.spaces.Box):
        half = (space.high - space.low) / 2
        noisy = np.asarray(action, dtype=np.float64) + noise * half * rng.standard_normal(space.shape)
        return np.clip(noisy, space.low, space.high).astype(space.dtype)
    raise ValueError(f"noise applies to Box and Discrete actions, the env's action space is {space}")


def _stack(items: list[Any]) -> Any:
    if isinstance(items[0], dict):
        return {key: _stack([item[key] for item in items]) for key in items[0]}
    return np.asarray(items)


def record_dataset(
    env: gym.Env | str,
    policy: Any,
    dataset_id: str,
    n_steps: int,
    seed: int = 0,
    deterministic: bool = False,
    noise: float = 0.0,
    algorithm_name: str | None = None,
    description: str | None = None,
    overwrite: bool = False,
    progress_bar: bool = False,
) -> Any:
    """Run ``policy`` in ``env`` for whole episodes until at least ``n_steps`` steps are recorded; write them with Minari.

    :param env: the env, or its id (made with ``gymnasium.make``; gymnasium-robotics' ids work too)
    :param policy: an SB3 model (anything with ``predict(obs, deterministic)``), a callable ``obs -> action``, or
        ``"random"``
    :param dataset_id: the Minari id to write (``namespace/name-v0``)
    :param n_steps: steps to record (the last episode is completed, so a few more may be written)
    :param seed: seeds the first reset (later resets continue its stream) and the exploration noise
    :param deterministic: ask the policy for its deterministic action
    :param noise: exploration added to the policy's actions (:data:`EXPLORATION_KINDS`; 0: none)
    :param algorithm_name: stored as the dataset's algorithm (default: the policy's class)
    :param description: stored as the dataset's description (default: what was recorded, and how)
    :param overwrite: replace an existing dataset of that id (only once the new one is completely written)
    :param progress_bar: show a progress bar
    :return: the written ``minari.MinariDataset``
    """
    from minari.data_collector import EpisodeBuffer
    from tqdm.auto import tqdm

    from sb3_mo2.common.registration import make_env
    from sb3_mo2.data.collect import check_new_dataset_id, write_minari_dataset
    from sb3_mo2.data.datasets import check_action_space

    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a number >= 0, got {noise!r}")
    check_new_dataset_id(dataset_id, overwrite)
    owned = isinstance(env, str)
    env = make_env(env) if isinstance(env, str) else env
    check_action_space(env.action_space, f"env {getattr(env.spec, 'id', env)!r}")
    callable_policy: Callable[..., Any] | Any = policy
    if not (isinstance(policy, str) and policy == "random") and not hasattr(policy, "predict") and not callable(policy):
        raise TypeError(f"policy must be 'random', an SB3 model or a callable obs -> action, got {type(policy).__name__}")
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    buffers, recorded = [], 0
    obs, _ = env.reset(seed=seed)
    bar = tqdm(total=n_steps, desc=f"record {dataset_id}", disable=not progress_bar)
    try:
        while recorded < n_steps:
            observations, actions, rewards = [obs], [], []
            terminated = truncated = False
            while not (terminated or truncated):
                action = _explore(_act(callable_policy, obs, env, deterministic), env.action_space, noise, rng)
                obs, reward, terminated, truncated, _ = env.step(action)
                observations.append(obs)
                actions.append(action)
                rewards.append(float(reward))
            n = len(actions)
            terminations = np.zeros(n, dtype=bool)
            truncations = np.zeros(n, dtype=bool)
            terminations[-1], truncations[-1] = bool(terminated), bool(truncated)
            buffers.append(
                EpisodeBuffer(
                    id=len(buffers),
                    observations=_stack(observations),
                    actions=np.asarray(actions),
                    rewards=np.asarray(rewards),
                    terminations=terminations,
                    truncations=truncations,
                )
            )
            recorded += n
            bar.update(n)
            obs, _ = env.reset()
    finally:
        bar.close()
    name = algorithm_name or ("uniformly random actions" if isinstance(policy, str) else type(policy).__name__)
    env_name = getattr(env.spec, "id", type(env.unwrapped).__name__)
    text = description or (
        f"{recorded} steps ({len(buffers)} episodes) of {name} in {env_name}"
        + (f", exploration noise {noise:g}" if noise else "")
        + f", seed {seed}. Recorded by sb3-mo2 (sb3_mo2.data.record)."
    )
    try:
        return write_minari_dataset(dataset_id, buffers, env, name, text, overwrite=overwrite, requirements=[])
    finally:
        if owned:
            env.close()
