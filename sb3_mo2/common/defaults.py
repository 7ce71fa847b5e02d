"""Defaults shared by several layers, each in one place."""

from __future__ import annotations

__all__ = ["DEFAULT_GAMMA"]

#: The discount per primitive step when none is given: OptionEnv's option returns, MPO, its replay buffers and the
#: transfer harness (SB3's own default). The transfer mazes need 0.999 (docs/transfer.md); the zoo entries set it.
DEFAULT_GAMMA = 0.99
