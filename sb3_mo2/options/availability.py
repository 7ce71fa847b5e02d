"""Option availability (initiation sets) for options that do not define their own, e.g. options learnt offline.

``OptionEnv`` reports ``options.available(state)`` and ``MPO`` masks the unavailable options (see
:mod:`sb3_mo2.envs.option_env`). Scripted options know where they can move (:class:`~sb3_mo2.options.corridor.
CorridorOptions`); learnt options do not, and the offline objective does not define initiation sets. This module gives
them one rule, chosen to be computable from the options alone:

- ``"controller"`` (controller support): option o is available at s where the offline controller pi^C(o | s) puts at
  least ``min_prob`` on it (the most probable option always is). pi^C was fitted to the hindsight posterior over the
  dataset's behaviour, so an option it never picks at s is one the data never executed from there: its pi^L has not
  been trained for that state and, at the maze's dead ends, it is typically the one pushing into the wall.
- ``"continuation"`` (the option would run on): option o is available at s where its termination probability
  beta(s, o) is below ``max_beta`` (the option with the lowest beta always is). An option whose termination fires at
  once from s ends after one primitive step: a no-op, whose semi-MDP target gamma^k V(s') with k = 1 and s' ~ s lets
  critic noise compound in a self-loop (``benchmarks/RESULTS.md``, "What makes MPO learn on the transfer mazes"). Only
  ``termination_prob`` is needed, so it fits any options that follow the protocol.

- ``"support"`` (the data went there; :mod:`sb3_mo2.options.support`): for options that walk a heading (heading-frame
  AntMaze options), option k is available where the point ``lookahead`` ahead along its heading lies in the x, y
  support of the offline data (``"support:<lookahead>"`` or ``"support:<lookahead>:<min_share>"``). It needs the
  options' ``option_headings`` and ``position_support``, which the offline trainer saves with heading-frame options.

Rules combine with ``+`` (``"support+controller:0.1"``): an option is available where every rule allows it; where
their intersection is empty, the first rule's choice holds.

``with_availability(options, rule)`` wraps an options object and adds ``available``; everything else is delegated
unchanged, so executions are identical to those of the unwrapped options.

``with_unavailable_termination(options)`` (``OptionEnv(terminate_unavailable=True)``) also ends an execution where
its option stops being available: the option has left its initiation set. Learnt ant options whose beta never fires
walk into the wall at a corridor's end, where pi^C would not start them (benchmarks/RESULTS.md, "AntMaze: options that
walk, hold a heading and stay off the walls"); an option that may not start at a state does not continue through it
either.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_mo2.options.wrapping import OptionsWrapper

#: Default probability threshold of the ``"controller"`` rule.
DEFAULT_MIN_CONTROLLER_PROB = 0.05
#: Default termination-probability threshold of the ``"continuation"`` rule.
DEFAULT_MAX_CONTINUATION_BETA = 0.5
AVAILABILITY_RULES = ("controller", "continuation", "support")


class WithAvailability(OptionsWrapper):
    """An options object plus an ``available(state)`` method; every other attribute is the wrapped object's.

    :param options: the options (anything that follows OptionEnv's options protocol)
    :param available: ``available(state) -> bool[num_options]``
    :param description: how the availability is decided (shown in ``repr``)
    """

    def __init__(self, options: Any, available: Callable[[np.ndarray], np.ndarray], description: str = "custom") -> None:
        super().__init__(options)
        self._available_fn = available
        self.availability_rule = description

    def available(self, state: np.ndarray) -> np.ndarray:
        """Which options may start at ``state``, bool [num_options]."""
        return np.asarray(self._available_fn(state), dtype=bool)

    def __repr__(self) -> str:
        return f"WithAvailability({self.options!r}, rule={self.availability_rule!r})"


def controller_support(options: Any, min_prob: float = DEFAULT_MIN_CONTROLLER_PROB) -> Callable[[np.ndarray], np.ndarray]:
    """The ``"controller"`` rule: available where pi^C(o | s) >= ``min_prob``, and always the most probable option.

    :param options: options with ``controller_probs(state) -> [num_options]`` (e.g. :class:`OptionPolicy`)
    :param min_prob: the probability threshold, in (0, 1]
    :return: ``available(state) -> bool[num_options]``
    """
    if not callable(getattr(options, "controller_probs", None)):
        raise TypeError(
            f"the 'controller' availability rule needs options with controller_probs(state) (an offline controller pi^C); "
            f"{type(options).__name__} has none"
        )
    if not 0.0 < float(min_prob) <= 1.0:
        raise ValueError(f"the 'controller' availability rule needs 0 < min_prob <= 1, got {min_prob}")
    threshold = float(min_prob)

    def available(state: np.ndarray) -> np.ndarray:
        probs = np.asarray(options.controller_probs(state), dtype=np.float64)
        mask = probs >= threshold
        mask[int(np.argmax(probs))] = True
        return mask

    return available


def continuation_support(options: Any, max_beta: float = DEFAULT_MAX_CONTINUATION_BETA) -> Callable[[np.ndarray], np.ndarray]:
    """The ``"continuation"`` rule: available where beta(s, o) < ``max_beta``, and always the option with the lowest beta.

    :param options: options with ``termination_prob(state, option)`` and ``num_options`` (OptionEnv's protocol)
    :param max_beta: the termination-probability threshold, in (0, 1]
    :return: ``available(state) -> bool[num_options]``
    """
    if not callable(getattr(options, "termination_prob", None)) or not hasattr(options, "num_options"):
        raise TypeError(
            f"the 'continuation' availability rule needs options with termination_prob(state, option) and num_options; "
            f"{type(options).__name__} has not"
        )
    if not 0.0 < float(max_beta) <= 1.0:
        raise ValueError(f"the 'continuation' availability rule needs 0 < max_beta <= 1, got {max_beta}")
    threshold, num_options = float(max_beta), int(options.num_options)

    def available(state: np.ndarray) -> np.ndarray:
        betas = np.array([options.termination_prob(state, o) for o in range(num_options)], dtype=np.float64)
        mask = betas < threshold
        mask[int(np.argmin(betas))] = True
        return mask

    return available


def with_availability(options: Any, rule: str | Callable[[np.ndarray], np.ndarray]) -> WithAvailability:
    """Wrap ``options`` with an availability rule.

    :param options: the options
    :param rule: ``"controller"`` / ``"controller:<min_prob>"``, ``"continuation"`` / ``"continuation:<max_beta>"``,
        ``"support"`` / ``"support:<lookahead>[:<min_share>]"`` (see the module docstring), several of them joined by
        ``+``, or a callable ``available(state) -> bool[num_options]``
    :return: the wrapped options
    """
    if callable(rule):
        return WithAvailability(options, rule, getattr(rule, "__name__", "custom"))
    if not isinstance(rule, str):
        raise TypeError(f"availability must be a rule name or a callable, got {type(rule).__name__}")
    parts = [part.strip() for part in rule.split("+")]
    if len(parts) == 1:
        available, description = _parse_rule(options, parts[0])
        return WithAvailability(options, available, description)
    rules = [_parse_rule(options, part) for part in parts]

    def combined(state: np.ndarray) -> np.ndarray:
        masks = [np.asarray(fn(state), dtype=bool) for fn, _ in rules]
        mask = np.logical_and.reduce(masks)
        return mask if mask.any() else masks[0]

    return WithAvailability(options, combined, "+".join(description for _, description in rules))


def _parse_rule(options: Any, rule: str) -> tuple[Callable[[np.ndarray], np.ndarray], str]:
    """One rule string -> (``available`` function, canonical description)."""
    name, _, argument = rule.partition(":")
    if name not in AVAILABILITY_RULES:
        raise ValueError(f"unknown availability rule {rule!r}; known: {', '.join(AVAILABILITY_RULES)} (or a callable)")
    if name == "support":
        from sb3_mo2.options.support import DEFAULT_SUPPORT_LOOKAHEAD, DEFAULT_SUPPORT_MIN_SHARE, heading_support

        values = argument.split(":") if argument else []
        try:
            numbers = [float(v) for v in values]
        except ValueError:
            raise ValueError(f"availability rule {rule!r}: expected support:<lookahead>[:<min_share>]") from None
        if len(numbers) > 2:
            raise ValueError(f"availability rule {rule!r}: expected support:<lookahead>[:<min_share>]")
        lookahead = numbers[0] if numbers else DEFAULT_SUPPORT_LOOKAHEAD
        min_share = numbers[1] if len(numbers) > 1 else DEFAULT_SUPPORT_MIN_SHARE
        return heading_support(options, lookahead, min_share), f"support:{lookahead:g}:{min_share:g}"
    try:
        threshold = float(argument) if argument else None
    except ValueError:
        raise ValueError(f"availability rule {rule!r}: {argument!r} is not a probability") from None
    if name == "controller":
        min_prob = DEFAULT_MIN_CONTROLLER_PROB if threshold is None else threshold
        return controller_support(options, min_prob), f"controller:{min_prob:g}"
    max_beta = DEFAULT_MAX_CONTINUATION_BETA if threshold is None else threshold
    return continuation_support(options, max_beta), f"continuation:{max_beta:g}"


class WithUnavailableTermination(OptionsWrapper):
    """Options whose executions also terminate (beta = 1) at every state where the running option is not available.

    :param options: options with ``available(state)`` (e.g. :func:`with_availability`'s result, or scripted options)
    """

    def __init__(self, options: Any) -> None:
        if not callable(getattr(options, "available", None)):
            raise ValueError(
                "terminating unavailable options needs options with available(state): give OptionEnv an availability "
                "rule (e.g. availability='controller:0.2')"
            )
        super().__init__(options)
        self.unavailable_terminations = 0  # executions ended by the rule (a diagnostic)

    def _left(self, state: np.ndarray, option: int) -> bool:
        if bool(np.asarray(self.options.available(state), dtype=bool)[int(option)]):
            return False
        self.unavailable_terminations += 1
        return True

    def termination_prob(self, state: np.ndarray, option: int) -> float:
        """1 where ``option`` is not available at ``state``, else the wrapped options' beta(state, option)."""
        return 1.0 if self._left(state, option) else float(self.options.termination_prob(state, option))

    def termination_prob_and_act(
        self, state: np.ndarray, option: int, deterministic: bool = False, draw: float | None = None
    ) -> tuple[float, np.ndarray | None]:
        """OptionEnv's one-call method: ``(1, None)`` where unavailable, else the wrapped options' (or the two calls)."""
        if self._left(state, option):
            return 1.0, None
        return self._wrapped_termination_prob_and_act(state, option, deterministic, draw)

    def __repr__(self) -> str:
        return f"WithUnavailableTermination({self.options!r})"


def with_unavailable_termination(options: Any) -> WithUnavailableTermination:
    """Wrap ``options`` so that an execution also ends where its option is not available (see the module docstring)."""
    return WithUnavailableTermination(options)


__all__ = [
    "AVAILABILITY_RULES",
    "DEFAULT_MAX_CONTINUATION_BETA",
    "DEFAULT_MIN_CONTROLLER_PROB",
    "WithAvailability",
    "WithUnavailableTermination",
    "continuation_support",
    "controller_support",
    "with_availability",
    "with_unavailable_termination",
]
