"""Sweep files, trials and summaries without Ray; tests/test_sweeps_ray.py runs sweeps on Ray Tune."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sb3_mo2.sweeps.spec import available_sweeps, load_sweep
from sb3_mo2.sweeps.trials import LocalReporter, run_offline_trial

REPO = Path(__file__).resolve().parents[1]
SWEEPS = REPO / "zoo_configs" / "sweeps"


def write_sweep(tmp_path: Path, **entries) -> Path:
    base = {"kind": "offline", "base": "options_pointmaze_cpu", "grid": {"alpha": [0.2]}, "seeds": [0]}
    base.update(entries)
    path = tmp_path / "sweep.yml"
    path.write_text(yaml.safe_dump({k: v for k, v in base.items() if v is not None}))
    return path


def test_the_paper_sweeps_are_packaged_with_their_grids():
    assert {p.stem for p in SWEEPS.glob("*.yml")} == set(available_sweeps())
    alpha = load_sweep("pointmaze_alpha_cpu")
    assert alpha.grid == {"alpha": [0.1, 0.2, 0.4, 0.6, 0.8, 1.0]} and alpha.seeds == [0, 1, 2]
    assert len(alpha.trials()) == 18 and alpha.base_config["batch_size"] == 32
    assert {t.settings["alpha"] for t in alpha.trials()} == {0.1, 0.2, 0.4, 0.6, 0.8, 1.0}
    assert alpha.trials()[0].key == "alpha=0.1_seed0" and alpha.trials()[0].settings["total_steps"] == 4000
    n_sweep = load_sweep("pointmaze_ho2lim_n_cpu")
    assert n_sweep.grid == {"max_switches": [1, 5, 10]} and n_sweep.trials()[0].settings["method"] == "ho2-lim"
    ratio = load_sweep("pointmaze_data_grad_ratio")
    assert ratio.grid["hyperparams.data_grad_ratio"] == [50, 500, 5000] and len(ratio.trials()) == 27
    assert ratio.trials()[0].settings["hyperparams"] == {"data_grad_ratio": 50}
    options = load_sweep("pointmaze_transfer_options")
    assert len(options.grid["options"]) == 4 and options.seeds == [0, 1, 2]
    assert len(load_sweep("smoke").trials()) >= 4
    for name in available_sweeps():
        load_sweep(name)  # every packaged sweep file passes its checks


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ({"gird": {"alpha": [0.1]}}, r"unknown key\(s\) \['gird'\]"),
        ({"base": "options_pointmaze_gpu"}, r"unknown base config 'options_pointmaze_gpu'.*packaged configs"),
        ({"base": "mpo"}, r"base 'mpo' is not an option-training config"),
        ({"grid": {"alpha": ["big"]}}, r"grid: alpha must be a number, got 'big'"),
        ({"grid": {"alpha": 0.2}}, r"grid: alpha must be a non-empty list of values, got 0.2"),
        ({"grid": {"alpha": [0.2, 0.2]}}, r"grid: alpha lists the same value more than once"),
        ({"grid": {"alhpa": [0.2]}}, r"grid: unknown key 'alhpa'; allowed keys:"),
        ({"grid": {"seed": [1, 2]}}, r"grid: 'seed' is set by the sweep \(use seeds"),
        ({"settings": {"checkpoint_dir": "x"}}, r"settings: 'checkpoint_dir' is set by the sweep"),
        ({"settings": {"method": "ho2"}}, r"method 'ho2' trains on O_bc only, so alpha must be 0"),
        ({"seeds": 3}, r"seeds must be a list of integers"),
        ({"metric": "success"}, r"metric 'success' is not a offline metric"),
        ({"mode": "best"}, r"mode must be min or max"),
        ({"resources": {"cpus": 2}}, r"resources: unknown key\(s\) \['cpus'\]"),
        ({"search": {"learning_rate": {"normal": [0, 1]}}}, r"unknown distribution 'normal'"),
        ({"search": {"learning_rate": {"loguniform": [0, 1]}}}, r"loguniform needs low > 0"),
        ({"num_samples": 4}, r"num_samples > 1 needs a search space"),
        ({"evaluation": {"episodes": 3}}, r"evaluation: unknown key\(s\) \['episodes'\]"),
        ({"kind": "online"}, r"kind must be one of offline, transfer"),
    ],
)
def test_bad_sweep_files_are_refused_with_one_line_naming_the_problem(tmp_path, entries, message):
    path = write_sweep(tmp_path, **entries)
    with pytest.raises(ValueError, match=message) as error:
        load_sweep(path)
    assert str(error.value).startswith(f"sweep file {path}: ") and "\n" not in str(error.value)


def test_bad_transfer_sweep_values_are_refused(tmp_path):
    transfer = {"kind": "transfer", "base": "mpo", "grid": None}
    settings = {"env": "point", "decisions": 10, "eval_freq": 5}
    cases = [
        ({"settings": {**settings, "desicions": 10}}, r"settings: unknown key 'desicions'; allowed keys \(sb3-mo2 transfer"),
        ({"settings": {**settings, "env": "maze"}}, r"the base mpo.yml has no entry for maze"),  # any env id, with an entry
        ({"settings": {**settings, "eval_freq": "often"}}, r"trial base_seed0: eval_freq must be an integer, got 'often'"),
        ({"settings": {**settings, "algo": "sac"}}, r"'algo' is not for a transfer sweep"),
        ({"settings": {"env": "point", "eval_freq": 5}}, r"trial base_seed0: no decisions \(set it in settings or the grid\)"),
        ({"settings": {**settings, "out": "x"}}, r"'out' is set by the sweep"),
        ({"settings": {**settings, "hyperparams": {"gamma": 0.9}}}, r"use the --gamma flag instead"),
        ({"settings": settings, "base": "options_pointmaze_cpu"}, r"not an rl-zoo3 hyperparameter file"),
        ({"settings": settings, "base": "zoo_typo"}, r"unknown base config 'zoo_typo'"),
    ]
    for entries, message in cases:
        with pytest.raises(ValueError, match=message):
            load_sweep(write_sweep(tmp_path, **{**transfer, **entries}))


def test_search_samples_are_reproducible_and_shared_by_the_seeds(tmp_path):
    search = {"learning_rate": {"loguniform": [1e-4, 1e-3]}, "num_options": {"randint": [2, 6]}}
    spec = load_sweep(write_sweep(tmp_path, search=search, num_samples=3, seeds=[0, 1]))
    trials = spec.trials()
    assert len(trials) == 6 and [t.key for t in trials][:2] == ["alpha=0.2,sample=0_seed0", "alpha=0.2,sample=0_seed1"]
    assert trials[0].settings["learning_rate"] == trials[1].settings["learning_rate"]  # both seeds of a sample
    assert all(1e-4 <= t.settings["learning_rate"] <= 1e-3 and 2 <= t.settings["num_options"] < 6 for t in trials)
    again = load_sweep(write_sweep(tmp_path, search=search, num_samples=3, seeds=[0, 1]))
    assert [t.settings for t in again.trials()] == [t.settings for t in trials]
    config = {"alpha": 0.2, "sample": 2, "seed": 1}  # a Tune trial's config -> the same trial
    assert spec.trial_from_config(config).to_dict() == trials[5].to_dict()


def test_set_overrides_are_applied_and_recorded(tmp_path):
    spec = load_sweep(write_sweep(tmp_path), ["total_steps=100", "batch_size=8"])
    assert spec.trials()[0].settings["total_steps"] == 100 and spec.overrides == {"total_steps": 100, "batch_size": 8}
    with pytest.raises(ValueError, match="batch_size must be an integer"):
        load_sweep(write_sweep(tmp_path), ["batch_size=big"])


def test_the_cli_dry_run_lists_trials_and_bad_files_are_one_line_errors(tmp_path, capsys):
    from sb3_mo2.cli import main

    assert main(["sweep", "pointmaze_alpha_cpu", "--dry-run", "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert (
        "18 trials = 6 point(s) x 3 seed(s)" in printed
        and "alpha=1.0_seed2: alpha=1.0, seed 2, 4000 gradient steps" in printed
    )
    assert main(["sweep", str(write_sweep(tmp_path, grid={"alpha": ["x"]}))]) == 1
    error = capsys.readouterr().err
    assert error.startswith("error: sweep file ") and "alpha must be a number" in error and error.count("\n") == 1
    assert main(["sweep", "no_such_sweep"]) == 1
    assert "packaged sweeps: " in capsys.readouterr().err


def test_without_ray_the_sweep_command_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    from sb3_mo2.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main(["sweep", "smoke", "--out", str(tmp_path / "out")]) == 1
    error = capsys.readouterr().err
    hint = 'pip install -e ".[sweep]" (or pip install "ray[tune]")'
    assert error == f"error: sb3-mo2 sweep needs Ray Tune, which is not installed: {hint}\n"
    assert not (tmp_path / "out").exists()


def test_building_the_parsers_imports_neither_ray_nor_torch():
    import subprocess

    code = (
        "import sys; from sb3_mo2.cli import build_parser; from sb3_mo2.sweeps.cli import build_parser as b; "
        "build_parser(); b(); print('ray' in sys.modules, 'torch' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["False", "False"]


class _Killed(Exception):
    pass


class _DyingReporter(LocalReporter):
    """Dies (like a killed process) right after its second checkpoint was kept."""

    def report(self, metrics, checkpoint_dir=None):
        super().report(metrics, checkpoint_dir)
        if len(self.checkpoints) == 2:
            raise _Killed


def test_an_offline_trial_resumed_from_its_checkpoint_ends_bitwise_where_an_uninterrupted_one_does(
    pointmaze_dataset_id, tmp_path, capsys
):
    spec = load_sweep("smoke")
    assert spec.settings["dataset"] == pointmaze_dataset_id
    trial = spec.trials()[0]
    reference = run_offline_trial(trial, spec, tmp_path / "reference", LocalReporter(tmp_path / "ref_ckpt"))
    dying = _DyingReporter(tmp_path / "ckpt_a")
    with pytest.raises(_Killed):
        run_offline_trial(trial, spec, tmp_path / "interrupted", dying)
    interval = spec.report_interval
    assert [r["step"] for r in dying.reports] == [interval, 2 * interval]
    resumed = run_offline_trial(
        trial, spec, tmp_path / "interrupted", LocalReporter(tmp_path / "ckpt_b", dying.checkpoints[-1])
    )
    assert resumed["metrics"]["options_sha256"] == reference["metrics"]["options_sha256"]
    assert resumed["metrics"]["switch_rate"] == reference["metrics"]["switch_rate"]
    starts = resumed["start_records"]
    assert [s["from_step"] for s in starts] == [0, 2 * interval] and starts[1]["restored_checkpoint"]
    total = spec.trials()[0].settings["total_steps"]
    assert reference["metrics"]["steps"] == total and resumed["metrics"]["steps"] == total
    folder = tmp_path / "interrupted" / "trials" / trial.key
    assert {"options.pt", "transition_model.pt", "final_checkpoint.pt", "result.json"} <= {p.name for p in folder.iterdir()}
    # a finished trial is reported again, not recomputed
    capsys.readouterr()
    again = LocalReporter(tmp_path / "ckpt_c")
    assert run_offline_trial(trial, spec, tmp_path / "interrupted", again)["starts"] == 2
    assert again.reports[-1]["recomputed"] is False and "not recomputed" in capsys.readouterr().out


def test_summaries_are_mean_and_std_over_seeds_per_grid_point(tmp_path, capsys):
    from sb3_mo2.sweeps.runner import _record
    from sb3_mo2.sweeps.summary import summarise_sweep

    spec = load_sweep(write_sweep(tmp_path, grid={"alpha": [0.2, 1.0]}, seeds=[0, 1, 2]))
    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps(_record(spec, "sb3-mo2 sweep x"), default=str))
    values = {("alpha=0.2", 0): 0.03, ("alpha=0.2", 1): 0.05, ("alpha=1.0", 0): 0.01}  # alpha 1.0: 1 of 3 seeds
    for trial in spec.trials():
        if (trial.label, trial.seed) in values:
            folder = out / "trials" / trial.key
            folder.mkdir(parents=True)
            result = {"key": trial.key, "label": trial.label, "point": trial.point, "seed": trial.seed, "node_id": "n1"}
            result["metrics"] = {"switch_rate": values[(trial.label, trial.seed)], "bc": -1.0 - trial.seed}
            (folder / "result.json").write_text(json.dumps(result))
    summary = summarise_sweep(out, results_dir=tmp_path / "results")
    first, second = summary["points"]
    assert first["point"] == "alpha=0.2" and first["seeds"] == [0, 1]
    assert first["metrics"]["switch_rate"]["mean"] == pytest.approx(0.04)
    assert first["metrics"]["switch_rate"]["std"] == pytest.approx(0.01)  # population std
    assert second["n_seeds"] == 1 and second["planned_seeds"] == 3 and summary["best"] == "alpha=1.0"
    assert summary["trials_planned"] == 6 and summary["trials_finished"] == 3
    printed = capsys.readouterr().out
    assert "| alpha=0.2 | 0,1 (2 of 3) | 0.040 ± 0.010 |" in printed and "| alpha=1.0 | 0 (1 of 3) |" in printed
    assert "best by switch_rate (min): alpha=1.0" in printed  # mode min: the default for switch_rate
    header = (tmp_path / "results" / "summary.csv").read_text().splitlines()[0]
    assert header.startswith("point,alpha,n_seeds,seeds,switch_rate_mean,switch_rate_std,bc_mean")
    assert len((tmp_path / "results" / "trials.csv").read_text().splitlines()) == 4


def _fake_results(out: Path, spec, values: dict, command: str = "sb3-mo2 sweep x") -> None:
    from sb3_mo2.sweeps.runner import _record

    out.mkdir(parents=True)
    (out / "sweep.json").write_text(json.dumps(_record(spec, command), default=str))
    for trial in spec.trials():
        if trial.key in values:
            folder = out / "trials" / trial.key
            folder.mkdir(parents=True)
            result = {"key": trial.key, "label": trial.label, "point": trial.point, "seed": trial.seed, "node_id": "n1"}
            result.update(hostname="h", starts=1, metrics={"switch_rate": values[trial.key], "bc": -1.0 - trial.seed})
            (folder / "result.json").write_text(json.dumps(result))


def test_only_runs_the_named_trials_and_unknown_keys_are_refused(tmp_path, capsys):
    from sb3_mo2.cli import main

    path = write_sweep(tmp_path, grid={"alpha": [0.2, 1.0]}, seeds=[0, 1])
    spec = load_sweep(path, only=["alpha=1.0_seed1", "alpha=0.2_seed1"])
    assert [t.key for t in spec.trials()] == ["alpha=0.2_seed1", "alpha=1.0_seed1"]  # the file's order
    assert len(spec.all_trials()) == 4 and spec.fingerprint() != load_sweep(path).fingerprint()
    assert spec.trial_from_config({"key": "alpha=1.0_seed1"}).settings["alpha"] == 1.0  # Tune's config with --only
    again = type(spec).from_dict(spec.to_dict())
    assert [t.key for t in again.trials()] == [t.key for t in spec.trials()]
    out = str(tmp_path / "out")
    assert main(["sweep", str(path), "--dry-run", "--out", out, "--only", "alpha=0.2_seed1,alpha=1.0_seed1"]) == 0
    printed = capsys.readouterr().out
    assert "2 (--only) of the 4 trials" in printed and "alpha=0.2_seed0" not in printed
    assert main(["sweep", str(path), "--dry-run", "--only", "alpha=0.3_seed0"]) == 1
    error = capsys.readouterr().err
    assert "--only names no trial of this sweep: alpha=0.3_seed0" in error and error.count("\n") == 1


def test_a_sweep_run_in_two_parts_merges_into_one_table(tmp_path, capsys):
    from sb3_mo2.cli import main
    from sb3_mo2.sweeps.summary import summarise_sweep

    path = write_sweep(tmp_path, grid={"alpha": [0.2, 1.0]}, seeds=[0, 1])
    first = load_sweep(path, only=["alpha=0.2_seed0", "alpha=1.0_seed0"])
    _fake_results(tmp_path / "part1", first, {"alpha=0.2_seed0": 0.03, "alpha=1.0_seed0": 0.01}, "sb3-mo2 sweep part1")
    results = tmp_path / "results"
    summarise_sweep(tmp_path / "part1", results_dir=results, quiet=True)
    second = load_sweep(path, only=["alpha=0.2_seed1", "alpha=1.0_seed1"])
    _fake_results(tmp_path / "part2", second, {"alpha=0.2_seed1": 0.05, "alpha=1.0_seed1": 0.02})
    assert main(["sweep", "summarise", str(tmp_path / "part2"), "--results", str(results), "--merge"]) == 0
    assert "4 of 4 trials finished, on 1 Ray node id(s) (2 kept from" in capsys.readouterr().out
    summary = json.loads((results / "summary.json").read_text())
    low, high = summary["points"]
    assert low["seeds"] == [0, 1] and low["metrics"]["switch_rate"]["mean"] == pytest.approx(0.04)
    assert low["metrics"]["switch_rate"]["std"] == pytest.approx(0.01) and low["metrics"]["bc"]["values"] == [-1.0, -2.0]
    assert high["n_seeds"] == high["planned_seeds"] == 2 and summary["trials_planned"] == 4
    assert summary["merged"]["trials"] == ["alpha=0.2_seed0", "alpha=1.0_seed0"]
    assert summary["merged"]["command"] == "sb3-mo2 sweep part1"
    keys = [line.split(",")[0] for line in (results / "trials.csv").read_text().splitlines()[1:]]
    assert keys == ["alpha=0.2_seed0", "alpha=0.2_seed1", "alpha=1.0_seed0", "alpha=1.0_seed1"]  # the sweep's order
    # merging again (the same part) is idempotent: OUT's trials replace their earlier rows
    summarise_sweep(tmp_path / "part2", results_dir=results, quiet=True, merge=True)
    assert json.loads((results / "summary.json").read_text())["points"] == summary["points"]
    # another sweep's results, or nothing to merge with: one-line errors, the results folder untouched
    (tmp_path / "other").mkdir()
    other = load_sweep(write_sweep(tmp_path / "other", seeds=[0, 1]))  # alpha 0.2 only: another grid
    _fake_results(tmp_path / "part3", other, {"alpha=0.2_seed1": 0.05})
    before = (results / "summary.json").read_text()
    assert main(["sweep", "summarise", str(tmp_path / "part3"), "--results", str(results), "--merge"]) == 1
    assert "is of another sweep than the output folder (grid differ)" in capsys.readouterr().err
    assert (results / "summary.json").read_text() == before
    assert main(["sweep", "summarise", str(tmp_path / "part2"), "--merge"]) == 1
    assert main(["sweep", "summarise", str(tmp_path / "part2"), "--results", str(tmp_path / "empty"), "--merge"]) == 1
    assert "holds no summary.json and trials.csv to merge with" in capsys.readouterr().err


def _bash_commands(text: str) -> list[str]:
    blocks = [b.split("\n", 1)[1] for b in text.split("```")[1::2] if b.startswith("bash\n")]
    lines = [line.split("  #")[0].strip() for block in blocks for line in block.splitlines()]
    return [part.strip() for line in lines if line for part in line.split("&&")]


def test_the_sweep_commands_of_the_readme_and_the_docs_parse_and_name_packaged_sweeps():
    import shlex

    from sb3_mo2.sweeps.cli import build_parser, build_summarise_parser

    found = []
    for page in ("README.md", "docs/sweeps.md", "docs/cli.md"):
        found += [shlex.split(c)[2:] for c in _bash_commands((REPO / page).read_text()) if c.startswith("sb3-mo2 sweep ")]
    assert len(found) >= 8
    for argv in found:
        if argv[0] == "summarise":
            build_summarise_parser().parse_args(argv[1:])
        else:
            build_parser().parse_args(argv)
            assert argv[0] in available_sweeps(), argv


def test_ci_runs_the_readme_test_command_with_the_sweep_extra_then_the_type_checker():
    readme = _bash_commands((REPO / "README.md").read_text())
    ci = [line for line in (REPO / ".ci" / "run").read_text().splitlines() if line and not line.startswith("#")]
    assert 'pip install -e ".[dev,sweep]"' in readme
    assert ci[-2:] == ['pip install -e ".[dev,sweep]" && pytest', "mypy"]


def test_a_local_offline_sweep_without_its_dataset_stops_before_it_starts(tmp_path, capsys):
    pytest.importorskip("ray.tune", reason="the sweep extra is not installed")
    from sb3_mo2.cli import main

    out = tmp_path / "out"
    assert main(["sweep", "smoke", "--out", str(out), "--set", "dataset=sb3_mo2_test/missing-v0"]) == 1
    error = capsys.readouterr().err
    assert "Minari dataset 'sb3_mo2_test/missing-v0' is not in" in error and "sb3-mo2 collect" in error
    assert not out.exists()


def test_an_offline_trial_whose_evaluation_failed_is_evaluated_again_without_training(
    pointmaze_dataset_id, tmp_path, monkeypatch
):
    import sb3_mo2.offline.metrics as metrics_module

    spec = load_sweep("smoke")
    trial = spec.trials()[1]
    original = metrics_module.evaluate_options

    def failing(*args, **kwargs):
        raise RuntimeError("the evaluation failed (e.g. an import error of code edited while the trial trained)")

    monkeypatch.setattr(metrics_module, "evaluate_options", failing)
    with pytest.raises(RuntimeError, match="the evaluation failed"):
        run_offline_trial(trial, spec, tmp_path, LocalReporter(tmp_path / "a"))
    monkeypatch.setattr(metrics_module, "evaluate_options", original)
    result = run_offline_trial(trial, spec, tmp_path, LocalReporter(tmp_path / "b"))
    total = trial.settings["total_steps"]
    assert [s["from_step"] for s in result["start_records"]] == [0, total] and result["metrics"]["steps"] == total
    reference = run_offline_trial(trial, spec, tmp_path / "reference", LocalReporter(tmp_path / "c"))
    assert result["metrics"]["options_sha256"] == reference["metrics"]["options_sha256"]
    assert result["metrics"]["switch_rate"] == reference["metrics"]["switch_rate"]


def test_an_offline_trial_measures_what_the_offline_experiment_run_measures(pointmaze_dataset_id, tmp_path):
    """The same settings and seed through ``benchmarks/offline_experiment.py run`` (``run_offline``) and through a sweep
    trial give the same metrics: the sweep's table compares with the hand-run points."""
    from sb3_mo2.experiments.offline import run_offline

    spec = load_sweep("smoke")
    trial = spec.trials()[2]
    swept = run_offline_trial(trial, spec, tmp_path / "sweep", LocalReporter(tmp_path / "ckpt"))["metrics"]
    settings = dict(trial.settings)
    steps = settings.pop("total_steps")
    by_hand = run_offline(
        settings, tmp_path / "hand", seed=trial.seed, steps=steps, evaluation=spec.evaluation, progress_bar=False
    )
    keys = ("switch_rate", "bc", "junction_lift", "turn_lift", "ce", "tran_nll", "exploration_depth", "stalled_options")
    assert {k: swept[k] for k in keys} == {k: by_hand[k] for k in keys}


