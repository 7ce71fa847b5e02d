"""The AntMaze table measured fairly: every recipe, method and seed, MPO over every option set, and the floors.

The recipes (sweep files under ``zoo_configs/sweeps/``):

- **R0**: the packaged heading recipe: heading-frame pi^L (a fixed compass direction per option), the three
  hindsight label terms (pi^L, pi^C, beta), the support availability rule and ``terminate_unavailable`` at transfer;
- **R1**: the paper's terminations and initiation: the same pi^L and the pi^L label term only, every option
  available everywhere, an execution ends when beta fires (or at the 100-step cap, or when the ant flips);
- **R2**: R1 with a learnt heading per option in place of the given directions.

``floors`` measures a uniformly random controller over every option set of a recipe under that recipe's rules (success
within the task's 1000 steps, the share of episodes in which the ant flipped, the mean deepest BFS cell), cached beside
the options in the sweep's results folder. ``table`` writes ``benchmarks/results/antmaze_fair.json``: one row per
(recipe, method, offline seed, MPO seed) with ``greedy_success`` (the mean over the last 5 evaluations, at the task's
1000-step limit), ``primitive_steps`` and ``options``; the random-controller rows; and the recipe-free floors (the
scripted corridor options, flat SAC / TQC, HO2 from scratch) from their committed runs::

    python benchmarks/antmaze_fair.py floors --recipe R1 --episodes 30
    python benchmarks/antmaze_fair.py table --json benchmarks/results/antmaze_fair.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path("benchmarks/results")
#: recipe -> (offline sweep, transfer sweep, OptionEnv rules of the transfer and of the random-controller floor)
RECIPES: dict[str, dict[str, Any]] = {
    "R0": {
        "offline": "antmaze_fair_r0_offline",
        "transfer": "antmaze_fair_r0_transfer",
        "rules": {"availability": "support+controller:0.1", "terminate_unavailable": True, "max_option_steps": 100},
    },
    "R1": {
        "offline": "antmaze_fair_r1_offline",
        "transfer": "antmaze_fair_r1_transfer",
        "rules": {"max_option_steps": 100},
    },
    "R2": {
        "offline": "antmaze_fair_r2_offline",
        "transfer": "antmaze_fair_r2_transfer",
        "rules": {"max_option_steps": 100},
    },
}
#: the recipe-free floors: method -> the committed transfer run groups (benchmarks/results/transfer/<group>_seed<S>)
FLAT_FLOORS = {
    "scripted": "ant_scripted-corridor_smdp",
    "sac": "ant_flat-sac-flip_budget",
    "tqc": "ant_flat-tqc-flip_budget",
    "ho2-scratch": "ho2_scratch_ant_800k",
}


def _offline_trials(recipe: str) -> list[Path]:
    folder = RESULTS / "sweeps" / RECIPES[recipe]["offline"] / "trials"
    return sorted(p for p in folder.glob("*") if (p / "result.json").is_file() and (p / "options.pt").is_file())


def random_floor(options_path: Path, rules: dict[str, Any], episodes: int, seed: int) -> dict[str, float]:
    """A uniformly random controller over the options under the recipe's rules on ``sb3_mo2/AntMazeTransfer-v0``."""
    from sb3_mo2.common.registration import ANT_MAZE_TRANSFER_ID, make_maze_env
    from sb3_mo2.envs.exploration import random_controller_depth
    from sb3_mo2.envs.option_env import OptionEnv

    env = OptionEnv(make_maze_env(ANT_MAZE_TRANSFER_ID), str(options_path), **rules)
    try:
        return random_controller_depth(env, n_episodes=episodes, seed=seed)
    finally:
        env.close()


def floors(recipe: str, episodes: int, seed: int) -> list[dict[str, Any]]:
    """The random-controller floor of every finished option set of a recipe (cached as ``floor_random.json``)."""
    rows = []
    for trial in _offline_trials(recipe):
        cache = trial / "floor_random.json"
        settings = {"episodes": episodes, "seed": seed, "rules": RECIPES[recipe]["rules"]}
        cached = json.loads(cache.read_text()) if cache.is_file() else None
        if cached is not None and cached.get("settings") == settings:
            rows.append(cached)
            continue
        start = time.time()
        measured = random_floor(trial / "options.pt", RECIPES[recipe]["rules"], episodes, seed)
        record = {"settings": settings, "trial": trial.name, "measured": measured, "seconds": time.time() - start}
        cache.write_text(json.dumps(record, indent=2) + "\n")
        print(
            f"{recipe} {trial.name}: success {measured['success_rate']:.2f}, flipped {measured.get('flip_fraction', 0):.2f}, "
            f"depth {measured['depth_mean']:.2f} ({record['seconds']:.0f} s)",
            flush=True,
        )
        rows.append(record)
    return rows


