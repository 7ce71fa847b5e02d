"""``OptionEnv``: run frozen options call-and-return so that an agent acts at the option level (the semi-MDP).

The wrapper turns an environment with primitive actions into one whose action is an option index. One
``step(o)`` executes option ``o`` until it terminates (paper section 3.3, appendix B.2 "Semi-MDP learning"):

    repeat { a = act(s, o); env.step(a); G += gamma^k r; k += 1; s = state(obs) }
    until the inner episode terminates or truncates, or a termination drawn with probability
    termination_prob(s, o) at the new state fires, or k reaches max_option_steps.

and returns ``(s, G, terminated, truncated, info)`` with ``info["option_duration"] = k`` and
``info["discount"] = gamma^k``, which is what a semi-MDP TD(0) target ``G + gamma^k V(s')`` needs.
With ``record_transitions=True`` it also returns the per-timestep transitions of the execution and the
termination probabilities beta(s_{t+1}, o) along the way, which MDP (intra-option) value learning needs.

Two optional methods of the options protocol extend this (see :class:`OptionSet`): ``start(state, option)`` is
called at the start of every execution (options whose behaviour depends on where the execution began), and
``available(state) -> bool[num_options]`` (initiation sets) is reported as ``info["action_mask"]`` and by
``action_masks()``, the method sb3-contrib's ``MaskablePPO`` and ``MPO`` read.
``MPO`` reads only these env protocols, never this class (:mod:`sb3_mo2.common.env_protocols` lists them), so any
env that speaks them serves it as this one does.
"""

from __future__ import annotations

import os
from typing import Any, Protocol, SupportsFloat, runtime_checkable

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from sb3_mo2.common.defaults import DEFAULT_GAMMA

#: Default cap on the primitive steps of one option execution. The options are trained offline on snippets
#: of 100 steps (paper appendix B.1), so 100 is the longest duration the offline objective has ever scored;
#: the cap also guarantees the controller a decision at least every 100 steps when beta is close to 0.
DEFAULT_MAX_OPTION_STEPS = 100

_REQUIRED_METHODS = ("state", "act", "termination_prob")


@runtime_checkable
class OptionSet(Protocol):
    """What ``OptionEnv`` needs from a set of options (docs/design.md, "OptionEnv and the options protocol").

    Trained options (``sb3_mo2.options.policy.OptionPolicy``) implement it, and so can a hand-written double.
    An object may also define ``seed(seed: int)``: ``OptionEnv.reset(seed=...)`` then calls it so that the
    sampling inside ``act`` is reproducible too; and, for speed,
    ``termination_prob_and_act(state, option, deterministic=False, draw=u) -> (beta, action | None)``: beta as
    ``termination_prob(state, option)``, and ``None`` if ``u < beta`` (the termination fires), else
    ``act(state, option, deterministic)``. ``OptionEnv`` then makes one call per state reached instead of two, with
    the same termination draws and the same actions.

    Two more optional methods (extensions of the DESIGN contract, used only when present):

    - ``start(state, option) -> None``: called once at the start of every execution of ``option``, at the state
      where it starts, before the first ``act``. Options that need memory of where their execution began (e.g. the
      scripted corridor options' target cell) keep it here instead of relying on the order of calls.
    - ``available(state) -> bool[num_options]``: which options may be started at ``state`` (the options framework's
      initiation sets). ``OptionEnv`` reports it as ``info["action_mask"]`` (after ``reset`` and every ``step``) and
      from ``action_masks()``; ``MPO`` masks unavailable options out of acting, its E-step and its bootstrap value.
      At least one option must be available in every state. Without the method every option is available.

    And one optional attribute: ``execute_mean: bool``, the options' own choice of how they are executed (trained
    options record it from the trainer's ``execute_mean``). ``OptionEnv(deterministic_actions=None)`` (the default)
    then passes it to ``act`` as ``deterministic``; without it, options act stochastically, as before.
    """

    num_options: int
    observation_space: spaces.Box

    def state(self, obs: Any) -> np.ndarray: ...

    def act(self, state: np.ndarray, option: int, deterministic: bool = False) -> np.ndarray: ...

    def termination_prob(self, state: np.ndarray, option: int) -> float: ...


