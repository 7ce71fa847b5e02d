"""The online transfer experiment (paper Figure 4): a new categorical MPO controller over frozen options, and flat baselines.

The commands run as ``sb3-mo2 transfer run|flat|routes|summarise|plot`` (and, unchanged, as
``python benchmarks/transfer_experiment.py ...``, a thin script over this module); from Python,
``sb3_mo2.run_transfer(sb3_mo2.TransferSettings(...))`` does what ``run`` and ``flat`` do.

One run per call, each in its own directory, so runs can go in parallel; a finished run (its ``summary.json`` exists) is
skipped. ``run`` trains ``sb3_mo2.MPO`` on ``sb3_mo2.OptionEnv`` (``Monitor`` inside) over frozen options, with the
hyperparameters of the env's entry in ``zoo_configs/mpo.yml`` (where it has one: the transfer mazes) and the command
line's overrides; ``flat`` trains SAC or TQC (sb3-contrib) on the raw env. ``--env`` is any Gymnasium id, or ``point``
/ ``ant`` for the transfer mazes ``sb3_mo2/PointMazeTransfer-v0`` / ``sb3_mo2/AntMazeTransfer-v0``. Both evaluate every
``--eval-freq`` agent steps (option decisions for ``run``, env steps for ``flat``) on a separate env with the registered
time limit (800 steps point, 1000 ant): ``--eval-episodes`` greedy episodes (``deterministic=True``) and as many
stochastic ones, with the same reset seeds at every evaluation. An episode's success is the env's own
``info["is_success"]`` or ``info["success"]`` at its last step (the mazes report ``success``: the goal reached, which
ends the episode); an env that reports neither gets no success (empty cells), unless ``--success positive_return``
(terminated with a return > 0, for sparse-reward goal tasks); returns are recorded always. ``summarise`` prints a
markdown table over seeds and draws success rate vs primitive env steps; ``plot`` draws only the figure, one curve per
run group (or per ``--group``), its seeds as a band. ``--flip-termination`` (ant mazes only) ends training episodes
when the ant flips over (``sb3_mo2.ant.FlipTermination``: a flipped ant almost never gets up, so the rest of the
episode is worth about 0); the evaluation env is the task's, unchanged. ``routes`` needs a maze.

Corridor options (hand-made, ``scripted:corridor``), semi-MDP and MDP (intra-option) value learning, 3 seeds each::

    for vl in smdp mdp; do for s in 0 1 2; do
      python benchmarks/transfer_experiment.py run --env point --options scripted:corridor --value-learning $vl \\
          --seed $s --decisions 20000 --eval-freq 500 --eval-episodes 20 --train-time-limit 5000 --gamma 0.999 \\
          --learning-starts 5000 --out benchmarks/output/transfer
    done; done

The packaged offline options (``sb3_mo2/options/pretrained/README.md``), MO2 vs HO2 vs HO2-lim::

    for o in mo2 ho2 ho2-lim; do for s in 0 1 2; do
      python benchmarks/transfer_experiment.py run --env point --options pretrained:pointmaze_$o --value-learning smdp \\
          --seed $s --decisions 20000 --eval-freq 500 --eval-episodes 20 --train-time-limit 5000 --gamma 0.999 \\
          --learning-starts 5000 --out benchmarks/output/transfer
    done; done
    # AntMaze: --env ant --options pretrained:antmaze_$o (the ant entry of zoo_configs/mpo.yml)

Flat SAC / TQC on the raw maze at the same primitive-step budget (the ``primitive_steps`` of the option runs'
``summary.json``, e.g. 500k), evaluated at a similar primitive-step spacing::

    for algo in sac tqc; do for s in 0 1 2; do
      python benchmarks/transfer_experiment.py flat --algo $algo --env point --seed $s --steps 500000 \\
          --eval-freq 10000 --eval-episodes 20 --train-time-limit 5000 --gamma 0.999 --learning-starts 5000 \\
          --out benchmarks/output/transfer
    done; done

``flat --algo ho2`` trains HO2 from scratch instead (``sb3_mo2.HO2Online``, the paper's "HO2 scratch": options learnt
online, acting call-and-return) on the maze's option state (``sb3_mo2.ho2_online.OptionStateObservation``; a Box
observation as it is), with the same evaluation; ``docs/ho2_online.md`` has the settings that were run.

Then::

    python benchmarks/transfer_experiment.py summarise --out benchmarks/output/transfer \\
        --plot benchmarks/output/transfer/figure4.png --json benchmarks/results/transfer_point.json

Each run writes ``<out>/<name>_seed<S>/``: ``curve.csv`` (one row per evaluation, columns ``CURVE_COLUMNS``),
``summary.json`` (the config, the command line, training and final evaluation numbers) and ``model.zip``. ``<name>``
defaults to ``<env>_<options>_<value_learning>`` (``run``) or ``<env>_flat-<algo>`` (``flat``); the summary groups runs
by it. Hyperparameters: ``--gamma``, ``--learning-starts`` and ``--value-learning`` replace the zoo's values (for
``flat``: SB3's defaults), then ``--hyperparams key=value ...`` (values parsed with ``ast.literal_eval`` where they
parse, else kept as strings; ``policy_kwargs`` strings are evaluated as rl-zoo3 does, with ``nn`` = ``torch.nn``).
``policy_entropy`` is the mean entropy of the controller over the states the last evaluation acted on (over the
available options only, renormalised, when the env reports ``info["action_mask"]``), ``eta`` MPO's temperature. For
the flat runs ``eta`` holds the SAC/TQC entropy coefficient and ``policy_entropy`` a Monte Carlo estimate of the
(tanh-squashed) policy's differential entropy at the visited states.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_mo2.experiments.transfer.settings import ALGOS, SUCCESS_RULES, TransferError, TransferSettings, parse_hyperparams

__all__ = ["SCRIPT_COMMAND", "build_parser", "main", "settings_from_args"]

#: How the command lines recorded in ``summary.json`` start (``main(prog=...)`` replaces it).
SCRIPT_COMMAND = ("python", "benchmarks/transfer_experiment.py")
#: The arguments of ``run`` / ``flat`` that are no setting of :class:`TransferSettings`.
_NOT_SETTINGS = ("command", "prog")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", required=True, help="a Gymnasium id, or point / ant for the transfer mazes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-freq", dest="eval_freq", type=int, required=True, help="agent steps between evaluations")
    p.add_argument("--eval-episodes", dest="eval_episodes", type=int, default=20, help="per mode (greedy, stochastic)")
    p.add_argument(
        "--train-time-limit", dest="train_time_limit", type=int, default=5000, help="primitive steps per training episode"
    )
    p.add_argument(
        "--flip-termination",
        dest="flip_termination",
        action="store_true",
        help="ant mazes only: end training episodes when the ant flips (sb3_mo2.ant.FlipTermination; it almost never "
        "gets up); evaluation uses the task's env unchanged",
    )
    p.add_argument("--gamma", type=float, help="discount per primitive step (default: the zoo's / SB3's)")
    p.add_argument("--learning-starts", dest="learning_starts", type=int, help="agent steps before learning starts")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="algorithm keyword overrides")
    p.add_argument(
        "--success",
        choices=SUCCESS_RULES,
        default="auto",
        help="auto: the env's info['is_success'] / info['success'] (none for an env that reports neither); "
        "positive_return: terminated with a return > 0 (sparse goal tasks)",
    )
    p.add_argument("--out", default="benchmarks/output/transfer")
    p.add_argument(
        "--name", help="run group name (the directory is <out>/<name>_seed<seed>; a trailing _seed<seed> is not repeated)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--device", default="auto")


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line parser (``run``, ``flat``, ``routes``, ``summarise``, ``plot``).

    :param prog: the program name in usage lines (default: argparse's, the script's file name)
    """
    parser = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="MPO over frozen options (OptionEnv)")
    _add_common(r)
    r.add_argument("--options", help="options file, pretrained:<name> or scripted:<name> (default: the zoo entry's)")
    r.add_argument("--value-learning", dest="value_learning", choices=["smdp", "mdp"], default="smdp")
    r.add_argument("--decisions", type=int, required=True, help="option decisions to train for")
    r.add_argument("--max-option-steps", dest="max_option_steps", type=int, help="default: the zoo entry's (100)")
    r.add_argument(
        "--zoo-config",
        dest="zoo_config",
        default=None,
        help="rl-zoo3 file of MPO's hyperparameters (default: zoo_configs/mpo.yml where it has an entry for the env, "
        "else MPO's defaults)",
    )
    r.add_argument(
        "--stall-termination",
        dest="stall_termination",
        default=None,
        metavar="WINDOW,DISTANCE",
        help="OptionEnv stall termination, e.g. 50,0.05 (an execution ends after moving < DISTANCE in WINDOW steps)",
    )
    r.add_argument(
        "--availability",
        help="OptionEnv availability rule for options without their own: controller[:MIN_PROB], continuation[:MAX_BETA], "
        "support[:LOOKAHEAD], joined by + ('none': off, and the zoo entry's terminate_unavailable with it; "
        "default: the zoo entry's)",
    )
    r.add_argument(
        "--terminate-unavailable",
        dest="terminate_unavailable",
        action="store_true",
        help="OptionEnv terminate_unavailable: an execution also ends where its option is not available",
    )
    r.add_argument(
        "--decision-cost",
        dest="decision_cost",
        type=float,
        default=None,
        help="OptionEnv decision_cost: subtracted from every option execution's reward (default: the zoo entry's, else 0)",
    )
    f = sub.add_parser(
        "flat", help="SAC / TQC on the raw env, or HO2 from scratch (ho2); DQN / MPO (flat_mpo) for Discrete actions"
    )
    _add_common(f)
    f.add_argument("--algo", choices=[a for a in ALGOS if a != "mpo"], required=True)
    f.add_argument("--steps", type=int, required=True, help="env steps to train for")
    t = sub.add_parser("routes", help="greedy route lengths of finished option runs on a maze, at a long time limit")
    t.add_argument("runs", nargs="+", help="run directories (<out>/<name>_seed<S>) with summary.json and model.zip")
    t.add_argument("--episodes", type=int, default=20, help="greedy episodes per run")
    t.add_argument("--time-limit", dest="time_limit", type=int, default=5000, help="primitive steps per episode")
    t.add_argument("--seed", type=int, default=0, help="reset seeds: the evaluation seeds of this seed")
    t.add_argument("--threads", type=int, default=1, help="torch threads")
    s = sub.add_parser("summarise", help="markdown table over seeds, Figure-4 plot, JSON table")
    s.add_argument("--out", required=True)
    s.add_argument("--plot", help="write the success-vs-primitive-steps figure here (png)")
    s.add_argument("--metric", choices=["greedy", "stochastic"], default="greedy", help="evaluation mode plotted")
    s.add_argument("--json", help="write the aggregated table here")
    g = sub.add_parser("plot", help="Figure 4 only: success vs primitive steps, one curve per group or --group label")
    g.add_argument("figure", help="the image file to write (png, pdf, svg)")
    g.add_argument("--out", required=True, help="the runs' directory (<out>/<name>_seed<S>/summary.json)")
    g.add_argument("--metric", choices=["greedy", "stochastic"], default="greedy", help="evaluation mode plotted")
    g.add_argument(
        "--group",
        action="append",
        default=[],
        metavar="LABEL=GROUP[,GROUP...]",
        help="plot only these run groups, under this legend label (repeat; groups of both mazes may share a label); "
        "default: every group under its own name",
    )
    return parser


