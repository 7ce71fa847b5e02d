"""Sweeps on Ray Tune: the smoke sweep killed mid-run and resumed, and a sweep over a two-node cluster.

Both run ``sb3-mo2 sweep`` as a subprocess, as a user would. They need the ``sweep`` extra (``pip install -e
".[sweep]"``, which the README's test command installs) and are skipped without Ray.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray.tune", reason='the sweep extra is not installed (pip install -e ".[sweep]")')

SWEEP = [sys.executable, "-m", "sb3_mo2.cli", "sweep"]


def _env(minari_root: str) -> dict[str, str]:
    return {**os.environ, "MINARI_DATASETS_PATH": minari_root, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def _tune_iterations(out: Path, key: str) -> int:
    """The training iteration of a trial's last result in Tune's own record (``tune/<trial>/result.json``)."""
    return _lines(out / "tune" / key / "result.json")[-1]["training_iteration"]


def test_only_gives_tune_a_grid_over_the_named_trials():
    from ray import tune

    from sb3_mo2.sweeps.spec import load_sweep

    spec = load_sweep("pointmaze_alpha_cpu", only=["alpha=1.0_seed2", "alpha=0.4_seed1"])
    assert spec.param_space() == {"key": tune.grid_search(["alpha=0.4_seed1", "alpha=1.0_seed2"])}
    assert [spec.trial_from_config({"key": k}).key for k in spec.only] == spec.only
    full = load_sweep("pointmaze_alpha_cpu").param_space()  # without --only: the grid x seeds, as before
    assert full == {"alpha": tune.grid_search([0.1, 0.2, 0.4, 0.6, 0.8, 1.0]), "seed": tune.grid_search([0, 1, 2])}


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_the_smoke_sweep_killed_after_a_finished_trial_resumes_without_recomputing_it(
    pointmaze_dataset_id, minari_root, tmp_path
):
    from sb3_mo2.sweeps.spec import load_sweep

    spec = load_sweep("smoke")
    assert spec.settings["dataset"] == pointmaze_dataset_id and len(spec.trials()) >= 4
    keys = [t.key for t in spec.trials()]
    reports_per_trial = spec.settings["total_steps"] // spec.report_interval  # the last one is the final evaluation
    out = tmp_path / "smoke"
    command = [*SWEEP, "smoke", "--out", str(out), "--max-concurrent", "2"]  # trials 3-4 start after 1-2 finished
    log = (tmp_path / "first.log").open("w")
    start = time.time()
    sweep = subprocess.Popen(command, env=_env(minari_root), stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)
    # interrupt it once a trial has finished and an unfinished one has been checkpointed
    while True:
        assert sweep.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
        assert time.time() - start < 240, "the smoke sweep did not get there in 4 minutes"
        finished = {k for k in keys if (out / "trials" / k / "result.json").is_file()}
        # two reports: Tune has taken in the first one's checkpoint (a report returns once the driver has it)
        running = {k for k in keys if k not in finished and len(_lines(out / "trials" / k / "reports.jsonl")) >= 2}
        if finished and running:
            break
        time.sleep(0.2)
    sweep.send_signal(signal.SIGINT)  # Ctrl-C: Tune saves its state and stops the trials
    assert sweep.wait(timeout=120) == 130, (tmp_path / "first.log").read_text()[-3000:]
    finished = {k for k in keys if (out / "trials" / k / "result.json").is_file()}
    assert len(finished) < len(keys)
    before = {k: (out / "trials" / k / "result.json").read_bytes() for k in finished}
    checkpointed = {k: _lines(out / "trials" / k / "reports.jsonl")[-1]["step"] for k in running - finished}
    assert "--resume" in (tmp_path / "first.log").read_text()  # the interrupted sweep says how to finish it

    resumed = subprocess.run([*command, "--resume"], env=_env(minari_root), capture_output=True, text=True, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    # A trial whose result.json was written but whose last report Tune had not marked final when it was interrupted is
    # started again by Tune and reports its result once more without training ("finished before ...; not recomputed").
    reported_again = {k for k in keys if f"{k}: finished before" in resumed.stdout}
    assert reported_again <= finished
    for key in keys:
        starts = _lines(out / "trials" / key / "starts.jsonl")
        result = json.loads((out / "trials" / key / "result.json").read_text())
        assert result["metrics"]["steps"] == spec.settings["total_steps"]
        # every trial: the iteration count of an uninterrupted one (one more if its final report was repeated after a
        # restore from its final checkpoint)
        iterations = _tune_iterations(out, key)
        assert (
            iterations in (reports_per_trial, reports_per_trial + 1)
            if key in reported_again
            else iterations == reports_per_trial
        )
        if key in finished:  # finished before the kill: never started again, its result untouched
            assert len(starts) == 1 and (out / "trials" / key / "result.json").read_bytes() == before[key]
        elif key in checkpointed:  # killed mid-run: continued from its latest Tune checkpoint, not from step 0
            assert len(starts) == 2 and starts[1]["restored_checkpoint"], starts
            assert 0 < starts[1]["from_step"] <= checkpointed[key]
        else:  # not started, or killed before Tune had its first checkpoint
            assert len(starts) in (1, 2) and starts[0]["from_step"] == 0

    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials_finished"] == summary["trials_planned"] == len(keys)
    assert [(p["point"], p["n_seeds"]) for p in summary["points"]] == [("alpha=0.2", 2), ("alpha=1.0", 2)]
    with (out / "summary.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r["point"] for r in rows] == ["alpha=0.2", "alpha=1.0"] and float(rows[0]["switch_rate_mean"]) > 0
    assert "| alpha=0.2 | 0,1 |" in resumed.stdout

    # one command from the output to result files; a second run into the same folder is refused
    results = tmp_path / "results"
    summarised = subprocess.run([*SWEEP, "summarise", str(out), "--results", str(results)], capture_output=True, text=True)
    assert summarised.returncode == 0 and {p.name for p in results.iterdir()} == {"summary.csv", "summary.json", "trials.csv"}
    again = subprocess.run(command, env=_env(minari_root), capture_output=True, text=True, cwd=tmp_path)
    assert again.returncode == 1 and "holds a sweep already: add --resume" in again.stderr


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_the_smoke_sweep_runs_in_an_empty_folder_on_a_machine_without_any_dataset(tmp_path):
    """A fresh machine: no Minari dataset at all and an empty working folder. The smoke sweep makes its tiny dataset
    (its datasets: recipe) before Ray starts, then runs every trial on local Ray."""
    fresh, work = tmp_path / "minari", tmp_path / "work"
    fresh.mkdir()
    work.mkdir()
    sweep = subprocess.run([*SWEEP, "smoke"], env=_env(str(fresh)), capture_output=True, text=True, cwd=work, timeout=380)
    assert sweep.returncode == 0, sweep.stdout[-3000:] + sweep.stderr[-3000:]
    assert "sweep smoke: made sb3_mo2_test/pointmaze-tiny-v0" in sweep.stdout
    assert sweep.stdout.index("made sb3_mo2_test") < sweep.stdout.index("local Ray")  # before Ray started
    assert [p.name for p in fresh.iterdir()] == ["sb3_mo2_test"]
    out = work / "runs" / "sweeps" / "smoke"
    with (out / "trials.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == 4
    assert json.loads((out / "summary.json").read_text())["trials_finished"] == 4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_node(args: list[str], log: Path) -> subprocess.Popen:
    """``ray start ... --block`` with 1 CPU and ports of its own: stopping this process stops that node."""
    ports = [
        "--dashboard-agent-listen-port",
        "--dashboard-agent-grpc-port",
        "--runtime-env-agent-port",
        "--metrics-export-port",
    ]
    argv = [str(Path(sys.executable).with_name("ray")), "start", *args, "--block", "--num-cpus", "1"]
    argv += ["--node-ip-address", "127.0.0.1", "--disable-usage-stats", "--object-store-memory", str(100 * 1024 * 1024)]
    for flag in ports:
        argv += [flag, str(_free_port())]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    return subprocess.Popen(argv, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _alive_nodes(address: str) -> int:
    status = subprocess.run(
        [str(Path(sys.executable).with_name("ray")), "status", "--address", address], capture_output=True, text=True
    )
    return status.stdout.split("Pending:")[0].count(" node_") if status.returncode == 0 else 0


def _stop(node: subprocess.Popen) -> None:
    node.terminate()
    try:
        node.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(node.pid, signal.SIGKILL)
        node.wait(timeout=30)


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_transfer_sweep_on_a_two_node_cluster_runs_trials_on_both_nodes(minari_root, tmp_path):
    port = _free_port()
    address = f"127.0.0.1:{port}"
    head_args = ["--head", "--port", str(port), "--include-dashboard", "false", "--ray-client-server-port", str(_free_port())]
    nodes = [_ray_node(head_args, tmp_path / "head.log")]
    try:
        start = time.time()
        while _alive_nodes(address) < 1:
            assert time.time() - start < 120 and nodes[0].poll() is None, (tmp_path / "head.log").read_text()[-2000:]
            time.sleep(1)
        nodes.append(_ray_node(["--address", address], tmp_path / "worker.log"))
        while _alive_nodes(address) < 2:
            assert time.time() - start < 180 and nodes[1].poll() is None, (tmp_path / "worker.log").read_text()[-2000:]
            time.sleep(1)
        out = tmp_path / "transfer"
        sweep = subprocess.run(
            [*SWEEP, "smoke_transfer", "--address", address, "--out", str(out)],
            env=_env(minari_root),
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=300,
        )
        assert sweep.returncode == 0, sweep.stdout[-3000:] + sweep.stderr[-3000:]
    finally:
        for node in reversed(nodes):
            _stop(node)
    assert "Ray cluster at 127.0.0.1" in sweep.stdout and "2 node(s), 2 CPU(s)" in sweep.stdout
    with (out / "trials.csv").open() as handle:
        trials = list(csv.DictReader(handle))
    assert len(trials) == 2 and len({t["node_id"] for t in trials}) == 2  # one trial on each node (1 CPU each)
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["nodes"]) == 2 and summary["trials_finished"] == 2
    for trial in trials:
        result = json.loads((out / "trials" / trial["key"] / "result.json").read_text())
        assert result["metrics"]["decisions"] == 60 and result["metrics"]["n_evaluations"] == 2
        reports = _lines(out / "trials" / trial["key"] / "reports.jsonl")
        assert [r["decisions"] for r in reports] == [30, 60] and reports[-1]["final"]  # each evaluation as it came
        assert (out / "trials" / trial["key"] / result["run_dir"] / "curve.csv").is_file()  # relative to the trial folder