def _last5(curve_path: Path) -> float | None:
    import csv

    if not curve_path.is_file():
        return None
    with curve_path.open() as handle:
        values = [float(r["success_greedy"]) for r in csv.DictReader(handle) if r.get("success_greedy") not in ("", None)]
    return float(np.mean(values[-5:])) if values else None


def table() -> list[dict[str, Any]]:
    """Every row of the fair table (see the module docstring)."""
    rows: list[dict[str, Any]] = []
    for recipe, spec in RECIPES.items():
        offline = {p.name: json.loads((p / "result.json").read_text()) for p in _offline_trials(recipe)}
        for key, result in offline.items():
            options = (RESULTS / "sweeps" / spec["offline"] / "trials" / key / "options.pt").as_posix()
            floor_path = RESULTS / "sweeps" / spec["offline"] / "trials" / key / "floor_random.json"
            if floor_path.is_file():
                measured = json.loads(floor_path.read_text())["measured"]
                rows.append(
                    {
                        "recipe": recipe,
                        "method": "random-controller",
                        "options_method": result["point"]["method"],
                        "offline_seed": result["seed"],
                        "mpo_seed": None,
                        "greedy_success": measured["success_rate"],
                        "primitive_steps": None,
                        "flip_fraction": measured.get("flip_fraction"),
                        "depth_mean": measured["depth_mean"],
                        "options": options,
                    }
                )
        transfer_trials = RESULTS / "sweeps" / spec["transfer"] / "trials"
        for folder in sorted(transfer_trials.glob("*")) if transfer_trials.is_dir() else []:
            result_path = folder / "result.json"
            if not result_path.is_file():
                continue
            result = json.loads(result_path.read_text())
            offline_key = result["point"]["offline"]
            method, offline_seed = offline_key.rsplit("_s", 1)
            metrics = result["metrics"]
            rows.append(
                {
                    "recipe": recipe,
                    "method": method,
                    "offline_seed": int(offline_seed),
                    "mpo_seed": result["seed"],
                    "greedy_success": metrics.get("success_greedy_last5"),
                    "primitive_steps": metrics.get("primitive_steps"),
                    "decisions": metrics.get("decisions"),
                    "train_successes": metrics.get("train_successes"),
                    "train_episodes": metrics.get("train_episodes"),
                    "options": result["settings"].get("options"),
                }
            )
    for method, group in FLAT_FLOORS.items():
        for run in sorted((RESULTS / "transfer").glob(f"{group}_seed*")):
            summary = json.loads((run / "summary.json").read_text())
            rows.append(
                {
                    "recipe": None,
                    "method": method,
                    "offline_seed": None,
                    "mpo_seed": summary.get("seed"),
                    "greedy_success": _last5(run / "curve.csv"),
                    "primitive_steps": summary.get("primitive_steps"),
                    "options": summary.get("options"),
                    "run": (run / "summary.json").as_posix(),
                }
            )
    return rows


def main(argv: list[str] | None = None) -> Any:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    f = sub.add_parser("floors", help="the random-controller floor of every option set of a recipe")
    f.add_argument("--recipe", choices=sorted(RECIPES), required=True)
    f.add_argument("--episodes", type=int, default=30)
    f.add_argument("--seed", type=int, default=0)
    t = sub.add_parser("table", help="write the fair table")
    t.add_argument("--json", default=str(RESULTS / "antmaze_fair.json"))
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    if args.command == "floors":
        return floors(args.recipe, args.episodes, args.seed)
    rows = table()
    command = shlex.join(["python", "benchmarks/antmaze_fair.py", *(argv if argv is not None else sys.argv[1:])])
    record = {"command": command, "date": time.strftime("%Y-%m-%d"), "recipes": RECIPES, "rows": rows}
    Path(args.json).write_text(json.dumps(record, indent=2) + "\n")
    by_key: dict[tuple[Any, Any], list[float]] = {}
    for row in rows:
        if row["greedy_success"] is not None:
            by_key.setdefault((row["recipe"], row["method"]), []).append(row["greedy_success"])
    for (recipe, method), values in sorted(by_key.items(), key=lambda kv: (str(kv[0][0]), kv[0][1])):
        shown = ", ".join(f"{v:.2f}" for v in values)
        print(
            f"{recipe or '-':>4} {method:>17}: mean {np.mean(values):.2f} ± {np.std(values):.2f} over {len(values)} ({shown})"
        )
    return record


if __name__ == "__main__":
    main()
