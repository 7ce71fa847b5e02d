"""How much compute does behaviour cloning need to keep the AntMaze ant walking? A floor under every option method.

The learnt ant options flip the ant (``benchmarks/ant_option_flips.py``). Before blaming the option objective, this
script asks the same of plain behaviour cloning on the same data: a diagonal-Gaussian MLP policy (ELU torso, tanh mean
in the action bounds, the options' pi^L without options), trained with Adam on single (state, action) pairs of the
AntMaze dataset, ``--batch`` states per step (default 3,200 = the offline trainer's B 32 x T 100), evaluated after each
of ``--steps``. Two inputs:

- ``state + command``: the 29-dim option state plus the world-frame direction the collector's waypoint controller
  commanded the walker (replayed exactly from the data by :func:`sb3_mo2.ant.collect.replay_walker_commands`). This
  is the walker's own input, so it is what a perfect set of heading options could reach. Evaluated in the waypoint
  controller's loop on ``--goals`` random start / goal pairs of ``AntMaze_Large_Diverse_GR-v5`` (1000-step limit):
  success, flip rate (episodes ended by a flipped ant), median steps to the goal, beside the packaged walker itself
  on the same pairs (the expert, with the dataset's gait scale 0.5 and no noise).
- ``state``: the option state alone (what a single option sees). Run alone for ``--episode-steps`` steps from the
  AntMazeTransfer spawn, ``--episodes`` times: the fraction of episodes in which the ant flips, as for the options.

Both report the held-out log-likelihood per step (nats, 5% of the episodes held out) and the noise floor: the
log-likelihood of the held-out actions under the walker's own action plus the collector's Gaussian noise (what a
perfect imitation of the expert would score; the replay residual's std is printed first as a check).
Actions are the mean (deterministic) of the policy::

    python benchmarks/ant_bc_gait.py --steps 2000 8000 24000 --json benchmarks/results/ant_bc_gait.json
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_mo2.common.result_files import print_table_header, print_table_row, write_result_rows

ANTMAZE_ENV_ID = "AntMaze_Large_Diverse_GR-v5"
ANT_TRANSFER_ID = "sb3_mo2/AntMazeTransfer-v0"
GOAL_RADIUS = 0.45


class GaussianBC(nn.Module):
    """A diagonal-Gaussian policy: ELU MLP, tanh mean in [-1, 1], log-std squashed into [log 0.01, 0].

    :param in_dim: input dimension
    :param action_dim: action dimension
    :param hidden: hidden layer widths
    :param mean: input normalisation mean
    :param std: input normalisation std
    """

    def __init__(self, in_dim: int, action_dim: int, hidden: list[int], mean: torch.Tensor, std: torch.Tensor) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        last = in_dim
        for width in hidden:
            layers += [nn.Linear(last, width), nn.ELU()]
            last = width
        self.net = nn.Sequential(*layers, nn.Linear(last, 2 * action_dim))
        self.register_buffer("in_mean", mean)
        self.register_buffer("in_std", std)
        self.log_std_min = math.log(0.01)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net((x - self.in_mean) / self.in_std).chunk(2, dim=-1)
        return torch.tanh(mean), self.log_std_min * (1.0 - torch.sigmoid(log_std))

    def log_prob(self, x: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Per-step log-likelihood (summed over action dims), nats."""
        mean, log_std = self(x)
        z = (actions - mean) / log_std.exp()
        return (-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    def act(self, x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self(torch.as_tensor(x, dtype=torch.float32)[None])[0][0].numpy().astype(np.float64)


def load_data(dataset_id: str, walker: Any, noise: float, action_scale: float) -> dict[str, Any]:
    """States, replayed commands, actions and episode ids of a collector's dataset, plus the replay check."""
    import minari

    from sb3_mo2.ant.collect import replay_walker_commands
    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.data.states import state_from_obs

    dataset = minari.load_dataset(dataset_id)
    maze = MazeGraph.from_env_id(ANTMAZE_ENV_ID)
    states, commands, actions, episode_of, residuals = [], [], [], [], []
    for k, ep in enumerate(dataset.iterate_episodes()):
        obs = ep.observations
        command = replay_walker_commands(ep, maze)
        before = {"observation": obs["observation"][:-1], "achieved_goal": obs["achieved_goal"][:-1]}
        states.append(state_from_obs(before, "ant"))
        commands.append(command)
        actions.append(np.asarray(ep.actions, dtype=np.float32))
        episode_of.append(np.full(len(ep.actions), k))
        expert = walker.act(obs["observation"][:-1], command, deterministic=True, action_scale=action_scale)
        residuals.append(np.asarray(ep.actions) - np.clip(expert, -1.0, 1.0))
    residual = np.concatenate(residuals)
    # the expert's noise floor: log N(a; walker(s, c), noise^2), per step; clipped steps are rare at noise 0.1
    noise_std = max(noise, 1e-3)
    floor = (-0.5 * (residual / noise_std) ** 2 - math.log(noise_std) - 0.5 * math.log(2 * math.pi)).sum(-1)
    return {
        "states": np.concatenate(states).astype(np.float32),
        "commands": np.concatenate(commands).astype(np.float32),
        "actions": np.concatenate(actions),
        "episode": np.concatenate(episode_of),
        "residual_std": residual.std(axis=0),
        "floor_per_step": floor,
    }


def evaluate_with_command(policy: GaussianBC | None, walker: Any, goals: int, seed: int, action_scale: float) -> dict:
    """Success / flips of the waypoint-controller loop on random start / goal pairs; ``policy=None``: the walker."""
    from sb3_mo2.ant.controller import AntWaypointController
    from sb3_mo2.ant.frames import is_flipped
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.data.states import state_from_obs

    env = make_maze_env(
        ANTMAZE_ENV_ID,
        continuing_task=True,
        reset_target=False,
        max_episode_steps=1000,
        include_cfrc_ext_in_observation=False,
    )
    core = env.unwrapped
    maze = MazeGraph.from_env(env)
    controller = AntWaypointController(maze, walker=walker, action_scale=action_scale)
    rng = np.random.default_rng(seed)
    successes, flips, steps = 0, 0, []
    try:
        for g in range(goals):
            obs, _ = core.reset(seed=seed + g)
            here = maze.xy_to_cell(obs["achieved_goal"])
            cells = [c for c in maze.free_cells if c != here]
            goal = maze.cell_to_xy(cells[int(rng.integers(len(cells)))])
            core.goal = goal.copy()
            controller.set_goal(goal, obs["achieved_goal"])
            for t in range(1000):
                if policy is None:
                    action = controller.act(obs)
                else:
                    command = controller.direction(obs["achieved_goal"])
                    action = policy.act(np.concatenate([state_from_obs(obs, "ant"), command]))
                obs, *_ = core.step(action)
                if np.linalg.norm(np.asarray(obs["achieved_goal"]) - goal) <= GOAL_RADIUS:
                    successes += 1
                    steps.append(t + 1)
                    break
                if is_flipped(obs["observation"]):
                    flips += 1
                    break
    finally:
        env.close()
    median_steps = float(np.median(steps)) if steps else None
    return {"success": successes / goals, "flip_rate": flips / goals, "steps_to_goal": median_steps}


def evaluate_alone(policy: GaussianBC, episodes: int, episode_steps: int) -> dict:
    """Flip fraction of the state-only policy run alone from the AntMazeTransfer spawn."""
    from sb3_mo2.ant.frames import is_flipped
    from sb3_mo2.common.registration import make_maze_env
    from sb3_mo2.data.states import state_from_obs

    env = make_maze_env(ANT_TRANSFER_ID, max_episode_steps=episode_steps)
    flip_steps, distances = [], []
    try:
        for e in range(episodes):
            obs, _ = env.reset(seed=e)
            spawn = np.asarray(obs["achieved_goal"], dtype=np.float64).copy()
            for t in range(episode_steps):
                obs, _, terminated, truncated, _ = env.step(policy.act(state_from_obs(obs, "ant")))
                if is_flipped(obs["observation"]):
                    flip_steps.append(t + 1)
                    break
                if terminated or truncated:
                    break
            distances.append(float(np.linalg.norm(np.asarray(obs["achieved_goal"]) - spawn)))
    finally:
        env.close()
    return {
        "flip_fraction": len(flip_steps) / episodes,
        "flip_steps_median": float(np.median(flip_steps)) if flip_steps else None,
        "distance_median": float(np.median(distances)),
    }


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Train and evaluate both BC inputs, print a markdown table, optionally write the rows as JSON.

    :param argv: command line arguments (default: ``sys.argv[1:]``)
    :return: one row per (input, steps), after an ``expert`` row
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="sb3_mo2/antmaze-large-diverse-v0", help="a dataset of sb3-mo2's ant collector")
    parser.add_argument("--noise", type=float, default=0.1, help="the collector's action noise (for the noise floor)")
    parser.add_argument("--steps", type=int, nargs="+", default=[2000, 8000, 24000], help="evaluate after these steps")
    parser.add_argument("--batch", type=int, default=3200, help="states per gradient step")
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--inputs", nargs="+", default=["state+command", "state"], choices=["state+command", "state"])
    parser.add_argument("--goals", type=int, default=20, help="controller-loop episodes (state + command)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes run alone from the spawn (state)")
    parser.add_argument("--episode-steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    if sorted(args.steps) != args.steps or args.steps[0] < 1:
        parser.error("--steps must be increasing positive integers")

    from sb3_mo2.ant.controller import DEFAULT_ACTION_SCALE
    from sb3_mo2.ant.walker import AntWalker

    torch.set_num_threads(args.threads)
    walker = AntWalker.load()
    data = load_data(args.dataset, walker, args.noise, DEFAULT_ACTION_SCALE)
    print(f"replay check: residual std per action dim {np.round(data['residual_std'], 3).tolist()} (noise {args.noise})")
    n_episodes = int(data["episode"].max()) + 1
    held_out = np.random.default_rng(args.seed).permutation(n_episodes)[: max(1, round(0.05 * n_episodes))]
    val = np.isin(data["episode"], held_out)
    floor = float(data["floor_per_step"][val].mean())
    expert = evaluate_with_command(None, walker, args.goals, 100 + args.seed, DEFAULT_ACTION_SCALE)
    rows: list[dict[str, Any]] = [{"input": "expert (walker)", "steps": None, "val_log_lik": floor, **expert}]

    actions = torch.from_numpy(data["actions"])
    for inputs in args.inputs:
        x = data["states"] if inputs == "state" else np.concatenate([data["states"], data["commands"]], axis=1)
        x = torch.from_numpy(x)
        train_rows = torch.from_numpy(np.flatnonzero(~val))
        val_rows = torch.from_numpy(np.flatnonzero(val)[:20000])
        torch.manual_seed(args.seed)
        mean, std = x[train_rows].mean(0), x[train_rows].std(0) + 1e-6
        if inputs != "state":
            mean[-2:], std[-2:] = 0.0, 1.0  # unit directions: leave them as they are
        policy = GaussianBC(x.shape[1], actions.shape[1], args.hidden, mean, std)
        optimiser = torch.optim.Adam(policy.parameters(), lr=args.lr)
        generator = torch.Generator().manual_seed(args.seed)
        start, step = time.time(), 0
        for target in args.steps:
            while step < target:
                idx = train_rows[torch.randint(0, len(train_rows), (args.batch,), generator=generator)]
                loss = -policy.log_prob(x[idx], actions[idx]).mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                step += 1
            train_s = time.time() - start
            with torch.no_grad():
                val_log_lik = float(policy.log_prob(x[val_rows], actions[val_rows]).mean())
            if inputs == "state":
                result = evaluate_alone(policy, args.episodes, args.episode_steps)
            else:
                result = evaluate_with_command(policy, walker, args.goals, 100 + args.seed, DEFAULT_ACTION_SCALE)
            rows.append({"input": inputs, "steps": step, "train_s": train_s, "val_log_lik": val_log_lik, **result})
            print(rows[-1], flush=True)

    print(f"\nnoise floor (expert + noise {args.noise}): {floor:.2f} nats per step")
    print_table_header(
        ["input", "steps", "held-out log-lik (nats/step)", "success", "flip rate / fraction", "steps to goal", "train s"]
    )
    for r in rows:
        flips = r.get("flip_rate", r.get("flip_fraction"))
        success = "-" if "success" not in r else f"{r['success']:.2f}"
        to_goal = "-" if r.get("steps_to_goal") is None else f"{r['steps_to_goal']:.0f}"
        train = "-" if r["steps"] is None else f"{r['train_s']:.0f}"
        steps = r["steps"] or "-"
        print_table_row([r["input"], steps, f"{r['val_log_lik']:.2f}", success, f"{flips:.2f}", to_goal, train])
    if args.json:
        write_result_rows(args.json, "benchmarks/ant_bc_gait.py", argv, rows)
    return rows


if __name__ == "__main__":
    main()
