"""``OptionsWrapper``: the base of wrappers that add or change one part of the options protocol and delegate the rest."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["OptionsWrapper"]


class OptionsWrapper:
    """Delegates every attribute it does not define to the wrapped options (``num_options``, ``act``, ``seed``, ...).

    :param options: the options (anything that follows OptionEnv's options protocol)
    """

    def __init__(self, options: Any) -> None:
        self.options = options

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes not found on the wrapper itself: the whole protocol of the wrapped options.
        if name == "options":  # not yet set (e.g. during unpickling): avoid infinite recursion
            raise AttributeError(name)
        return getattr(self.options, name)

    def _wrapped_termination_prob_and_act(
        self, state: np.ndarray, option: int, deterministic: bool = False, draw: float | None = None
    ) -> tuple[float, np.ndarray | None]:
        """The wrapped options' ``termination_prob_and_act`` when they have it, else the same from the two calls."""
        fused = getattr(self.options, "termination_prob_and_act", None)
        if callable(fused):
            return fused(state, option, deterministic=deterministic, draw=draw)
        beta = float(self.options.termination_prob(state, option))
        if draw is not None and draw < beta:
            return beta, None
        return beta, self.options.act(state, option, deterministic=deterministic)
