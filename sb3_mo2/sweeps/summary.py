"""From a sweep's output to result tables: mean and std over seeds per grid point (no Ray needed).

``sb3-mo2 sweep summarise OUT`` reads every finished trial's ``OUT/trials/<key>/result.json`` and writes

- ``OUT/summary.csv``: one row per grid point: its values, the seeds, ``<metric>_mean`` / ``<metric>_std`` of each
  metric (std over seeds, population std as ``sb3_mo2.experiments.offline.summary_table`` computes it), the nodes;
- ``OUT/summary.json``: the same with each seed's value, the sweep's settings and the best point by its metric;
- ``OUT/trials.csv``: one row per trial: its point, seed, the node it ran on, how often it started, every metric;

and prints the table in markdown. ``--results DIR`` also copies the three files into ``DIR`` (e.g.
``benchmarks/results/sweeps/<name>/``, the small files that notebooks and benchmarks/RESULTS.md read). With
``--merge``, the trials already in ``DIR/trials.csv`` that ``OUT`` does not hold are kept: a sweep run in parts
(``sb3-mo2 sweep ... --only``, on several machines or sessions) ends as one set of tables.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_mo2.sweeps.spec import OFFLINE_METRICS, TRANSFER_METRICS, SweepSpec

__all__ = [
    "TABLE_METRICS",
    "load_sweep_results",
    "markdown_table",
    "merge_earlier_results",
    "summarise_sweep",
    "summary_rows",
]

#: The metric columns of the printed table, per kind (the files hold every metric).
TABLE_METRICS = {
    "offline": ("switch_rate", "bc", "junction_lift", "turn_lift", "exploration_depth", "stalled_options", "train_minutes"),
    "transfer": ("success_greedy_last5", "success_greedy", "return_greedy", "primitive_steps", "wall_s"),
}


def load_sweep_results(out: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The sweep record and the finished trials of a sweep's output folder.

    :param out: the folder ``sb3-mo2 sweep`` wrote (``OUT/sweep.json``, ``OUT/trials/*/result.json``)
    :return: (the sweep record, the trials' results sorted by point and seed)
    :raises FileNotFoundError: ``out`` holds no sweep
    """
    out = Path(out)
    record_path = out / "sweep.json"
    if not record_path.is_file():
        raise FileNotFoundError(f"{os.fspath(out)!r} holds no sweep (no sweep.json): pass the --out folder of sb3-mo2 sweep")
    record = json.loads(record_path.read_text())
    results = [json.loads(p.read_text()) for p in sorted((out / "trials").glob("*/result.json"))]
    order = {t["key"]: i for i, t in enumerate(record.get("trials", []))}
    results.sort(key=lambda r: (order.get(r["key"], len(order)), r["key"]))
    return record, results


#: What a results folder and a sweep output must share to be merged (the summary.json keys).
_SAME_SWEEP_KEYS = ("sweep", "kind", "base", "settings", "overrides", "grid", "linked", "search", "seeds")
#: The trials.csv columns that are not metrics (besides the grid keys).
_TRIAL_COLUMNS = ("key", "point", "seed", "node_id", "hostname", "starts")


def _number(text: str) -> float | int | None:
    if text == "":
        return None
    value = float(text)
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


