"""Sweep files: what a sweep runs, read and checked before anything starts (no Ray, no torch).

A sweep file is one YAML mapping::

    name: pointmaze_alpha_cpu          # the sweep's name (default: the file's stem)
    kind: offline                      # offline (option training) or transfer (MPO over options)
    base: options_pointmaze_cpu        # offline: an option-training config; transfer: an rl-zoo3 file (mpo)
    settings: {method: mo2}            # fixed values over the base config (offline: its keys; transfer: run flags)
    grid:                              # the cross product of these lists
      alpha: [0.1, 0.2, 0.4, 0.6, 0.8, 1.0]
    linked:                            # optional: settings that go with a grid value (here: HO2 trains with alpha 0)
      method: {ho2: {alpha: 0}, ho2-lim: {alpha: 0}}
    search:                            # optional: sampled values (uniform, loguniform, randint, choice)
      learning_rate: {loguniform: [1.0e-4, 1.0e-3]}
    num_samples: 1                     # samples of the search space (each one crossed with the grid and the seeds)
    search_seed: 0                     # seeds the samples, so a sweep (and its resume) draws the same points
    seeds: [0, 1, 2]                   # every grid point and sample runs once per seed
    metric: switch_rate                # the metric the summary ranks the points by
    mode: min                          # min or max (default: min for switch_rate, ce, ... and times; else max)
    resources: {cpu: 1, gpu: 0}        # per trial; gpu: auto takes one GPU per trial where the cluster has GPUs
    evaluation: {n_val_batches: 16}    # offline: the final evaluate_options arguments
    report_interval: 500               # offline: gradient steps between reports and Tune checkpoints
    datasets:                          # offline: how to make a dataset that is missing (sb3-mo2 collect NAME, flags)
      sb3_mo2/pointmaze-large-v0: {collect: pointmaze-large, steps: 1000000, seed: 0}

Offline settings and grid keys are those of an option-training config (``zoo_configs/options_*.yml``) except the ones
the sweep sets itself (``seed`` from ``seeds``; where checkpoints and logs go). Transfer settings and grid keys are the
fields of :class:`~sb3_mo2.experiments.transfer.settings.TransferSettings`, which are the flags of
``sb3-mo2 transfer run`` by their long names with ``_`` for ``-`` (``env``, ``options``, ``decisions``, ``eval_freq``,
...), and ``hyperparams`` (a mapping of MPO keywords) or ``hyperparams.<keyword>`` for one of them
(``hyperparams.data_grad_ratio: [50, 500, 5000]``). A bad file is refused with one line that names the problem.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sb3_mo2.offline.run import DEFAULT_EVALUATION as OFFLINE_RUN_EVALUATION
from sb3_mo2.sweeps.checks import (
    OFFLINE_SWEEP_KEYS,
    Checker,
    absolute_options,
    check_grid,
    check_linked,
    check_offline_trial,
    check_offline_values,
    check_resources,
    check_search,
    check_seeds,
    check_transfer_trial,
    check_transfer_values,
    format_value,
    offline_base,
    transfer_base,
    transfer_setting_names,
)

__all__ = [
    "KINDS",
    "OFFLINE_METRICS",
    "OFFLINE_SWEEP_KEYS",
    "SPEC_KEYS",
    "TRANSFER_METRICS",
    "SweepSpec",
    "TrialSpec",
    "available_sweeps",
    "load_sweep",
    "resolve_sweep_path",
    "sweep_dir",
]

KINDS = ("offline", "transfer")
#: The keys of a sweep file.
SPEC_KEYS = (
    "name",
    "kind",
    "description",
    "base",
    "settings",
    "grid",
    "linked",
    "search",
    "num_samples",
    "search_seed",
    "seeds",
    "metric",
    "mode",
    "resources",
    "evaluation",
    "report_interval",
    "datasets",
)
#: The offline metrics a trial reports (the trainer's validation as it trains, evaluate_options at the end).
OFFLINE_METRICS = (
    "switch_rate",
    "bc",
    "junction_lift",
    "doorway_lift",
    "turn_lift",
    "ce",
    "tran_nll",
    "exploration_depth",
    "exploration_depth_max",
    "stalled_options",
    "stall_fraction",
    "rollout_switch_rate",
    "transitions_per_episode",
    "train_minutes",
)
#: The transfer metrics a trial reports (one row of ``curve.csv`` per evaluation, the run's summary at the end).
TRANSFER_METRICS = (
    "success_greedy",
    "success_stochastic",
    "return_greedy",
    "return_stochastic",
    "success_greedy_last5",
    "success_stochastic_last5",
    "train_successes",
    "train_episodes",
    "primitive_steps",
    "decisions",
    "wall_s",
)
#: The metrics whose default ``mode`` is ``min`` (every other one: ``max``).
LOWER_IS_BETTER = (
    "switch_rate",
    "ce",
    "tran_nll",
    "stalled_options",
    "stall_fraction",
    "rollout_switch_rate",
    "train_minutes",
    "primitive_steps",
    "wall_s",
)
#: The final ``evaluate_options`` arguments of an offline trial (those of every offline run, ``OfflineRun.evaluate``).
DEFAULT_EVALUATION = dict(OFFLINE_RUN_EVALUATION)
EVALUATION_KEYS = (
    "n_val_batches",
    "batch_size",
    "n_rollout_episodes",
    "rollout_max_steps",
    "seed",
    "n_exploration_episodes",
    "exploration_env_id",
    "exploration_max_steps",
    "n_stall_resets",
)
#: Where the packaged sweep files live (in a clone: ``zoo_configs/sweeps/``).
SWEEP_DIR_NAME = "sweeps"


def sweep_dir() -> Path:
    """The folder of the packaged sweep files (``zoo_configs/sweeps/``; in a wheel ``sb3_mo2/configs/sweeps/``)."""
    from sb3_mo2.common.configs import CONFIG_DIR

    return CONFIG_DIR / SWEEP_DIR_NAME


def available_sweeps() -> list[str]:
    """The names of the packaged sweep files (file stems, sorted)."""
    return sorted(p.stem for p in sweep_dir().glob("*.yml"))


def resolve_sweep_path(path: str | os.PathLike[str]) -> Path:
    """A sweep file: ``path`` itself when it exists, else the packaged sweep of that name (``pointmaze_alpha_cpu``).

    :param path: a file or a packaged sweep's name
    :raises FileNotFoundError: neither exists (the message lists the packaged sweeps)
    """
    candidate = Path(path)
    if candidate.is_file():
        return candidate
    stem = candidate.name if candidate.name.endswith((".yml", ".yaml")) else f"{candidate.name}.yml"
    packaged = sweep_dir() / stem
    if packaged.is_file():
        return packaged
    raise FileNotFoundError(
        f"sweep file {os.fspath(path)!r} not found (packaged sweeps: {', '.join(available_sweeps()) or 'none'})"
    )


def _short_key(key: str) -> str:
    return key.split(".", 1)[1] if key.startswith("hyperparams.") else key


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a sweep: a grid point (and search sample) at one seed.

    :param key: the trial's unique, file-name-safe name (``alpha=0.2_seed0``)
    :param label: its grid point without the seed (``alpha=0.2``): the rows of the summary
    :param point: the grid values and sampled values of the point, by sweep key
    :param seed: the training seed
    :param sample: the search sample's index (None without a search space)
    :param settings: the trial's full settings: base config, then ``settings``, then the point (offline: an
        option-training config; transfer: ``transfer run`` arguments by name, ``hyperparams`` a mapping)
    """

    key: str
    label: str
    point: dict[str, Any]
    seed: int
    sample: int | None
    settings: dict[str, Any] = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready copy."""
        return {
            "key": self.key,
            "label": self.label,
            "point": dict(self.point),
            "seed": self.seed,
            "sample": self.sample,
            "settings": copy.deepcopy(self.settings),
        }


@dataclass
class SweepSpec:
    """A checked sweep file (see the module docstring for the keys).

    :param name: the sweep's name
    :param kind: ``"offline"`` or ``"transfer"``
    :param base: the base config as written in the file
    :param base_path: the resolved base config file
    :param base_config: offline: the base option-training config (a mapping); transfer: empty
    :param settings: fixed values over the base config
    :param grid: key -> the list of its values
    :param label_keys: grid keys that only name points (every value linked, the key no setting of its own): they are
        in the trials' keys and labels but not in their settings
    :param linked: grid key -> grid value (as formatted in trial keys) -> settings applied with that value, e.g.
        ``{"method": {"ho2": {"alpha": 0}}}``: the settings that change together with a grid value
    :param search: key -> its distribution (``{"uniform": [low, high]}``, ...)
    :param num_samples: samples of the search space
    :param search_seed: seeds the samples
    :param seeds: the seeds
    :param metric: the metric the summary ranks points by
    :param mode: ``"min"`` or ``"max"``
    :param resources: ``{"cpu": float, "gpu": float | "auto"}`` per trial
    :param evaluation: offline: the final ``evaluate_options`` arguments
    :param report_interval: offline: gradient steps between reports (and Tune checkpoints)
    :param description: free text
    :param source: the file it was read from
    :param overrides: ``--set`` values applied over ``settings`` (recorded with the results)
    :param only: run only these trials (their keys, ``--only``; empty: every trial), e.g. to split a sweep over
        machines; ``sb3-mo2 sweep summarise OUT --results DIR --merge`` joins the parts' tables
    :param datasets: offline: dataset id -> how to make it when it is missing (:mod:`sb3_mo2.sweeps.datasets`)
    """

    name: str
    kind: str
    base: str
    base_path: str
    base_config: dict[str, Any]
    settings: dict[str, Any]
    grid: dict[str, list[Any]]
    search: dict[str, dict[str, Any]]
    num_samples: int
    search_seed: int
    seeds: list[int]
    metric: str
    mode: str
    resources: dict[str, Any]
    evaluation: dict[str, Any]
    report_interval: int | None
    description: str = ""
    source: str = ""
    overrides: dict[str, Any] = field(default_factory=dict)
    only: list[str] = field(default_factory=list)
    linked: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    label_keys: list[str] = field(default_factory=list)
    datasets: dict[str, dict[str, Any]] = field(default_factory=dict)

    # -------------------------------------------------------------------------------------------------- trials
    def samples(self) -> list[dict[str, Any]]:
        """The search space's samples (one dict per sample; ``[{}]`` without a search space), drawn from
        ``search_seed``: the same on every call, so a resumed sweep runs the same points."""
        import numpy as np

        if not self.search:
            return [{}]
        rng = np.random.default_rng(self.search_seed)
        drawn: list[dict[str, Any]] = []
        for _ in range(self.num_samples):
            sample = {}
            for key, distribution in self.search.items():
                ((kind, args),) = distribution.items()
                if kind == "uniform":
                    sample[key] = float(rng.uniform(args[0], args[1]))
                elif kind == "loguniform":
                    sample[key] = float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
                elif kind == "randint":
                    sample[key] = int(rng.integers(args[0], args[1]))
                else:
                    sample[key] = copy.deepcopy(args[int(rng.integers(len(args)))])
            drawn.append(sample)
        return drawn

    def grid_points(self) -> list[dict[str, Any]]:
        """The cross product of the grid (``[{}]`` without a grid), in file order."""
        keys = list(self.grid)
        return [dict(zip(keys, values)) for values in itertools.product(*(self.grid[k] for k in keys))]

    def trial_settings(self, point: Mapping[str, Any]) -> dict[str, Any]:
        """The full settings of a point: the base config, ``settings``, then the point's values."""
        settings = copy.deepcopy(self.base_config) if self.kind == "offline" else {}
        settings.update(copy.deepcopy(self.settings))
        if self.kind == "transfer":
            settings["hyperparams"] = dict(settings.get("hyperparams") or {})
        for key, value in point.items():
            if key in self.label_keys:
                continue
            if key.startswith("hyperparams."):
                settings["hyperparams"][key.split(".", 1)[1]] = copy.deepcopy(value)
            else:
                settings[key] = copy.deepcopy(value)
        for key, table in self.linked.items():
            if key in point:
                settings.update(copy.deepcopy(table.get(format_value(point[key]), {})))
        return settings

    def make_trial(self, point: Mapping[str, Any], seed: int, sample: int | None) -> TrialSpec:
        """The trial of a grid point (with its sampled values), seed and sample index."""
        parts = [f"{_short_key(k)}={format_value(v)}" for k, v in point.items() if k in self.grid]
        if sample is not None:
            parts.append(f"sample={sample}")
        label = ",".join(parts) or "base"
        settings = self.trial_settings(point)
        return TrialSpec(f"{label}_seed{seed}", label, dict(point), int(seed), sample, settings)

    def all_trials(self) -> list[TrialSpec]:
        """Every trial of the sweep file: grid points x samples x seeds (``only`` not applied)."""
        samples = self.samples()
        trials = []
        for point in self.grid_points():
            for index, sample in enumerate(samples):
                for seed in self.seeds:
                    trials.append(self.make_trial({**point, **sample}, seed, index if self.search else None))
        return trials

    def trials(self) -> list[TrialSpec]:
        """The trials this sweep runs: :meth:`all_trials`, or those named by ``only`` (in the file's order)."""
        trials = self.all_trials()
        if self.only:
            wanted = set(self.only)
            trials = [t for t in trials if t.key in wanted]
        return trials

    def trial_from_config(self, config: Mapping[str, Any]) -> TrialSpec:
        """The trial of a Tune trial config (:meth:`param_space`'s values: the grid keys, ``seed``, ``sample``; or
        ``key`` where ``only`` names the trials)."""
        if "key" in config:
            (trial,) = [t for t in self.all_trials() if t.key == config["key"]]
            return trial
        sample_index = config.get("sample")
        point = {key: config[key] for key in self.grid}
        if sample_index is not None:
            point.update(self.samples()[int(sample_index)])
        return self.make_trial(point, int(config["seed"]), None if sample_index is None else int(sample_index))

    def param_space(self) -> dict[str, Any]:
        """Tune's param space: a grid search over each grid key, the sample index and the seeds; with ``only``, a grid
        search over the named trials' keys (imports Ray)."""
        from ray import tune

        if self.only:
            return {"key": tune.grid_search([t.key for t in self.trials()])}
        space: dict[str, Any] = {key: tune.grid_search(list(values)) for key, values in self.grid.items()}
        if self.search:
            space["sample"] = tune.grid_search(list(range(self.num_samples)))
        space["seed"] = tune.grid_search(list(self.seeds))
        return space

    # ------------------------------------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready copy (what a trial receives, and ``OUT/sweep.json``)."""
        return copy.deepcopy(
            {
                "name": self.name,
                "kind": self.kind,
                "base": self.base,
                "base_path": self.base_path,
                "base_config": self.base_config,
                "settings": self.settings,
                "grid": self.grid,
                "search": self.search,
                "num_samples": self.num_samples,
                "search_seed": self.search_seed,
                "seeds": self.seeds,
                "metric": self.metric,
                "mode": self.mode,
                "resources": self.resources,
                "evaluation": self.evaluation,
                "report_interval": self.report_interval,
                "description": self.description,
                "source": self.source,
                "overrides": self.overrides,
                "only": self.only,
                "linked": self.linked,
                "label_keys": self.label_keys,
                "datasets": self.datasets,
            }
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SweepSpec:
        """The spec of :meth:`to_dict` (already checked: no file is read)."""
        return cls(**copy.deepcopy(dict(data)))

    def fingerprint(self) -> str:
        """What must not change between a sweep and its resume: the trials' settings, as canonical JSON."""
        return json.dumps([t.to_dict() for t in self.trials()], sort_keys=True, default=str)


# ------------------------------------------------------------------------------------------------------ loading
def _coerce_override(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"--set expects KEY=VALUE, got {text!r}")
    return key.strip(), yaml.safe_load(value)


def _label_keys(
    check: Any, grid: Mapping[str, list[Any]], linked: Mapping[str, Mapping[str, Any]], names: Sequence[str]
) -> list[str]:
    """The grid keys that only name points: no setting of that name, and every value linked to settings."""
    labels = []
    for key, values in grid.items():
        if key in names or key.startswith("hyperparams.") or key not in linked:
            continue
        missing = [format_value(v) for v in values if format_value(v) not in linked[key]]
        if missing:
            check.fail(
                f"grid: {key!r} is no setting, so each of its values needs its settings in linked; "
                f"{', '.join(missing)} have none"
            )
        labels.append(str(key))
    return labels


def load_sweep(
    path: str | os.PathLike[str],
    overrides: Sequence[str] | Mapping[str, Any] | None = None,
    only: Sequence[str] | None = None,
) -> SweepSpec:
    """Read and check a sweep file.

    :param path: the YAML file, or a packaged sweep's name (``pointmaze_alpha_cpu``)
    :param overrides: ``KEY=VALUE`` strings (``--set``, values parsed as YAML) or a mapping, applied over ``settings``
    :param only: run only the trials of these keys (``alpha=0.4_seed1``; ``--dry-run`` lists them); None: all
    :return: the spec
    :raises FileNotFoundError: no such file
    :raises ValueError: one line naming the file and the problem (unknown keys, unknown base config, bad values)
    """
    resolved = resolve_sweep_path(path)
    source = os.fspath(path)
    check = Checker(source)
    try:
        data = yaml.safe_load(resolved.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        check.fail("not a text (UTF-8) YAML file")
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        check.fail(f"not valid YAML{where}: {getattr(exc, 'problem', None) or str(exc).splitlines()[0]}")
    if not isinstance(data, Mapping):
        check.fail(f"must be a mapping of sweep keys ({', '.join(SPEC_KEYS)}), got {type(data).__name__}")
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        check.fail(f"unknown key(s) {unknown}; allowed keys: {', '.join(SPEC_KEYS)}")
    kind = data.get("kind", "offline")
    if kind not in KINDS:
        check.fail(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    name = data.get("name", resolved.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        check.fail(f"name must be letters, digits, '_', '.' or '-', got {name!r}")
    base = data.get("base")
    if not isinstance(base, str) or not base:
        check.fail("base must name a config of zoo_configs/ (offline: e.g. options_pointmaze_cpu; transfer: mpo)")
    settings = data.get("settings") or {}
    if not isinstance(settings, Mapping):
        check.fail(f"settings must be a mapping, got {settings!r}")
    settings = dict(settings)
    override_values: dict[str, Any] = {}
    if overrides:
        items = overrides.items() if isinstance(overrides, Mapping) else (_coerce_override(o) for o in overrides)
        for key, value in items:
            if key.startswith("hyperparams."):
                settings.setdefault("hyperparams", {})
                settings["hyperparams"] = {**(settings["hyperparams"] or {}), key.split(".", 1)[1]: value}
            else:
                settings[key] = value
            override_values[key] = value
    grid = check_grid(check, data.get("grid"))
    linked = check_linked(check, data.get("linked"), grid)
    search = check_search(check, data.get("search"))
    both = sorted(set(grid) & set(search))
    if both:
        check.fail(f"{both} appear in both grid and search")
    num_samples = data.get("num_samples", 1)
    if not isinstance(num_samples, int) or isinstance(num_samples, bool) or num_samples < 1:
        check.fail(f"num_samples must be an integer >= 1, got {num_samples!r}")
    if num_samples > 1 and not search:
        check.fail("num_samples > 1 needs a search space (search:); repeat runs with seeds: instead")
    search_seed = data.get("search_seed", 0)
    if not isinstance(search_seed, int) or isinstance(search_seed, bool):
        check.fail(f"search_seed must be an integer, got {search_seed!r}")
    seeds = check_seeds(check, data.get("seeds"))
    metrics = OFFLINE_METRICS if kind == "offline" else TRANSFER_METRICS
    metric = data.get("metric", "switch_rate" if kind == "offline" else "success_greedy_last5")
    # an env's grid names its bottleneck lift (<name>_lift, sb3_mo2.data.geometry): any such name is an offline metric
    lift = kind == "offline" and isinstance(metric, str) and re.fullmatch(r"[a-z]+_lift", metric) is not None
    if metric not in metrics and not lift:
        check.fail(f"metric {metric!r} is not a {kind} metric; use one of {', '.join(metrics)}")
    mode = data.get("mode", "min" if metric in LOWER_IS_BETTER else "max")
    if mode not in ("min", "max"):
        check.fail(f"mode must be min or max, got {mode!r}")
    resources = check_resources(check, data.get("resources"))
    from sb3_mo2.sweeps.datasets import check_recipes

    datasets = check_recipes(data.get("datasets"), check.fail)
    if datasets and kind != "offline":
        check.fail("datasets is for offline sweeps (a transfer sweep trains over options, on no dataset)")
    evaluation = data.get("evaluation") or {}
    report_interval = data.get("report_interval")
    if kind == "offline":
        if not isinstance(evaluation, Mapping):
            check.fail(f"evaluation must be a mapping of evaluate_options arguments, got {evaluation!r}")
        bad = sorted(set(evaluation) - set(EVALUATION_KEYS))
        if bad:
            check.fail(f"evaluation: unknown key(s) {bad}; allowed: {', '.join(EVALUATION_KEYS)}")
        evaluation = {**DEFAULT_EVALUATION, **evaluation}
        if report_interval is not None and (
            not isinstance(report_interval, int) or isinstance(report_interval, bool) or report_interval < 1
        ):
            check.fail(f"report_interval must be an integer >= 1, got {report_interval!r}")
        base_path, base_config = offline_base(check, base)
        check_offline_values(check, "settings", settings)
        from sb3_mo2.offline.config import CONFIG_KEYS

        label_keys = _label_keys(check, grid, linked, CONFIG_KEYS)
        for key, values in grid.items():
            for value in values:
                if key not in label_keys:
                    check_offline_values(check, "grid", {key: value})
        for key, table in linked.items():
            for label, link in table.items():
                check_offline_values(check, f"linked: {key}: {label}", link)
        check_offline_values(check, "search", dict.fromkeys(search), keys_only=True)
    else:
        if evaluation:
            check.fail("evaluation is for offline sweeps (transfer runs evaluate with eval_freq / eval_episodes)")
        if report_interval is not None:
            check.fail("report_interval is for offline sweeps (a transfer trial reports at every evaluation, eval_freq)")
        base_path, base_config = transfer_base(check, base), {}
        # options files by absolute path: trials may run in another working directory (a cluster node)
        if "options" in settings:
            settings["options"] = absolute_options(settings["options"])
        if "options" in grid:
            grid["options"] = [absolute_options(v) for v in grid["options"]]
        names = transfer_setting_names()
        check_transfer_values(check, "settings", settings, names)
        label_keys = _label_keys(check, grid, linked, names)
        check_transfer_values(check, "grid", dict.fromkeys(k for k in grid if k not in label_keys), names)
        for key, table in linked.items():
            for label, link in table.items():
                check_transfer_values(check, f"linked: {key}: {label}", link, names)
        check_transfer_values(check, "search", dict.fromkeys(search), names)
    spec = SweepSpec(
        name=name,
        kind=kind,
        base=base,
        base_path=os.fspath(Path(base_path).resolve()),
        base_config=dict(base_config),
        settings=settings,
        grid=grid,
        search=search,
        num_samples=num_samples,
        search_seed=search_seed,
        seeds=seeds,
        metric=metric,
        mode=mode,
        resources=resources,
        evaluation=dict(evaluation),
        report_interval=report_interval,
        description=str(data.get("description") or ""),
        source=os.fspath(resolved),
        overrides=override_values,
        linked=linked,
        label_keys=label_keys,
        datasets=datasets,
    )
    trials = spec.all_trials()
    keys = [t.key for t in trials]
    if len(set(keys)) != len(keys):
        check.fail("two trials have the same name; grid values must differ after formatting")
    if only:
        unknown_keys = [k for k in only if k not in keys]
        if unknown_keys:
            check.fail(f"--only names no trial of this sweep: {', '.join(unknown_keys)}; its trials: {', '.join(keys)}")
        spec.only = [k for k in keys if k in set(only)]
        trials = spec.trials()
    for trial in trials:
        if kind == "offline":
            check_offline_trial(check, trial)
        else:
            check_transfer_trial(check, trial, Path(base_path))
    return spec