def test_linked_settings_follow_their_grid_value_and_bad_links_are_refused(tmp_path):
    path = write_sweep(
        tmp_path,
        grid={"method": ["mo2", "ho2", "ho2-lim"]},
        settings={"alpha": 0.2},
        linked={"method": {"ho2": {"alpha": 0}, "ho2-lim": {"alpha": 0}}},
    )
    spec = load_sweep(path)
    alphas = {t.key: t.settings["alpha"] for t in spec.trials()}
    assert alphas == {"method=mo2_seed0": 0.2, "method=ho2_seed0": 0, "method=ho2-lim_seed0": 0}
    assert type(spec).from_dict(spec.to_dict()).trials()[1].settings["alpha"] == 0  # what a Tune trial receives
    for linked, message in [
        ({"alpha": {"0.2": {"seq_len": 50}}}, "'alpha' is not a grid key"),
        ({"method": {"sac": {"alpha": 0}}}, "'sac' is not one of its grid values"),
        ({"method": {"ho2": {"method": "mo2"}}}, "sets a grid key"),
        ({"method": {"ho2": {"no_such_setting": 1}}}, "unknown key 'no_such_setting'"),
    ]:
        bad = write_sweep(tmp_path, grid={"method": ["mo2", "ho2"]}, settings={"alpha": 0.2}, linked=linked)
        with pytest.raises(ValueError, match=message):
            load_sweep(bad)
    # without the link, HO2 with MO2's alpha is refused as before
    with pytest.raises(ValueError, match="alpha must be 0"):
        load_sweep(write_sweep(tmp_path, grid={"method": ["mo2", "ho2"]}, settings={"alpha": 0.2}))


