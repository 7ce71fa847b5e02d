"""What one sweep trial does, with or without Ray: an offline option-training run or a transfer run.

Every trial keeps its own folder ``<out>/trials/<key>/`` (on a cluster, ``<out>`` must be a folder every node sees):

- ``starts.jsonl``: one line each time the trial starts (the step it starts from, the node, the process);
- ``reports.jsonl``: every report, as Tune got it;
- ``result.json``: the final metrics, written when the trial has finished. A trial that finds it reports it again
  and returns without training: a resumed sweep never recomputes a finished trial, even when Tune's own record of the
  experiment is older than the kill;
- offline: ``options.pt``, ``transition_model.pt`` and ``final_checkpoint.pt`` (the trainer's, resumable; a trial
  restarted after its final evaluation failed evaluates it instead of training again); transfer:
  ``run/run_seed<S>/`` (``curve.csv``, ``summary.json``, ``model.zip`` of ``sb3-mo2 transfer run``).

An offline trial reports the trainer's validation metrics every ``report_interval`` gradient steps with a Tune
checkpoint holding the trainer's exact checkpoint (:meth:`~sb3_mo2.offline.trainer.OfflineOptionTrainer.save`); a
restarted trial resumes from it (:meth:`~sb3_mo2.offline.trainer.OfflineOptionTrainer.resume`) and ends bitwise where
an uninterrupted one would. A transfer trial is one :func:`~sb3_mo2.experiments.transfer.run.run_transfer` call that
reports each evaluation as it comes; MPO has no exact mid-run checkpoint here (its replay buffer), so an interrupted
transfer trial starts again from its beginning.

The reporting goes through a :class:`Reporter`: :class:`LocalReporter` runs a trial without Ray (tests, debugging);
``sb3_mo2.sweeps.runner`` has Tune's.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from sb3_mo2.sweeps.checks import transfer_trial_settings
from sb3_mo2.sweeps.spec import SweepSpec, TrialSpec

__all__ = [
    "KEPT_FILES",
    "LocalReporter",
    "Reporter",
    "keep_trial",
    "read_result",
    "restore_kept_trials",
    "run_offline_trial",
    "run_transfer_trial",
    "run_trial",
    "trial_dir",
]

RESULT_FILE = "result.json"
STARTS_FILE = "starts.jsonl"
REPORTS_FILE = "reports.jsonl"
TRAINER_FILE = "trainer.pt"
STATE_FILE = "trial_state.json"
#: an offline trial's trainer at its last step, and its training time: a restart after a failed evaluation evaluates it
FINAL_CHECKPOINT = "final_checkpoint.pt"
FINAL_STATE = "final_state.json"
#: the modules a trial uses late (its final evaluation), imported when it starts: a long trial then runs on the code of
#: one moment even when the installed package is edited while it trains (an editable install)
PRELOAD = {
    "offline": (
        "sb3_mo2.offline.metrics",
        "sb3_mo2.envs.exploration",
        "sb3_mo2.envs.option_env",
        "sb3_mo2.envs.transfer",
        "sb3_mo2.data.maze",
        "sb3_mo2.common.registration",
    ),
    "transfer": (
        "sb3_mo2.experiments.transfer.run",
        "sb3_mo2.experiments.transfer.evaluation",
        "sb3_mo2.experiments.transfer.aggregation",
        "sb3_mo2.mpo",
        "sb3_mo2.envs.option_env",
        "sb3_mo2.envs.transfer",
    ),
}
#: what a results folder (``sb3-mo2 sweep --results DIR``) keeps of each finished trial: small files, meant to be
#: committed; a transfer trial also keeps its run's ``curve.csv`` and ``summary.json`` (not ``model.zip``)
KEPT_FILES = {
    "offline": (RESULT_FILE, STARTS_FILE, REPORTS_FILE, "options.pt", "transition_model.pt"),
    "transfer": (RESULT_FILE, STARTS_FILE, REPORTS_FILE),
}
KEPT_RUN_FILES = ("curve.csv", "summary.json")


class Reporter:
    """Where a trial's reports and checkpoints go (the base class discards them).

    :param node_id: the machine (Ray node) the trial runs on
    :param gpu_ids: the GPUs the trial may use (empty: CPU only)
    """

    def __init__(self, node_id: str = "local", gpu_ids: list[Any] | None = None) -> None:
        self.node_id = node_id
        self.gpu_ids = list(gpu_ids or [])

    @contextlib.contextmanager
    def restored_checkpoint(self) -> Iterator[str | None]:
        """The folder of the checkpoint to resume from (None: start afresh)."""
        yield None

    def report(self, metrics: Mapping[str, Any], checkpoint_dir: str | None = None) -> None:
        """Report metrics, with a checkpoint folder whose files are copied before this returns.

        :param metrics: flat metrics
        :param checkpoint_dir: a folder to keep as the trial's latest checkpoint (None: no checkpoint)
        """


class LocalReporter(Reporter):
    """Runs a trial without Ray: keeps the reports in :attr:`reports` and each checkpoint in ``root/checkpoint_<n>``.

    :param root: where the checkpoints are copied (None: a temporary folder)
    :param restore_from: a checkpoint folder to resume from
    """

    def __init__(self, root: str | os.PathLike[str] | None = None, restore_from: str | os.PathLike[str] | None = None) -> None:
        super().__init__(node_id=f"local-{socket.gethostname()}")
        self.root = Path(root) if root is not None else Path(tempfile.mkdtemp(prefix="sweep_trial_"))
        self.restore_from = None if restore_from is None else os.fspath(restore_from)
        self.reports: list[dict[str, Any]] = []
        self.checkpoints: list[Path] = []

    @contextlib.contextmanager
    def restored_checkpoint(self) -> Iterator[str | None]:
        yield self.restore_from

    def report(self, metrics: Mapping[str, Any], checkpoint_dir: str | None = None) -> None:
        self.reports.append(dict(metrics))
        if checkpoint_dir is not None:
            target = self.root / f"checkpoint_{len(self.checkpoints):06d}"
            shutil.copytree(checkpoint_dir, target)
            self.checkpoints.append(target)


# ---------------------------------------------------------------------------------------------------- ledger
def trial_dir(out: str | os.PathLike[str], key: str) -> Path:
    """A trial's own folder, ``<out>/trials/<key>``."""
    return Path(out) / "trials" / key


