"""A registry of named objects given by entry point strings (``"module:attribute"``), loaded on first use.

As gymnasium names env constructors, so that a registry, and the code that looks names up in it, import no package
that registers into it: the domain packages (:mod:`sb3_mo2.ant`) register their pieces here by name, and the options
find them by name (:mod:`sb3_mo2.common.input_transforms`, :mod:`sb3_mo2.common.walkers`).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["EntryPointRegistry"]


class EntryPointRegistry:
    """Names -> objects, each given as an entry point ``"module:attribute"`` (imported on its first lookup) or as the
    object itself.

    :param what: what an entry is, for error messages (e.g. ``"frame transform"``)
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self._entries: dict[str, Any] = {}

    def register(self, name: str, target: Any) -> None:
        """Add (or replace) an entry.

        :param name: its name
        :param target: an entry point ``"module:attribute"`` (loaded on first use), or the object
        :raises ValueError: an entry point string without ``module:attribute``
        """
        if isinstance(target, str) and ":" not in target:
            raise ValueError(f"{self.what} {name!r}: entry point must be 'module:attribute', got {target!r}")
        self._entries[name] = target

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._entries)

    def get(self, name: str) -> Any:
        """The object registered under ``name`` (its module is imported on the first lookup).

        :param name: a registered name
        :raises ValueError: nothing has that name (the message lists the registered ones)
        """
        target = self._entries.get(name)
        if target is None:
            known = ", ".join(self._entries) or "none"
            raise ValueError(f"no {self.what} {name!r} is registered (registered: {known})")
        if isinstance(target, str):
            module, _, attribute = target.partition(":")
            target = self._entries[name] = getattr(importlib.import_module(module), attribute)
        return target