def test_a_results_folder_keeps_finished_trials_and_a_fresh_output_folder_continues_from_it(
    pointmaze_dataset_id, tmp_path, capsys
):
    """What a sweep run with --results DIR does without Ray: each finished trial keeps its small files in DIR; on a
    fresh machine (a new --out) those trials are restored and reported again, only the others train."""
    from sb3_mo2.sweeps.trials import keep_trial, read_result, restore_kept_trials, trial_dir

    spec = load_sweep("smoke")
    first, second = spec.trials()[:2]
    results = tmp_path / "committed"
    done = run_offline_trial(first, spec, tmp_path / "machine_a", LocalReporter(tmp_path / "a"), str(results))
    kept = results / "trials" / first.key
    assert {p.name for p in kept.iterdir()} == {
        "result.json",
        "starts.jsonl",
        "reports.jsonl",
        "options.pt",
        "transition_model.pt",
    }
    assert not (kept / "final_checkpoint.pt").exists()  # the resumable checkpoint stays out of the committed folder
    fresh = tmp_path / "machine_b"
    assert restore_kept_trials(results, fresh, spec.trials(), "offline") == [first.key]
    assert restore_kept_trials(results, fresh, spec.trials(), "offline") == []  # already there: left as it is
    capsys.readouterr()
    again = LocalReporter(tmp_path / "b")
    assert run_offline_trial(first, spec, fresh, again, str(results))["metrics"] == done["metrics"]
    assert again.reports[-1]["recomputed"] is False and "not recomputed" in capsys.readouterr().out
    assert len((kept / "starts.jsonl").read_text().splitlines()) == 1  # trained once, on the first machine
    assert read_result(trial_dir(fresh, second.key)) is None  # the unfinished trial has nothing to restore
    # a results folder of other settings is refused in one line, before anything is copied
    other = load_sweep("smoke", overrides=["total_steps=31"])
    with pytest.raises(ValueError, match=r"other settings than this sweep's trial .*total_steps"):
        restore_kept_trials(results, tmp_path / "machine_c", other.trials(), "offline")
    assert not (tmp_path / "machine_c").exists()
    assert keep_trial(trial_dir(fresh, first.key), tmp_path / "copy", "offline").joinpath("options.pt").is_file()