def merge_earlier_results(
    record: Mapping[str, Any], results: Sequence[Mapping[str, Any]], results_dir: str | os.PathLike[str]
) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any]]:
    """Add the trials of an earlier summary (``results_dir/trials.csv``) that ``results`` does not hold.

    Hand-written: Tune's own ``ResultGrid`` only reads a Tune experiment folder, and an earlier part of a sweep may
    survive only as its small result files (its ``runs/`` folder gone with a machine).

    :param record: the sweep record of the output folder (``OUT/sweep.json``)
    :param results: its finished trials (:func:`load_sweep_results`)
    :param results_dir: a folder ``sb3-mo2 sweep summarise ... --results`` wrote for the same sweep
    :return: (the record with every trial of the sweep file planned, the merged results in sweep order, what was
        merged: the folder, the kept trials' keys and the earlier command)
    :raises FileNotFoundError: ``results_dir`` holds no summary
    :raises ValueError: the earlier summary is of another sweep (name, base, settings, grid or seeds differ), or names a
        trial the sweep does not have
    """
    folder = Path(results_dir)
    summary_path, trials_path = folder / "summary.json", folder / "trials.csv"
    if not summary_path.is_file() or not trials_path.is_file():
        raise FileNotFoundError(
            f"--merge: {os.fspath(folder)!r} holds no summary.json and trials.csv to merge with (an earlier --results DIR)"
        )
    earlier = json.loads(summary_path.read_text())
    spec_data = dict(record["spec"])
    ours = {
        "sweep": spec_data["name"],
        "kind": spec_data["kind"],
        "base": spec_data["base"],
        "settings": spec_data["settings"],
        "overrides": spec_data.get("overrides", {}),
        "grid": spec_data["grid"],
        "linked": spec_data.get("linked") or {},
        "search": spec_data["search"],
        "seeds": spec_data["seeds"],
    }
    differ = [
        k
        for k in _SAME_SWEEP_KEYS
        if json.dumps(earlier.get(k, {} if k == "linked" else None), sort_keys=True, default=str)
        != json.dumps(ours[k], sort_keys=True, default=str)
    ]
    if differ:
        raise ValueError(
            f"--merge: {os.fspath(summary_path)} is of another sweep than the output folder ({', '.join(differ)} differ); "
            "merge parts of one sweep file run with the same --set values"
        )
    full = SweepSpec.from_dict({**spec_data, "only": []}).all_trials()
    by_key = {t.key: t for t in full}
    have = {r["key"] for r in results}
    grid_keys = set(spec_data["grid"]) | set(spec_data["search"])
    kept: list[dict[str, Any]] = []
    with trials_path.open(newline="") as handle:
        for row in csv.DictReader(handle):
            key = row["key"]
            if key in have:
                continue
            if key not in by_key:
                raise ValueError(f"--merge: {os.fspath(trials_path)} names trial {key!r}, which the sweep does not have")
            trial = by_key[key]
            metrics = {
                name: _number(value)
                for name, value in row.items()
                if name not in _TRIAL_COLUMNS and name not in grid_keys and _number(value) is not None
            }
            starts = _number(row.get("starts", ""))
            kept.append(
                {
                    "key": key,
                    "label": trial.label,
                    "point": dict(trial.point),
                    "seed": trial.seed,
                    "node_id": row.get("node_id", ""),
                    "hostname": row.get("hostname", ""),
                    "starts": starts,
                    "metrics": metrics,
                }
            )
    order = {t.key: i for i, t in enumerate(full)}
    merged = sorted([*results, *kept], key=lambda r: (order.get(r["key"], len(order)), r["key"]))
    full_record = {**record, "trials": [{k: v for k, v in t.to_dict().items() if k != "settings"} for t in full]}
    info = {"from": os.fspath(folder), "trials": [r["key"] for r in kept], "command": earlier.get("command")}
    return full_record, merged, info


def _metric_names(kind: str, results: Sequence[Mapping[str, Any]]) -> list[str]:
    known = OFFLINE_METRICS if kind == "offline" else TRANSFER_METRICS
    present = {k for r in results for k, v in r["metrics"].items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    extra = sorted(present - set(known) - {"seed", "steps", "batch_size", "seq_len", "max_switches", "alpha", "sample"})
    return [k for k in known if k in present] + extra


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = sum(values) / len(values)
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))


