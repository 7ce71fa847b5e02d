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
    for key in ("method", "alpha", "max_switches", "dataset", "batch_size", "likelihood"):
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
        batch_size=int(trainer.batch_size),
        seq_len=int(trainer.seq_len),
        likelihood=trainer.likelihood,
        clipped_action_fraction=trainer.clipped_action_fraction,
    )
    metrics_path.write_text(json.dumps(metrics, indent=2))
    print(json.dumps(metrics, indent=2))


SUMMARY_KEYS = [
    "switch_rate",
    "bc",
    "junction_lift",
    "turn_lift",
    "ce",
    "tran_nll",
    "exploration_depth",
    "stalled_options",
]


def summarise(args: argparse.Namespace) -> None:
    """A markdown table (mean ± std over seeds per run name); with ``--results DIR`` also copy every run's
    ``metrics.json`` there as ``<name>_seed<S>.json`` (the small files the notebooks and RESULTS.md read)."""
    groups: dict[str, list[dict]] = defaultdict(list)
    if args.results:
        Path(args.results).mkdir(parents=True, exist_ok=True)
    for path in sorted(glob.glob(os.path.join(args.out, "*", "metrics.json"))):
        name, seed = os.path.basename(os.path.dirname(path)).rsplit("_seed", 1)
        metrics = json.loads(Path(path).read_text())
        groups[name].append(metrics)
        if args.results:
            (Path(args.results) / f"{name}_seed{seed}.json").write_text(json.dumps(metrics, indent=2))
    keys = SUMMARY_KEYS
    print("| run | likelihood | seeds | steps | " + " | ".join(keys) + " | train min |")
    print("|---|---|---|---|" + "---|" * len(keys) + "---|")
    for name, rows in groups.items():
        cells = []
        for key in keys:
            values = np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)
            cells.append("n/a" if values.size == 0 else f"{values.mean():.3f} ± {values.std():.3f}")
        minutes = np.mean([r["train_minutes"] for r in rows])
        seeds = ",".join(str(r["seed"]) for r in rows)
        likelihood = ",".join(sorted({str(r.get("likelihood", "gaussian")) for r in rows}))
        print(f"| {name} | {likelihood} | {seeds} | {rows[0]['steps']} | " + " | ".join(cells) + f" | {minutes:.0f} |")


def exploration_depths(
    options_path: str, env_id: str, n_episodes: int, seed: int, variants: dict[str, dict]
) -> dict[str, dict[str, float]]:
    """``random_controller_depth`` of one options file under each OptionEnv variant (availability / stall rules)."""
    from sb3_mo2.envs.exploration import random_controller_depth
    from sb3_mo2.envs.option_env import OptionEnv
    from sb3_mo2.envs.registration import make_maze_env

    results = {}
    for variant, kwargs in variants.items():
        env = OptionEnv(make_maze_env(env_id), options_path, **kwargs)
        try:
            results[variant] = random_controller_depth(env, n_episodes=n_episodes, seed=seed)
        finally:
            env.close()
    return results


#: OptionEnv settings under which exploration depth is measured; the selection rule uses ``plain``
DEPTH_VARIANTS = {
    "plain": {},
    "controller": {"availability": "controller"},
    "controller+stall": {"availability": "controller", "stall_termination": True},
}


