"""A package's names imported on first access (PEP 562), so that importing the package stays cheap."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

__all__ = ["LazyExports"]


class LazyExports:
    """The lazily imported names of a package: its ``__getattr__`` and ``__dir__`` call :meth:`attribute` and
    :meth:`names`.

    :param namespace: the package's ``globals()`` (a name, once imported, is kept there)
    :param exports: public name -> the module that defines it
    """

    def __init__(self, namespace: dict[str, Any], exports: Mapping[str, str]) -> None:
        self.namespace = namespace
        self.exports = dict(exports)

    def attribute(self, name: str) -> Any:
        """The exported ``name``, imported from its module on the first access.

        :raises AttributeError: not an exported name (as for any module)
        """
        module_name = self.exports.get(name)
        if module_name is None:
            raise AttributeError(f"module {self.namespace['__name__']!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module_name), name)
        self.namespace[name] = value
        return value

    def names(self) -> list[str]:
        """The package's public names (its ``__all__``), sorted."""
        return sorted(self.namespace["__all__"])