def settings_from_args(args: argparse.Namespace) -> TransferSettings:
    """The settings of a parsed ``run`` or ``flat`` command.

    :param args: the parsed arguments
    :raises ValueError: a bad value (one line naming the setting)
    """
    values = {k: v for k, v in vars(args).items() if k not in _NOT_SETTINGS}
    values["hyperparams"] = parse_hyperparams(values.get("hyperparams") or [])
    if args.command == "run":
        values["algo"] = "mpo"
    return TransferSettings(**values)


def plot(out: str, figure: str, metric: str = "greedy", group: Sequence[str] = ()) -> Path:
    """The ``plot`` command: Figure 4 from the finished runs under ``out`` (optionally only the ``group`` ones).

    :param out: the runs' folder
    :param figure: the image file
    :param metric: ``"greedy"`` or ``"stochastic"``
    :param group: ``LABEL=GROUP[,GROUP...]`` items (empty: every group under its own name)
    :return: the image path
    """
    from sb3_mo2.experiments.transfer.aggregation import load_runs
    from sb3_mo2.experiments.transfer.plotting import parse_group_labels, plot_success

    groups = load_runs(out)
    labels = parse_group_labels(group) if group else None
    if labels is not None:
        missing = [g for g in labels if g not in groups]
        if missing:
            raise SystemExit(f"no finished runs of group(s) {', '.join(missing)} under {out}")
    if not groups:
        raise SystemExit(f"no finished runs (summary.json) under {out}")
    path = plot_success(groups, figure, metric, labels)
    print(f"plot: {path}")
    return path


