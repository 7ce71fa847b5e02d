"""``sb3-mo2 quickstart``: the whole pipeline at CPU scale (collect, train MO2 options, score them, transfer over options)
and whether it worked."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from sb3_mo2.cli.common import add_no_progress, add_num_threads, add_parser, set_num_threads
from sb3_mo2.common.arguments import positive_int

__all__ = [
    "QUICKSTART_CONFIG",
    "QUICKSTART_TRAINER_SETTINGS",
    "add_quickstart",
    "quickstart_trainer_settings",
    "run_quickstart",
]


#: The config whose setting the quickstart trains with (read by name: ``zoo_configs/`` ships inside the package).
QUICKSTART_CONFIG = "options_pointmaze_cpu"


def quickstart_trainer_settings() -> dict[str, Any]:
    """The CPU setting the quickstart trains with: ``zoo_configs/options_pointmaze_cpu.yml`` without its run keys.

    :return: ``method``, ``total_steps`` and the trainer's keyword arguments
    """
    from sb3_mo2.common.configs import LOGGING_KEYS, read_config

    # the quickstart sets its own data, logging and seed
    return {key: value for key, value in read_config(QUICKSTART_CONFIG).items() if key not in LOGGING_KEYS}


#: :func:`quickstart_trainer_settings`, read once.
QUICKSTART_TRAINER_SETTINGS: dict[str, Any] = quickstart_trainer_settings()


def add_quickstart(sub: argparse._SubParsersAction) -> None:
    p = add_parser(
        sub,
        "quickstart",
        "the whole pipeline at CPU scale: collect a dataset, train MO2 options, score them, transfer over options, "
        "and say whether it worked",
    )
    p.add_argument(
        "--output-dir", default="quickstart_output", help="where pictures, options and logs are written (replaced on reruns)"
    )
    p.add_argument("--steps", type=positive_int, default=100_000, help="dataset size in environment steps")
    p.add_argument(
        "--train-steps", type=positive_int, default=QUICKSTART_TRAINER_SETTINGS["total_steps"], help="MO2 gradient steps"
    )
    p.add_argument("--seed", type=int, default=0, help="seeds the collection, the training and the transfer run")
    p.add_argument(
        "--dataset-id",
        default=None,
        help="Minari id of the quickstart dataset (default: one keyed by --steps and --seed, e.g. "
        "sb3_mo2/pointmaze-large-quickstart-100k-seed0-v0; an existing dataset is reused, and the command says so)",
    )
    p.add_argument(
        "--transfer-decisions",
        type=positive_int,
        default=4000,
        help="option decisions of the transfer stage (MPO over the scripted corridor options on the transfer maze)",
    )
    p.add_argument("--transfer-episodes", type=positive_int, default=10, help="greedy episodes that score the transfer")
    p.add_argument("--no-transfer", action="store_true", help="skip the transfer stage (about 1-2 minutes on one core)")
    add_no_progress(p, "no progress bars")
    add_num_threads(p)


#: What earlier releases of the quickstart wrote into --output-dir and this one does not (removed on a rerun, so that
#: no picture of an earlier run sits beside the new ones), and what only the transfer stage writes.
_EARLIER_QUICKSTART_FILES = ("option_rollout.png",)
_TRANSFER_FILES = ("transfer.png", "transfer_mpo.zip")


def _remove_stale_quickstart_files(out: Path, transfer: bool) -> list[str]:
    """Remove files of an earlier quickstart run that this run will not write again; return their names."""
    from sb3_mo2.common.outputs import periodic_checkpoints

    stale = [out / name for name in _EARLIER_QUICKSTART_FILES]
    if not transfer:
        stale += [out / name for name in _TRANSFER_FILES]
    checkpoints = out / "checkpoints"  # earlier releases wrote periodic checkpoints (run name mo2); this one writes none
    stale += [path for _, path in periodic_checkpoints(checkpoints, "mo2")]
    removed = []
    for path in stale:
        if path.is_file():
            path.unlink()
            removed.append(str(path.relative_to(out)))
    if checkpoints.is_dir() and not any(checkpoints.iterdir()):
        checkpoints.rmdir()
    return removed


def _quickstart_dataset(args: argparse.Namespace) -> Any:
    """Collect the quickstart dataset, or reuse an existing one and say which (and with which parameters)."""
    import minari

    from sb3_mo2.data.collect import collect_pointmaze_dataset, datasets_root, validate_dataset_id
    from sb3_mo2.quickstart import dataset_parameters, quickstart_dataset_id

    dataset_id = args.dataset_id or quickstart_dataset_id(args.steps, args.seed)
    validate_dataset_id(dataset_id)
    if dataset_id not in minari.list_local_datasets():
        print(f"[1/5] collecting {args.steps} Maze2D-large steps (seed {args.seed}) into {dataset_id} ({datasets_root()})")
        return collect_pointmaze_dataset(dataset_id, n_steps=args.steps, seed=args.seed, progress_bar=not args.no_progress)
    dataset = minari.load_dataset(dataset_id)
    found = dataset_parameters(dataset)
    seed = "an unrecorded seed" if found["seed"] is None else f"seed {found['seed']}"
    print(f"[1/5] reusing {dataset_id} ({datasets_root()}): {found['steps']} steps, {seed}, collected earlier")
    if found["steps"] != args.steps or found["seed"] not in (None, args.seed):
        print(
            f"      note: it was not collected with --steps {args.steps} --seed {args.seed}, which apply only to a new "
            f"dataset: pass another --dataset-id (or none), or `minari delete {dataset_id}`"
        )
    return dataset


def run_quickstart(args: argparse.Namespace) -> int:
    import time

    from sb3_mo2.common.outputs import check_output_dir

    out = check_output_dir(args.output_dir, what="--output-dir")  # before anything is collected or trained
    if args.dataset_id is not None:
        from sb3_mo2.data.collect import validate_dataset_id

        validate_dataset_id(args.dataset_id)
    started = time.time()

    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.data.plotting import plot_dataset, plot_option_route, plot_option_switches
    from sb3_mo2.offline.config import build_trainer
    from sb3_mo2.offline.metrics import evaluate_options, format_metrics_report
    from sb3_mo2.options.corridor import DIRECTION_NAMES
    from sb3_mo2.quickstart import (
        expectation_line,
        held_out_trips,
        quickstart_verdict,
        segment_steps,
        train_corridor_controller,
    )

    set_num_threads(args.num_threads)
    removed = _remove_stale_quickstart_files(out, transfer=not args.no_transfer)
    if removed:
        print(f"removed from an earlier quickstart run in {out}: {', '.join(removed)}")
    dataset = _quickstart_dataset(args)
    print(
        f"      {dataset.total_episodes} goal-to-goal episodes, {dataset.total_steps} steps; "
        f"picture: {plot_dataset(dataset, out / 'dataset.png')} ({time.time() - started:.0f} s)"
    )

    print(f"[2/5] training MO2 options (CPU setting, {args.train_steps} gradient steps); tensorboard: {out / 'tensorboard'}")
    settings = {**QUICKSTART_TRAINER_SETTINGS, "total_steps": args.train_steps}
    trainer, total_steps = build_trainer(
        settings,
        dataset=dataset.id,
        seed=args.seed,
        tensorboard_log=str(out / "tensorboard"),
        checkpoint_dir=None,
        checkpoint_interval=None,
        eval_interval=None,
        verbose=0,
    )
    posterior_only = {"n_rollout_episodes": 0, "n_exploration_episodes": 0, "n_stall_resets": 0, "seed": args.seed}
    untrained = evaluate_options(trainer.options, None, trainer.dataset, **posterior_only)
    stage = time.time()
    assert total_steps is not None  # the quickstart's settings name it
    trainer.learn(int(total_steps), progress_bar=not args.no_progress)
    options_path = out / "options_mo2.pt"
    trainer.save(out / "options_mo2_trainer.pt")  # the checkpoint first: it holds the options too
    trainer.save_options(options_path)
    print(
        f"      options: {options_path} (load with OptionPolicy.load, or OptionEnv(env, '{options_path}')); "
        f"{total_steps} steps in {time.time() - stage:.0f} s"
    )

    print("[3/5] metrics on held-out snippets and rollouts (`sb3-mo2 evaluate-options --help` explains each row)")
    metrics = evaluate_options(
        trainer.options, trainer.transition_model, trainer.dataset, n_rollout_episodes=2, seed=args.seed
    )
    print(format_metrics_report({"MO2 (quickstart)": metrics}))

    trips = held_out_trips(trainer.options, trainer.dataset)
    picture = plot_option_switches(
        MazeGraph.from_env_id(trainer.dataset.env_id or "PointMaze_Large-v3"),
        trips,
        trainer.options.num_options,
        out / "option_switches.png",
        title=f"MO2 options ({args.train_steps} gradient steps) on {len(trips)} held-out trips: the most likely option "
        f"at each step; an option runs {segment_steps(trips):.0f} steps on average",
    )
    print(f"[4/5] held-out trips segmented by the options, with their switch points: {picture}")

    transfer = None
    if args.no_transfer:
        print("[5/5] transfer: skipped (--no-transfer)")
    else:
        print(
            f"[5/5] transfer: MPO over the scripted corridor options on sb3_mo2/PointMazeTransfer-v0, "
            f"{args.transfer_decisions} option decisions, then {args.transfer_episodes} greedy episodes"
        )
        transfer = train_corridor_controller(args.transfer_decisions, seed=args.seed, n_episodes=args.transfer_episodes)
        transfer.model.save(out / "transfer_mpo.zip")
        reached = "reached the goal" if transfer.reached[0] else "did not reach the goal"
        picture = plot_option_route(
            transfer.maze,
            transfer.segments,
            out / "transfer.png",
            [f"option {k}: corridor {name}" for k, name in enumerate(DIRECTION_NAMES)],
            title=f"MPO over corridor options ({transfer.decisions} decisions): {transfer.successes} of "
            f"{transfer.episodes} greedy episodes reach the goal\n(shown: the first, {transfer.route_steps[0]} steps, "
            f"{reached})",
            goal_xy=transfer.goal,
        )
        print(
            f"      success {transfer.successes}/{transfer.episodes} ({transfer.primitive_steps} primitive training "
            f"steps, {transfer.seconds:.0f} s); controller: {out / 'transfer_mpo.zip'}; picture: {picture}"
        )

    _, verdict = quickstart_verdict(untrained, metrics, trips, transfer)
    print(verdict)
    print(expectation_line(args.train_steps, QUICKSTART_TRAINER_SETTINGS["batch_size"]))
    minutes, seconds = divmod(round(time.time() - started), 60)
    pictures = ", ".join(["option_switches.png", *(["transfer.png"] if transfer else []), "dataset.png"])
    print(f"quickstart finished in {minutes} min {seconds:02d} s; pictures in {out}: {pictures}")
    return 0
