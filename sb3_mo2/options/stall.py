"""Stall termination: end an option execution that has stopped moving (an execution-time addition to the paper).

Options learnt offline meet states at transfer that the data barely has; at the dead-end spawn of the transfer mazes
(the agent at rest facing walls) some of them keep pushing into a wall and their termination never fires, so one
execution burns up to ``max_option_steps`` primitive steps standing still (benchmarks/RESULTS.md, "Exploration depth:
how far the options carry a random controller"). The paper's objective has no term for this (the data never stands
still against a wall), and this module does not change it: :func:`with_stall_termination` wraps frozen options so that
``termination_prob`` returns 1 once the agent's position has moved less than ``min_distance`` over the last ``window``
steps of the running execution. The history restarts at every execution (``OptionEnv`` calls ``start(state, option)``,
which the wrapper defines and forwards).

Use it through ``OptionEnv(env, options, stall_termination=(50, 0.05))`` or wrap the options yourself; everything
but ``termination_prob`` / ``termination_prob_and_act`` / ``start`` is the wrapped object's.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_mo2.options.wrapping import OptionsWrapper

#: (window in primitive steps, minimum distance in the env's position units): 5 cm over 50 steps, the stalled-option
#: criterion of the exploration metrics (docs/metrics.md)
DEFAULT_STALL = (50, 0.05)

__all__ = ["DEFAULT_STALL", "WithStallTermination", "parse_stall_termination", "with_stall_termination"]


class WithStallTermination(OptionsWrapper):
    """Options whose executions also terminate when the position stops changing.

    :param options: the options (anything that follows OptionEnv's options protocol)
    :param window: the number of primitive steps over which progress is measured
    :param min_distance: an execution that moved less than this (Euclidean, over ``position_dims``) in the last
        ``window`` steps terminates
    :param position_dims: which option-state dims hold the position (both maze layouts start with x, y)
    """

    def __init__(
        self,
        options: Any,
        window: int = DEFAULT_STALL[0],
        min_distance: float = DEFAULT_STALL[1],
        position_dims: Sequence[int] = (0, 1),
    ) -> None:
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
            raise ValueError(f"stall termination: window must be an int >= 1, got {window!r}")
        if not (isinstance(min_distance, (int, float)) and math.isfinite(min_distance) and min_distance > 0):
            raise ValueError(f"stall termination: min_distance must be a positive number, got {min_distance!r}")
        super().__init__(options)
        self.window = int(window)
        self.min_distance = float(min_distance)
        self.position_dims = [int(d) for d in position_dims]
        self._history: deque[np.ndarray] = deque(maxlen=self.window + 1)
        self._option: int | None = None
        self.stall_terminations = 0  # executions ended by the stall rule (a diagnostic)

    def start(self, state: np.ndarray, option: int) -> None:
        """Begin an execution of ``option`` at ``state`` (forwarded to the wrapped options' ``start`` if any)."""
        self._history.clear()
        self._history.append(np.asarray(state, dtype=np.float64)[self.position_dims].copy())
        self._option = int(option)
        inner = getattr(self.options, "start", None)
        if callable(inner):
            inner(state, option)

    def _stalled(self, state: np.ndarray, option: int) -> bool:
        if self._option != int(option):  # called without start(): begin a history for this option here
            self._history.clear()
            self._option = int(option)
        position = np.asarray(state, dtype=np.float64)[self.position_dims]
        self._history.append(position.copy())
        if len(self._history) <= self.window:
            return False
        return float(np.linalg.norm(position - self._history[0])) < self.min_distance

    def termination_prob(self, state: np.ndarray, option: int) -> float:
        """1 when the execution has stalled, else the wrapped options' beta(state, option)."""
        if self._stalled(state, option):
            self.stall_terminations += 1
            return 1.0
        return float(self.options.termination_prob(state, option))

    def termination_prob_and_act(
        self, state: np.ndarray, option: int, deterministic: bool = False, draw: float | None = None
    ) -> tuple[float, np.ndarray | None]:
        """OptionEnv's one-call method: ``(1, None)`` when stalled, else the wrapped options' (or the two calls)."""
        if self._stalled(state, option):
            self.stall_terminations += 1
            return 1.0, None
        return self._wrapped_termination_prob_and_act(state, option, deterministic, draw)

    def __repr__(self) -> str:
        return f"WithStallTermination({self.options!r}, window={self.window}, min_distance={self.min_distance})"


def with_stall_termination(options: Any, stall: Sequence[Any] | bool | None = True) -> Any:
    """Wrap ``options`` with stall termination.

    :param options: the options
    :param stall: ``(window, min_distance)``, or ``True`` for :data:`DEFAULT_STALL`; ``None`` / ``False`` returns the
        options unchanged
    """
    if stall is None or stall is False:
        return options
    if stall is True:
        stall = DEFAULT_STALL
    try:
        window, min_distance = stall  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"stall_termination must be (window, min_distance) or True, got {stall!r}") from None
    return WithStallTermination(options, window, min_distance)


def parse_stall_termination(text: str) -> tuple[int, float]:
    """``"WINDOW,DISTANCE"`` (a command line flag, e.g. ``"50,0.05"``) as ``(window, min_distance)``.

    :param text: the flag's value
    :raises ValueError: one line naming the value when it is not two numbers separated by a comma
    """
    try:
        window, distance = text.split(",")
        return int(window), float(distance)
    except ValueError:
        raise ValueError(f"stall termination must be WINDOW,DISTANCE (e.g. 50,0.05), got {text!r}") from None
