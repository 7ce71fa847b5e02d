"""``sb3-mo2 sweep``: run a sweep file on Ray Tune, or summarise a sweep's output (docs/sweeps.md).

::

    sb3-mo2 sweep SWEEP.yml [--out OUT] [--address auto|ray://host:port] [--max-concurrent N] [--resume] [--dry-run]
                            [--only KEY[,KEY...]]
    sb3-mo2 sweep summarise OUT [--results DIR [--merge]]

Building the parser imports neither Ray nor torch; only running a sweep imports Ray.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from sb3_mo2.common.arguments import positive_int

__all__ = ["build_parser", "build_summarise_parser", "main"]

_DESCRIPTION = """\
Run a sweep file (zoo_configs/sweeps/*.yml: a base config, a grid and / or a search space, seeds, a metric) as Ray
Tune trials: offline option training (MO2 / HO2 / HO2-lim) or transfer runs (MPO over options). Local Ray on this
machine by default (one trial per core with resources: {cpu: 1}); --address runs it on an existing Ray cluster.

  sb3-mo2 sweep pointmaze_alpha_cpu --max-concurrent 2      # a packaged sweep by name, or a file
  sb3-mo2 sweep my_sweep.yml --dry-run                       # list its trials, run nothing
  sb3-mo2 sweep my_sweep.yml --resume                        # finish an interrupted sweep (same --out)
  sb3-mo2 sweep summarise runs/sweeps/pointmaze_alpha_cpu    # tables: mean +- std over seeds per grid point

A sweep split over machines or sessions: run each part with --only (trial keys, as --dry-run lists them) and its own
--out, then `sb3-mo2 sweep summarise PART_OUT --results DIR --merge` adds that part's trials to the tables in DIR.
"""


def build_parser(prog: str = "sb3-mo2 sweep") -> argparse.ArgumentParser:
    """The parser of ``sb3-mo2 sweep SWEEP.yml``.

    :param prog: the program name in usage lines
    """
    parser = argparse.ArgumentParser(prog=prog, description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", help="the sweep file (YAML) or a packaged sweep's name; or 'summarise OUT' (see above)")
    parser.add_argument("--out", help="the sweep's output folder (default: runs/sweeps/<name>)")
    parser.add_argument(
        "--address",
        help="an existing Ray cluster: 'auto' (the one started with `ray start` on this machine) or ray://host:10001 "
        "(default: start Ray on this machine)",
    )
    parser.add_argument(
        "--max-concurrent", dest="max_concurrent", type=positive_int, metavar="N", help="at most N trials at once"
    )
    parser.add_argument(
        "--num-cpus", dest="num_cpus", type=positive_int, metavar="N", help="CPUs of the local Ray (default: all)"
    )
    parser.add_argument("--resume", action="store_true", help="finish the sweep in --out; finished trials are kept")
    parser.add_argument(
        "--results",
        help="a results folder to commit (e.g. benchmarks/results/sweeps/<name>): trials finished there are not rerun, "
        "each trial that finishes keeps its small files there, and the summary tables go there",
    )
    parser.add_argument("--dry-run", dest="dry_run", action="store_true", help="list the trials and exit (no Ray)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting of every trial (YAML value, e.g. total_steps=1000); recorded with the results",
    )
    parser.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="KEY[,KEY...]",
        help="run only these trials (keys as --dry-run lists them, e.g. alpha=0.4_seed1; repeat or separate by commas)",
    )
    parser.add_argument("--verbose", type=int, choices=[0, 1, 2], default=1, help="Tune's verbosity (default: 1)")
    return parser


def build_summarise_parser(prog: str = "sb3-mo2 sweep summarise") -> argparse.ArgumentParser:
    """The parser of ``sb3-mo2 sweep summarise OUT``.

    :param prog: the program name in usage lines
    """
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Tables of a sweep's finished trials: mean +- std over seeds per grid point, written to OUT/summary.csv, "
        "OUT/summary.json and OUT/trials.csv (one row per trial, with its node).",
    )
    parser.add_argument("out", help="the sweep's output folder (its --out)")
    parser.add_argument("--results", help="also copy the three files here (e.g. benchmarks/results/sweeps/<name>)")
    parser.add_argument(
        "--merge",
        action="store_true",
        help="keep the trials already in --results (its trials.csv, the same sweep) that OUT does not hold, and "
        "write the tables of both: a sweep run in parts (--only) or resumed on another machine",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sb3-mo2 sweep``.

    :param argv: the arguments after ``sb3-mo2 sweep`` (default: ``sys.argv[1:]``)
    :return: the exit status
    """
    from sb3_mo2.sweeps.runner import MissingRayError

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] in (["summarise"], ["summarize"]):
            args = build_summarise_parser().parse_args(argv[1:])
            from sb3_mo2.sweeps.summary import summarise_sweep

            summarise_sweep(args.out, args.results, merge=args.merge)
            return 0
        args = build_parser().parse_args(argv)
        from sb3_mo2.sweeps.spec import load_sweep

        only = [key.strip() for item in args.only for key in item.split(",") if key.strip()]
        spec = load_sweep(args.sweep, args.overrides, only=only or None)
        out = args.out or f"runs/sweeps/{spec.name}"
        if args.dry_run:
            from sb3_mo2.sweeps.runner import describe_sweep

            print(describe_sweep(spec, out))
            return 0
        from sb3_mo2.sweeps.runner import command_line, run_sweep

        command = command_line([a for a in argv if a != "--resume"] + (["--out", out] if not args.out else []))
        return run_sweep(
            spec,
            out,
            address=args.address,
            max_concurrent=args.max_concurrent,
            resume=args.resume,
            num_cpus=args.num_cpus,
            verbose=args.verbose,
            command=command,
            results=args.results,
        )
    except (MissingRayError, OSError, ValueError, TypeError) as exc:  # one line: the install hint, a bad sweep file, ...
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
