"""Random-controller exploration depth of option sets on the transfer mazes, with and without an availability rule.

For each options set and availability rule, ``sb3_mo2.envs.exploration.random_controller_depth`` runs a uniformly random
controller over the available options from the transfer spawn and reports the deepest BFS cell distance reached
(R -> G is 19 cells on PointMazeTransfer, 11 on AntMazeTransfer), the success rate and the share of executions that
end within a step (the "no-op" executions an MPO controller collapses onto)::

    python benchmarks/exploration_depth.py --env point --episodes 50 \\
        --options scripted:corridor pretrained:pointmaze_mo2 pretrained:pointmaze_ho2 pretrained:pointmaze_ho2-lim \\
        --availability none controller --json benchmarks/results/exploration_depth_point.json

``--availability none`` uses the options' own ``available`` (the corridor options have one) or none at all;
``controller`` and ``continuation`` are :mod:`sb3_mo2.options.availability`'s rules (not applied to scripted options).
``--stall-termination 50,0.05`` adds OptionEnv's stall rule (:mod:`sb3_mo2.options.stall`) to every run.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

ENV_IDS = {"point": "sb3_mo2/PointMazeTransfer-v0", "ant": "sb3_mo2/AntMazeTransfer-v0"}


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
    parser.add_argument("--max-option-steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--stall-termination", metavar="WINDOW,DISTANCE", help="OptionEnv stall termination for every run, e.g. 50,0.05"
    )
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)

    import gymnasium as gym

    import sb3_mo2  # noqa: F401  (registers the transfer mazes)
    from sb3_mo2.envs.exploration import random_controller_depth
    from sb3_mo2.envs.option_env import OptionEnv
    from sb3_mo2.options.stall import parse_stall_termination

    stall = parse_stall_termination(args.stall_termination) if args.stall_termination else None
    rows = []
    print("| options | availability | depth mean | depth max | success | short executions | available | s |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in args.options:
        for rule in args.availability:
            if rule != "none" and spec.startswith("scripted:"):
                continue  # scripted options define their own availability
            start = time.time()
            env = OptionEnv(
                gym.make(ENV_IDS[args.env]),
                spec,
                max_option_steps=args.max_option_steps,
                availability=None if rule == "none" else rule,
                stall_termination=stall,
            )
            result = random_controller_depth(env, n_episodes=args.episodes, seed=args.seed)
            row = {"env": args.env, "options": spec, "availability": rule, "stall_termination": stall}
            row.update(episodes=args.episodes, **result)
            row["wall_s"] = time.time() - start
            rows.append(row)
            print(
                f"| {spec} | {rule} | {row['depth_mean']:.2f} | {row['depth_max']:.0f} | {row['success_rate']:.2f} | "
                f"{row['short_execution_fraction']:.2f} | {row['available_mean']:.2f} | {row['wall_s']:.0f} |",
                flush=True,
            )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        command = shlex.join(["python", "benchmarks/exploration_depth.py", *(sys.argv[1:] if argv is None else argv)])
        path.write_text(json.dumps({"command": command, "rows": rows}, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    main()