def keep_trial(directory: str | os.PathLike[str], results: str | os.PathLike[str], kind: str) -> Path:
    """Copy a finished trial's small files (:data:`KEPT_FILES`) into ``results/trials/<key>/``, each atomically.

    A sweep run with ``--results DIR`` does this as each trial finishes, so the folder holds every finished trial
    even when the machine goes away mid-sweep; committed, it lets a fresh clone continue the sweep
    (:func:`restore_kept_trials`) without rerunning them.

    :param directory: the trial's folder (``<out>/trials/<key>``)
    :param results: the results folder
    :param kind: ``"offline"`` or ``"transfer"``
    :return: the trial's folder in ``results``
    """
    source = Path(directory)
    target = Path(results) / "trials" / source.name
    target.mkdir(parents=True, exist_ok=True)
    pairs = [(source / name, target / name) for name in KEPT_FILES[kind]]
    if kind == "transfer":
        for run in sorted((source / "run").glob("run_seed*")):
            (target / "run" / run.name).mkdir(parents=True, exist_ok=True)
            pairs += [(run / name, target / "run" / run.name / name) for name in KEPT_RUN_FILES]
    # result.json last: a folder with a result.json holds the trial's other files too
    pairs.sort(key=lambda pair: pair[0].name == RESULT_FILE)
    for src, dst in pairs:
        if src.is_file():
            tmp = dst.with_name(f".{dst.name}.tmp{os.getpid()}")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)
    return target


