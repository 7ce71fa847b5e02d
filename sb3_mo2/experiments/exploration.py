"""Random-controller exploration depth of option sets on the transfer mazes, with and without an availability rule.

For each options set and availability rule, ``sb3_mo2.envs.exploration.random_controller_depth`` runs a uniformly random
controller over the available options from the transfer spawn and reports the deepest BFS cell distance reached
(R -> G is 19 cells on PointMazeTransfer, 11 on AntMazeTransfer), the success rate and the share of executions that
end within a step (the "no-op" executions an MPO controller collapses onto); on the ant maze also the share of episodes
in which the ant flipped over, and the median primitive step of the flip::

    python benchmarks/exploration_depth.py --env point --episodes 50 \\
        --options scripted:corridor pretrained:pointmaze_mo2 pretrained:pointmaze_ho2 pretrained:pointmaze_ho2-lim \\
        --availability none controller --json benchmarks/results/exploration_depth_point.json

``--availability none`` uses the options' own ``available`` (the corridor options have one) or none at all;
``controller`` and ``continuation`` are :mod:`sb3_mo2.options.availability`'s rules (not applied to scripted options).
``--stall-termination 50,0.05`` adds OptionEnv's stall rule (:mod:`sb3_mo2.options.stall`) to every run, and
``--terminate-unavailable`` ends an execution where its option is not available (with a rule other than ``none``).
``--episode-steps`` replaces the registered time limit (800 point, 1000 ant), e.g. with the transfer runs' 5000-step
training limit, to ask whether a random controller can find G in a training episode at all.
"""

from __future__ import annotations

import argparse
import time

from sb3_mo2.common.registration import TRANSFER_ENV_IDS
from sb3_mo2.common.result_files import print_table_header, print_table_row, write_result_rows
from sb3_mo2.envs.option_env import DEFAULT_MAX_OPTION_STEPS

#: ``--env`` -> the transfer maze's id.
ENV_IDS = dict(TRANSFER_ENV_IDS)


def main(argv: list[str] | None = None) -> list[dict]:
    """Run the measurement and print a markdown table; optionally write the rows as JSON.

    :param argv: command line arguments (default: ``sys.argv[1:]``)
    :return: one dict per (options, availability) pair
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=sorted(ENV_IDS), default="point")
    parser.add_argument("--options", nargs="+", required=True, help="options specs (file, pretrained:<name>, scripted:<name>)")
    parser.add_argument("--availability", nargs="+", default=["none"], help="'none' or rules such as controller:0.05")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument(
        "--max-option-steps",
        type=int,
        default=DEFAULT_MAX_OPTION_STEPS,
        help=f"OptionEnv's cap per execution (default: {DEFAULT_MAX_OPTION_STEPS})",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--episode-steps", type=int, help="primitive steps per episode (default: the registered limit, 800 point / 1000 ant)"
    )
    parser.add_argument(
        "--stall-termination", metavar="WINDOW,DISTANCE", help="OptionEnv stall termination for every run, e.g. 50,0.05"
    )
    parser.add_argument(
        "--terminate-unavailable", action="store_true", help="an execution also ends where its option is unavailable"
    )
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)

    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.envs.exploration import random_controller_depth
    from sb3_mo2.envs.option_env import OptionEnv
    from sb3_mo2.options.stall import parse_stall_termination

    if args.episode_steps is not None and args.episode_steps < 1:
        parser.error(f"--episode-steps must be >= 1, got {args.episode_steps}")
    stall = parse_stall_termination(args.stall_termination) if args.stall_termination else None
    time_limit = {} if args.episode_steps is None else {"max_episode_steps": args.episode_steps}
    rows = []
    columns = ["depth mean", "depth max", "success", "short executions", "available", "flipped (median step)", "s"]
    print_table_header(["options", "availability", *columns])
    for spec in args.options:
        for rule in args.availability:
            if rule != "none" and spec.startswith("scripted:"):
                continue  # scripted options define their own availability
            start = time.time()
            env = OptionEnv(
                make_maze_env(ENV_IDS[args.env], **time_limit),
                spec,
                max_option_steps=args.max_option_steps,
                availability=None if rule == "none" else rule,
                stall_termination=stall,
                terminate_unavailable=args.terminate_unavailable and (rule != "none" or spec.startswith("scripted:")),
            )
            result = random_controller_depth(env, n_episodes=args.episodes, seed=args.seed)
            row = {"env": args.env, "options": spec, "availability": rule, "stall_termination": stall}
            row["terminate_unavailable"] = args.terminate_unavailable and (rule != "none" or spec.startswith("scripted:"))
            row["episode_steps"] = args.episode_steps  # None: the registered limit
            row.update(episodes=args.episodes, **result)
            row["wall_s"] = time.time() - start
            rows.append(row)
            flips = "-" if "flip_fraction" not in row else f"{row['flip_fraction']:.2f} ({row['flip_steps_median']:.0f})"
            numbers = [f"{row['depth_mean']:.2f}", f"{row['depth_max']:.0f}", f"{row['success_rate']:.2f}"]
            numbers += [f"{row['short_execution_fraction']:.2f}", f"{row['available_mean']:.2f}"]
            print_table_row([spec, rule, *numbers, flips, f"{row['wall_s']:.0f}"])
    if args.json:
        write_result_rows(args.json, "benchmarks/exploration_depth.py", argv, rows)
    return rows


if __name__ == "__main__":
    main()
