"""Measure the ant walker (speed along the commanded direction, falls) and the AntMaze waypoint controller (goal success).

    python benchmarks/eval_ant_walker.py                                   # newest packaged weights
    python benchmarks/eval_ant_walker.py --run-dir ant_walker_run --quick  # latest training checkpoint, fast
    python benchmarks/eval_ant_walker.py --weights sb3_mo2/ant/weights/walker_step200000.pt --noise-std 0.1
    python benchmarks/eval_ant_walker.py --action-scale 1.0,0.7,0.5   # the controller's gait scale, side by side

Writes the numbers as JSON to ``benchmarks/output/ant_walker_eval.json`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch

from sb3_mo2.ant.controller import DEFAULT_ACTION_SCALE
from sb3_mo2.ant.evaluate import as_dict, evaluate_controller, evaluate_walker, load_walker


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--weights", default=None, help="walker weights file (default: newest in sb3_mo2/ant/weights/)")
    src.add_argument("--run-dir", default=None, help="evaluate the latest checkpoint of this train_walker run")
    parser.add_argument("--quick", action="store_true", help="3 walker episodes of 300 steps, 10 maze goals")
    parser.add_argument("--walker-episodes", type=int, default=10)
    parser.add_argument("--goals", type=int, default=50, help="controller episodes (random start and goal)")
    parser.add_argument("--env-id", default="AntMaze_Large_Diverse_GR-v5")
    parser.add_argument("--max-steps", type=int, default=1000, help="controller step limit per goal")
    parser.add_argument("--switch-radius", type=float, default=1.5)
    parser.add_argument("--noise-std", type=float, default=0.0, help="controller Gaussian action noise")
    parser.add_argument(
        "--action-scale", type=str, default=str(DEFAULT_ACTION_SCALE), help="controller gait scale(s), comma list: 1.0,0.5"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/output/ant_walker_eval.json")
    parser.add_argument("--plot", default=None, help="also draw the controller's trajectories over the maze to this image")
    args = parser.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))

    walker = load_walker(args.weights, args.run_dir)
    walker_eps, walker_steps, goals = args.walker_episodes, 1000, args.goals
    if args.quick:
        walker_eps, walker_steps, goals = 3, 300, 10
    print(f"{walker} from {args.run_dir or args.weights or 'packaged weights'}")

    scales = [float(s) for s in args.action_scale.split(",")]
    walkers = {}
    for scale in scales:
        t0 = time.time()
        ws = evaluate_walker(
            walker, episodes=walker_eps, max_episode_steps=walker_steps, seed=args.seed, progress_bar=True, action_scale=scale
        )
        print(
            f"walker, action scale {scale} ({ws.episodes} episodes, {ws.steps} steps, {time.time() - t0:.0f} s): "
            f"velocity along command {ws.mean_velocity_along_direction:.2f} m/s "
            f"(steady {ws.steady_velocity_along_direction:.2f}), lateral {ws.mean_lateral_speed:.2f} m/s, "
            f"flip rate {ws.flip_rate:.2f}, training-task fall check fired in {ws.training_termination_rate:.2f} of "
            f"episodes, mean episode length {ws.mean_episode_length:.0f}"
        )
        walkers[str(scale)] = as_dict(ws)
    trajectories: list = []
    controllers = {}
    for scale in scales:
        t1 = time.time()
        trajectories = []
        cs = evaluate_controller(
            walker,
            env_id=args.env_id,
            episodes=goals,
            max_episode_steps=args.max_steps,
            switch_radius=args.switch_radius,
            noise_std=args.noise_std,
            seed=args.seed,
            progress_bar=True,
            trajectories=trajectories,
            action_scale=scale,
        )
        print(
            f"controller on {args.env_id} ({cs.episodes} goals, limit {args.max_steps} steps, noise {args.noise_std}, "
            f"action scale {scale}, {time.time() - t1:.0f} s): success {cs.success_rate:.2f}, flip rate {cs.flip_rate:.2f}, "
            f"steps to success {cs.mean_steps_to_success:.0f}, mean path {cs.mean_path_cells:.1f} cells"
        )
        print("success by shortest-path length (cells):", cs.success_rate_by_path_cells)
        controllers[str(scale)] = {
            "env_id": args.env_id,
            "max_steps": args.max_steps,
            "noise_std": args.noise_std,
            "switch_radius": args.switch_radius,
            "action_scale": scale,
            **as_dict(cs),
        }
    result = {
        "walker_num_timesteps": walker.num_timesteps,
        "walker_final": walker.final,
        "source": args.run_dir or args.weights or "packaged",
        "walker": walkers,
        "controller": controllers,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    if args.plot:
        from sb3_mo2.data.maze import MazeGraph
        from sb3_mo2.data.plotting import plot_trajectories

        plot_trajectories(
            MazeGraph.from_env_id(args.env_id), trajectories, args.plot, title=f"ant waypoint controller on {args.env_id}"
        )
        print(f"wrote {args.plot}")
    return result


if __name__ == "__main__":
    main()
