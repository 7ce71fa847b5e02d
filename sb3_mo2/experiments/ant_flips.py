"""Do ant options keep the ant upright? Each option run alone, without terminating, in the maze and on an open floor.

Under a random controller the learnt ant options flip the ant in most 1000-step episodes on AntMazeTransfer
(``exploration_flip_fraction``, docs/metrics.md), and a flipped ant almost never gets up. This script separates the two
suspects: switching between options (a gait interrupted by another) and the options themselves. Every option is run
alone for ``--steps`` primitive steps, its termination ignored, from the transfer spawn (reset seeds 0, 1, ...; the
options' action noise seeded per option and episode, the same in both places):

- ``maze``: in ``sb3_mo2/AntMazeTransfer-v0``, walls included;
- ``open floor``: the same MuJoCo ant on the walker's open floor (``sb3_mo2.ant.AntDirectionEnv``), placed at the
  spawn's xy (the options read xy), so nothing but the option's own gait can flip it.

It reports, per option, the episodes that flipped, the median step of the first flip, the median distance from the
spawn at the end (or at the flip), and how many flipped ants got upright again before the episode's end (the option
keeps acting after the flip: does the flipped state have to be absorbing?)::

    python benchmarks/ant_option_flips.py --options pretrained:antmaze_mo2 pretrained:antmaze_ho2 \\
        pretrained:antmaze_ho2-lim --episodes 5 --json benchmarks/results/ant_option_flips.json
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from sb3_mo2.common.registration import ANT_MAZE_TRANSFER_ID
from sb3_mo2.common.result_files import print_table_header, print_table_row, write_result_rows

ANT_TRANSFER_ID = ANT_MAZE_TRANSFER_ID


def run_alone(options: Any, option: int, where: str, episodes: int, steps: int) -> dict[str, Any]:
    """Run ``option`` alone (no termination) ``episodes`` times; count flips and measure the distance travelled.

    :param options: frozen options (the ``OptionEnv`` protocol, ant state layout: xy then the 27-dim proprioception)
    :param option: the option index
    :param where: ``"maze"`` or ``"open floor"``
    :param episodes: episodes (reset seeds 0 ... episodes - 1)
    :param steps: primitive steps per episode (the option keeps acting after a flip)
    """
    from sb3_mo2.ant.frames import is_flipped
    from sb3_mo2.ant.walker_env import AntDirectionEnv
    from sb3_mo2.common.registration import make_maze_env

    maze = make_maze_env(ANT_TRANSFER_ID, max_episode_steps=steps)
    floor = AntDirectionEnv() if where == "open floor" else None
    flip_steps, distances = [], []
    recoveries = steps_after_flip = 0
    try:
        for episode in range(episodes):
            obs, _ = maze.reset(seed=episode)
            spawn = np.asarray(obs["achieved_goal"], dtype=np.float64).copy()
            if floor is not None:  # the maze's reset state (noise included), moved to the open floor
                floor.reset(seed=episode)
                ant = maze.unwrapped.ant_env
                floor.ant.set_state(ant.data.qpos.copy(), ant.data.qvel.copy())
            seed = getattr(options, "seed", None)
            if callable(seed):  # the same action noise in the maze and on the floor: a paired comparison
                seed(1000 * option + episode)
            flipped_at, distance, recovered = None, None, False
            mean_action = bool(getattr(options, "execute_mean", False))  # as OptionEnv executes them
            for t in range(steps):
                if floor is None:
                    state = options.state(obs)
                    obs, _, terminated, truncated, _ = maze.step(options.act(state, option, deterministic=mean_action))
                    xy, proprio = np.asarray(obs["achieved_goal"]), np.asarray(obs["observation"])
                else:
                    # the maze observation's layout, so options.state builds the option state as in the maze
                    state = options.state({"observation": floor.proprio(), "achieved_goal": floor.xy()})
                    floor.ant.step(options.act(state, option, deterministic=mean_action))
                    xy, proprio, terminated, truncated = floor.xy(), floor.proprio(), False, False
                flipped = is_flipped(proprio)
                if flipped and flipped_at is None:
                    flipped_at = t + 1
                    distance = float(np.linalg.norm(np.asarray(xy, dtype=np.float64) - spawn))
                recovered = recovered or (flipped_at is not None and not flipped)
                if terminated or truncated:
                    break
            if flipped_at is None:
                distance = float(np.linalg.norm(np.asarray(xy, dtype=np.float64) - spawn))
            else:
                flip_steps.append(flipped_at)
                recoveries += int(recovered)
                steps_after_flip += t + 1 - flipped_at
            distances.append(distance)
    finally:
        maze.close()
    return {
        "option": option,
        "where": where,
        "episodes": episodes,
        "steps": steps,
        "flipped": len(flip_steps),
        "flip_step_median": float(np.median(flip_steps)) if flip_steps else None,
        "distance_median": float(np.median(distances)),
        "recovered": recoveries,
        "steps_after_flips": steps_after_flip,
    }


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Run the measurement, print a markdown table, optionally write the rows as JSON.

    :param argv: command line arguments (default: ``sys.argv[1:]``)
    :return: one row per (options, option, where)
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--options", nargs="+", required=True, help="ant options specs (file, pretrained:<name>)")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--steps", type=int, default=1000, help="primitive steps per episode")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.steps < 1:
        parser.error(f"--episodes and --steps must be >= 1, got {args.episodes} and {args.steps}")

    import torch

    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.envs.option_env import OptionEnv

    torch.set_num_threads(1)
    rows = []
    print_table_header(
        ["options", "option", "where", "flipped", "median flip step", "median distance (m)", "got up again", "s"]
    )
    for spec in args.options:
        probe = make_maze_env(ANT_TRANSFER_ID)
        options = OptionEnv(probe, spec).options  # loads and checks the options against the ant maze
        probe.close()
        for option in range(int(options.num_options)):
            for where in ("maze", "open floor"):
                start = time.time()
                row = {"options": spec, **run_alone(options, option, where, args.episodes, args.steps)}
                row["wall_s"] = time.time() - start
                rows.append(row)
                flip = "-" if row["flip_step_median"] is None else f"{row['flip_step_median']:.0f}"
                flipped, distance = f"{row['flipped']} of {args.episodes}", f"{row['distance_median']:.1f}"
                recovered = f"{row['recovered']} of {row['flipped']}"
                print_table_row([spec, option, where, flipped, flip, distance, recovered, f"{row['wall_s']:.0f}"])
    if args.json:
        write_result_rows(args.json, "benchmarks/ant_option_flips.py", argv, rows)
    return rows


if __name__ == "__main__":
    main()
