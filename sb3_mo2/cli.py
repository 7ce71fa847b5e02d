"""The ``sb3-mo2`` command line: ``collect``, ``quickstart``, ``train-options`` and ``evaluate-options``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_mo2.data.collect import DEFAULT_POINTMAZE_DATASET_ID


def _add_collect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("collect", help="collect a D4RL-style maze dataset into Minari's format")
    p.add_argument("env", help="which collector: pointmaze-large (or antmaze-large-diverse, with the ant walker)")
    p.add_argument("--steps", type=int, default=1_000_000, help="environment steps to collect (D4RL Maze2D: 4000000)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--dataset-id",
        default=None,
        help=f"Minari dataset id (defaults: {DEFAULT_POINTMAZE_DATASET_ID}, sb3_mo2/antmaze-large-diverse-v0)",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=None,
        help="std of the Gaussian action noise (default: pointmaze 0.5 as D4RL, antmaze 0.1)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=1000,
        help="pointmaze: truncate a goal-to-goal trip after this many steps; antmaze: the episode length (D4RL: 1000)",
    )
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


# The CPU setting of zoo_configs/options_pointmaze_cpu.yml (tests/test_cli.py keeps the two in step), embedded so that
# the quickstart runs from an installed package too.
QUICKSTART_TRAINER_SETTINGS: dict[str, Any] = {
    "method": "mo2",
    "total_steps": 4000,
    "alpha": 0.2,
    "m": "auto",
    "num_options": 4,
    "batch_size": 32,
    "seq_len": 100,
    "learning_rate": 3e-4,
    "transition_learning_rate": 3e-4,
    "net_arch": [128, 128],
    "controller_component_size": 64,
    "transition_net_arch": [128, 128],
    "n_components": 4,
    "transition_dims": [0, 1],
    "sigma_min": 1e-3,
    "censored_targets": "drop",
}


def _add_quickstart(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("quickstart", help="the main job on an embedded CPU-sized default: collect, train MO2, evaluate, plot")
    p.add_argument("--output-dir", default="quickstart_output", help="where pictures, options and logs are written")
    p.add_argument("--steps", type=int, default=100_000, help="dataset size in environment steps")
    p.add_argument("--train-steps", type=int, default=QUICKSTART_TRAINER_SETTINGS["total_steps"], help="MO2 gradient steps")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--dataset-id", default="sb3_mo2/pointmaze-large-quickstart-v0", help="Minari id of the quickstart dataset")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_num_threads(p)


def _add_num_threads(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--num-threads",
        type=int,
        default=1,
        help="torch CPU threads (default 1: the option networks are small, and more threads mostly contend)",
    )


def _set_num_threads(n: int) -> None:
    import torch

    if n < 1:
        raise ValueError(f"--num-threads must be >= 1, got {n}")
    torch.set_num_threads(n)


def _run_quickstart(args: argparse.Namespace) -> int:
    import minari
    import numpy as np

    from sb3_mo2.data.collect import collect_pointmaze_dataset, datasets_root
    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.data.plotting import plot_dataset, plot_option_rollout
    from sb3_mo2.envs.registration import make_maze_env
    from sb3_mo2.offline.config import build_trainer
    from sb3_mo2.offline.metrics import evaluate_options, format_metrics_table
    from sb3_mo2.options.rollout import rollout_options

    _set_num_threads(args.num_threads)
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    print(f"[1/4] collecting {args.steps} Maze2D-large steps into {args.dataset_id} ({datasets_root()})")
    if args.dataset_id in minari.list_local_datasets():
        print(f"      {args.dataset_id} exists already: reusing it (delete it with `minari delete {args.dataset_id}`)")
        dataset = minari.load_dataset(args.dataset_id)
    else:
        dataset = collect_pointmaze_dataset(
            args.dataset_id, n_steps=args.steps, seed=args.seed, progress_bar=not args.no_progress
        )
    print(
        f"      {dataset.total_episodes} goal-to-goal episodes, {dataset.total_steps} steps; "
        f"picture: {plot_dataset(dataset, out / 'dataset.png')}"
    )

    print(f"[2/4] training MO2 options (CPU setting, {args.train_steps} gradient steps); tensorboard: {out / 'tensorboard'}")
    settings = {**QUICKSTART_TRAINER_SETTINGS, "total_steps": args.train_steps}
    trainer, total_steps = build_trainer(
        settings,
        dataset=args.dataset_id,
        seed=args.seed,
        tensorboard_log=str(out / "tensorboard"),
        checkpoint_dir=str(out / "checkpoints"),
        checkpoint_interval=1000,
        eval_interval=None,
        verbose=0,
    )
    trainer.learn(int(total_steps), progress_bar=not args.no_progress)
    options_path = out / "options_mo2.pt"
    trainer.options.save(options_path)
    trainer.save(out / "options_mo2_trainer.pt")
    print(f"      options: {options_path} (load with OptionPolicy.load, or OptionEnv(env, '{options_path}'))")

    print("[3/4] metrics on held-out snippets and rollouts (DESIGN.md: switch rate, BC, CE, bottleneck lift)")
    metrics = evaluate_options(
        trainer.options, trainer.transition_model, trainer.dataset, n_rollout_episodes=2, seed=args.seed
    )
    print(format_metrics_table({"MO2 (quickstart)": metrics}))

    env = make_maze_env(trainer.dataset.env_id or "PointMaze_Large-v3")
    rollout = rollout_options(trainer.options, env, np.random.default_rng(args.seed), seed=args.seed, max_steps=800)
    starts = rollout.start_steps[1:]
    xy = rollout.states[:, :2]
    picture = plot_option_rollout(
        MazeGraph.from_env(env),
        xy,
        xy[starts],
        rollout.options[starts],
        trainer.options.num_options,
        out / "option_rollout.png",
        title=f"MO2 options: {len(starts)} terminations in {len(rollout.actions)} steps (dots: next option)",
    )
    env.close()
    print(f"[4/4] rollout with option terminations (the paper's Figure 3): {picture}")
    return 0


def _add_train_options(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-options", help="learn options offline with MO2, HO2 or HO2-lim")
    p.add_argument(
        "--method", choices=["mo2", "ho2", "ho2-lim"], default=None, help="objective (default: the config's, else mo2)"
    )
    p.add_argument("--dataset", default=None, help="Minari dataset id (default: the config's)")
    p.add_argument("--config", default=None, help="YAML config, e.g. zoo_configs/options_pointmaze_cpu.yml")
    p.add_argument("--steps", type=int, default=None, help="total gradient steps (default: the config's total_steps)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--alpha", type=float, default=None, help="O_pred weight (MO2)")
    p.add_argument("--max-switches", type=int, default=None, help="switch cap N (HO2-lim)")
    p.add_argument("--device", default=None)
    p.add_argument("--save-path", default=None, help="options file to write (default: options_<method>.pt)")
    p.add_argument("--resume", default=None, help="continue from a trainer checkpoint")
    p.add_argument("--tensorboard-log", default=None)
    p.add_argument("--no-eval", action="store_true", help="skip the metrics table at the end")
    p.add_argument("--no-progress", action="store_true")
    _add_num_threads(p)


def _run_train_options(args: argparse.Namespace) -> int:
    from sb3_mo2.offline.config import build_trainer, load_trainer_config
    from sb3_mo2.offline.metrics import evaluate_options, format_metrics_table
    from sb3_mo2.offline.trainer import OfflineOptionTrainer

    _set_num_threads(args.num_threads)
    overrides = {
        key: value
        for key, value in {
            "method": args.method,
            "dataset": args.dataset,
            "seed": args.seed,
            "alpha": args.alpha,
            "max_switches": args.max_switches,
            "device": args.device,
            "tensorboard_log": args.tensorboard_log,
        }.items()
        if value is not None
    }
    if args.method in ("ho2", "ho2-lim") and args.alpha is None:
        overrides["alpha"] = 0.0
    if args.resume:
        resume_overrides = {k: v for k, v in overrides.items() if k in ("device", "tensorboard_log")}
        trainer = OfflineOptionTrainer.resume(args.resume, dataset=args.dataset, **resume_overrides)
        total_steps = args.steps
        if total_steps is None:
            raise ValueError("--resume needs --steps (the total step count to reach)")
    else:
        config = load_trainer_config(args.config) if args.config else {}
        if "dataset" not in {**config, **overrides}:
            raise ValueError("name a dataset with --dataset or a config that has one")
        trainer, config_steps = build_trainer(config, **overrides)
        total_steps = args.steps or config_steps
        if total_steps is None:
            raise ValueError("give --steps or a config with total_steps")
    print(f"training {trainer!r} to {total_steps} steps")
    trainer.learn(int(total_steps), progress_bar=not args.no_progress)
    save_path = Path(args.save_path or f"options_{trainer.method}.pt")
    trainer.options.save(save_path)
    checkpoint = trainer.save(save_path.with_name(save_path.stem + "_trainer.pt"))
    print(f"options: {save_path}\ntrainer checkpoint (options + p~T + optimisers, resumable): {checkpoint}")
    if not args.no_eval:
        metrics = evaluate_options(trainer.options, trainer.transition_model, trainer.dataset, seed=0)
        print(format_metrics_table({trainer.method: metrics}))
    return 0


def _add_evaluate_options(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate-options", help="switch rate, BC, CE(p~T) and bottleneck lift of saved options")
    p.add_argument(
        "path", nargs="+", help="options files or trainer checkpoints (p~T, needed for CE, comes from a checkpoint)"
    )
    p.add_argument("--dataset", default=None, help="Minari dataset id (default: the one the options were trained on)")
    p.add_argument("--val-batches", type=int, default=8)
    p.add_argument("--rollouts", type=int, default=2, help="CE rollout episodes")
    p.add_argument("--seed", type=int, default=0)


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
    from sb3_mo2.offline.metrics import evaluate_options, format_metrics_table

    rows = {}
    for path in args.path:
        options, model = _load_options_and_model(path)
        dataset = args.dataset or options.metadata.get("dataset_id")
        if dataset is None:
            raise ValueError(f"{path}: the options name no dataset; pass --dataset")
        if model is None:
            print(f"note: {path} holds no p~T (no trainer checkpoint beside it): CE and tran_nll are left out")
        rows[path] = evaluate_options(
            options,
            model,
            dataset,
            n_val_batches=args.val_batches,
            n_rollout_episodes=args.rollouts if model else 0,
            seed=args.seed,
        )
    print(format_metrics_table(rows))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sb3-mo2``."""
    from sb3_mo2.version import __version__

    parser = argparse.ArgumentParser(prog="sb3-mo2", description="MO2 / HO2 options for Stable-Baselines3")
    parser.add_argument("--version", action="version", version=f"sb3-mo2 {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_collect(sub)
    _add_quickstart(sub)
    _add_train_options(sub)
    _add_evaluate_options(sub)
    return parser


_COMMANDS = {
    "collect": _run_collect,
    "quickstart": _run_quickstart,
    "train-options": _run_train_options,
    "evaluate-options": _run_evaluate_options,
}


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