def test_a_transfer_trial_reports_each_evaluation_as_it_comes_and_is_not_recomputed(tmp_path, capsys):
    """A transfer trial is one run_transfer call: its evaluations go to the reporter through the callback (no polling
    of curve.csv), the last one as the final report with the run's metrics."""
    from sb3_mo2.sweeps.trials import run_transfer_trial

    spec = load_sweep("smoke_transfer")
    trial = spec.trials()[1]
    reporter = LocalReporter(tmp_path / "ckpt")
    result = run_transfer_trial(trial, spec, tmp_path / "out", reporter)
    assert [(r["decisions"], r["final"]) for r in reporter.reports] == [(30, False), (60, True)]
    folder = tmp_path / "out" / "trials" / trial.key
    summary = json.loads((folder / result["run_dir"] / "summary.json").read_text())
    assert (
        summary["config"]["hyperparams"]["data_grad_ratio"] == 5 and summary["config"]["zoo_config"] == "zoo_configs/mpo.yml"
    )
    assert summary["command"].startswith("sb3-mo2 transfer run --env point --eval-freq 30")
    metrics = result["metrics"]
    assert metrics["decisions"] == 60 and metrics["n_evaluations"] == 2 and metrics["primitive_steps"] > 60
    assert metrics["success_greedy_last5"] == pytest.approx(np.mean([r["success_greedy"] for r in reporter.reports]))
    capsys.readouterr()
    again = LocalReporter(tmp_path / "ckpt_again")
    assert run_transfer_trial(trial, spec, tmp_path / "out", again)["metrics"] == metrics
    assert again.reports[-1]["recomputed"] is False and "not recomputed" in capsys.readouterr().out


