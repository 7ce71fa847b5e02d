"""The offline Maze2D / AntMaze experiment: train options with one method and seed, then measure them.

One run per call, checkpointed, so runs can go in parallel and survive an interruption (the same command resumes)::

    python benchmarks/offline_experiment.py run --config zoo_configs/options_pointmaze_cpu.yml \\
        --name ho2 --method ho2 --alpha 0 --seed 0 --out benchmarks/output/pointmaze_cpu
    python benchmarks/offline_experiment.py summarise --out benchmarks/output/pointmaze_cpu

``run`` builds the trainer from the config (:func:`sb3_mo2.offline.config.build_trainer`, the path of
``sb3-mo2 train-options --config``), or resumes it from the run's latest periodic checkpoint (by step), and writes
``<out>/<name>_seed<seed>/{options.pt, transition_model.pt, final_checkpoint.pt, metrics.json}`` (the metrics of
:func:`sb3_mo2.offline.metrics.evaluate_options` on held-out snippets, plus wall time); ``summarise`` prints a markdown
table with the mean and spread over seeds of each run name; ``select`` applies the rule that chose the packaged
options (:func:`select_seeds`).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEPTH_VARIANTS",
    "SELECTION_RULE",
    "SUMMARY_KEYS",
    "build_parser",
    "exploration_depths",
    "latest_checkpoint",
    "load_run_metrics",
    "main",
    "run_offline",
    "select_seeds",
    "summary_table",
]

#: The metrics of the ``summarise`` table.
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
#: OptionEnv settings under which exploration depth is measured; the selection rule uses ``plain``
DEPTH_VARIANTS = {
    "plain": {},
    "controller": {"availability": "controller"},
    "controller+stall": {"availability": "controller", "stall_termination": True},
}
#: The packaging rule of the paper's appendix B.2, as recorded in ``selection.json`` and the options' metadata.
SELECTION_RULE = "max mean exploration depth (plain OptionEnv), ties to the lower seed"
#: The trainer overrides ``run`` takes from its flags (None: the config's value).
OVERRIDE_FLAGS = ("method", "alpha", "max_switches", "dataset", "batch_size", "likelihood")


def latest_checkpoint(checkpoint_dir: str | os.PathLike[str], run_name: str) -> Path | None:
    """The periodic checkpoint of the highest step of a run (the trainer's ``<run_name>_checkpoint_<step>_steps.pt``).

    :param checkpoint_dir: the run's checkpoint directory (missing: None)
    :param run_name: the trainer's run name (``tb_log_name``, by default the method)
    :return: the path, or None when the run has none
    """
    from sb3_mo2.common.outputs import periodic_checkpoints

    found = periodic_checkpoints(checkpoint_dir, run_name)
    return found[-1][1] if found else None


def run_offline(
    config: str | os.PathLike[str] | Mapping[str, Any],
    run_dir: str | os.PathLike[str],
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    steps: int | None = None,
    evaluation: Mapping[str, Any] | None = None,
    progress_bar: bool = True,
    config_label: str | None = None,
) -> dict[str, Any]:
    """Train one method and seed into ``run_dir`` (or resume it there), save the options and measure them.

    The lifecycle is :class:`~sb3_mo2.offline.run.OfflineRun`'s: a run with periodic checkpoints in
    ``<run_dir>/checkpoints`` resumes from the latest one (by step), and the settings asked for must agree with it.

    :param config: an option-training config (a file, a packaged config's name, or its loaded mapping)
    :param run_dir: the run's folder (``<out>/<name>_seed<seed>``); its ``checkpoints/`` and ``tb/`` are the trainer's
    :param seed: the training seed
    :param overrides: trainer settings that replace the config's (e.g. ``method``, ``alpha``, ``max_switches``)
    :param steps: gradient steps (None: the config's ``total_steps``)
    :param evaluation: :func:`~sb3_mo2.offline.metrics.evaluate_options` arguments over
        :data:`~sb3_mo2.offline.run.DEFAULT_EVALUATION` (16 held-out batches of 64 snippets, 4 CE rollout episodes,
        seed 0)
    :param progress_bar: show the trainer's progress bar
    :param config_label: what ``metrics.json`` records as ``config`` (default: the config file's name)
    :return: the metrics, also written to ``<run_dir>/metrics.json``
    :raises ~sb3_mo2.offline.run.ResumeMismatchError: resuming with settings that disagree with the checkpoint
    """
    from sb3_mo2.offline.config import load_trainer_config
    from sb3_mo2.offline.run import DEFAULT_EVALUATION, OfflineRun

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    settings = dict(config) if isinstance(config, Mapping) else load_trainer_config(config)
    if config_label is None:
        config_label = "config" if isinstance(config, Mapping) else os.path.basename(os.fspath(config))
    overrides = {
        "seed": seed,
        "checkpoint_dir": str(run_dir / "checkpoints"),
        "tensorboard_log": str(run_dir / "tb"),
        "verbose": 0,
        **(overrides or {}),
    }
    run_name = settings.get("tb_log_name") or overrides.get("method") or settings.get("method") or "mo2"
    checkpoint = latest_checkpoint(run_dir / "checkpoints", run_name)
    run = OfflineRun.start(settings, resume=checkpoint, total_steps=steps, **overrides)
    if checkpoint is not None:
        print(f"resumed from {checkpoint} at step {run.trainer.num_steps}")
    run.learn(progress_bar=progress_bar)
    run.save_files(run_dir)
    metrics = run.evaluate({**DEFAULT_EVALUATION, **(evaluation or {})}, config=config_label)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _run(args: argparse.Namespace) -> None:
    """The ``run`` command (see the module docstring)."""
    import torch

    torch.set_num_threads(args.threads)
    run_dir = Path(args.out) / f"{args.name}_seed{args.seed}"
    metrics_path = run_dir / "metrics.json"
    if metrics_path.exists():
        print(f"{metrics_path} exists: nothing to do")
        return
    overrides = {key: getattr(args, key) for key in OVERRIDE_FLAGS if getattr(args, key) is not None}
    metrics = run_offline(
        args.config,
        run_dir,
        seed=args.seed,
        overrides=overrides,
        steps=args.steps,
        evaluation={"n_val_batches": args.val_batches, "n_rollout_episodes": args.rollouts},
        progress_bar=not args.no_progress,
    )
    print(json.dumps(metrics, indent=2))


def load_run_metrics(out: str | os.PathLike[str]) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """The ``metrics.json`` of every finished run under ``out``, grouped by run name.

    :param out: the runs' folder (``<out>/<name>_seed<S>/metrics.json``)
    :return: run name -> ``(seed, metrics)`` pairs, in file-name order
    """
    groups: dict[str, list[tuple[int, dict[str, Any]]]] = defaultdict(list)
    for path in sorted(glob.glob(os.path.join(os.fspath(out), "*", "metrics.json"))):
        name, seed = os.path.basename(os.path.dirname(path)).rsplit("_seed", 1)
        groups[name].append((int(seed), json.loads(Path(path).read_text())))
    return dict(groups)


def summary_table(groups: Mapping[str, Sequence[tuple[int, Mapping[str, Any]]]], keys: Sequence[str] = SUMMARY_KEYS) -> str:
    """A markdown table: per run name the likelihood, seeds, steps, mean ± std over seeds of each key, train minutes.

    :param groups: from :func:`load_run_metrics`
    :param keys: the metric columns
    :return: the table text
    """
    lines = ["| run | likelihood | seeds | steps | " + " | ".join(keys) + " | train min |"]
    lines.append("|---|---|---|---|" + "---|" * len(keys) + "---|")
    for name, runs in groups.items():
        rows = [metrics for _, metrics in runs]
        cells = []
        for key in keys:
            values = np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)
            cells.append("n/a" if values.size == 0 else f"{values.mean():.3f} ± {values.std():.3f}")
        minutes = np.mean([r["train_minutes"] for r in rows])
        seeds = ",".join(str(r["seed"]) for r in rows)
        likelihood = ",".join(sorted({str(r.get("likelihood", "gaussian")) for r in rows}))
        lines.append(f"| {name} | {likelihood} | {seeds} | {rows[0]['steps']} | " + " | ".join(cells) + f" | {minutes:.0f} |")
    return "\n".join(lines)


def _summarise(args: argparse.Namespace) -> None:
    """The ``summarise`` command: the markdown table (mean ± std over seeds per run name); with ``--results DIR`` also
    copy every run's ``metrics.json`` there as ``<name>_seed<S>.json`` (the small files the notebooks and RESULTS.md
    read)."""
    groups = load_run_metrics(args.out)
    if args.results:
        Path(args.results).mkdir(parents=True, exist_ok=True)
        for name, runs in groups.items():
            for seed, metrics in runs:
                (Path(args.results) / f"{name}_seed{seed}.json").write_text(json.dumps(metrics, indent=2))
    print(summary_table(groups))


def exploration_depths(
    options_path: str, env_id: str, n_episodes: int, seed: int, variants: Mapping[str, Mapping[str, Any]]
) -> dict[str, dict[str, float]]:
    """``random_controller_depth`` of one options file under each OptionEnv variant (availability / stall rules).

    :param options_path: the options file
    :param env_id: the maze whose spawn depth is measured from
    :param n_episodes: random-controller episodes per variant
    :param seed: their first reset seed
    :param variants: variant name -> OptionEnv keyword arguments (e.g. :data:`DEPTH_VARIANTS`)
    :return: variant -> the depth measurements
    """
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.envs.exploration import random_controller_depth
    from sb3_mo2.envs.option_env import OptionEnv

    results = {}
    for variant, kwargs in variants.items():
        env = OptionEnv(make_maze_env(env_id), options_path, **kwargs)
        try:
            results[variant] = random_controller_depth(env, n_episodes=n_episodes, seed=seed)
        finally:
            env.close()
    return results


def select_seeds(
    out: str | os.PathLike[str],
    names: Sequence[str],
    env_id: str = "sb3_mo2/PointMazeTransfer-v0",
    episodes: int = 30,
    seed: int = 0,
    package: str | os.PathLike[str] | None = None,
    prefix: str = "pointmaze",
) -> dict[str, Any]:
    """The paper's rule for what gets packaged (appendix B.2): per method, the seed that traverses the maze deepest.

    Depth is the mean deepest BFS cell distance from the transfer spawn reached by a uniformly random controller over
    the options (:func:`sb3_mo2.envs.exploration.random_controller_depth`), without availability or stall rules. Ties
    go to the lower seed. Each seed's depths are cached beside its run, so a later selection (more seeds finished)
    does not recompute the finished ones. Writes ``<out>/selection.json`` (every seed's depth under every variant)
    and, with ``package``, copies each selected ``options.pt`` to ``<package>/<prefix>_<method>.pt`` with the
    selection recorded in its metadata.

    :param out: the runs' folder (``<out>/<name>_seed<S>/options.pt``)
    :param names: run names (e.g. ``mo2_a0.2 ho2 ho2-lim_N1``)
    :param env_id: the maze whose spawn depth is measured from
    :param episodes: random-controller episodes per seed and variant
    :param seed: their first reset seed
    :param package: where the selected options are copied (None: nowhere)
    :param prefix: the packaged file names' prefix
    :return: the selection (as written to ``selection.json``)
    :raises FileNotFoundError: a run name has no finished run under ``out``
    """
    from sb3_mo2.options.policy import OptionPolicy

    selection: dict[str, Any] = {"rule": SELECTION_RULE, "runs": {}}
    selection.update(env_id=env_id, episodes=episodes, seed=seed, variants=DEPTH_VARIANTS)
    for name in names:
        runs = sorted(glob.glob(os.path.join(os.fspath(out), f"{name}_seed*", "options.pt")))
        if not runs:
            raise FileNotFoundError(f"no {name}_seed*/options.pt under {out}")
        per_seed = {}
        for path in runs:
            run_seed = int(Path(path).parent.name.rsplit("_seed", 1)[1])
            start = time.time()
            cache = Path(path).parent / f"depth_{Path(env_id).name}_{episodes}eps_seed{seed}.json"
            cached = json.loads(cache.read_text()) if cache.exists() else None
            if cached is not None and cached.keys() == DEPTH_VARIANTS.keys():
                per_seed[run_seed] = cached
            else:
                per_seed[run_seed] = exploration_depths(path, env_id, episodes, seed, DEPTH_VARIANTS)
                cache.write_text(json.dumps(per_seed[run_seed], indent=2))
            print(
                f"{name} seed {run_seed}: "
                + ", ".join(f"{v} {r['depth_mean']:.2f}" for v, r in per_seed[run_seed].items())
                + f" ({time.time() - start:.0f} s)",
                flush=True,
            )
        best = max(sorted(per_seed), key=lambda s: (per_seed[s]["plain"]["depth_mean"], -s))
        selection["runs"][name] = {"selected_seed": best, "depths": per_seed}
        if package:
            options = OptionPolicy.load(os.path.join(os.fspath(out), f"{name}_seed{best}", "options.pt"))
            options.metadata["selection"] = {
                "rule": selection["rule"],
                "env_id": env_id,
                "episodes": episodes,
                "depth_by_seed": {str(s): r["plain"]["depth_mean"] for s, r in per_seed.items()},
            }
            method = options.metadata.get("method", name)
            target = Path(package) / f"{prefix}_{method}.pt"
            options.save(target)
            print(f"{name}: seed {best} -> {target}")
    (Path(out) / "selection.json").write_text(json.dumps(selection, indent=2))
    return selection


def _select(args: argparse.Namespace) -> None:
    """The ``select`` command (:func:`select_seeds`); ``--results`` also writes the selection JSON there."""
    import torch

    torch.set_num_threads(args.threads)
    selection = select_seeds(args.out, args.names, args.env, args.episodes, args.seed, args.package, args.prefix)
    if args.results:
        Path(args.results).write_text(json.dumps(selection, indent=2))


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line parser (``run``, ``summarise``, ``select``).

    :param prog: the program name in usage lines (default: argparse's)
    """
    parser = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    return parser


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Run one command.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :param prog: the program name in usage lines
    :return: the exit status
    """
    args = build_parser(prog).parse_args(list(sys.argv[1:] if argv is None else argv))
    {"run": _run, "summarise": _summarise, "select": _select}[args.command](args)
    return 0
