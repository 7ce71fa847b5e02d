"""Validation of numeric settings shared by the offline trainer and MPO: one rule, one wording of the error.

An integer setting accepts ints (numpy's too) and integer-valued floats (yaml reads ``1e6`` as a float); it rejects
bools, strings and fractions. A float setting must be finite. Each error is one line that names the setting.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Literal, overload

__all__ = ["check_float", "check_int"]


@overload
def check_int(name: str, value: Any, minimum: int | None = None, allow_none: Literal[False] = False) -> int: ...
@overload
def check_int(name: str, value: Any, minimum: int | None = None, *, allow_none: bool) -> int | None: ...
def check_int(name: str, value: Any, minimum: int | None = None, allow_none: bool = False) -> int | None:
    """``value`` as an int; integer-valued floats are accepted, fractions, bools and strings are not.

    :param name: the setting's name, as the error message should call it
    :param value: the value given
    :param minimum: the smallest accepted value (``None``: no bound)
    :param allow_none: accept ``None`` (and return it)
    :raises ValueError: naming the setting and the value
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if not isinstance(value, numbers.Integral) and not (math.isfinite(value) and float(value).is_integer()):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)  # type: ignore[call-overload]  # typeshed's numbers.Real declares no __int__ (float has one)


@overload
def check_float(
    name: str, value: Any, minimum: float | None = None, positive: bool = False, allow_none: Literal[False] = False
) -> float: ...
@overload
def check_float(
    name: str, value: Any, minimum: float | None = None, positive: bool = False, *, allow_none: bool
) -> float | None: ...
def check_float(
    name: str, value: Any, minimum: float | None = None, positive: bool = False, allow_none: bool = False
) -> float | None:
    """``value`` as a finite float (``nan`` and ``inf`` are rejected), optionally ``> 0`` or ``>= minimum``.

    :param name: the setting's name, as the error message should call it
    :param value: the value given
    :param minimum: the smallest accepted value (``None``: no bound)
    :param positive: require ``value > 0``
    :param allow_none: accept ``None`` (and return it)
    :raises ValueError: naming the setting and the value
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value
