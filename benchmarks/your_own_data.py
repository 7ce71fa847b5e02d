"""A dataset no one in the project made, end to end (docs/your_own_data.md), measured.

In a fresh working directory: train a Stable-Baselines3 agent on a standard Gymnasium env (PPO for Discrete actions,
SAC for Box actions), record a Minari dataset from it with exploration noise (``sb3-mo2 record``), learn options with
nothing but the dataset id (``sb3-mo2 train-options --dataset ID``: the generic setting), evaluate them
(``sb3-mo2 evaluate-options``), then train MPO over them in ``OptionEnv(gym.make(ENV_ID), options)``. Nothing in the
library names the env. Printed and written side by side: the data agent's return, a uniformly random controller over
the options, and MPO's greedy return over the options, with the primitive steps each used and the wall time of each
stage (one thread)::

    python benchmarks/your_own_data.py --env LunarLander-v3 --agent-steps 200000 --record-steps 200000 \\
        --decisions 20000 --json benchmarks/results/your_own_data_lunarlander.json
    python benchmarks/your_own_data.py --env Hopper-v5 --agent-steps 50000 --record-steps 200000 \\
        --decisions 20000 --json benchmarks/results/your_own_data_hopper.json

LunarLander needs Box2D (``pip install "Box2D>=2.3.10"``), Hopper MuJoCo (a dependency of sb3-mo2).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _returns(env: Any, act: Any, episodes: int, seed: int) -> dict[str, float]:
    """Mean and std of the undiscounted episode return of ``act(obs) -> action`` over ``episodes`` episodes."""
    totals, steps = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, n, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            total += float(reward)
            n += int(info.get("option_duration", 1))
            done = terminated or truncated
        totals.append(total)
        steps.append(n)
    return {"return_mean": float(np.mean(totals)), "return_std": float(np.std(totals)), "steps_mean": float(np.mean(steps))}


def _cli(argv: list[str], cwd: Path) -> float:
    """Run ``sb3-mo2 ARGV`` in ``cwd`` (a fresh process, one thread); return its wall time."""
    start = time.time()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, "-m", "sb3_mo2.cli", *argv], cwd=cwd, check=True, env=env)
    return time.time() - start


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True, help="a Gymnasium env id with Box observations")
    parser.add_argument("--agent-steps", type=int, default=200_000, help="steps to train the data agent")
    parser.add_argument("--record-steps", type=int, default=200_000, help="steps of data to record")
    parser.add_argument("--noise", type=float, default=0.1, help="exploration noise of the recording")
    parser.add_argument("--decisions", type=int, default=20_000, help="MPO's option decisions")
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes of each row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workdir", default=None, help="the fresh directory (default: a new temporary one)")
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="keep the data agent and the dataset a previous run left in --workdir (the options and MPO are redone)",
    )
    parser.add_argument("--json", default=None, help="write the results here")
    args = parser.parse_args(argv)

    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO, SAC

    import sb3_mo2  # noqa: F401 (gymnasium-robotics' ids, as a user's import would)
    from sb3_mo2 import MPO, OptionEnv

    torch.set_num_threads(1)
    work = Path(args.workdir or tempfile.mkdtemp(prefix="your_own_data_"))
    work.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("MINARI_DATASETS_PATH", str(work / "datasets"))
    name = args.env.split("-")[0].lower()
    dataset_id = f"someone/{name}-agent-v0"
    rows: dict[str, Any] = {"env": args.env, "dataset_id": dataset_id, "workdir": "a fresh temporary directory"}
    timing: dict[str, float] = {}

    # 1. the data agent
    start = time.time()
    probe = gym.make(args.env)
    discrete = isinstance(probe.action_space, gym.spaces.Discrete)
    algo = PPO if discrete else SAC
    agent_path = work / f"{algo.__name__.lower()}_{name}.zip"
    if args.reuse and agent_path.is_file():
        agent = algo.load(agent_path)
    else:
        agent = algo("MlpPolicy", args.env, seed=args.seed, verbose=0)
        agent.learn(args.agent_steps, progress_bar=False)
        agent.save(agent_path)
        timing["agent_s"] = time.time() - start
    rows["agent"] = {"algo": algo.__name__, "steps": args.agent_steps}
    rows["agent"].update(_returns(probe, lambda o: agent.predict(o, deterministic=True)[0], args.episodes, 1000))

    # 2. the dataset, 3. the options, 4. their metrics: the command line in the fresh directory, ids only
    import minari

    if not (args.reuse and dataset_id in minari.list_local_datasets()):
        timing["record_s"] = _cli(
            ["record", args.env, "--policy", str(agent_path), "--steps", str(args.record_steps), "--noise", str(args.noise),
             "--dataset-id", dataset_id, "--seed", str(args.seed), "--no-progress"],
            work,
        )  # fmt: skip
    train = ["train-options", "--dataset", dataset_id, "--no-progress", "--no-eval", "--overwrite"]
    timing["train_options_s"] = _cli(train, work)
    timing["evaluate_options_s"] = _cli(["evaluate-options", "options_mo2.pt"], work)
    options_path = work / "options_mo2.pt"
    from sb3_mo2.offline.metrics import evaluate_options
    from sb3_mo2.offline.trainer import OfflineOptionTrainer

    trainer = OfflineOptionTrainer.resume(work / "options_mo2_trainer.pt", verbose=0)
    metrics = evaluate_options(trainer.options, trainer.transition_model, trainer.dataset, seed=0)
    rows["options"] = {"settings": trainer.config(), "metrics": {k: float(v) for k, v in metrics.items()}}

    # 5. a uniformly random controller over the options, then MPO over them, in the env itself
    env = OptionEnv(gym.make(args.env), str(options_path), gamma=args.gamma)
    rng = np.random.default_rng(args.seed)
    rows["random_controller"] = _returns(env, lambda o: int(rng.integers(env.action_space.n)), args.episodes, 2000)
    start = time.time()
    model = MPO("MlpPolicy", env, gamma=args.gamma, seed=args.seed, verbose=0)
    primitive = {"steps": 0}

    from stable_baselines3.common.callbacks import BaseCallback

    class _Count(BaseCallback):
        def _on_step(self) -> bool:
            primitive["steps"] += int(sum(i.get("option_duration", 1) for i in self.locals["infos"]))
            return True

    model.learn(args.decisions, callback=_Count(), progress_bar=False)
    timing["mpo_s"] = time.time() - start
    rows["mpo_over_options"] = {"decisions": args.decisions, "primitive_steps": primitive["steps"]}
    rows["mpo_over_options"].update(_returns(env, lambda o: int(model.predict(o, deterministic=True)[0]), args.episodes, 3000))
    rows["timing"] = timing
    rows["command"] = shlex.join(["python", "benchmarks/your_own_data.py", *(argv if argv is not None else sys.argv[1:])])
    rows["date"] = time.strftime("%Y-%m-%d")
    for key in ("agent", "random_controller", "mpo_over_options"):
        row = rows[key]
        print(f"{key:>18}: return {row['return_mean']:8.1f} +- {row['return_std']:6.1f} over {args.episodes} episodes")
    print(f"wall time (s): {', '.join(f'{k} {v:.0f}' for k, v in timing.items())}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    main()
