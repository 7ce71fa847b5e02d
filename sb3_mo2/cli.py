"""The ``sb3-mo2`` command line: ``collect``, ``quickstart`` and the option-training commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_mo2.data.collect import DEFAULT_POINTMAZE_DATASET_ID


def _add_collect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="collect a D4RL-style maze dataset into Minari's format")
    p.add_argument("env", help="which collector: pointmaze-large (or antmaze-large-diverse, with the ant walker)")
    p.add_argument("--steps", type=int, default=1_000_000, help="environment steps to collect (D4RL Maze2D: 4000000)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--dataset-id", default=None, help=f"Minari dataset id (pointmaze default: {DEFAULT_POINTMAZE_DATASET_ID})")
    p.add_argument("--noise", type=float, default=0.5, help="std of the Gaussian action noise (D4RL noisy datasets: 0.5)")
    p.add_argument("--max-episode-steps", type=int, default=1000, help="truncate a goal-to-goal trip after this many steps")
    p.add_argument("--overwrite", action="store_true", help="replace an existing local dataset with the same id")
    p.add_argument("--plot", default=None, help="also save a picture of the dataset over the maze to this PNG path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_collect(args: argparse.Namespace) -> int:
    from sb3_mo2.data.collect import SUPPORTED_COLLECTORS, collect, datasets_root

    known = {*SUPPORTED_COLLECTORS, "antmaze-large-diverse"}
    if args.env not in known:
        print(f"error: no collector for {args.env!r}; supported: {', '.join(sorted(known))}", file=sys.stderr)
        return 2
    kwargs = {
        "n_steps": args.steps,
        "seed": args.seed,
        "noise": args.noise,
        "max_episode_steps": args.max_episode_steps,
        "progress_bar": not args.no_progress,
        "overwrite": args.overwrite,
    }
    if args.dataset_id is not None:
        kwargs["dataset_id"] = args.dataset_id
    dataset = collect(args.env, **kwargs)
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps under {datasets_root()}")
    if args.plot:
        from sb3_mo2.data.plotting import plot_dataset

        print(f"picture: {plot_dataset(dataset, args.plot)}")
    return 0


def _add_quickstart(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("quickstart", help="the main job on an embedded default (CPU-sized)")
    p.add_argument("--output-dir", default="quickstart_output", help="where pictures and files are written")
    p.add_argument("--steps", type=int, default=100_000, help="dataset size in environment steps")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--dataset-id", default="sb3_mo2/pointmaze-large-quickstart-v0", help="Minari id of the quickstart dataset")


def _run_quickstart(args: argparse.Namespace) -> int:
    import minari

    from sb3_mo2.data.collect import collect_pointmaze_dataset, datasets_root
    from sb3_mo2.data.plotting import plot_dataset

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    print(f"[1/2] collecting {args.steps} Maze2D-large steps into {args.dataset_id} ({datasets_root()})")
    if args.dataset_id in minari.list_local_datasets():
        print(f"      {args.dataset_id} exists already: reusing it (delete it with `minari delete {args.dataset_id}`)")
        dataset = minari.load_dataset(args.dataset_id)
    else:
        dataset = collect_pointmaze_dataset(args.dataset_id, n_steps=args.steps, seed=args.seed)
    print(f"      {dataset.total_episodes} goal-to-goal episodes, {dataset.total_steps} steps")
    picture = plot_dataset(dataset, out / "dataset.png")
    print(f"[2/2] picture of the dataset over the maze: {picture}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sb3-mo2``."""
    from sb3_mo2.version import __version__

    parser = argparse.ArgumentParser(prog="sb3-mo2", description="MO2 / HO2 options for Stable-Baselines3")
    parser.add_argument("--version", action="version", version=f"sb3-mo2 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_collect(sub)
    _add_quickstart(sub)
    return parser


_COMMANDS = {"collect": _run_collect, "quickstart": _run_quickstart}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sb3-mo2`` console script.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: the exit code
    """
    args = build_parser().parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except (FileNotFoundError, FileExistsError, ValueError, NotImplementedError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
