"""The parser of ``sb3-mo2`` and :func:`main`, which runs a command (``transfer`` and ``sweep`` go to their own parsers)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from sb3_mo2.cli.collect import add_collect, add_record, run_collect, run_record
from sb3_mo2.cli.common import add_parser
from sb3_mo2.cli.evaluate_options import add_evaluate_options, run_evaluate_options
from sb3_mo2.cli.quickstart import add_quickstart, run_quickstart
from sb3_mo2.cli.train_options import add_train_options, run_train_options
from sb3_mo2.common.arguments import HelpFormatter

__all__ = ["build_parser", "main"]

#: The commands with a parser of their own, listed for ``sb3-mo2 --help``: their help, and that of their arguments.
#: :func:`main` hands ``sb3-mo2 transfer ...`` to the experiment's parser and ``sb3-mo2 sweep ...`` to
#: :mod:`sb3_mo2.sweeps.cli`, which import torch (Ray) only when they run.
HANDED_OVER = {
    "transfer": (
        "the online transfer experiment (paper Figure 4): run (MPO over frozen options), flat (SAC / TQC baselines), "
        "routes, summarise (table over seeds), plot (the figure); `sb3-mo2 transfer --help` for each",
        "the transfer command and its arguments (their defaults: sb3-mo2 transfer CMD --help)",
    ),
    "sweep": (
        "a sweep file (zoo_configs/sweeps/) as Ray Tune trials, on this machine or a Ray cluster (--address); "
        "`sb3-mo2 sweep summarise OUT` for its tables; `sb3-mo2 sweep --help` for the flags (needs the sweep extra)",
        "the sweep file and its flags (their defaults: sb3-mo2 sweep --help), or summarise OUT",
    ),
}


def hand_over(command: str, rest: Sequence[str]) -> int:
    """Run ``sb3-mo2 transfer ...`` or ``sb3-mo2 sweep ...`` with the parser of the experiment or of the sweeps.

    :param command: ``"transfer"`` or ``"sweep"``
    :param rest: the arguments after the command
    :return: the exit code
    """
    if command == "transfer":
        from sb3_mo2.experiments.transfer.cli import main as transfer_main

        return transfer_main(list(rest), prog=("sb3-mo2", "transfer"))
    from sb3_mo2.sweeps.cli import main as sweep_main

    return sweep_main(list(rest))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sb3-mo2``."""
    from sb3_mo2.version import __version__

    parser = argparse.ArgumentParser(
        prog="sb3-mo2", description="MO2 / HO2 options for Stable-Baselines3", formatter_class=HelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"sb3-mo2 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    add_collect(sub)
    add_record(sub)
    add_quickstart(sub)
    add_train_options(sub)
    add_evaluate_options(sub)
    for command, (help_text, rest_help) in HANDED_OVER.items():
        add_parser(sub, command, help_text).add_argument("rest", nargs=argparse.REMAINDER, help=rest_help)
    return parser


_COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "collect": run_collect,
    "record": run_record,
    "quickstart": run_quickstart,
    "train-options": run_train_options,
    "evaluate-options": run_evaluate_options,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sb3-mo2`` console script.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: the exit code
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] and argv[0] in HANDED_OVER:  # their own parsers: `sb3-mo2 transfer run --help` shows run's flags
        return hand_over(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    try:
        if args.command in HANDED_OVER:
            return hand_over(args.command, args.rest)
        return _COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C); files written before were kept", file=sys.stderr)
        return 130
    except (OSError, ValueError, TypeError, NotImplementedError) as exc:
        # (OSError covers FileNotFoundError, FileExistsError, NotADirectoryError, PermissionError and OutputError)
        print(f"error: {exc}", file=sys.stderr)
        return 1
