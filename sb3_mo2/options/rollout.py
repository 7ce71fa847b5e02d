"""Call-and-return rollouts of frozen options in an env: pi^C picks, the option acts until beta fires."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class OptionRollout(NamedTuple):
    """One episode of options acting in an env.

    :param states: ``[n + 1, D]`` option states s_0 .. s_n
    :param actions: ``[n, A]`` primitive actions (Discrete actions one-hot, as datasets store them and p~T reads them)
    :param options: ``[n]`` the option active at each step
    :param switched: ``[n]`` bool, a termination fired on reaching ``states[t + 1]`` (a new option starts there)
    :param done: the episode ended by the env (terminated or truncated) rather than by the step cap
    """

    states: np.ndarray
    actions: np.ndarray
    options: np.ndarray
    switched: np.ndarray
    done: bool

    @property
    def start_steps(self) -> np.ndarray:
        """Steps at which an option starts (0 and every step after a termination)."""
        return np.concatenate([[0], np.flatnonzero(self.switched) + 1]).astype(np.int64)

    @property
    def end_steps(self) -> np.ndarray:
        """States at which each option ended: every termination, then the episode's last state."""
        return np.concatenate([np.flatnonzero(self.switched) + 1, [len(self.options)]]).astype(np.int64)


def rollout_options(
    options: Any,
    env: Any,
    rng: np.random.Generator,
    seed: int | None = None,
    max_steps: int | None = None,
    deterministic: bool | None = None,
) -> OptionRollout:
    """Run one episode of call-and-return option execution.

    The random draws happen in a fixed order (option choice, action, termination test), all from ``rng``, so a
    seeded generator gives a reproducible rollout.

    :param options: an object with the options protocol plus ``sample_option(state, rng)`` and ``act(..., rng=)``
        (:class:`~sb3_mo2.options.policy.OptionPolicy`)
    :param env: the env (its observations go through ``options.state``)
    :param rng: the generator for option choices, actions and terminations
    :param seed: passed to ``env.reset``
    :param max_steps: cap on the episode's steps (default: until the env ends it)
    :param deterministic: use pi^L's mean actions (``None``: the options' own ``execute_mean``, else sampled)
    """
    if deterministic is None:
        deterministic = bool(getattr(options, "execute_mean", False))
    obs, _ = env.reset(seed=seed)
    state = options.state(obs)
    option = options.sample_option(state, rng)
    states, actions, active, switched = [state], [], [], []
    done = False
    while True:
        action = options.act(state, option, deterministic=deterministic, rng=rng)
        obs, _, terminated, truncated, _ = env.step(action)
        state = options.state(obs)
        states.append(state)
        actions.append(action)
        active.append(option)
        done = bool(terminated or truncated)
        if done or (max_steps is not None and len(actions) >= max_steps):
            switched.append(False)
            break
        fired = bool(rng.random() < options.termination_prob(state, option))
        switched.append(fired)
        if fired:
            option = options.sample_option(state, rng)
    action_array = np.stack(actions)
    if getattr(options, "discrete_actions", False):
        start = int(getattr(options, "action_start", 0))
        action_array = np.eye(int(options.action_dim), dtype=np.float32)[action_array.astype(np.int64).reshape(-1) - start]
    return OptionRollout(
        states=np.stack(states),
        actions=action_array,
        options=np.asarray(active, dtype=np.int64),
        switched=np.asarray(switched, dtype=bool),
        done=done,
    )