def summary_rows(record: Mapping[str, Any], results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per grid point (in sweep order): the point, its seeds, per metric the mean, std and per-seed values.

    :param record: the sweep record (``OUT/sweep.json``)
    :param results: the finished trials (:func:`load_sweep_results`)
    """
    kind = record["spec"]["kind"]
    metrics = _metric_names(kind, results)
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for result in results:
        groups.setdefault(result["label"], []).append(result)
    planned: dict[str, int] = {}
    for trial in record.get("trials", []):
        planned[trial["label"]] = planned.get(trial["label"], 0) + 1
    rows = []
    for label, members in groups.items():
        row: dict[str, Any] = {
            "point": label,
            "values": dict(members[0]["point"]),
            "seeds": [m["seed"] for m in members],
            "n_seeds": len(members),
            "planned_seeds": planned.get(label, len(members)),
            "nodes": sorted({m.get("node_id", "") for m in members}),
            "metrics": {},
        }
        for name in metrics:
            values = [float(m["metrics"][name]) for m in members if isinstance(m["metrics"].get(name), (int, float))]
            mean, std = _mean_std(values)
            row["metrics"][name] = {"mean": mean, "std": std, "values": values}
        rows.append(row)
    return rows


def _best(rows: Sequence[Mapping[str, Any]], metric: str, mode: str) -> str | None:
    scored = [(r["metrics"].get(metric, {}).get("mean"), r["point"]) for r in rows]
    scored = [(v, p) for v, p in scored if v is not None]
    if not scored:
        return None
    return (max if mode == "max" else min)(scored)[1]


def _fmt(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def markdown_table(rows: Sequence[Mapping[str, Any]], kind: str, metric: str | None = None) -> str:
    """The summary as a markdown table: point, seeds, ``mean ± std`` of the kind's table metrics.

    :param rows: from :func:`summary_rows`
    :param kind: ``"offline"`` or ``"transfer"``
    :param metric: the sweep's metric (always shown)
    """
    columns = [m for m in TABLE_METRICS[kind] if any(m in r["metrics"] for r in rows)]
    if metric and metric not in columns and any(metric in r["metrics"] for r in rows):
        columns.insert(0, metric)
    lines = ["| point | seeds | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    for row in rows:
        cells = []
        for name in columns:
            stats = row["metrics"].get(name)
            digits = 1 if name in ("train_minutes", "wall_s", "primitive_steps") else 3
            cells.append(
                "n/a"
                if not stats or stats["mean"] is None
                else f"{_fmt(stats['mean'], digits)} ± {_fmt(stats['std'], digits)}"
            )
        seeds = ",".join(str(s) for s in row["seeds"])
        if row["n_seeds"] < row["planned_seeds"]:
            seeds += f" ({row['n_seeds']} of {row['planned_seeds']})"
        lines.append(f"| {row['point']} | {seeds} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)


def summarise_sweep(
    out: str | os.PathLike[str],
    results_dir: str | os.PathLike[str] | None = None,
    quiet: bool = False,
    merge: bool = False,
) -> dict[str, Any]:
    """Write ``summary.csv``, ``summary.json`` and ``trials.csv`` into ``out`` (and ``results_dir``), print the table.

    :param out: the sweep's output folder
    :param results_dir: also copy the three files here (None: only ``out``)
    :param quiet: do not print
    :param merge: keep the trials of ``results_dir``'s earlier summary that ``out`` does not hold
        (:func:`merge_earlier_results`); the files in ``out`` then hold the merged tables too
    :return: the summary (as in ``summary.json``)
    :raises ValueError: ``merge`` without ``results_dir``, or an earlier summary of another sweep
    """
    if merge and results_dir is None:
        raise ValueError("--merge adds OUT's trials to those in --results DIR (results_dir): pass it")
    out = Path(out)
    record, results = load_sweep_results(out)
    merged = None
    if merge:
        record, results, merged = merge_earlier_results(record, results, results_dir)
    spec = record["spec"]
    rows = summary_rows(record, results)
    metric, mode = spec["metric"], spec["mode"]
    summary = {
        "sweep": spec["name"],
        "kind": spec["kind"],
        "base": spec["base"],
        "source": spec.get("source"),
        "command": record.get("command"),
        "settings": spec["settings"],
        "overrides": spec.get("overrides", {}),
        "grid": spec["grid"],
        **({"linked": spec["linked"]} if spec.get("linked") else {}),
        "search": spec["search"],
        "seeds": spec["seeds"],
        "metric": metric,
        "mode": mode,
        "std": "population std over seeds (ddof 0)",
        "trials_planned": len(record.get("trials", [])),
        "trials_finished": len(results),
        "nodes": sorted({r.get("node_id", "") for r in results}),
        "best": _best(rows, metric, mode),
        "points": rows,
    }
    if merged is not None:
        summary["merged"] = merged
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    names = _metric_names(spec["kind"], results)
    grid_keys = list(spec["grid"]) + list(spec["search"])
    _write_csv(
        out / "summary.csv",
        ["point", *grid_keys, "n_seeds", "seeds", *[f"{n}_{s}" for n in names for s in ("mean", "std")], "nodes"],
        [
            [
                r["point"],
                *[r["values"].get(k) for k in grid_keys],
                r["n_seeds"],
                " ".join(str(s) for s in r["seeds"]),
                *[r["metrics"][n][s] for n in names for s in ("mean", "std")],
                " ".join(r["nodes"]),
            ]
            for r in rows
        ],
    )
    _write_csv(
        out / "trials.csv",
        ["key", "point", *grid_keys, "seed", "node_id", "hostname", "starts", *names],
        [
            [
                r["key"],
                r["label"],
                *[r["point"].get(k) for k in grid_keys],
                r["seed"],
                r.get("node_id"),
                r.get("hostname"),
                r.get("starts"),
                *[r["metrics"].get(n) for n in names],
            ]
            for r in results
        ],
    )
    if results_dir is not None:
        target = Path(results_dir)
        target.mkdir(parents=True, exist_ok=True)
        for name in ("summary.csv", "summary.json", "trials.csv"):
            shutil.copyfile(out / name, target / name)
    if not quiet:
        print(
            f"sweep {spec['name']} ({spec['kind']}): {len(results)} of {summary['trials_planned']} trials finished"
            f", on {len(summary['nodes'])} Ray node id(s)"
            + (f" ({len(merged['trials'])} kept from {merged['from']})" if merged is not None else "")
        )
        print(markdown_table(rows, spec["kind"], metric))
        if summary["best"] is not None:
            print(f"best by {metric} ({mode}): {summary['best']}")
        where = f"{out / 'summary.csv'}, {out / 'summary.json'}, {out / 'trials.csv'}"
        print(f"wrote {where}" + (f" (and copies in {results_dir})" if results_dir is not None else ""))
    return summary
