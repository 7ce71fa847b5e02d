"""``sb3-mo2 collect`` (a D4RL-style maze or four-rooms dataset) and ``sb3-mo2 record`` (a dataset from any policy in
any Gymnasium env)."""

from __future__ import annotations

import argparse
import sys

from sb3_mo2.cli.common import add_no_progress, add_overwrite, add_parser, check_picture_path
from sb3_mo2.common.arguments import finite_float, positive_int
from sb3_mo2.common.collectors import COLLECTORS

__all__ = ["add_collect", "add_record", "run_collect", "run_record"]


def add_collect(sub: argparse._SubParsersAction) -> None:
    p = add_parser(sub, "collect", "collect a D4RL-style maze or four-rooms dataset into Minari's format")
    p.add_argument("env", help=f"which collector: {', '.join(COLLECTORS)} (the ant maze's drives the ant walker)")
    p.add_argument("--steps", type=positive_int, default=1_000_000, help="environment steps to collect (D4RL Maze2D: 4000000)")
    p.add_argument("--seed", type=int, default=0, help="seeds the env, the goals and the action noise")
    p.add_argument(
        "--dataset-id",
        default=None,
        help=f"Minari dataset id (defaults: {', '.join(spec.dataset_id for spec in COLLECTORS.values())})",
    )
    p.add_argument(
        "--noise",
        type=finite_float,
        default=None,
        help="action noise: the std of Gaussian noise on the mazes' actions, the probability of a random action in the "
        "four rooms (default: "
        + ", ".join(f"{name} {spec.noise:g}" for name, spec in COLLECTORS.items())
        + "; the point maze's is D4RL's)",
    )
    p.add_argument(
        "--max-episode-steps",
        type=positive_int,
        default=1000,
        help="pointmaze: truncate a goal-to-goal trip after this many steps; antmaze: the episode length (D4RL: 1000)",
    )
    add_overwrite(p, "replace an existing local dataset with the same id (it is kept until the new one is written)")
    p.add_argument("--plot", default=None, help="also save a picture of the dataset over the maze to this PNG path")
    add_no_progress(p)


def run_collect(args: argparse.Namespace) -> int:
    if args.plot:  # before collecting: a bad picture path must not cost a collection
        check_picture_path(args.plot, "--plot")
    if args.env not in COLLECTORS:
        print(f"error: no collector for {args.env!r}; supported: {', '.join(sorted(COLLECTORS))}", file=sys.stderr)
        return 2
    from sb3_mo2.common.collectors import collect
    from sb3_mo2.data.collect import datasets_root

    kwargs = {
        "n_steps": args.steps,
        "seed": args.seed,
        "max_episode_steps": args.max_episode_steps,
        "progress_bar": not args.no_progress,
        "overwrite": args.overwrite,
    }
    if args.dataset_id is not None:
        kwargs["dataset_id"] = args.dataset_id
    if args.noise is not None:  # else each collector's own default
        kwargs["noise"] = args.noise
    dataset = collect(args.env, **kwargs)
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps under {datasets_root()}")
    if args.plot:
        from sb3_mo2.data.plotting import plot_dataset

        print(f"picture: {plot_dataset(dataset, args.plot)}")
    return 0


def add_record(sub: argparse._SubParsersAction) -> None:
    p = add_parser(
        sub,
        "record",
        "record a Minari dataset from a policy (an SB3 model file, or random actions) in any Gymnasium env",
        epilog="Then: sb3-mo2 train-options --dataset DATASET_ID (docs/your_own_data.md).",
    )
    p.add_argument("env", help="the Gymnasium env id, e.g. LunarLander-v3 or Hopper-v5")
    p.add_argument("--policy", default="random", help="'random' (default) or an SB3 / sb3-contrib model .zip")
    p.add_argument("--algo", default=None, help="the model's algorithm (ppo, sac, dqn, tqc, ...; default: the file name's)")
    p.add_argument("--steps", type=positive_int, required=True, help="steps to record (whole episodes)")
    p.add_argument("--dataset-id", required=True, help="the Minari id to write, namespace/name-v0")
    p.add_argument("--seed", type=int, default=0, help="seeds the first reset and the exploration noise")
    p.add_argument(
        "--noise",
        type=finite_float,
        default=0.0,
        help="exploration added to the policy's actions: Box: Gaussian, std = noise x half the bounds' width; "
        "Discrete: a random action with probability noise (default 0)",
    )
    p.add_argument("--deterministic", action="store_true", help="the model's deterministic actions (plus --noise)")
    add_overwrite(p, "replace an existing dataset of that id")
    add_no_progress(p)


def run_record(args: argparse.Namespace) -> int:
    from sb3_mo2.common.registration import make_env
    from sb3_mo2.data.collect import check_new_dataset_id, datasets_root
    from sb3_mo2.data.record import load_policy, record_dataset

    check_new_dataset_id(args.dataset_id, args.overwrite)  # before the env and the model are loaded
    env = make_env(args.env)
    try:
        policy = load_policy(args.policy, env, algo=args.algo)
        dataset = record_dataset(
            env,
            policy,
            args.dataset_id,
            args.steps,
            seed=args.seed,
            deterministic=args.deterministic,
            noise=args.noise,
            overwrite=args.overwrite,
            progress_bar=not args.no_progress,
        )
    finally:
        env.close()
    print(f"wrote {dataset.id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps under {datasets_root()}")
    print(f"next: sb3-mo2 train-options --dataset {dataset.id}")
    return 0