def select(args: argparse.Namespace) -> None:
    """The paper's rule for what gets packaged (appendix B.2): per method, the seed that traverses the maze deepest.

    Depth is the mean deepest BFS cell distance from the transfer spawn reached by a uniformly random controller over
    the options (``sb3_mo2.envs.exploration.random_controller_depth``), without availability or stall rules. Ties go
    to the lower seed. Writes ``<out>/selection.json`` (every seed's depth under every variant) and, with
    ``--package DIR``, copies each selected ``options.pt`` to ``DIR/<prefix>_<method>.pt`` with the selection recorded
    in its metadata.
    """
    import torch

    from sb3_mo2.options.policy import OptionPolicy

    torch.set_num_threads(args.threads)
    selection: dict = {"rule": "max mean exploration depth (plain OptionEnv), ties to the lower seed", "runs": {}}
    selection.update(env_id=args.env, episodes=args.episodes, seed=args.seed, variants=DEPTH_VARIANTS)
    for name in args.names:
        runs = sorted(glob.glob(os.path.join(args.out, f"{name}_seed*", "options.pt")))
        if not runs:
            raise FileNotFoundError(f"no {name}_seed*/options.pt under {args.out}")
        per_seed = {}
        for path in runs:
            seed = int(Path(path).parent.name.rsplit("_seed", 1)[1])
            start = time.time()
            # cached beside the run: a later select (more seeds finished) does not recompute the finished ones
            cache = Path(path).parent / f"depth_{Path(args.env).name}_{args.episodes}eps_seed{args.seed}.json"
            cached = json.loads(cache.read_text()) if cache.exists() else None
            if cached is not None and cached.keys() == DEPTH_VARIANTS.keys():
                per_seed[seed] = cached
            else:
                per_seed[seed] = exploration_depths(path, args.env, args.episodes, args.seed, DEPTH_VARIANTS)
                cache.write_text(json.dumps(per_seed[seed], indent=2))
            print(
                f"{name} seed {seed}: "
                + ", ".join(f"{v} {r['depth_mean']:.2f}" for v, r in per_seed[seed].items())
                + f" ({time.time() - start:.0f} s)",
                flush=True,
            )
        best = max(sorted(per_seed), key=lambda s: (per_seed[s]["plain"]["depth_mean"], -s))
        selection["runs"][name] = {"selected_seed": best, "depths": per_seed}
        if args.package:
            options = OptionPolicy.load(os.path.join(args.out, f"{name}_seed{best}", "options.pt"))
            options.metadata["selection"] = {
                "rule": selection["rule"],
                "env_id": args.env,
                "episodes": args.episodes,
                "depth_by_seed": {str(s): r["plain"]["depth_mean"] for s, r in per_seed.items()},
            }
            method = options.metadata.get("method", name)
            target = Path(args.package) / f"{args.prefix}_{method}.pt"
            options.save(target)
            print(f"{name}: seed {best} -> {target}")
    (Path(args.out) / "selection.json").write_text(json.dumps(selection, indent=2))
    if args.results:
        Path(args.results).write_text(json.dumps(selection, indent=2))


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
    p.add_argument("--likelihood", choices=["auto", "gaussian", "censored"], help="pi^L's likelihood (default: the config's)")
    p.add_argument("--steps", type=int, help="gradient steps (default: the config's total_steps)")
    p.add_argument("--val-batches", type=int, default=16)
    p.add_argument("--rollouts", type=int, default=4, help="CE rollout episodes")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    s = sub.add_parser("summarise")
    s.add_argument("--out", required=True)
    s.add_argument("--results", default=None, help="copy each run's metrics.json here as <name>_seed<S>.json")
    c = sub.add_parser("select", help="per method, the seed whose options carry a random controller deepest")
    c.add_argument("--out", required=True)
    c.add_argument("--names", nargs="+", required=True, help="run names (e.g. mo2_a0.2 ho2 ho2-lim_N1)")
    c.add_argument("--env", default="sb3_mo2/PointMazeTransfer-v0", help="the maze whose spawn depth is measured from")
    c.add_argument("--episodes", type=int, default=30)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--package", default=None, help="copy the selected options here (e.g. sb3_mo2/options/pretrained)")
    c.add_argument("--prefix", default="pointmaze", help="packaged file name prefix: <prefix>_<method>.pt")
    c.add_argument("--results", default=None, help="also write the selection JSON here (benchmarks/results/...)")
    c.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    {"run": run, "summarise": summarise, "select": select}[args.command](args)


if __name__ == "__main__":
    main()