def test_a_sweep_makes_its_missing_datasets_from_their_recipes_and_names_the_others_in_one_line(tmp_path, monkeypatch, capsys):
    import minari

    from sb3_mo2.data.datasets import DatasetNotFoundError
    from sb3_mo2.sweeps.datasets import ensure_datasets
    from sb3_mo2.sweeps.runner import _check_local_datasets, describe_sweep

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "fresh"))  # a machine without any dataset
    recipe = {"collect": "pointmaze-large", "steps": 1500, "seed": 3, "noise": 0.5}
    path = write_sweep(tmp_path, settings={"dataset": "sb3_mo2_test/recipe-v0"}, datasets={"sb3_mo2_test/recipe-v0": recipe})
    spec = load_sweep(path)
    assert (
        spec.datasets == {"sb3_mo2_test/recipe-v0": recipe} and type(spec).from_dict(spec.to_dict()).datasets == spec.datasets
    )
    command = "sb3-mo2 collect pointmaze-large --steps 1500 --seed 3 --noise 0.5 --dataset-id sb3_mo2_test/recipe-v0"
    assert f"dataset sb3_mo2_test/recipe-v0: missing here; the sweep makes it: {command}" in describe_sweep(spec, tmp_path)
    _check_local_datasets(spec)
    assert "sb3_mo2_test/recipe-v0" in minari.list_local_datasets()
    dataset = minari.load_dataset("sb3_mo2_test/recipe-v0")
    assert dataset.total_steps == 1500 and "made sb3_mo2_test/recipe-v0" in capsys.readouterr().out
    assert ensure_datasets(["sb3_mo2_test/recipe-v0"], spec.datasets) == []  # there now: nothing is made again
    # datasets without a recipe: all named in one line with the commands that make them, before anything is made
    with pytest.raises(DatasetNotFoundError) as error:
        ensure_datasets(["nobody/a-v0", "sb3_mo2/pointmaze-large-v0", "sb3_mo2_test/recipe-v0"])
    message = str(error.value)
    assert "\n" not in message and message.startswith("Minari datasets 'nobody/a-v0', 'sb3_mo2/pointmaze-large-v0' are not")
    assert "sb3-mo2 collect pointmaze-large --steps 1000000 --seed 0 --dataset-id nobody/a-v0" in message
    for datasets, text in [
        ({"x/y-v0": {"collect": "nothing"}}, "datasets: x/y-v0: no collector 'nothing'; supported: antmaze-large-diverse"),
        ({"x/y-v0": {"collect": "pointmaze-large", "stesp": 5}}, r"unknown key\(s\) \['stesp'\]"),
        ({"x/y-v0": {"collect": "pointmaze-large", "steps": 0}}, "steps must be an integer >= 1, got 0"),
        ({"x/y-v0": "pointmaze-large"}, "needs a collector"),
    ]:
        with pytest.raises(ValueError, match=text):
            load_sweep(write_sweep(tmp_path, datasets=datasets))
    with pytest.raises(ValueError, match="datasets is for offline sweeps"):
        transfer = {"env": "point", "decisions": 10, "eval_freq": 5}
        load_sweep(
            write_sweep(tmp_path, kind="transfer", base="mpo", grid=None, settings=transfer, datasets={"x/y-v0": recipe})
        )


def test_a_grid_key_of_linked_values_only_names_its_points(tmp_path):
    """A grid key that is no setting (``offline``) names points whose settings come from ``linked`` (e.g. one options
    file per offline seed): it is in the trials' keys, not in their settings; an unlinked value is refused."""
    path = write_sweep(
        tmp_path,
        grid={"variant": ["small", "wide"]},
        linked={"variant": {"small": {"net_arch": [16]}, "wide": {"net_arch": [64, 64]}}},
    )
    spec = load_sweep(path)
    assert [t.key for t in spec.trials()] == ["variant=small_seed0", "variant=wide_seed0"]
    assert spec.trials()[1].settings["net_arch"] == [64, 64] and "variant" not in spec.trials()[1].settings
    assert type(spec).from_dict(spec.to_dict()).trials()[0].settings["net_arch"] == [16]
    bad = write_sweep(tmp_path, grid={"variant": ["small", "wide"]}, linked={"variant": {"small": {"net_arch": [16]}}})
    with pytest.raises(ValueError, match="'variant' is no setting, so each of its values needs its settings in linked; wide"):
        load_sweep(bad)
