"""``sb3-mo2 evaluate-options``: the metrics of saved options (switch rate, BC, CE(p~T), bottleneck and turn lifts,
exploration)."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from sb3_mo2.cli.common import add_parser
from sb3_mo2.common.arguments import non_negative_int, positive_int

__all__ = ["add_evaluate_options", "run_evaluate_options"]


def add_evaluate_options(sub: argparse._SubParsersAction) -> None:
    from sb3_mo2.offline.metric_descriptions import metrics_epilog  # no torch: the parser stays light

    p = add_parser(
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
        "--val-batches", type=positive_int, default=8, help="held-out batches of 64 snippets for switch rate, BC, lift"
    )
    p.add_argument("--rollouts", type=non_negative_int, default=2, help="CE rollout episodes (0: no CE)")
    p.add_argument(
        "--exploration-episodes",
        type=non_negative_int,
        default=None,
        metavar="N",
        help="episodes of a uniformly random controller over the options from the transfer spawn, for "
        "exploration_depth (0: skip; default: 10 for point options, 3 for ant options, whose episodes take ~2 s each)",
    )
    p.add_argument(
        "--exploration-steps",
        type=positive_int,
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
        type=non_negative_int,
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


def run_evaluate_options(args: argparse.Namespace) -> int:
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
