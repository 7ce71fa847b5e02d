"""``sb3-mo2 train-options``: learn options offline with MO2, HO2 or HO2-lim, or resume such a run.

Every result file is checked before the dataset is loaded; a run that stops (Ctrl-C, a full disk) says how to resume it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sb3_mo2.cli.common import (
    DEFAULT_NUM_THREADS,
    add_no_progress,
    add_num_threads,
    add_overwrite,
    add_parser,
    set_num_threads,
)
from sb3_mo2.common.arguments import finite_float, non_negative_int, positive_int

__all__ = ["add_train_options", "run_train_options"]


def add_train_options(sub: argparse._SubParsersAction) -> None:
    p = add_parser(sub, "train-options", "learn options offline with MO2, HO2 or HO2-lim")
    p.add_argument("--method", choices=["mo2", "ho2", "ho2-lim"], help="objective (default: the config's, else mo2)")
    p.add_argument("--dataset", help="Minari dataset id (default: the config's)")
    p.add_argument(
        "--config",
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
        type=positive_int,
        help="total gradient steps to reach, >= 1 (default: the config's total_steps; required with --resume)",
    )
    p.add_argument("--seed", type=int, help="seeds initialisation, data split and sampling (default: 0)")
    p.add_argument(
        "--alpha",
        type=finite_float,
        help="MO2's predictability weight alpha (the O_pred weight; default: the config's, else 1.0)",
    )
    p.add_argument("--max-switches", type=non_negative_int, help="switch cap N (HO2-lim; default 1)")
    p.add_argument("--device", help="torch device: auto, cpu, cuda, cuda:1, ... (default: auto)")
    p.add_argument(
        "--save-path",
        help="options file to write; the trainer checkpoint goes beside it as <stem>_trainer.pt "
        "(default: options_<method>.pt)",
    )
    p.add_argument("--resume", help="continue from a trainer checkpoint (<stem>_trainer.pt or a periodic one)")
    p.add_argument(
        "--allow-dataset-change",
        action="store_true",
        help="with --resume: continue even if the dataset differs from the one the checkpoint was trained on",
    )
    add_overwrite(
        p, "replace the options file and trainer checkpoint of an earlier run (and write over its periodic checkpoints)"
    )
    p.add_argument("--checkpoint-dir", help="where periodic checkpoints go (default: the config's)")
    p.add_argument(
        "--keep-checkpoints",
        type=positive_int,
        metavar="N",
        help="keep only the N latest periodic checkpoints, deleting older ones (default: the config's, else all)",
    )
    p.add_argument("--tensorboard-log", help="tensorboard log root; each run gets its own subfolder (default: none)")
    p.add_argument("--no-eval", action="store_true", help="skip the metrics table at the end")
    add_no_progress(p)
    add_num_threads(p)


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
    if args.num_threads != DEFAULT_NUM_THREADS:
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


def run_train_options(args: argparse.Namespace) -> int:
    from sb3_mo2.common.outputs import check_free_space
    from sb3_mo2.offline.config import load_trainer_config, validate_trainer_config
    from sb3_mo2.offline.metrics import format_metrics_report
    from sb3_mo2.offline.run import OfflineRun
    from sb3_mo2.offline.trainer import TrainingInterrupted, resolve_device

    set_num_threads(args.num_threads)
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
