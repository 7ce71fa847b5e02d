"""The four-rooms experiment: the doorway lift of every option set of a sweep, both ways, in one table.

After ``sb3-mo2 sweep fourrooms_methods --results benchmarks/results/sweeps/fourrooms_methods`` (and the other
four-rooms sweeps), measure every finished trial's options (:func:`sb3_mo2.experiments.fourrooms.doorway_metrics`:
the doorway lift on held-out data and in execution under a uniformly random controller, switch rate, BC, exploration
depth) and write one JSON of rows, with the mean and population std over seeds per grid point::

    python benchmarks/fourrooms_experiment.py doorways benchmarks/results/sweeps/fourrooms_methods \\
        --json benchmarks/results/fourrooms/doorways_methods.json

Each trial's row is cached beside its options (``doorways.json``), so a rerun measures only new trials.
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

#: the columns of the printed table (and of the per-point means)
COLUMNS = (
    "doorway_lift",
    "doorway_lift_execution",
    "switch_rate",
    "bc",
    "execution_mean",
    "exploration_depth",
    "doorway_end_share",
    "doorway_step_share",
)


def measure_sweep(results: Path, n_val_batches: int, n_execution_episodes: int, seed: int) -> list[dict[str, Any]]:
    """One row per finished trial of a sweep results folder (``trials/<key>/result.json`` and ``options.pt``)."""
    import torch

    from sb3_mo2.experiments.fourrooms import doorway_metrics
    from sb3_mo2.options.policy import OptionPolicy
    from sb3_mo2.options.transition_model import TransitionModel

    rows = []
    for folder in sorted((results / "trials").iterdir()):
        result_path, options_path = folder / "result.json", folder / "options.pt"
        if not (result_path.is_file() and options_path.is_file()):
            continue
        cache = folder / "doorways.json"
        settings = {"n_val_batches": n_val_batches, "n_execution_episodes": n_execution_episodes, "seed": seed}
        cached = json.loads(cache.read_text()) if cache.is_file() else None
        if cached is not None and cached.get("settings") == settings:
            rows.append(cached["row"])
            continue
        result = json.loads(result_path.read_text())
        options = OptionPolicy.load(options_path)
        model = None
        model_path = folder / "transition_model.pt"
        if model_path.is_file():  # a sweep keeps p~T's state dict; its sizes are read back from the weights
            config = dict(result["settings"])
            state = torch.load(model_path, weights_only=True)
            model = TransitionModel.from_config(
                {
                    "state_dim": options.state_dim,
                    "action_dim": options.action_dim,
                    "num_options": options.num_options,
                    "net_arch": config.get("transition_net_arch") or config.get("net_arch"),
                    "n_components": config.get("n_components", 4),
                    "target_dims": state["target_index"].tolist(),
                    "sigma_min": config.get("sigma_min", 1e-3),
                    "normalize_states": bool(config.get("normalize_states", True)),
                },
                state,
            )
        start = time.time()
        metrics = doorway_metrics(
            options, result["settings"]["dataset"], model, n_val_batches, n_execution_episodes, seed=seed
        )
        row = {"key": result["key"], "label": result["label"], "seed": result["seed"], "point": result["point"]}
        row.update({k: float(v) for k, v in metrics.items()})
        row["seconds"] = time.time() - start
        cache.write_text(json.dumps({"settings": settings, "row": row}, indent=2) + "\n")
        print(f"{row['key']}: " + ", ".join(f"{c} {row.get(c, float('nan')):.3f}" for c in COLUMNS[:4]), flush=True)
        rows.append(row)
    return rows


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and population std over seeds of each column, per grid point (label)."""
    points: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        points.setdefault(row["label"], []).append(row)
    summary = []
    for label, group in points.items():
        entry: dict[str, Any] = {"label": label, "seeds": sorted(r["seed"] for r in group)}
        for column in COLUMNS:
            values = np.asarray([r.get(column, np.nan) for r in group], dtype=np.float64)
            entry[column] = {"mean": float(np.nanmean(values)), "std": float(np.nanstd(values)), "values": values.tolist()}
        summary.append(entry)
    return summary


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("doorways", help="the doorway lifts of every finished trial of a sweep results folder")
    d.add_argument("results", nargs="+", help="sweep results folders (benchmarks/results/sweeps/<name>)")
    d.add_argument("--val-batches", dest="val_batches", type=int, default=16, help="held-out batches of 64 snippets")
    d.add_argument("--episodes", type=int, default=20, help="random-controller episodes of the execution lift")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--json", default=None, help="write the rows and the summary here")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    rows: list[dict[str, Any]] = []
    for folder in args.results:
        sweep_rows = measure_sweep(Path(folder), args.val_batches, args.episodes, args.seed)
        for row in sweep_rows:
            row["sweep"] = Path(folder).name
        rows += sweep_rows
    summary = summarise(rows)
    print("| point | seeds | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 2) + "|")
    for entry in summary:
        cells = " | ".join(f"{entry[c]['mean']:.3f} ± {entry[c]['std']:.3f}" for c in COLUMNS)
        print(f"| {entry['label']} | {','.join(map(str, entry['seeds']))} | {cells} |")
    record = {
        "command": shlex.join(["python", "benchmarks/fourrooms_experiment.py", *(argv if argv is not None else sys.argv[1:])]),
        "date": time.strftime("%Y-%m-%d"),
        "rows": rows,
        "summary": summary,
    }
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n")
    return record


if __name__ == "__main__":
    main()
