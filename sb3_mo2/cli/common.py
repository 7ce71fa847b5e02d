"""What the commands of ``sb3-mo2`` share: their sub-parsers, the picture-path check and the torch thread count."""

from __future__ import annotations

import argparse
from pathlib import Path

from sb3_mo2.common.arguments import EpilogHelpFormatter, HelpFormatter, positive_int

__all__ = [
    "DEFAULT_NUM_THREADS",
    "PICTURE_SUFFIXES",
    "add_no_progress",
    "add_num_threads",
    "add_overwrite",
    "add_parser",
    "check_picture_path",
    "set_num_threads",
]

#: picture formats matplotlib writes without extra packages
PICTURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")
#: the torch CPU threads of a command without ``--num-threads``
DEFAULT_NUM_THREADS = 1


def add_parser(
    sub: argparse._SubParsersAction, name: str, help_text: str, epilog: str | None = None
) -> argparse.ArgumentParser:
    """A command's sub-parser: its help as the description, defaults shown, an epilog's line breaks kept.

    :param sub: the ``add_subparsers`` action of ``sb3-mo2``
    :param name: the command
    :param help_text: its one-line help
    :param epilog: text after the flags (``None``: none)
    """
    formatter = EpilogHelpFormatter if epilog else HelpFormatter
    return sub.add_parser(name, help=help_text, description=help_text, epilog=epilog, formatter_class=formatter)


def check_picture_path(path: str, what: str) -> None:
    """Refuse, before the long part of a command, a picture path without a picture suffix or that cannot be written.

    :param path: the picture's path
    :param what: the flag, as the error names it
    """
    from sb3_mo2.common.outputs import check_output_file

    if Path(path).suffix.lower() not in PICTURE_SUFFIXES:
        raise ValueError(f"{what} {path!r} needs a picture suffix ({', '.join(PICTURE_SUFFIXES)})")
    check_output_file(path, what=what)


def add_overwrite(p: argparse.ArgumentParser, help_text: str) -> None:
    """The ``--overwrite`` flag of a command that would otherwise refuse to replace earlier results.

    :param p: the command's parser
    :param help_text: what it replaces
    """
    p.add_argument("--overwrite", action="store_true", help=help_text)


def add_no_progress(p: argparse.ArgumentParser, help_text: str = "no progress bar") -> None:
    """The ``--no-progress`` flag.

    :param p: the command's parser
    :param help_text: its help
    """
    p.add_argument("--no-progress", action="store_true", help=help_text)


def add_num_threads(p: argparse.ArgumentParser) -> None:
    """The ``--num-threads`` flag of the commands that train."""
    p.add_argument(
        "--num-threads",
        type=positive_int,
        default=DEFAULT_NUM_THREADS,
        help="torch CPU threads (default 1: the option networks are small, and more threads mostly contend)",
    )


def set_num_threads(n: int) -> None:
    """``torch.set_num_threads(n)`` (torch is imported here, when a command runs)."""
    import torch

    if n < 1:
        raise ValueError(f"--num-threads must be >= 1, got {n}")
    torch.set_num_threads(n)