def restore_kept_trials(
    results: str | os.PathLike[str], out: str | os.PathLike[str], trials: list[TrialSpec], kind: str
) -> list[str]:
    """Put the finished trials a results folder holds (:func:`keep_trial`) into ``out``, so the sweep reports them
    again instead of running them; trials ``out`` has finished already are left as they are.

    :param results: the results folder (e.g. ``benchmarks/results/sweeps/<name>``, committed)
    :param out: the sweep's output folder
    :param trials: the sweep's trials
    :param kind: ``"offline"`` or ``"transfer"``
    :return: the keys of the trials restored
    :raises ValueError: a kept trial was run with other settings than the sweep's trial of that key
    """
    restored = []
    for trial in trials:
        kept = Path(results) / "trials" / trial.key
        result = read_result(kept)
        if result is None or read_result(trial_dir(out, trial.key)) is not None:
            continue
        ours = json.dumps(trial.settings, sort_keys=True, default=str)
        if json.dumps(result.get("settings"), sort_keys=True, default=str) != ours:
            theirs = result.get("settings") or {}
            differ = sorted(k for k in set(theirs) | set(trial.settings) if theirs.get(k) != trial.settings.get(k))
            raise ValueError(
                f"{kept} was run with other settings than this sweep's trial {trial.key} ({', '.join(differ)} differ); "
                "use the sweep file it was run with, or another --results folder"
            )
        target = trial_dir(out, trial.key)
        target.mkdir(parents=True, exist_ok=True)
        names = [p for p in kept.rglob("*") if p.is_file()]
        names.sort(key=lambda p: p.name == RESULT_FILE)  # result.json last, as keep_trial writes it
        for path in names:
            dst = target / path.relative_to(kept)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, dst)
        restored.append(trial.key)
    return restored


def _write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def _append_line(path: Path, data: Mapping[str, Any]) -> None:
    with path.open("a") as handle:
        handle.write(json.dumps(dict(data), default=str) + "\n")


def read_result(directory: str | os.PathLike[str]) -> dict[str, Any] | None:
    """A trial folder's ``result.json`` (None: the trial has not finished)."""
    path = Path(directory) / RESULT_FILE
    if not path.is_file():
        return None
    return json.loads(path.read_text())


def _record_start(directory: Path, reporter: Reporter, from_step: int, restored: bool) -> int:
    """Append this start to ``starts.jsonl``; return how many starts there have been."""
    record = {
        "time": time.strftime("%Y-%m-%d %H:%M:%S"),
        "from_step": int(from_step),
        "restored_checkpoint": bool(restored),
        "node_id": reporter.node_id,
        "hostname": socket.gethostname(),
        "pid": os.getpid(),
    }
    path = directory / STARTS_FILE
    _append_line(path, record)
    return len(path.read_text().splitlines())


def _report(directory: Path, reporter: Reporter, metrics: Mapping[str, Any], checkpoint_dir: str | None = None) -> None:
    _append_line(directory / REPORTS_FILE, {"time": round(time.time(), 3), **metrics})
    reporter.report(metrics, checkpoint_dir)


def _finished_again(directory: Path, trial: TrialSpec, reporter: Reporter, result: Mapping[str, Any]) -> dict[str, Any]:
    """Report a finished trial's result again (a resumed sweep) without computing anything."""
    print(f"{trial.key}: finished before ({directory / RESULT_FILE}); not recomputed", flush=True)
    metrics = {k: v for k, v in result.get("metrics", {}).items() if isinstance(v, (int, float, str, bool)) or v is None}
    reporter.report({**metrics, "final": True, "recomputed": False})
    return dict(result)


def _start_trial(
    kind: str, trial: TrialSpec, out: str | os.PathLike[str], reporter: Reporter, results: str | None
) -> tuple[Path, dict | None]:
    """The trial's folder, made, and its stored result when it finished before (reported again, nothing recomputed,
    its small files kept in ``results``); otherwise the modules a trial of ``kind`` uses are imported now, at its start
    (see :data:`PRELOAD`)."""
    directory = trial_dir(out, trial.key)
    directory.mkdir(parents=True, exist_ok=True)
    done = read_result(directory)
    if done is not None:
        if results:
            keep_trial(directory, results, kind)
        return directory, _finished_again(directory, trial, reporter, done)
    _preload(kind)
    return directory, None


