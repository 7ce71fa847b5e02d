"""Small JSON result files for ``benchmarks/`` scripts: the rows, and the command line that wrote them.

RESULTS.md and the notebooks read these files; each one carries the exact command that reproduces it.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def write_result_rows(
    path: str | os.PathLike[str], script: str, argv: Sequence[str] | None, rows: list[dict[str, Any]], indent: int = 2
) -> Path:
    """Write ``{"command": ..., "rows": rows}`` to ``path`` (parent folders created).

    :param path: the JSON file to write
    :param script: the script as users run it, e.g. ``"benchmarks/exploration_depth.py"``
    :param argv: the script's arguments (without the program name); ``None``: this process's, ``sys.argv[1:]``
    :param rows: JSON-serialisable result rows
    :param indent: JSON indentation
    :return: the written path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    command = shlex.join(["python", script, *(sys.argv[1:] if argv is None else argv)])
    path.write_text(json.dumps({"command": command, "rows": rows}, indent=indent) + "\n")
    return path


__all__ = ["write_result_rows"]
