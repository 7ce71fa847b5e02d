"""argparse pieces shared by the command lines (``sb3-mo2``, ``sb3-mo2 sweep``): help formatters and argument types whose
errors are one line naming the bound."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["EpilogHelpFormatter", "HelpFormatter", "finite_float", "int_at_least", "non_negative_int", "positive_int"]


class HelpFormatter(argparse.HelpFormatter):
    """Shows each option's default unless its help text already describes it (or it has none worth showing)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            "default" in text.lower()
            or not action.option_strings
            or action.default is None
            or action.default is False
            or action.default == argparse.SUPPRESS
            or isinstance(action, argparse._VersionAction)
        ):
            return text
        return f"{text} (default: %(default)s)"


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum`` (one-line error naming the bound otherwise).

    :param minimum: the smallest accepted value
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return value

    return parse


#: argparse type: an integer >= 1
positive_int = int_at_least(1)
#: argparse type: an integer >= 0
non_negative_int = int_at_least(0)


def finite_float(text: str) -> float:
    """argparse type: a finite number (no nan / inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


class EpilogHelpFormatter(argparse.RawDescriptionHelpFormatter, HelpFormatter):
    """:class:`HelpFormatter` that keeps the line breaks of the description and the epilog (a list of columns)."""