#: What one option execution returns: (last state, discounted return G, duration k, termination fired,
#: terminated, truncated, last inner info, recorded per-timestep transitions or None).
_OptionRun = tuple[np.ndarray, float, int, bool, bool, bool, dict[str, Any], "dict[str, np.ndarray] | None"]


def _load_options(path: str | os.PathLike[str], env: gym.Env) -> Any:
    from sb3_mo2.options.corridor import SCRIPTED_PREFIX, make_scripted_options
    from sb3_mo2.options.policy import OptionPolicy
    from sb3_mo2.options.pretrained import resolve_options_path

    if isinstance(path, str) and path.startswith(SCRIPTED_PREFIX):
        return make_scripted_options(path, env)
    resolved = resolve_options_path(path)  # "pretrained:<name>" -> the packaged file
    if not resolved.exists():
        raise FileNotFoundError(f"OptionEnv: options file {os.fspath(path)!r} does not exist")
    return OptionPolicy.load(resolved)


class OptionEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Act with options instead of primitive actions: ``action_space = Discrete(num_options)``.

    :param env: the environment with primitive actions (wrap it in ``Monitor`` *before* this wrapper to log
        undiscounted per-timestep episode returns: Monitor's ``info["episode"]`` is passed through).
    :param options: an object with ``num_options``, ``observation_space``, ``state(obs)``,
        ``act(state, option, deterministic=False)`` and ``termination_prob(state, option)``, or the path of an
        options file saved by ``OptionPolicy.save`` (loaded with ``OptionPolicy.load``), or ``"pretrained:<name>"``
        for options shipped with the package (``sb3_mo2.options.pretrained.list_pretrained()``), or
        ``"scripted:corridor"`` for the scripted corridor options of :mod:`sb3_mo2.options.corridor` (built for ``env``).
    :param gamma: discount used inside an option: the option reward is ``G = sum_i gamma^i r_i`` and
        ``info["discount"] = gamma^k``. Use the same value as the learning algorithm.
    :param max_option_steps: at most this many primitive steps per option execution
        (default ``DEFAULT_MAX_OPTION_STEPS`` = 100, the offline snippet length).
    :param deterministic_actions: passed to ``options.act`` as ``deterministic``; ``None`` (default): the options'
        own ``execute_mean`` attribute when they have one, else ``False`` (sampled actions).
    :param availability: give the options an ``available(state)`` method (initiation sets) they lack, or replace
        theirs: ``"controller"`` / ``"controller:<min_prob>"`` (available where the offline controller pi^C(o | s) >=
        min_prob, default 0.05), ``"continuation"`` / ``"continuation:<max_beta>"`` (available where the option's
        termination probability beta(s, o) < max_beta, default 0.5: no option that would stop at once),
        ``"support"`` / ``"support:<lookahead>[:<min_share>]"`` (heading options: available where the point
        ``lookahead`` ahead along the option's heading lies where the offline data went; :mod:`sb3_mo2.options.support`),
        several joined by ``+`` (all must allow it; see :mod:`sb3_mo2.options.availability`), or a callable
        ``available(state) -> bool[M]``.
        None (default): the options' own ``available`` if they define one, else every option is always available
    :param stall_termination: ``(window, min_distance)`` or ``True`` for ``(50, 0.05)``: an execution also
        terminates once the agent's xy has moved less than ``min_distance`` over its last ``window`` primitive steps
        (:mod:`sb3_mo2.options.stall`; an execution-time addition, not part of the paper). None (default): off
    :param terminate_unavailable: an execution also terminates at a state where its option is not available (it has
        left its initiation set; needs ``available``, e.g. from ``availability``). With ``availability="controller:p"``
        learnt options then hand back control where pi^C would not start them, e.g. before the wall at a corridor's
        end (:func:`sb3_mo2.options.availability.with_unavailable_termination`; an execution-time addition). Off by
        default
    :param record_transitions: if True, ``info["primitive_transitions"]`` holds the per-timestep execution:
        ``states`` [k+1, D] (s_t, ..., s_{t+k}), ``actions`` [k, A], ``rewards`` [k] and ``betas`` [k] with
        ``betas[i] = beta(s_{t+i+1}, o)``, the termination probability at each state reached (also at the last
        one, where a truncated episode still bootstraps), and, when the options define ``available``,
        ``action_masks`` [k+1, num_options] at each state. Off by default (it costs one extra
        ``termination_prob`` call at episode ends and the copies). MPO with ``value_learning="mdp"`` turns it on.
    :param decision_cost: a cost c >= 0 subtracted from the reward of every option execution (a *deliberation cost*,
        Harb et al. 2018, "When waiting is not an option"): ``step`` returns ``G - c``, and with
        ``record_transitions`` the execution's first recorded reward is ``r_0 - c``, so that semi-MDP and MDP value
        learning see the same cost. It makes a controller that re-decides every few steps (dithering in a corridor,
        pushing into a wall) pay for each decision, where the discount alone charges it only ``(1 - gamma^k) V``. The
        inner env's rewards, and so ``Monitor``'s episode returns and success, are unchanged. An execution-time
        addition, not part of the paper; with the packaged point-maze options it made no measurable difference
        (benchmarks/RESULTS.md, "What makes MPO learn on the transfer mazes"). 0 (default): off
    """

    def __init__(
        self,
        env: gym.Env,
        options: Any,
        gamma: float = DEFAULT_GAMMA,
        max_option_steps: int = DEFAULT_MAX_OPTION_STEPS,
        deterministic_actions: bool | None = None,
        record_transitions: bool = False,
        availability: Any = None,
        stall_termination: Any = None,
        decision_cost: float = 0.0,
        terminate_unavailable: bool = False,
    ) -> None:
        # Recorded so that ``env.spec`` can rebuild the wrapper (``gymnasium.make`` / the env checker's re-creation).
        gym.utils.RecordConstructorArgs.__init__(
            self,
            options=options,
            gamma=gamma,
            max_option_steps=max_option_steps,
            deterministic_actions=deterministic_actions,
            record_transitions=record_transitions,
            availability=availability,
            stall_termination=stall_termination,
            decision_cost=decision_cost,
            terminate_unavailable=terminate_unavailable,
        )
        gym.Wrapper.__init__(self, env)
        if isinstance(options, (str, os.PathLike)):
            options = _load_options(options, env)
        self._check_options(options)
        if availability is not None:
            from sb3_mo2.options.availability import with_availability

            options = with_availability(options, availability)
        if terminate_unavailable:
            from sb3_mo2.options.availability import with_unavailable_termination

            options = with_unavailable_termination(options)
        if stall_termination is not None and stall_termination is not False:
            from sb3_mo2.options.stall import with_stall_termination

            options = with_stall_termination(options, stall_termination)
        if not 0.0 < float(gamma) <= 1.0:
            raise ValueError(f"OptionEnv: gamma must be in (0, 1], got {gamma}")
        if isinstance(max_option_steps, bool) or not isinstance(max_option_steps, (int, np.integer)) or max_option_steps < 1:
            raise ValueError(f"OptionEnv: max_option_steps must be an int >= 1, got {max_option_steps!r}")
        if isinstance(decision_cost, bool) or not isinstance(decision_cost, (int, float, np.integer, np.floating)):
            raise TypeError(f"OptionEnv: decision_cost must be a number >= 0, got {decision_cost!r}")
        if not (np.isfinite(decision_cost) and decision_cost >= 0.0):
            raise ValueError(f"OptionEnv: decision_cost must be a finite number >= 0, got {decision_cost!r}")

        self.options = options
        self.gamma = float(gamma)
        self.decision_cost = float(decision_cost)
        self.max_option_steps = int(max_option_steps)
        if deterministic_actions is None:
            deterministic_actions = bool(getattr(options, "execute_mean", False))
        self.deterministic_actions = bool(deterministic_actions)
        self.record_transitions = bool(record_transitions)
        self.num_options = int(options.num_options)
        start = getattr(options, "start", None)
        available = getattr(options, "available", None)
        self._start_execution = start if callable(start) else None
        self._available = available if callable(available) else None
        self._all_available = np.ones(self.num_options, dtype=bool)
        self._state_mask = self._all_available  # the mask of self._state, set with it in reset() and step()

        self.action_space = spaces.Discrete(self.num_options)
        self.observation_space = options.observation_space
        self._state_dtype = self.observation_space.dtype
        self._check_state_fits(env)

        # The wrapper's own generator (gym.Wrapper.np_random would forward to the inner env's).
        self._option_np_random: np.random.Generator | None = None
        self._option_np_random_seed: int | None = None
        self._state: np.ndarray | None = None

    # ------------------------------------------------------------------ validation

    @staticmethod
    def _check_options(options: Any) -> None:
        missing = [name for name in ("num_options", "observation_space") if not hasattr(options, name)]
        missing += [name for name in _REQUIRED_METHODS if not callable(getattr(options, name, None))]
        if missing:
            raise TypeError(
                f"OptionEnv: options object {type(options).__name__} lacks {', '.join(missing)}; it needs num_options, "
                "observation_space, state(obs), act(state, option, deterministic=False), termination_prob(state, option)"
            )
        n = options.num_options
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"OptionEnv: options.num_options must be an int >= 1, got {n!r}")
        if not isinstance(options.observation_space, spaces.Box):
            raise TypeError(
                f"OptionEnv: options.observation_space must be a gymnasium.spaces.Box, got {options.observation_space!r}"
            )

    def _check_state_fits(self, env: gym.Env) -> None:
        check_env = getattr(self.options, "check_env", None)
        if callable(check_env):
            try:
                check_env(env)
            except ValueError as error:  # one line that says who refused the env
                raise ValueError(f"OptionEnv: {error}") from None
        sample_obs = env.observation_space.sample()
        try:
            state = np.asarray(self.options.state(sample_obs))
        except Exception as error:  # the options cannot read this env's observations at all
            raise ValueError(
                f"OptionEnv: options.state(obs) fails on an observation of this env "
                f"(observation_space={env.observation_space}): {error!r}"
            ) from error
        expected = self.observation_space.shape
        if state.shape != expected:
            raise ValueError(
                f"OptionEnv: the options do not fit this env: options.state(env obs) has shape {state.shape} but "
                f"options.observation_space has shape {expected} (env observation_space={env.observation_space})"
            )

    def _option_index(self, action: Any) -> int:
        if isinstance(action, np.ndarray) and action.size == 1 and np.issubdtype(action.dtype, np.integer):
            action = action.reshape(()).item()
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise TypeError(
                f"OptionEnv.step expects an integer option index in [0, {self.num_options}), got {action!r} "
                f"of type {type(action).__name__}"
            )
        option = int(action)
        if not 0 <= option < self.num_options:
            raise ValueError(f"OptionEnv.step: option {option} is out of range [0, {self.num_options})")
        return option

    # ------------------------------------------------------------------ randomness

    @property
    def np_random(self) -> np.random.Generator:  # type: ignore[override]
        """The wrapper's own generator for termination draws (seeded by ``reset(seed=...)``)."""
        if self._option_np_random is None:
            self._option_np_random, self._option_np_random_seed = seeding.np_random()
        return self._option_np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._option_np_random = value
        self._option_np_random_seed = -1

    @property
    def np_random_seed(self) -> int:  # type: ignore[override]
        """The seed of the wrapper's own generator (-1 if it was set directly)."""
        if self._option_np_random_seed is None:
            self._option_np_random, self._option_np_random_seed = seeding.np_random()
        return self._option_np_random_seed

    # ------------------------------------------------------------------ gym API

    def _to_state(self, obs: Any) -> np.ndarray:
        # Always a fresh array: the inner env may reuse its observation buffer.
        return np.array(self.options.state(obs), dtype=self._state_dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the inner env; with ``seed``, also seed the wrapper's generator (and ``options.seed`` if defined).

        :param seed: seed for the inner env, the wrapper's ``np_random`` and, if it has ``seed()``, the options
        :param options: the inner env's reset options (a gymnasium reset argument, not the option set)
        :return: the option state of the first observation and the inner env's info
        """
        if seed is not None:
            self._option_np_random, self._option_np_random_seed = seeding.np_random(seed)
            seed_options = getattr(self.options, "seed", None)
            if callable(seed_options):
                seed_options(seed)
        obs, info = self.env.reset(seed=seed, options=options)
        self._state = self._to_state(obs)
        if self._available is not None:
            self._state_mask = self._mask(self._state)
            info = {**info, "action_mask": self._state_mask.copy()}
        return self._state.copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Execute one option until it terminates (see the module docstring).

        :param action: the option index, an int in ``[0, num_options)``
        :return: (state, G, terminated, truncated, info) with ``info["option_duration"]``, ``info["discount"]``,
            ``info["option_terminated"]`` (the termination draw fired), ``info["action_mask"]`` (the options available
            at the state reached, when the options define ``available``) and the last inner info's keys
        """
        option = self._option_index(action)
        if self._state is None:
            raise gym.error.ResetNeeded("OptionEnv: call reset() before step()")
        if self._start_execution is not None:
            self._start_execution(self._state, option)
        if self.record_transitions:
            run = self._run_recorded(option)
        else:
            fused = getattr(self.options, "termination_prob_and_act", None)
            run = self._run_fused(option, fused if callable(fused) else self._termination_prob_and_act)
        state, option_return, k, fired, terminated, truncated, info, recorded = run
        if self.decision_cost:
            # Paid at the decision (the execution's first primitive step), so that the semi-MDP return and the
            # recorded per-timestep rewards of MDP value learning agree: G - c = (r_0 - c) + gamma r_1 + ...
            option_return -= self.decision_cost
            if recorded is not None:
                recorded["rewards"][0] -= self.decision_cost

        self._state = state
        info = dict(info)
        info["option_duration"] = k
        info["discount"] = self.gamma**k
        info["option_terminated"] = fired
        info["decision_cost"] = self.decision_cost
        if self._available is not None:
            # Kept for action_masks(): availability is a function of the state, computed once per state reached.
            self._state_mask = recorded["action_masks"][-1].copy() if recorded is not None else self._mask(state)
            info["action_mask"] = self._state_mask.copy()
        if recorded is not None:
            info["primitive_transitions"] = recorded
        return state.copy(), option_return, bool(terminated), bool(truncated), info

    @property
    def option_gamma(self) -> float:
        """The ``gamma`` of ``info["discount"] = gamma**k`` (``sb3_mo2.common.env_protocols``: learners check theirs)."""
        return self.gamma

    # ------------------------------------------------------------------ availability

    @property
    def has_availability(self) -> bool:
        """Whether the options define ``available(state)`` (initiation sets); else every option is always available."""
        return self._available is not None

    @property
    def availability_fn(self) -> Any:
        """The options' ``available(state) -> bool[num_options]`` method, or None (MPO's predict masks with it)."""
        return self._available

    def _mask(self, state: np.ndarray) -> np.ndarray:
        assert self._available is not None
        mask = np.asarray(self._available(state), dtype=bool)
        if mask.shape != (self.num_options,):
            raise ValueError(
                f"OptionEnv: {type(self.options).__name__}.available(state) must return {self.num_options} booleans, "
                f"got shape {mask.shape}"
            )
        if not mask.any():
            raise ValueError(
                f"OptionEnv: no option is available at state {state} ({type(self.options).__name__}.available returned "
                "all False); every state needs at least one available option"
            )
        return mask

    def action_masks(self) -> np.ndarray:
        """The options available at the current state, bool [num_options] (all True without ``options.available``).

        The method name and semantics are sb3-contrib's (``MaskablePPO``'s ``get_action_masks``); MPO reads it too.
        """
        if self._state is None:
            raise gym.error.ResetNeeded("OptionEnv: call reset() before action_masks()")
        if self._available is None:
            return self._all_available.copy()
        return self._state_mask.copy()

    # Two versions of the execution loop of the module docstring: the per-step work is a few microseconds, so each
    # keeps its locals and skips what it does not need.
    def _termination_prob_and_act(
        self, state: np.ndarray, option: int, deterministic: bool = False, draw: float | None = None
    ) -> tuple[float, np.ndarray | None]:
        # The optional one-call method of the protocol, from the two required ones.
        beta = float(self.options.termination_prob(state, option))
        if draw is not None and draw < beta:
            return beta, None
        return beta, self.options.act(state, option, deterministic=deterministic)

    def _run_fused(self, option: int, termination_prob_and_act: Any) -> _OptionRun:
        to_state, env_step = self._to_state, self.env.step
        rng, gamma, max_steps, deterministic = self.np_random, self.gamma, self.max_option_steps, self.deterministic_actions
        state, option_return, discount, k, fired = self._state, 0.0, 1.0, 0, False
        primitive_action = self.options.act(state, option, deterministic=deterministic)
        while True:
            obs, reward, terminated, truncated, info = env_step(primitive_action)
            option_return += discount * float(reward)
            discount *= gamma
            k += 1
            state = to_state(obs)
            if terminated or truncated or k >= max_steps:
                break
            draw = rng.random()
            beta, primitive_action = termination_prob_and_act(state, option, deterministic=deterministic, draw=draw)
            if draw < beta:  # decided here from beta, whatever the options' own shortcut did
                fired = True
                break
            if primitive_action is None:
                raise RuntimeError(
                    f"OptionEnv: {type(self.options).__name__}.termination_prob_and_act returned no action although the "
                    f"termination did not fire (draw {draw} >= beta {beta})"
                )
        return state, option_return, k, fired, terminated, truncated, info, None

    def _run_recorded(self, option: int) -> _OptionRun:
        act, termination_prob = self.options.act, self.options.termination_prob
        to_state, env_step = self._to_state, self.env.step
        rng, gamma, max_steps, deterministic = self.np_random, self.gamma, self.max_option_steps, self.deterministic_actions
        state, option_return, discount, k, fired = self._state, 0.0, 1.0, 0, False
        assert state is not None  # step() checked it
        states, actions, rewards, betas = [state], [], [], []
        mask = self._mask if self._available is not None else None
        masks = [mask(state)] if mask is not None else None
        while True:
            primitive_action = act(state, option, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env_step(primitive_action)
            option_return += discount * float(reward)
            discount *= gamma
            k += 1
            state = to_state(obs)
            beta = float(termination_prob(state, option))  # also at episode ends: a truncated episode bootstraps
            states.append(state)
            actions.append(np.array(primitive_action, copy=True))
            rewards.append(float(reward))
            betas.append(beta)
            if masks is not None:
                masks.append(mask(state))  # type: ignore[misc]
            if terminated or truncated or k >= max_steps:
                break
            if rng.random() < beta:
                fired = True
                break
        recorded = {
            "states": np.stack(states),
            "actions": np.stack(actions),
            "rewards": np.asarray(rewards, dtype=np.float32),
            "betas": np.asarray(betas, dtype=np.float32),
        }
        if masks is not None:
            recorded["action_masks"] = np.stack(masks)
        return state, option_return, k, fired, terminated, truncated, info, recorded

    def set_record_transitions(self, enabled: bool = True) -> None:
        """Turn ``info["primitive_transitions"]`` on or off (callable through ``VecEnv.env_method``).

        :param enabled: record the per-timestep transitions of each option execution
        """
        self.record_transitions = bool(enabled)
