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


def print_table_header(columns: Sequence[str]) -> None:
    """Print a markdown table's header line and its rule.

    :param columns: the column titles
    """
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))


def print_table_row(cells: Sequence[Any]) -> None:
    """Print one markdown table row at once (flushed: the rows of a long measurement appear as they are measured).

    :param cells: the row's cells, formatted already (``str`` of anything else)
    """
    print("| " + " | ".join(str(cell) for cell in cells) + " |", flush=True)


__all__ = ["print_table_header", "print_table_row", "write_result_rows"]