def _numbers(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON-friendly scalars of a metrics dict (None for NaN)."""
    result: dict[str, Any] = {}
    for key, value in metrics.items():
        if isinstance(value, bool) or value is None or isinstance(value, str):
            result[key] = value
        elif isinstance(value, (int, float)):
            result[key] = None if value != value else value  # NaN -> None
        elif hasattr(value, "item"):
            number = value.item()
            result[key] = None if number != number else number
    return result


def parameters_sha256(*modules: Any) -> str:
    """SHA-256 of the parameters and buffers of torch modules, in state-dict order (bitwise identity of two runs)."""
    digest = hashlib.sha256()
    for module in modules:
        for name, tensor in module.state_dict().items():
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


# --------------------------------------------------------------------------------------------------- offline
def _offline_progress(trial: TrialSpec, step: int, total: int, metrics: Mapping[str, Any], per_second: float) -> str:
    shown = " ".join(
        f"{k} {metrics[k]:.3f}"
        for k in ("switch_rate", "bc", "junction_lift", "exploration_depth")
        if isinstance(metrics.get(k), (int, float))
    )
    remaining = (total - step) / per_second / 60 if per_second > 0 else float("nan")
    return f"{trial.key}: step {step}/{total} | {shown} | {per_second:.2f} steps/s | {remaining:.1f} min left"


def run_offline_trial(
    trial: TrialSpec, spec: SweepSpec, out: str | os.PathLike[str], reporter: Reporter, results: str | None = None
) -> dict[str, Any]:
    """Train one method / grid point / seed, report as it trains, then evaluate and save the options.

    The run's lifecycle is :class:`~sb3_mo2.offline.run.OfflineRun`'s, the one of ``sb3-mo2``'s offline experiment
    (``sb3_mo2.experiments.offline.run_offline``), with the same final metrics:
    :func:`~sb3_mo2.offline.metrics.evaluate_options` on held-out snippets with the sweep's ``evaluation`` arguments
    (default: 16 batches of 64, 4 CE rollouts, seed 0), plus the training minutes.

    :param trial: the trial
    :param spec: its sweep
    :param out: the sweep's output folder
    :param reporter: where reports and checkpoints go
    :param results: a results folder that keeps the finished trial's small files (:func:`keep_trial`)
    :return: the trial's result (also ``<out>/trials/<key>/result.json``)
    """
    import torch

    from sb3_mo2.offline.run import OfflineRun

    directory, finished_before = _start_trial("offline", trial, out, reporter, results)
    if finished_before is not None:
        return finished_before

    from sb3_mo2.sweeps.datasets import ensure_datasets

    ensure_datasets([str(trial.settings["dataset"])], spec.datasets)  # on a cluster node: made here where missing
    threads = max(1, int(spec.resources.get("cpu", 1)))
    torch.set_num_threads(threads)
    total_steps = int(trial.settings["total_steps"])
    device = "cuda" if reporter.gpu_ids else trial.settings.get("device", "auto")
    # what the sweep sets itself (OFFLINE_SWEEP_KEYS): checkpoints go through Tune, logs into the trial's folder
    overrides: dict[str, Any] = {
        "seed": trial.seed,
        "checkpoint_interval": None,
        "checkpoint_dir": None,
        "keep_checkpoints": None,
        "tensorboard_log": str(directory / "tb"),
        "verbose": 0,
        "device": device,
    }
    trained = None  # the state of a trainer that finished training in an earlier start (its evaluation failed)
    if (directory / FINAL_CHECKPOINT).is_file() and (directory / FINAL_STATE).is_file():
        saved = json.loads((directory / FINAL_STATE).read_text())
        trained = saved if saved.get("step") == total_steps else None
    with reporter.restored_checkpoint() as checkpoint:
        state = {"train_seconds": 0.0}
        if trained is not None:
            checkpoint = os.fspath(directory / FINAL_CHECKPOINT)
            state.update(trained)
            resume = directory / FINAL_CHECKPOINT
        elif checkpoint is not None:
            resume = Path(checkpoint) / TRAINER_FILE
            state_path = Path(checkpoint) / STATE_FILE
            if state_path.is_file():
                state.update(json.loads(state_path.read_text()))
        else:
            resume = None
        run = OfflineRun.start(trial.settings, resume=resume, earlier_seconds=float(state["train_seconds"]), **overrides)
    trainer = run.trainer
    starts = _record_start(directory, reporter, trainer.num_steps, checkpoint is not None)
    interval = spec.report_interval or trainer.eval_interval or max(1, total_steps // 10)
    print(
        f"{trial.key}: {'resumed at step ' + str(trainer.num_steps) if checkpoint else 'started'} on node "
        f"{reporter.node_id[:12]} ({trainer.method}, alpha {trainer.alpha}, max_switches {trainer.max_switches}, "
        f"{total_steps} steps, report every {interval}; start {starts})",
        flush=True,
    )
    base = {"trial": trial.key, "node_id": reporter.node_id, "total_steps": total_steps}
    segment_start = time.time()
    steps_at_start = trainer.num_steps

    def _checkpoint_and_report(metrics: Mapping[str, Any], final: bool = False) -> None:
        with tempfile.TemporaryDirectory(prefix="sweep_ckpt_") as folder:
            trainer.save(Path(folder) / TRAINER_FILE)
            _write_json(Path(folder) / STATE_FILE, {"train_seconds": run.train_seconds, "step": trainer.num_steps})
            _report(directory, reporter, {**base, **metrics, "step": trainer.num_steps, "final": final}, folder)

    def _report_progress(model: Any) -> None:
        """Validation metrics and a Tune checkpoint of the trainer (every report interval but the last)."""
        step = model.num_steps
        validated = bool(model.eval_interval) and step % model.eval_interval == 0 and model.last_validation
        metrics = _numbers(dict(model.last_validation) if validated else model.validate())
        per_second = (step - steps_at_start) / max(time.time() - segment_start, 1e-9)
        metrics["train_minutes"] = run.train_seconds / 60
        _checkpoint_and_report(metrics)
        print(_offline_progress(trial, step, total_steps, metrics, per_second), flush=True)

    if trained is None:
        run.learn(total_steps, report=_report_progress, report_interval=interval)
        run.save_files(directory)
        _write_json(directory / FINAL_STATE, {"train_seconds": run.train_seconds, "step": trainer.num_steps})
    else:
        print(f"{trial.key}: trained in an earlier start ({directory / FINAL_CHECKPOINT}); evaluating it", flush=True)
    train_seconds = run.train_seconds
    metrics = run.evaluate(spec.evaluation, options_sha256=parameters_sha256(trainer.options, trainer.transition_model))
    metrics = _numbers(metrics)
    metrics["train_minutes"] = train_seconds / 60
    result = _result(trial, spec, reporter, directory, metrics)
    _write_json(directory / RESULT_FILE, result)
    if results:
        keep_trial(directory, results, "offline")
    _checkpoint_and_report(metrics, final=True)
    print(
        _offline_progress(trial, trainer.num_steps, total_steps, metrics, 0.0).rsplit(" | ", 2)[0]
        + f" | done in {train_seconds / 60:.1f} min",
        flush=True,
    )
    return result


def _preload(kind: str) -> None:
    import importlib

    for name in PRELOAD[kind]:
        importlib.import_module(name)


def _result(trial: TrialSpec, spec: SweepSpec, reporter: Reporter, directory: Path, metrics: Mapping[str, Any]) -> dict:
    starts = [json.loads(line) for line in (directory / STARTS_FILE).read_text().splitlines() if line.strip()]
    return {
        "sweep": spec.name,
        "kind": spec.kind,
        "key": trial.key,
        "label": trial.label,
        "point": trial.point,
        "seed": trial.seed,
        "sample": trial.sample,
        "node_id": reporter.node_id,
        "hostname": socket.gethostname(),
        "starts": len(starts),
        "start_records": starts,
        "settings": trial.settings,
        "metrics": dict(metrics),
    }


# -------------------------------------------------------------------------------------------------- transfer
def _last_mean(rows: list[dict[str, Any]], column: str, n: int = 5) -> float | None:
    values = [r[column] for r in rows[-n:] if r.get(column) is not None]
    return sum(values) / len(values) if values else None


def run_transfer_trial(
    trial: TrialSpec, spec: SweepSpec, out: str | os.PathLike[str], reporter: Reporter, results: str | None = None
) -> dict[str, Any]:
    """One transfer run (MPO over frozen options, :func:`~sb3_mo2.experiments.transfer.run.run_transfer`), each
    evaluation reported as it comes.

    Final metrics: the last evaluation's ``success_greedy`` / ``success_stochastic`` / returns, their means over the
    last 5 evaluations (``success_greedy_last5``), and the run summary's training counts and wall time.

    :param trial: the trial
    :param spec: its sweep
    :param out: the sweep's output folder
    :param reporter: where reports go
    :param results: a results folder that keeps the finished trial's small files (:func:`keep_trial`)
    :return: the trial's result (also ``<out>/trials/<key>/result.json``)
    """
    from sb3_mo2.experiments.transfer.run import run_transfer

    directory, finished_before = _start_trial("transfer", trial, out, reporter, results)
    if finished_before is not None:
        return finished_before
    runs = directory / "run"
    run_dir = runs / f"run_seed{trial.seed}"
    if not (run_dir / "summary.json").is_file() and run_dir.exists():  # interrupted: MPO starts again from its beginning
        shutil.rmtree(run_dir)
    threads = max(1, int(spec.resources.get("cpu", 1)))
    device = "cuda" if reporter.gpu_ids else "cpu"
    settings = transfer_trial_settings(trial, os.fspath(runs), threads, device, spec.base_path)
    starts = _record_start(directory, reporter, 0, False)
    print(f"{trial.key}: started on node {reporter.node_id[:12]} (start {starts}): {settings.command_line()}", flush=True)
    base = {"trial": trial.key, "node_id": reporter.node_id}
    total = settings.total_steps

    def _report_evaluation(row: dict[str, Any]) -> None:
        if (row.get("decisions") or 0) < total:  # the last one goes out as the final report
            _report(directory, reporter, {**base, **_numbers(row), "final": False})

    result = run_transfer(settings, callback=_report_evaluation)
    rows = result.rows
    if result.skipped:  # finished before result.json was written: its evaluations were never reported
        for row in rows[:-1]:
            _report_evaluation(row)
    summary = result.summary
    metrics = _numbers(rows[-1] if rows else {})
    metrics.update(
        success_greedy_last5=_last_mean(rows, "success_greedy"),
        success_stochastic_last5=_last_mean(rows, "success_stochastic"),
        return_greedy_last5=_last_mean(rows, "return_greedy"),
        train_successes=summary.get("train_successes"),
        train_episodes=summary.get("train_episodes"),
        primitive_steps=summary.get("primitive_steps"),
        decisions=summary.get("decisions"),
        wall_s=summary.get("wall_s"),
        n_evaluations=len(rows),
        seed=trial.seed,
    )
    trial_result = _result(trial, spec, reporter, directory, metrics)
    trial_result["run_dir"] = os.fspath(result.run_dir.relative_to(directory))
    _write_json(directory / RESULT_FILE, trial_result)
    if results:
        keep_trial(directory, results, "transfer")
    _report(directory, reporter, {**base, **metrics, "final": True})
    print(
        f"{trial.key}: done: greedy success {metrics.get('success_greedy')} (last 5: "
        f"{metrics['success_greedy_last5']}), {metrics.get('wall_s')} s",
        flush=True,
    )
    return trial_result


def run_trial(
    trial: TrialSpec, spec: SweepSpec, out: str | os.PathLike[str], reporter: Reporter, results: str | None = None
) -> dict[str, Any]:
    """Run a trial of either kind (see :func:`run_offline_trial`, :func:`run_transfer_trial`)."""
    if spec.kind == "offline":
        return run_offline_trial(trial, spec, out, reporter, results)
    return run_transfer_trial(trial, spec, out, reporter, results)
