"""The offline Maze2D / AntMaze experiment: train options with one method and seed, then measure them.

One run per call, checkpointed, so runs can go in parallel and survive an interruption (the same command resumes):

    python benchmarks/offline_experiment.py run --config zoo_configs/options_pointmaze_cpu.yml \\
        --name ho2 --method ho2 --alpha 0 --seed 0 --out benchmarks/output/pointmaze_cpu
    python benchmarks/offline_experiment.py summarise --out benchmarks/output/pointmaze_cpu

``run`` writes ``<out>/<name>_seed<seed>/{options.pt, transition_model.pt, metrics.json}`` (the metrics of
:func:`sb3_mo2.offline.metrics.evaluate_options` on held-out snippets, plus wall time); ``summarise`` prints a markdown
table with the mean and spread over seeds of each run name.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import time
from collections import defaultdict
from pathlib import Path

import numpy as np


def run(args: argparse.Namespace) -> None:
    import torch

    from sb3_mo2.offline.config import build_trainer, load_trainer_config
    from sb3_mo2.offline.metrics import evaluate_options
    from sb3_mo2.offline.trainer import OfflineOptionTrainer

    torch.set_num_threads(args.threads)
    run_dir = Path(args.out) / f"{args.name}_seed{args.seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = run_dir / "metrics.json"
    if metrics_path.exists():
        print(f"{metrics_path} exists: nothing to do")
        return
    config = load_trainer_config(args.config)
    overrides: dict = {
        "seed": args.seed,
        "checkpoint_dir": str(run_dir / "checkpoints"),
        "tensorboard_log": str(run_dir / "tb"),
        "verbose": 0,
    }
    for key in ("method", "alpha", "max_switches", "dataset", "batch_size"):
        value = getattr(args, key)
        if value is not None:
            overrides[key] = value
    total_steps = args.steps or config.get("total_steps")
    checkpoints = sorted(glob.glob(str(run_dir / "checkpoints" / "*.pt")), key=os.path.getmtime)
    start = time.time()
    if checkpoints:
        trainer = OfflineOptionTrainer.resume(checkpoints[-1], verbose=0, tensorboard_log=str(run_dir / "tb"))
        print(f"resumed from {checkpoints[-1]} at step {trainer.num_steps}")
    else:
        trainer, config_steps = build_trainer(config, **overrides)
        total_steps = args.steps or config_steps
    trainer.learn(int(total_steps), progress_bar=not args.no_progress)
    train_minutes = (time.time() - start) / 60
    trainer.options.save(run_dir / "options.pt")
    torch.save(trainer.transition_model.state_dict(), run_dir / "transition_model.pt")
    trainer.save(run_dir / "final_checkpoint.pt")
    metrics = evaluate_options(
        trainer.options,
        trainer.transition_model,
        trainer.dataset,
        n_val_batches=args.val_batches,
        batch_size=64,
        n_rollout_episodes=args.rollouts,
        seed=0,
    )
    metrics.update(
        train_minutes=train_minutes,
        steps=int(trainer.num_steps),
        method=trainer.method,
        alpha=float(trainer.alpha),
        max_switches=trainer.max_switches,
        seed=args.seed,
        config=os.path.basename(args.config),
    )
    metrics_path.write_text(json.dumps(metrics, indent=2))
    print(json.dumps(metrics, indent=2))


def summarise(args: argparse.Namespace) -> None:
    groups: dict[str, list[dict]] = defaultdict(list)
    for path in sorted(glob.glob(os.path.join(args.out, "*", "metrics.json"))):
        name = os.path.basename(os.path.dirname(path)).rsplit("_seed", 1)[0]
        groups[name].append(json.loads(Path(path).read_text()))
    keys = ["switch_rate", "bc", "junction_lift", "ce", "tran_nll"]
    print("| run | seeds | steps | " + " | ".join(keys) + " | train min |")
    print("|---|---|---|" + "---|" * len(keys) + "---|")
    for name, rows in groups.items():
        cells = []
        for key in keys:
            values = np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)
            cells.append("n/a" if values.size == 0 else f"{values.mean():.3f} ± {values.std():.3f}")
        minutes = np.mean([r["train_minutes"] for r in rows])
        seeds = ",".join(str(r["seed"]) for r in rows)
        print(f"| {name} | {seeds} | {rows[0]['steps']} | " + " | ".join(cells) + f" | {minutes:.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run")
    p.add_argument("--config", required=True)
    p.add_argument("--name", required=True, help="run name (rows of the summary)")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--method", choices=["mo2", "ho2", "ho2-lim"])
    p.add_argument("--alpha", type=float)
    p.add_argument("--max-switches", dest="max_switches", type=int)
    p.add_argument("--dataset")
    p.add_argument("--batch-size", dest="batch_size", type=int)
    p.add_argument("--steps", type=int, help="gradient steps (default: the config's total_steps)")
    p.add_argument("--val-batches", type=int, default=16)
    p.add_argument("--rollouts", type=int, default=4, help="CE rollout episodes")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    s = sub.add_parser("summarise")
    s.add_argument("--out", required=True)
    args = parser.parse_args()
    run(args) if args.command == "run" else summarise(args)


if __name__ == "__main__":
    main()
