"""The registry of walkers: what drives a body along a commanded world direction, by the name of the state layout it
drives (:data:`sb3_mo2.data.states.STATE_LAYOUTS`).

The scripted corridor options (:class:`sb3_mo2.options.corridor.CorridorOptions`) of a layout whose bodies walk (the
ant maze's ``"ant"``) command its walker towards the corridor's next point; the ant's is registered from
:mod:`sb3_mo2.ant` (:func:`sb3_mo2.ant.registration.register_ant`), by entry point, so that the options import
no domain package. A walker entry provides:

- ``default_action_scale``: the scale of the walker's actions when the caller gives none;
- ``check_action_scale(scale) -> float``: the scale checked (a one-line ``ValueError`` otherwise);
- ``load()``: the walker (an object with ``act(proprio, direction, deterministic=..., rng=...)``, as
  :class:`sb3_mo2.ant.walker.AntWalker`), its packaged weights loaded.
"""

from __future__ import annotations

from typing import Any

from sb3_mo2.common.entry_points import EntryPointRegistry

__all__ = ["WALKERS", "register_walker", "walker"]

#: state layout -> walker entry
WALKERS = EntryPointRegistry("walker")


def register_walker(layout: str, entry: Any) -> None:
    """Add (or replace) the walker of a state layout.

    :param layout: the layout's name (e.g. ``"ant"``)
    :param entry: an entry point ``"module:attribute"`` (loaded on first use), or the entry object
    """
    WALKERS.register(layout, entry)


def walker(layout: str) -> Any:
    """The walker entry of a state layout (its module is imported on the first call).

    :param layout: a registered layout
    :raises ValueError: no walker is registered for it
    """
    return WALKERS.get(layout)
