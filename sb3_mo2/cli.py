"""The ``sb3-mo2`` command line: ``collect``, ``quickstart``, ``train-options`` and ``evaluate-options`` (and ``transfer``,
``sweep``, which hand over to their own parsers).

Building the parser imports nothing heavy (no torch, no Minari): each command imports what it needs when it runs.
Every output path is checked before the long part of a command starts (collection, training), and results of an
earlier run are only replaced with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_mo2.common.collectors import COLLECTORS

#: the point maze collector's dataset id (the registry imports no collector, so `sb3-mo2 --help` stays fast)
DEFAULT_POINTMAZE_DATASET_ID = COLLECTORS["pointmaze-large"].dataset_id

# picture formats matplotlib writes without extra packages
_PICTURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


class _HelpFormatter(argparse.HelpFormatter):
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


def _int_at_least(minimum: int) -> Any:
    """An argparse type: an integer >= ``minimum`` (one-line error naming the bound otherwise)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
        return value

    return parse


_positive_int = _int_at_least(1)
_non_negative_int = _int_at_least(0)


def _finite_float(text: str) -> float:
    """argparse type: a finite number (no nan / inf)."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


class _EpilogHelpFormatter(argparse.RawDescriptionHelpFormatter, _HelpFormatter):
    """:class:`_HelpFormatter` that keeps the line breaks of the description and the epilog (a list of columns)."""


def _add_parser(
    sub: argparse._SubParsersAction, name: str, help_text: str, epilog: str | None = None
) -> argparse.ArgumentParser:
    formatter = _EpilogHelpFormatter if epilog else _HelpFormatter
    return sub.add_parser(name, help=help_text, description=help_text, epilog=epilog, formatter_class=formatter)


def _check_picture_path(path: str, what: str) -> None:
    from sb3_mo2.common.outputs import check_output_file

    if Path(path).suffix.lower() not in _PICTURE_SUFFIXES:
        raise ValueError(f"{what} {path!r} needs a picture suffix ({', '.join(_PICTURE_SUFFIXES)})")
    check_output_file(path, what=what)


# --------------------------------------------------------------------------------------------------------- collect
def _add_collect(sub: argparse._SubParsersAction) -> None:
    p = _add_parser(sub, "collect", "collect a D4RL-style maze or four-rooms dataset into Minari's format")
    p.add_argument("env", help=f"which collector: {', '.join(COLLECTORS)} (the ant maze's drives the ant walker)")
    p.add_argument(
        "--steps", type=_positive_int, default=1_000_000, help="environment steps to collect (D4RL Maze2D: 4000000)"
    )
    p.add_argument("--seed", type=int, default=0, help="seeds the env, the goals and the action noise")
    p.add_argument(
        "--dataset-id",
        default=None,
        help=f"Minari dataset id (defaults: {', '.join(spec.dataset_id for spec in COLLECTORS.values())})",
    )
    p.add_argument(
        "--noise",
        type=_finite_float,
        default=None,
        help="action noise: the std of Gaussian noise on the mazes' actions, the probability of a random action in the "
        "four rooms (default: "
        + ", ".join(f"{name} {spec.noise:g}" for name, spec in COLLECTORS.items())
        + "; the point maze's is D4RL's)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=_positive_int,
        default=1000,
        help="pointmaze: truncate a goal-to-goal trip after this many steps; antmaze: the episode length (D4RL: 1000)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing local dataset with the same id (it is kept until the new one is written)",
    )
    p.add_argument("--plot", default=None, help="also save a picture of the dataset over the maze to this PNG path")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_collect(args: argparse.Namespace) -> int:
    if args.plot:  # before collecting: a bad picture path must not cost a collection
        _check_picture_path(args.plot, "--plot")
    if args.env not in COLLECTORS:
        print(f"error: no collector for {args.env!r}; supported: {', '.join(sorted(COLLECTORS))}", file=sys.stderr)
        return 2
    from sb3_mo2.common.collectors import collect
    from sb3_mo2.data.collect import datasets_root

    kwargs = {
        "n_steps": args.steps,
        "seed": args.seed,
        "max_episode_steps": args.max_episode_steps,
        "progress_bar": not args.no_progress,
        "overwrite": args.overwrite,
    }
    if args.dataset_id is not None:
        kwargs["dataset_id"] = args.dataset_id
    if args.noise is not None:  # else each collector's own default
        kwargs["noise"] = args.noise
    dataset = collect(args.env, **kwargs)
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps under {datasets_root()}")
    if args.plot:
        from sb3_mo2.data.plotting import plot_dataset

        print(f"picture: {plot_dataset(dataset, args.plot)}")
    return 0


# ---------------------------------------------------------------------------------------------------------- record
def _add_record(sub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        sub,
        "record",
        "record a Minari dataset from a policy (an SB3 model file, or random actions) in any Gymnasium env",
        epilog="Then: sb3-mo2 train-options --dataset DATASET_ID (docs/your_own_data.md).",
    )
    p.add_argument("env", help="the Gymnasium env id, e.g. LunarLander-v3 or Hopper-v5")
    p.add_argument("--policy", default="random", help="'random' (default) or an SB3 / sb3-contrib model .zip")
    p.add_argument("--algo", default=None, help="the model's algorithm (ppo, sac, dqn, tqc, ...; default: the file name's)")
    p.add_argument("--steps", type=_positive_int, required=True, help="steps to record (whole episodes)")
    p.add_argument("--dataset-id", required=True, help="the Minari id to write, namespace/name-v0")
    p.add_argument("--seed", type=int, default=0, help="seeds the first reset and the exploration noise")
    p.add_argument(
        "--noise",
        type=_finite_float,
        default=0.0,
        help="exploration added to the policy's actions: Box: Gaussian, std = noise x half the bounds' width; "
        "Discrete: a random action with probability noise (default 0)",
    )
    p.add_argument("--deterministic", action="store_true", help="the model's deterministic actions (plus --noise)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset of that id")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_record(args: argparse.Namespace) -> int:
    from sb3_mo2.common.registration import make_env
    from sb3_mo2.data.collect import check_new_dataset_id, datasets_root
    from sb3_mo2.data.record import load_policy, record_dataset

    check_new_dataset_id(args.dataset_id, args.overwrite)  # before the env and the model are loaded
    env = make_env(args.env)
    try:
        policy = load_policy(args.policy, env, algo=args.algo)
        dataset = record_dataset(
            env,
            policy,
            args.dataset_id,
            args.steps,
            seed=args.seed,
            deterministic=args.deterministic,
            noise=args.noise,
            overwrite=args.overwrite,
            progress_bar=not args.no_progress,
        )
    finally:
        env.close()
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps under {datasets_root()}")
    print(f"next: sb3-mo2 train-options --dataset {dataset.id}")
    return 0


# ------------------------------------------------------------------------------------------------------ quickstart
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


def _add_quickstart(sub: argparse._SubParsersAction) -> None:
    p = _add_parser(
        sub,
        "quickstart",
        "the whole pipeline at CPU scale: collect a dataset, train MO2 options, score them, transfer over options, "
        "and say whether it worked",
    )
    p.add_argument(
        "--output-dir", default="quickstart_output", help="where pictures, options and logs are written (replaced on reruns)"
    )
    p.add_argument("--steps", type=_positive_int, default=100_000, help="dataset size in environment steps")
    p.add_argument(
        "--train-steps", type=_positive_int, default=QUICKSTART_TRAINER_SETTINGS["total_steps"], help="MO2 gradient steps"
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
        type=_positive_int,
        default=4000,
        help="option decisions of the transfer stage (MPO over the scripted corridor options on the transfer maze)",
    )
    p.add_argument("--transfer-episodes", type=_positive_int, default=10, help="greedy episodes that score the transfer")
    p.add_argument("--no-transfer", action="store_true", help="skip the transfer stage (about 1-2 minutes on one core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_num_threads(p)


_DEFAULT_NUM_THREADS = 1


def _add_num_threads(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--num-threads",
        type=_positive_int,
        default=_DEFAULT_NUM_THREADS,
        help="torch CPU threads (default 1: the option networks are small, and more threads mostly contend)",
    )


def _set_num_threads(n: int) -> None:
    import torch

    if n < 1:
        raise ValueError(f"--num-threads must be >= 1, got {n}")
    torch.set_num_threads(n)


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


def _run_quickstart(args: argparse.Namespace) -> int:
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

    _set_num_threads(args.num_threads)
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


# --------------------------------------------------------------------------------------------------- train-options
def _add_train_options(sub: argparse._SubParsersAction) -> None:
    p = _add_parser(sub, "train-options", "learn options offline with MO2, HO2 or HO2-lim")
    p.add_argument(
        "--method", choices=["mo2", "ho2", "ho2-lim"], default=None, help="objective (default: the config's, else mo2)"
    )
    p.add_argument("--dataset", default=None, help="Minari dataset id (default: the config's)")
    p.add_argument(
        "--config",
        default=None,
        help="YAML config: a file, or the name of a packaged one, e.g. zoo_configs/options_pointmaze_cpu.yml or "
        "options_pointmaze_cpu (default: the generic setting of the dataset, sizes from its spaces; --print-config "
        "shows it)",
    )
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the config the run would use (YAML, a starting point for --config) and exit",
    )
    p.add_argument(
        "--steps",
        type=_positive_int,
        default=None,
        help="total gradient steps to reach, >= 1 (default: the config's total_steps; required with --resume)",
    )
    p.add_argument("--seed", type=int, default=None, help="seeds initialisation, data split and sampling (default: 0)")
    p.add_argument(
        "--alpha",
        type=_finite_float,
        default=None,
        help="MO2's predictability weight alpha (the O_pred weight; default: the config's, else 1.0)",
    )
    p.add_argument("--max-switches", type=_non_negative_int, default=None, help="switch cap N (HO2-lim; default 1)")
    p.add_argument("--device", default=None, help="torch device: auto, cpu, cuda, cuda:1, ... (default: auto)")
    p.add_argument(
        "--save-path",
        default=None,
        help="options file to write; the trainer checkpoint goes beside it as <stem>_trainer.pt "
        "(default: options_<method>.pt)",
    )
    p.add_argument("--resume", default=None, help="continue from a trainer checkpoint (<stem>_trainer.pt or a periodic one)")
    p.add_argument(
        "--allow-dataset-change",
        action="store_true",
        help="with --resume: continue even if the dataset differs from the one the checkpoint was trained on",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the options file and trainer checkpoint of an earlier run (and write over its periodic checkpoints)",
    )
    p.add_argument("--checkpoint-dir", default=None, help="where periodic checkpoints go (default: the config's)")
    p.add_argument(
        "--keep-checkpoints",
        type=_positive_int,
        default=None,
        metavar="N",
        help="keep only the N latest periodic checkpoints, deleting older ones (default: the config's, else all)",
    )
    p.add_argument(
        "--tensorboard-log", default=None, help="tensorboard log root; each run gets its own subfolder (default: none)"
    )
    p.add_argument("--no-eval", action="store_true", help="skip the metrics table at the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_num_threads(p)


def _run_paths(save_path: str | None, method: str, resume: str | None = None) -> tuple[Path, Path]:
    """The options file and its trainer checkpoint (``<stem>_trainer.pt`` beside it).

    Without ``--save-path`` the options file is ``options_<method>.pt``, except when resuming from a ``<stem>_trainer.pt``
    checkpoint: then it is that run's own ``<stem>.pt``.
    """
    if save_path is None and resume is not None and Path(resume).name.endswith("_trainer.pt"):
        save_path = str(Path(resume).with_name(Path(resume).name[: -len("_trainer.pt")] + ".pt"))
    options = Path(save_path or f"options_{method}.pt")
    return options, options.with_name(options.stem + "_trainer.pt")


def _same_file(a: Path, b: str | None) -> bool:
    return b is not None and Path(a).resolve() == Path(b).resolve()


def _check_result_files(options: Path, checkpoint: Path, overwrite: bool, resume: str | None) -> None:
    """The two result files can be written and belong to no other run (the resumed run's own files may be replaced)."""
    from sb3_mo2.common.outputs import check_output_file

    if options.resolve() == checkpoint.resolve() or _same_file(options, resume):
        raise ValueError(f"--save-path {str(options)!r} would overwrite the trainer checkpoint; pick another name")
    own_run = _same_file(checkpoint, resume)
    check_output_file(checkpoint, "trainer checkpoint", overwrite=overwrite or own_run)
    check_output_file(options, "options file", overwrite=overwrite or own_run)


def _periodic_checkpoints(trainer: Any) -> list[tuple[int, Path]]:
    """``(step, path)`` of the periodic checkpoints of the trainer's run name in its checkpoint directory, oldest first."""
    from sb3_mo2.common.outputs import periodic_checkpoints

    return periodic_checkpoints(trainer.checkpoint_dir or "checkpoints", trainer.tb_log_name)


def _resume_command(args: argparse.Namespace, resume: str | Path, steps: int | str, options_path: Path) -> str:
    """The command that continues this run from ``resume``: every flag of this call that still applies is kept.

    :param args: this call's arguments
    :param resume: the checkpoint to resume from
    :param steps: the total step count to reach (or a placeholder such as ``<more than 4000>``)
    :param options_path: where this call would have written the options file
    """
    import shlex

    parts = ["sb3-mo2", "train-options", "--resume", shlex.quote(str(resume)), "--steps", str(steps)]
    parts += ["--save-path", shlex.quote(str(options_path))]
    flags = [("--checkpoint-dir", args.checkpoint_dir), ("--tensorboard-log", args.tensorboard_log), ("--device", args.device)]
    if args.resume:  # only a resumed run names its dataset on the command line (a checkpoint remembers its own)
        flags.append(("--dataset", args.dataset))
    if args.keep_checkpoints is not None:
        flags.append(("--keep-checkpoints", str(args.keep_checkpoints)))
    if args.num_threads != _DEFAULT_NUM_THREADS:
        flags.append(("--num-threads", str(args.num_threads)))
    parts += [f"{flag} {shlex.quote(value)}" for flag, value in flags if value is not None]
    switches = [("--allow-dataset-change", args.allow_dataset_change), ("--no-eval", args.no_eval)]
    parts += [flag for flag, on in [*switches, ("--no-progress", args.no_progress)] if on]
    return " ".join(parts)


def _fallback_checkpoint(trainer: Any) -> str | None:
    """Write the trainer to the temporary directory when its own checkpoint path failed; ``None`` if that fails too."""
    import os
    import tempfile

    from sb3_mo2.common.outputs import OutputError

    path = Path(tempfile.gettempdir()) / f"sb3_mo2_{trainer.tb_log_name}_{trainer.num_steps}_steps_{os.getpid()}.pt"
    try:
        return trainer.save(path)
    except OutputError:
        return None


def _save_checkpoint_or_fallback(trainer: Any, checkpoint: Path) -> tuple[str | None, str | None]:
    """``(written path, error)``: the checkpoint, else a fallback copy in the temporary directory."""
    from sb3_mo2.common.outputs import OutputError

    try:
        return trainer.save(checkpoint), None
    except OutputError as exc:
        return _fallback_checkpoint(trainer), str(exc)


def _resume_hint(args: argparse.Namespace, trainer: Any, path: str | None, steps: int | str, options_path: Path) -> str:
    if path is not None:
        return f"resume with: {_resume_command(args, path, steps, options_path)}"
    periodic = _periodic_checkpoints(trainer)
    if periodic:
        step, latest = periodic[-1]
        return (
            f"no checkpoint of step {trainer.num_steps} could be written; resume from the latest periodic one (step "
            f"{step}) with: {_resume_command(args, latest, steps, options_path)}"
        )
    return "no checkpoint could be written anywhere (disk full?): the run is lost"


def _earlier_run_error(args: argparse.Namespace, checkpoint: Path, options_path: Path) -> FileExistsError | None:
    """For a fresh run whose trainer checkpoint exists already: how to continue that run, or start over.

    ``None`` when the file is no readable checkpoint (the plain refusal of :func:`_check_result_files` applies).
    """
    from sb3_mo2.options.policy import CHECKPOINT_FORMAT, load_torch_file

    try:
        payload = load_torch_file(checkpoint)
        done = int(payload["num_steps"]) if payload.get("format") == CHECKPOINT_FORMAT else None
    except (OSError, ValueError, KeyError, TypeError):
        done = None
    if done is None:
        return None
    command = _resume_command(args, checkpoint, f"<more than {done}>", options_path)
    return FileExistsError(
        f"trainer checkpoint {str(checkpoint)!r} exists already (an earlier run's result, at step {done}): to train "
        f"that run further: {command}; to start over and replace it, pass --overwrite"
    )


#: The flags of ``train-options`` by the setting they set (named in a refusal to resume).
_TRAIN_FLAGS = {
    "method": "--method",
    "seed": "--seed",
    "alpha": "--alpha",
    "max_switches": "--max-switches",
    "device": "--device",
    "tensorboard_log": "--tensorboard-log",
    "checkpoint_dir": "--checkpoint-dir",
    "keep_checkpoints": "--keep-checkpoints",
}


def _run_train_options(args: argparse.Namespace) -> int:
    from sb3_mo2.common.outputs import check_free_space
    from sb3_mo2.offline.config import load_trainer_config, validate_trainer_config
    from sb3_mo2.offline.metrics import format_metrics_report
    from sb3_mo2.offline.run import OfflineRun
    from sb3_mo2.offline.trainer import TrainingInterrupted, resolve_device

    _set_num_threads(args.num_threads)
    if args.device is not None:
        resolve_device(args.device)  # before the dataset is loaded
    overrides = {key: getattr(args, key) for key in _TRAIN_FLAGS if getattr(args, key) is not None}
    config = load_trainer_config(args.config) if args.config else {}
    if args.resume:
        if args.steps is None:
            raise ValueError("--resume needs --steps (the total step count to reach)")
        # what the command asks for (a config, flags) must agree with the checkpoint; one line names what does not
        labels = {**{key: f"--config's {key}" for key in config}, **_TRAIN_FLAGS}
        run = OfflineRun.start(
            config,
            resume=args.resume,
            total_steps=args.steps,
            dataset=args.dataset,
            allow_dataset_change=args.allow_dataset_change,
            labels=labels,
            **overrides,
        )
        trainer, total_steps = run.trainer, args.steps
        if total_steps <= trainer.num_steps:
            raise ValueError(
                f"{args.resume!r} is at step {trainer.num_steps} already and --steps is the total to reach: "
                f"give --steps larger than {trainer.num_steps} (nothing was trained)"
            )
        options_path, checkpoint_path = _run_paths(args.save_path, trainer.method, args.resume)
        _check_result_files(options_path, checkpoint_path, args.overwrite, args.resume)
    else:
        if args.allow_dataset_change:
            raise ValueError("--allow-dataset-change only applies with --resume")
        if not args.config and args.dataset:
            from sb3_mo2.offline.defaults import default_config

            config = default_config(args.dataset)
            if not args.print_config:
                print(
                    f"no --config: the generic setting for {args.dataset} (sizes from its spaces, docs/your_own_data.md; "
                    "--print-config shows it)"
                )
        if args.dataset is not None:
            overrides["dataset"] = args.dataset
        if args.method in ("ho2", "ho2-lim") and args.alpha is None:
            overrides["alpha"] = 0.0
        settings = validate_trainer_config({**config, **overrides}, source="settings")
        if args.print_config:
            import yaml

            print(yaml.safe_dump(settings, sort_keys=False).rstrip())
            return 0
        if "dataset" not in settings:
            raise ValueError("name a dataset with --dataset or a config that has one")
        total_steps = args.steps or settings.get("total_steps")
        if total_steps is None:
            raise ValueError("give --steps or a config with total_steps")
        if total_steps < 1:
            raise ValueError(f"total_steps must be >= 1, got {total_steps} (nothing would be trained)")
        options_path, checkpoint_path = _run_paths(args.save_path, settings.get("method") or "mo2")
        if checkpoint_path.is_file() and not args.overwrite:
            earlier_run = _earlier_run_error(args, checkpoint_path, options_path)
            if earlier_run is not None:
                raise earlier_run
        _check_result_files(options_path, checkpoint_path, args.overwrite, None)  # before the dataset is loaded
        run = OfflineRun.start(config, total_steps=total_steps, **overrides)
        trainer = run.trainer
        earlier = _periodic_checkpoints(trainer) if trainer.checkpoint_interval else []
        if earlier and not args.overwrite:
            step, latest = earlier[-1]
            steps = total_steps if step < total_steps else f"<more than {step}>"
            raise FileExistsError(
                f"checkpoint directory {str(latest.parent)!r} holds periodic checkpoints of an earlier "
                f"{trainer.tb_log_name} run (the latest at step {step}, e.g. after a crash or kill): to continue it: "
                f"{_resume_command(args, latest, steps, options_path)}; to start over and write over them, pass "
                "--overwrite (or use another --checkpoint-dir)"
            )
    trainer.check_outputs()
    check_free_space(checkpoint_path.parent, 2 * trainer.estimated_checkpoint_bytes(), "options file and trainer checkpoint")

    print(f"training {trainer!r} to {total_steps} steps")
    try:
        run.learn(int(total_steps), progress_bar=not args.no_progress)
    except TrainingInterrupted:
        written, error = _save_checkpoint_or_fallback(trainer, checkpoint_path)
        note = f" ({error})" if error else ""
        print(
            f"interrupted at step {trainer.num_steps} of {total_steps}; checkpoint: {written}{note}; "
            f"{_resume_hint(args, trainer, written, total_steps, options_path)}",
            file=sys.stderr,
        )
        return 130
    # the checkpoint first: it holds the options too, so a failing options file loses nothing
    written, error = _save_checkpoint_or_fallback(trainer, checkpoint_path)
    if error:
        where = f"the finished run was saved to {written} instead" if written else "no fallback could be written either"
        hint = _resume_hint(args, trainer, written, f"<more than {total_steps}>", options_path)
        print(f"error: {error}; {where}; {hint}", file=sys.stderr)
        return 1
    from sb3_mo2.common.outputs import OutputError

    try:
        trainer.save_options(options_path)
    except OutputError as exc:
        print(
            f"error: {exc}; the trainer checkpoint {written} holds the options (OptionPolicy.load reads it, "
            f"OptionEnv accepts it); resume from it with --resume {written}",
            file=sys.stderr,
        )
        return 1
    print(f"options: {options_path}\ntrainer checkpoint (options + p~T + optimisers, resumable): {written}")
    if not args.no_eval:
        print(format_metrics_report({trainer.method: run.metrics(seed=0)}))
    return 0


# ------------------------------------------------------------------------------------------------ evaluate-options
def _add_evaluate_options(sub: argparse._SubParsersAction) -> None:
    from sb3_mo2.offline.metric_descriptions import metrics_epilog  # no torch: the parser stays light

    p = _add_parser(
        sub,
        "evaluate-options",
        "switch rate, BC, CE(p~T), junction (bottleneck) and turn lifts, and exploration metrics of saved options",
        epilog=metrics_epilog(width=min(max(shutil.get_terminal_size().columns - 2, 60), 120)),
    )
    p.add_argument(
        "path",
        nargs="+",
        help="options files, trainer checkpoints (p~T, needed for CE, comes from a checkpoint) or pretrained:<name>",
    )
    p.add_argument("--dataset", default=None, help="Minari dataset id (default: the one the options were trained on)")
    p.add_argument(
        "--val-batches", type=_positive_int, default=8, help="held-out batches of 64 snippets for switch rate, BC, lift"
    )
    p.add_argument("--rollouts", type=_non_negative_int, default=2, help="CE rollout episodes (0: no CE)")
    p.add_argument(
        "--exploration-episodes",
        type=_non_negative_int,
        default=None,
        metavar="N",
        help="episodes of a uniformly random controller over the options from the transfer spawn, for "
        "exploration_depth (0: skip; default: 10 for point options, 3 for ant options, whose episodes take ~2 s each)",
    )
    p.add_argument(
        "--exploration-steps",
        type=_positive_int,
        default=None,
        metavar="STEPS",
        help="primitive steps per exploration episode (default: the env's own limit, 800 on PointMazeTransfer, "
        "1000 on AntMazeTransfer, as for the project's reference values)",
    )
    p.add_argument(
        "--exploration-env",
        default=None,
        metavar="ENV_ID",
        help="maze of the exploration metrics (default: the transfer maze of the options' family, "
        "sb3_mo2/PointMazeTransfer-v0 or sb3_mo2/AntMazeTransfer-v0)",
    )
    p.add_argument(
        "--stall-resets",
        type=_non_negative_int,
        default=None,
        metavar="K",
        help="spawn resets from which every option is run alone, for stalled_options and stall_fraction "
        "(0: skip; default: 5 for point options, 2 for ant options)",
    )
    p.add_argument("--seed", type=int, default=0, help="seeds the held-out batches, the rollouts and the exploration")


def _load_options_and_model(path: str) -> tuple[Any, Any]:
    """Options and (when the file, or its ``<stem>_trainer.pt`` sibling, is a trainer checkpoint) p~T."""
    from sb3_mo2.options.policy import CHECKPOINT_FORMAT, OptionPolicy, load_torch_file
    from sb3_mo2.options.transition_model import TransitionModel

    options = OptionPolicy.load(path)
    candidates = [Path(path), Path(path).with_name(Path(path).stem + "_trainer.pt")]
    for candidate in candidates:
        if candidate.is_file():
            payload = load_torch_file(candidate)
            if payload.get("format") == CHECKPOINT_FORMAT:
                tm = payload["transition_model"]
                return options, TransitionModel.from_config(tm["config"], tm["state_dict"])
    return options, None


def _run_evaluate_options(args: argparse.Namespace) -> int:
    from sb3_mo2.offline.metrics import evaluate_options, format_metrics_report, held_out_dataset, metric_applicability

    for path in args.path:  # every file before the first (slow) evaluation
        if path.startswith("pretrained:"):
            from sb3_mo2.options.pretrained import resolve_options_path

            resolve_options_path(path)  # an unknown name: one line listing the packaged ones
        elif not Path(path).is_file():
            raise FileNotFoundError(f"options file {path!r} does not exist")
    rows = {}
    for path in args.path:
        options, model = _load_options_and_model(path)
        dataset = args.dataset or options.metadata.get("dataset_id")
        if dataset is None:
            raise ValueError(f"{path}: the options name no dataset; pass --dataset")
        if model is None:
            print(f"note: {path} holds no p~T (no trainer checkpoint beside it): CE and tran_nll are left out")
        summary = getattr(options, "low_level_summary", None)
        if callable(summary):
            print(f"{path}: {summary()}")
        spec = getattr(options, "observation_spec", None)
        if spec is not None:
            print(f"{path}: option state {spec.describe()}")
        data = held_out_dataset(options, dataset)
        print(f"{path}: which metrics apply, and why:")
        for group, note in metric_applicability(options, data, exploration_env_id=args.exploration_env).items():
            print(f"  {group}: {note}")
        rows[path] = evaluate_options(
            options,
            model,
            data,
            n_val_batches=args.val_batches,
            n_rollout_episodes=args.rollouts if model else 0,
            seed=args.seed,
            n_exploration_episodes=args.exploration_episodes,
            exploration_env_id=args.exploration_env,
            exploration_max_steps=args.exploration_steps,
            n_stall_resets=args.stall_resets,
        )
    print(format_metrics_report(rows))
    return 0


# -------------------------------------------------------------------------------------------------------- transfer
_TRANSFER_HELP = (
    "the online transfer experiment (paper Figure 4): run (MPO over frozen options), flat (SAC / TQC baselines), "
    "routes, summarise (table over seeds), plot (the figure); `sb3-mo2 transfer --help` for each"
)


def _add_transfer(sub: argparse._SubParsersAction) -> None:
    # Listed here for `sb3-mo2 --help`; main() hands `sb3-mo2 transfer ...` to the experiment's own parser, which
    # imports torch only when it runs.
    p = _add_parser(sub, "transfer", _TRANSFER_HELP)
    p.add_argument(
        "rest",
        nargs=argparse.REMAINDER,
        help="the transfer command and its arguments (their defaults: sb3-mo2 transfer CMD --help)",
    )


def _run_transfer(args: argparse.Namespace) -> int:
    from sb3_mo2.experiments.transfer.cli import main as transfer_main

    return transfer_main(args.rest, prog=("sb3-mo2", "transfer"))


# ----------------------------------------------------------------------------------------------------------- sweep
_SWEEP_HELP = (
    "a sweep file (zoo_configs/sweeps/) as Ray Tune trials, on this machine or a Ray cluster (--address); "
    "`sb3-mo2 sweep summarise OUT` for its tables; `sb3-mo2 sweep --help` for the flags (needs the sweep extra)"
)


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    # Listed here for `sb3-mo2 --help`; main() hands `sb3-mo2 sweep ...` to sb3_mo2.sweeps.cli (Ray only when it runs).
    p = _add_parser(sub, "sweep", _SWEEP_HELP)
    p.add_argument(
        "rest",
        nargs=argparse.REMAINDER,
        help="the sweep file and its flags (their defaults: sb3-mo2 sweep --help), or summarise OUT",
    )


def _run_sweep(args: argparse.Namespace) -> int:
    from sb3_mo2.sweeps.cli import main as sweep_main

    return sweep_main(args.rest)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sb3-mo2``."""
    from sb3_mo2.version import __version__

    parser = argparse.ArgumentParser(
        prog="sb3-mo2", description="MO2 / HO2 options for Stable-Baselines3", formatter_class=_HelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"sb3-mo2 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_collect(sub)
    _add_record(sub)
    _add_quickstart(sub)
    _add_train_options(sub)
    _add_evaluate_options(sub)
    _add_transfer(sub)
    _add_sweep(sub)
    return parser


_COMMANDS = {
    "collect": _run_collect,
    "record": _run_record,
    "quickstart": _run_quickstart,
    "train-options": _run_train_options,
    "evaluate-options": _run_evaluate_options,
    "transfer": _run_transfer,
    "sweep": _run_sweep,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sb3-mo2`` console script.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: the exit code
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["transfer"]:  # its own parser: `sb3-mo2 transfer run --help` shows the run command's flags
        return _run_transfer(argparse.Namespace(rest=argv[1:]))
    if argv[:1] == ["sweep"]:  # its own parser too (sb3_mo2.sweeps.cli)
        return _run_sweep(argparse.Namespace(rest=argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C); files written before were kept", file=sys.stderr)
        return 130
    except (OSError, ValueError, TypeError, NotImplementedError) as exc:
        # (OSError covers FileNotFoundError, FileExistsError, NotADirectoryError, PermissionError and OutputError)
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