def summarise(out: str, plot_path: str | None = None, metric: str = "greedy", json_path: str | None = None) -> str:
    """The ``summarise`` command: print the markdown table and optionally write the plot and the JSON table.

    :param out: the runs' folder
    :param plot_path: where the figure goes (None: no figure)
    :param metric: the evaluation mode plotted
    :param json_path: where the aggregated table goes (None: nowhere)
    :return: the markdown table
    """
    from sb3_mo2.experiments.transfer.aggregation import aggregate, load_runs
    from sb3_mo2.experiments.transfer.plotting import plot_success
    from sb3_mo2.experiments.transfer.tables import markdown_table

    groups = load_runs(out)
    if not groups:
        print(f"no finished runs (summary.json) under {out}")
        return ""
    table = aggregate(groups)
    text = markdown_table(table)
    print(text)
    if plot_path:
        print(f"plot: {plot_success(groups, plot_path, metric)}")
    if json_path:
        target = Path(json_path)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps({"out": str(out), "metric_plotted": metric, "groups": table}, indent=2))
        print(f"json: {target}")
    return text


def main(argv: Sequence[str] | None = None, prog: Sequence[str] = SCRIPT_COMMAND) -> int:
    """Run one command.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :param prog: the program as typed, recorded in ``summary.json`` (``("sb3-mo2", "transfer")`` from the CLI)
    :return: the exit status
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = tuple(prog)
    parser = build_parser(prog=Path(prog[-1]).name if len(prog) == 2 and prog[0] == "python" else " ".join(prog))
    args = parser.parse_args(argv)
    if args.command in ("run", "flat"):
        from sb3_mo2.experiments.transfer.run import run_transfer

        try:
            settings = settings_from_args(args)
        except ValueError as error:
            parser.error(str(error))
        try:
            run_transfer(settings, argv=argv, prog=prog)
        except TransferError as error:
            parser.error(str(error))
    elif args.command == "routes":
        from sb3_mo2.experiments.transfer.routes import run_routes

        try:
            run_routes(args.runs, args.episodes, args.time_limit, args.seed, args.threads, command=[*prog, *argv])
        except TransferError as error:
            parser.error(str(error))
    elif args.command == "plot":
        from sb3_mo2.experiments.transfer.plotting import parse_group_labels

        try:
            parse_group_labels(args.group)
        except ValueError as error:
            parser.error(str(error))
        plot(args.out, args.figure, args.metric, args.group)
    else:
        summarise(args.out, args.plot, args.metric, args.json)
    return 0
