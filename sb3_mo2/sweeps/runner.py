"""Running a sweep as Ray Tune trials: local Ray by default, an existing cluster by address (the only Ray import).

:func:`run_sweep` starts Ray on this machine (``num_cpus`` CPUs, default all of them; with ``resources: {cpu: 1}`` one
trial per core) or connects to a running cluster (``address="auto"`` or ``"ray://host:10001"``), runs every trial of
the sweep through :class:`ray.tune.Tuner` with its output under ``<out>/tune`` and the trials' own files under
``<out>/trials``, and writes the summary tables at the end (:func:`sb3_mo2.sweeps.summary.summarise_sweep`).
``resume=True`` finishes an interrupted sweep with :meth:`ray.tune.Tuner.restore`: finished trials are kept, unfinished
ones continue from their latest Tune checkpoint.
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_mo2.sweeps.spec import SweepSpec
from sb3_mo2.sweeps.trials import Reporter, read_result, restore_kept_trials, run_trial, trial_dir

__all__ = ["RAY_MISSING", "MissingRayError", "TuneReporter", "describe_sweep", "require_ray", "run_sweep"]

RAY_MISSING = 'sb3-mo2 sweep needs Ray Tune, which is not installed: pip install -e ".[sweep]" (or pip install "ray[tune]")'
#: environment variables a trial needs from the command's environment (passed to Ray's workers)
PASSED_ENV = ("MINARI_DATASETS_PATH", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "MPLBACKEND", "CUBLAS_WORKSPACE_CONFIG")
#: Tune's own folder inside the sweep's output folder
TUNE_DIR = "tune"
#: the local object store: the trials exchange only small messages
LOCAL_OBJECT_STORE_BYTES = 256 * 1024 * 1024


#: Ray / Tune settings of the sweep command (an environment variable set by the user wins)
_TUNE_ENV = {
    "TUNE_GLOBAL_CHECKPOINT_S": "10",  # Tune saves the experiment state at least every 10 s
    "TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S": "0",  # frequent small checkpoints are fine here
    "RAY_DEDUP_LOGS": "0",  # every trial's progress lines, not "[repeated 3x across cluster]"
}


class MissingRayError(ImportError):
    """Ray Tune is not installed (``pip install -e ".[sweep]"``)."""


def require_ray() -> Any:
    """Import Ray Tune, or raise :class:`MissingRayError` with the one-line install hint.

    :return: the ``ray`` module
    """
    try:
        import ray
        from ray import tune  # noqa: F401
    except ImportError:
        raise MissingRayError(RAY_MISSING) from None
    return ray


class TuneReporter(Reporter):
    """Reports and checkpoints of a trial running inside Ray Tune."""

    def __init__(self) -> None:
        import ray

        super().__init__(node_id=ray.get_runtime_context().get_node_id(), gpu_ids=ray.get_gpu_ids())

    @contextlib.contextmanager
    def restored_checkpoint(self) -> Iterator[str | None]:
        from ray import tune

        checkpoint = tune.get_checkpoint()
        if checkpoint is None:
            yield None
            return
        with checkpoint.as_directory() as folder:
            yield folder

    def report(self, metrics: Mapping[str, Any], checkpoint_dir: str | None = None) -> None:
        from ray import tune

        checkpoint = None if checkpoint_dir is None else tune.Checkpoint.from_directory(checkpoint_dir)
        tune.report(dict(metrics), checkpoint=checkpoint)


def sweep_trainable(config: dict[str, Any], spec: dict[str, Any], out: str, results: str | None = None) -> None:
    """The Tune function trainable of every sweep trial: the trial of ``config`` (grid values, ``seed``, ``sample``).

    :param config: the Tune trial's config
    :param spec: the sweep (:meth:`SweepSpec.to_dict`)
    :param out: the sweep's output folder (absolute)
    :param results: a results folder that keeps each finished trial's small files (absolute; None: none)
    """
    sweep = SweepSpec.from_dict(spec)
    run_trial(sweep.trial_from_config(config), sweep, out, TuneReporter(), results)


def describe_sweep(spec: SweepSpec, out: str | os.PathLike[str]) -> str:
    """What a sweep would run (``--dry-run``): its trials, what each one changes over the base config, where output goes.

    :param spec: the sweep
    :param out: its output folder
    """
    trials = spec.trials()
    points = len(spec.grid_points()) * (spec.num_samples if spec.search else 1)
    count = f"{len(trials)} trials =" if not spec.only else f"{len(trials)} (--only) of the {len(spec.all_trials())} trials ="
    lines = [
        f"sweep {spec.name} ({spec.kind}) from {spec.source}: base {spec.base} ({spec.base_path})",
        f"{count} {points} point(s) x {len(spec.seeds)} seed(s) {spec.seeds}; resources per trial "
        f"{spec.resources}; metric {spec.metric} ({spec.mode})",
    ]
    if spec.settings:
        lines.append(f"settings over the base: {json.dumps(spec.settings, default=str)}")
    if spec.overrides:
        lines.append(f"--set overrides: {json.dumps(spec.overrides, default=str)}")
    for trial in trials:
        done = read_result(trial_dir(out, trial.key)) is not None
        values = ", ".join(f"{k}={v}" for k, v in trial.point.items())
        budget = trial.settings.get("total_steps") if spec.kind == "offline" else trial.settings.get("decisions")
        unit = "gradient steps" if spec.kind == "offline" else "decisions"
        lines.append(
            f"  {trial.key}: {values or 'base'}, seed {trial.seed}, {budget} {unit}" + (" (finished)" if done else "")
        )
    if spec.kind == "offline":
        from sb3_mo2.sweeps.datasets import collect_command, missing_datasets

        wanted = sorted({str(t.settings["dataset"]) for t in trials})
        missing = set(missing_datasets(wanted))
        for dataset in wanted:
            if dataset not in missing:
                state = "here"
            elif dataset in spec.datasets:
                state = f"missing here; the sweep makes it: {collect_command(dataset, spec.datasets[dataset])}"
            else:
                state = f"missing here: collect it first with {collect_command(dataset)}"
            lines.append(f"dataset {dataset}: {state}")
    lines.append(f"output: {Path(out) / TUNE_DIR} (Tune), {Path(out) / 'trials'} (each trial's files)")
    return "\n".join(lines)


def _record(spec: SweepSpec, command: str | None) -> dict[str, Any]:
    trials = [{k: v for k, v in t.to_dict().items() if k != "settings"} for t in spec.trials()]
    return {
        "spec": spec.to_dict(),
        "trials": trials,
        "fingerprint": spec.fingerprint(),
        "command": command,
        "created": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _check_output(spec: SweepSpec, out: Path, resume: bool) -> None:
    record_path = out / "sweep.json"
    if resume:
        if record_path.is_file():
            record = json.loads(record_path.read_text())
            if record.get("fingerprint") != spec.fingerprint():
                earlier = record.get("spec", {}).get("source")
                raise ValueError(
                    f"{out} holds a sweep whose trials differ from {spec.source}'s (sweep file or --set changed since "
                    f"it started from {earlier}); resume with the same file and --set values, or use another --out"
                )
        return
    if record_path.exists() or (out / TUNE_DIR).exists() or (out / "trials").exists():
        raise FileExistsError(f"{out} holds a sweep already: add --resume to finish it, or choose another --out")


def _check_local_datasets(spec: SweepSpec) -> None:
    """On this machine, an offline sweep's datasets must be here before any trial starts: the missing ones the sweep
    file has a recipe for are made now, any other missing one is refused in one line that names it and the command
    that makes it (:func:`~sb3_mo2.sweeps.datasets.ensure_datasets`)."""
    if spec.kind != "offline":
        return
    from sb3_mo2.sweeps.datasets import ensure_datasets

    made = ensure_datasets(sorted({str(t.settings["dataset"]) for t in spec.trials()}), spec.datasets)
    if made:
        print(f"sweep {spec.name}: made {', '.join(made)} (the sweep file's datasets)", flush=True)


def _init_ray(ray: Any, address: str | None, num_cpus: int | None) -> str:
    env_vars = {k: os.environ[k] for k in PASSED_ENV if k in os.environ}
    env_vars["RAY_CHDIR_TO_TRIAL_DIR"] = "0"  # trials keep the command's working directory (relative options paths)
    kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env_vars}, "log_to_driver": True}
    if address:
        ray.init(address=address, **kwargs)
        where = f"Ray cluster at {address}"
    else:
        cpus = int(num_cpus or os.cpu_count() or 1)
        # address="local": a new Ray instance of its own, even when a cluster started with `ray start` runs here
        ray.init(
            address="local", num_cpus=cpus, include_dashboard=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES, **kwargs
        )
        where = f"local Ray, {cpus} CPU(s)"
    resources = ray.cluster_resources()
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    return f"{where}: {len(nodes)} node(s), {resources.get('CPU', 0):g} CPU(s), {resources.get('GPU', 0):g} GPU(s)"


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike[str],
    address: str | None = None,
    max_concurrent: int | None = None,
    resume: bool = False,
    num_cpus: int | None = None,
    verbose: int = 1,
    command: str | None = None,
    results: str | os.PathLike[str] | None = None,
) -> int:
    """Run (or finish) a sweep on Ray Tune and write its summary tables.

    :param spec: the sweep (:func:`sb3_mo2.sweeps.spec.load_sweep`)
    :param out: the output folder (on a cluster: a folder every node sees at the same path)
    :param address: an existing Ray cluster (``"auto"``, ``"ray://host:10001"``); None: start Ray on this machine
    :param max_concurrent: at most this many trials at once (None: as many as the CPUs / GPUs allow)
    :param resume: finish the sweep in ``out`` (finished trials are not recomputed)
    :param num_cpus: CPUs of the local Ray (default: all of this machine's); not with ``address``
    :param verbose: Tune's verbosity (0 silent, 1 status tables, 2 every result)
    :param command: the command line, recorded in ``sweep.json``
    :param results: a results folder (e.g. ``benchmarks/results/sweeps/<name>``, committed): its finished trials are
        reported again instead of run (:func:`~sb3_mo2.sweeps.trials.restore_kept_trials`), each trial that finishes
        keeps its small files there as it finishes (:func:`~sb3_mo2.sweeps.trials.keep_trial`), and the summary tables
        are written there too. So a sweep can be continued on a fresh clone from committed results alone
    :return: the exit status: 0 every trial finished, 130 interrupted, 1 trials failed (``--resume`` finishes it)
    :raises MissingRayError: Ray Tune is not installed
    :raises FileExistsError: ``out`` holds a sweep and ``resume`` is False
    :raises ValueError: the sweep in ``out`` has other trials than ``spec``
    """
    for name, value in _TUNE_ENV.items():  # before Ray is imported: it reads some of them then
        os.environ.setdefault(name, value)
    ray = require_ray()
    from ray import tune

    from sb3_mo2.sweeps.summary import summarise_sweep

    if address and num_cpus:
        raise ValueError("--num-cpus is for the local Ray; a cluster's CPUs are those its nodes were started with")
    out = Path(out).resolve()
    _check_output(spec, out, resume)
    if not address:
        _check_local_datasets(spec)
    trials = spec.trials()
    results_dir = None if results is None else Path(results).resolve()
    if results_dir is not None:
        # every trial of the file, not only the --only part: the summary written into the folder then covers them all
        restored = restore_kept_trials(results_dir, out, spec.all_trials(), spec.kind)
        if restored:
            print(f"sweep {spec.name}: {len(restored)} finished trial(s) taken from {results_dir}: {', '.join(restored)}")
    finished_before = sum(read_result(trial_dir(out, t.key)) is not None for t in trials)
    resume_command = f"{command} --resume" if command else None  # ``command`` is the one typed, without --resume
    print(f"sweep {spec.name}: {len(trials)} trials ({finished_before} finished before) -> {out}", flush=True)
    where = _init_ray(ray, address, num_cpus)
    print(f"sweep {spec.name}: {where}", flush=True)
    interrupted = False
    errors = 0
    try:
        gpu = spec.resources["gpu"]
        if gpu == "auto":
            gpu = 1.0 if ray.cluster_resources().get("GPU", 0) > 0 else 0.0
        resources = {"cpu": spec.resources["cpu"], "gpu": gpu}
        available = ray.cluster_resources()
        for name, key in (("cpu", "CPU"), ("gpu", "GPU")):
            if resources[name] > available.get(key, 0):
                raise ValueError(
                    f"sweep {spec.name}: each trial asks for {resources[name]:g} {key}(s) (resources: {name}) but the Ray "
                    f"cluster has {available.get(key, 0):g}" + ("; use gpu: auto or 0" if name == "gpu" else "")
                )
        out.mkdir(parents=True, exist_ok=True)
        if not (out / "sweep.json").is_file():
            (out / "sweep.json").write_text(json.dumps(_record(spec, command), indent=2, default=str) + "\n")
        trainable = tune.with_resources(
            tune.with_parameters(
                sweep_trainable,
                spec=spec.to_dict(),
                out=str(out),
                results=None if results_dir is None else str(results_dir),
            ),
            resources,
        )
        tune_dir = out / TUNE_DIR
        if resume and tune.Tuner.can_restore(str(tune_dir)):
            print(
                f"sweep {spec.name}: resuming {tune_dir} (finished trials are kept, unfinished ones continue from "
                "their latest checkpoint)",
                flush=True,
            )
            if max_concurrent is not None:
                print("note: a resumed sweep keeps the --max-concurrent of its first run", flush=True)
            tuner = tune.Tuner.restore(str(tune_dir), trainable, resume_unfinished=True, resume_errored=True)
        else:
            if resume:
                print(
                    f"sweep {spec.name}: no Tune state in {tune_dir} yet; starting Tune afresh (trials that finished "
                    "are not recomputed)",
                    flush=True,
                )
            key_of = _TrialKey(spec)
            tuner = tune.Tuner(
                trainable,
                param_space=spec.param_space(),
                tune_config=tune.TuneConfig(
                    max_concurrent_trials=max_concurrent, trial_name_creator=key_of, trial_dirname_creator=key_of
                ),
                run_config=tune.RunConfig(
                    name=TUNE_DIR,
                    storage_path=str(out),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
                    failure_config=tune.FailureConfig(max_failures=0),
                    verbose=verbose,
                ),
            )
        start = time.time()
        try:
            grid = tuner.fit()
            errors = grid.num_errors
            for result in grid:
                if result.error is not None:
                    name = Path(result.path).name if result.path else "a trial"
                    lines = [line for line in str(result.error).splitlines() if line.strip()]
                    last = lines[-1].strip().strip('"') if lines else repr(result.error)
                    print(f"sweep {spec.name}: trial {name} failed: {last}", file=sys.stderr)
        except KeyboardInterrupt:
            interrupted = True
        print(f"sweep {spec.name}: Tune ran {time.time() - start:.0f} s", flush=True)
    finally:
        ray.shutdown()
    finished = sum(read_result(trial_dir(out, t.key)) is not None for t in trials)
    if finished:
        summarise_sweep(out, None if results_dir is None else results_dir)
    if finished < len(trials):
        stopped = interrupted or len(trials) - finished > errors  # trials neither finished nor failed: interrupted
        state = ", ".join(["interrupted"] * stopped + [f"{errors} trial(s) failed"] * bool(errors))
        hint = f"; resume with: {resume_command}" if resume_command else "; resume with --resume"
        print(f"sweep {spec.name}: {state}: {finished} of {len(trials)} trials finished{hint}", file=sys.stderr, flush=True)
        return 130 if stopped else 1
    return 0


class _TrialKey:
    """Tune trial names and folders: the trial's key (``alpha=0.2_seed0``), picklable with the experiment state."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec.to_dict()

    def __call__(self, trial: Any) -> str:
        return SweepSpec.from_dict(self.spec).trial_from_config(trial.config).key


def command_line(argv: Sequence[str]) -> str:
    """``sb3-mo2 sweep`` and its arguments, as typed."""
    return shlex.join(["sb3-mo2", "sweep", *argv])
