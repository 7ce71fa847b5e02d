"""The parts of ``sb3-mo2 quickstart`` that show whether the pipeline did its job.

- :func:`quickstart_dataset_id`: the quickstart's dataset id, keyed by its size and seed, so that
  ``--steps`` / ``--seed`` never silently reuse a dataset collected with other parameters;
- :func:`held_out_trips`: whole held-out dataset trips segmented by the learnt options (the most likely option of
  every step under the options' own model, and its switch points), for
  :func:`sb3_mo2.data.plotting.plot_option_switches`;
- :func:`train_corridor_controller`: a short transfer run, an MPO controller over the scripted corridor options on
  ``sb3_mo2/PointMazeTransfer-v0``, scored by its greedy success rate at the task's 800-step limit;
- :func:`quickstart_verdict` and :func:`expectation_line`: one line on whether the run worked, and one on what to
  expect at the quickstart's compute.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "TransferResult",
    "dataset_parameters",
    "expectation_line",
    "held_out_trips",
    "most_likely_options",
    "quickstart_dataset_id",
    "quickstart_verdict",
    "segment_steps",
    "train_corridor_controller",
]

#: Options that run at least this many steps on average on the segmented held-out trips count as temporally extended
#: (without trips: a switch rate below ``EXTENDED_SWITCH_RATE``). Untrained options switch every 2 steps.
MIN_SEGMENT_STEPS = 5
EXTENDED_SWITCH_RATE = 0.2
#: The held-out BC must rise by at least this much (nats per step) over the untrained options' to count as learnt.
MIN_BC_GAIN = 0.2
#: The transfer controller counts as solving the maze from this greedy success rate on.
MIN_TRANSFER_SUCCESS = 0.8
#: The transfer stage: MPO's defaults (its trust region 0.1 / 0.01, learning rate 1e-4, batch 256) with gamma 0.999 per
#: primitive step, a 5000-step training time limit and 1000 uniformly random decisions first (zoo_configs/mpo.yml
#: waits 5000). Measured: greedy success 10 of 10 after 3000 decisions for seeds 0-4, 0 of 10 after 2000 for 3 of 4
#: seeds (benchmarks/RESULTS.md, "The quickstart"); the quickstart trains 4000.
TRANSFER_GAMMA = 0.999
TRANSFER_TRAINING_TIME_LIMIT = 5000
TRANSFER_LEARNING_STARTS = 1000


def _steps_label(steps: int) -> str:
    return f"{steps // 1000}k" if steps % 1000 == 0 else str(steps)


def quickstart_dataset_id(steps: int, seed: int) -> str:
    """The quickstart's default dataset id, keyed by the collection's parameters (e.g. ``...-100k-seed0-v0``).

    :param steps: dataset size in environment steps
    :param seed: the collection seed
    """
    seed_label = f"seed{seed}" if seed >= 0 else f"seedm{-seed}"
    return f"sb3_mo2/pointmaze-large-quickstart-{_steps_label(steps)}-{seed_label}-v0"


def dataset_parameters(dataset: Any) -> dict[str, Any]:
    """The size, seed and noise of a dataset written by ``collect_pointmaze_dataset`` (read back from its description).

    :param dataset: a ``minari.MinariDataset``
    :return: ``steps`` (always), ``seed`` and ``noise`` (``None`` when the description does not say)
    """
    try:
        description = str(dataset.storage.metadata.get("description") or "")
    except AttributeError:  # not a Minari dataset with metadata
        description = ""
    seed = re.search(r"steps, seed (-?\d+)", description)
    noise = re.search(r"action noise ([0-9.eE+-]+),", description)
    return {
        "steps": int(dataset.total_steps),
        "seed": int(seed.group(1)) if seed else None,
        "noise": float(noise.group(1)) if noise else None,
    }


def most_likely_options(log_pi_low: np.ndarray, controller_logits: np.ndarray, termination_logits: np.ndarray) -> np.ndarray:
    """The most likely option sequence of one trip under the options' own model (Viterbi decoding).

    The model is HO2's: o_0 ~ pi^C(s_0); at s_t the running option o_{t-1} terminates with beta(s_t, o_{t-1}) and
    pi^C(s_t) picks the next (possibly the same) option; a_t ~ pi^L(s_t, o_t).

    :param log_pi_low: ``[T, M]`` log pi^L(a_t | s_t, o)
    :param controller_logits: ``[T, M]`` logits of pi^C(o | s_t)
    :param termination_logits: ``[T, M]`` logits of beta(s_t, o)
    :return: ``[T]`` the option of every step
    """
    log_pi_low = np.asarray(log_pi_low, dtype=np.float64)
    logits = np.asarray(controller_logits, dtype=np.float64)
    log_pi_c = logits - np.logaddexp.reduce(logits, axis=-1, keepdims=True)
    term = np.asarray(termination_logits, dtype=np.float64)
    log_beta, log_continue = -np.logaddexp(0.0, -term), -np.logaddexp(0.0, term)
    steps, num_options = log_pi_low.shape
    diagonal = np.arange(num_options)
    back = np.zeros((steps, num_options), dtype=np.int64)
    score = log_pi_c[0] + log_pi_low[0]
    for t in range(1, steps):
        move = log_beta[t][:, None] + log_pi_c[t][None, :]  # [from, to]: terminate, then pi^C picks `to`
        move[diagonal, diagonal] = np.logaddexp(log_continue[t], log_beta[t] + log_pi_c[t])  # continue, or re-pick
        total = score[:, None] + move
        back[t] = total.argmax(axis=0)
        score = total.max(axis=0) + log_pi_low[t]
    path = np.empty(steps, dtype=np.int64)
    path[-1] = int(score.argmax())
    for t in range(steps - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


def held_out_trips(options: Any, dataset: Any, n_trips: int = 4) -> list[dict[str, Any]]:
    """Whole held-out trips (episodes the trainer never trained on), segmented by the learnt options.

    Each step gets its option on the most likely option sequence of the trip (:func:`most_likely_options`); a switch
    point is a step where that option changes. The trips that reached their goal are preferred, longest first.

    :param options: an :class:`~sb3_mo2.options.policy.OptionPolicy`
    :param dataset: the trainer's :class:`~sb3_mo2.data.sequences.SequenceDataset`
    :param n_trips: how many trips
    :return: dicts with ``xy``, ``options``, ``switches``, ``goal``, ``switch_prob`` (the posterior's switch
        probability per step) and ``label``, as :func:`~sb3_mo2.data.plotting.plot_option_switches` takes them
    """
    import torch

    episodes = [int(e) for e in np.asarray(dataset.val_episodes)] or [int(e) for e in np.asarray(dataset.train_episodes)]
    minari_dataset = dataset.minari_dataset
    ids = [int(dataset.episode_ids[e]) for e in episodes]
    finished, goals = {}, {}
    for index, episode in zip(episodes, minari_dataset.iterate_episodes(ids)):
        finished[index] = bool(np.asarray(episode.terminations)[-1])
        observations = episode.observations
        goals[index] = np.asarray(observations["desired_goal"][0]) if isinstance(observations, dict) else None
    lengths = {e: len(dataset.episode(e)[1]) for e in episodes}
    chosen = sorted(episodes, key=lambda e: (not finished[e], -lengths[e]))[:n_trips]
    device = next(options.parameters()).device
    was_training = options.training
    options.eval()
    trips = []
    try:
        with torch.no_grad():
            for index in chosen:
                states, actions = dataset.episode(index)
                posterior, outputs = options.posterior(
                    torch.as_tensor(states, dtype=torch.float32, device=device)[None],
                    torch.as_tensor(actions, dtype=torch.float32, device=device)[None],
                )
                labels = most_likely_options(
                    outputs.log_pi_low[0].cpu().numpy(),
                    outputs.controller_logits[0].cpu().numpy(),
                    outputs.termination_logits[0].cpu().numpy(),
                )
                switches = np.flatnonzero(np.diff(labels)) + 1
                trips.append(
                    {
                        "xy": np.asarray(states[:, :2]),
                        "options": labels,
                        "switches": switches,
                        "goal": goals[index],
                        "switch_prob": posterior.init_prob[0].cpu().numpy(),
                        "label": f"held-out trip: {len(labels)} steps, {len(switches)} option switches",
                    }
                )
    finally:
        options.train(was_training)
    return trips


@dataclass
class TransferResult:
    """The transfer stage's outcome.

    :param decisions: option decisions trained
    :param primitive_steps: primitive env steps those decisions took
    :param successes: greedy evaluation episodes that reached the goal within the task's step limit
    :param episodes: greedy evaluation episodes
    :param route_steps: primitive steps of each evaluation episode (the limit when it failed)
    :param reached: whether each evaluation episode reached the goal
    :param segments: ``(option, xy)`` per option execution of the first evaluation episode
    :param seconds: wall time of training and evaluation
    :param model: the trained controller
    :param maze: the transfer maze's graph (for pictures)
    :param goal: the goal's xy
    """

    decisions: int
    primitive_steps: int
    successes: int
    episodes: int
    route_steps: list[int] = field(default_factory=list)
    reached: list[bool] = field(default_factory=list)
    segments: list[tuple[int, np.ndarray]] = field(default_factory=list)
    seconds: float = 0.0
    model: Any = None
    maze: Any = None
    goal: np.ndarray | None = None

    @property
    def success_rate(self) -> float:
        """Share of the greedy evaluation episodes that reached the goal."""
        return self.successes / self.episodes if self.episodes else float("nan")


def train_corridor_controller(decisions: int, seed: int = 0, n_episodes: int = 10) -> TransferResult:
    """Train an MPO controller over the scripted corridor options on the transfer maze and evaluate it greedily.

    Training uses a 5000-step time limit and ``learning_starts = min(1000, decisions // 4)`` uniformly random
    decisions; the evaluation episodes run at the task's own 800-step limit.

    :param decisions: option decisions to train (>= 1)
    :param seed: seeds MPO and the evaluation resets
    :param n_episodes: greedy evaluation episodes (>= 1)
    """
    import gymnasium as gym

    from sb3_mo2.common.registration import POINT_MAZE_TRANSFER_ID
    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.envs.option_env import OptionEnv
    from sb3_mo2.mpo import MPO

    if decisions < 1 or n_episodes < 1:
        raise ValueError(f"decisions and n_episodes must be >= 1, got {decisions} and {n_episodes}")
    start = time.time()
    train_env = OptionEnv(
        gym.make(POINT_MAZE_TRANSFER_ID, max_episode_steps=TRANSFER_TRAINING_TIME_LIMIT),
        "scripted:corridor",
        gamma=TRANSFER_GAMMA,
    )
    model = MPO(
        "MlpPolicy",
        train_env,
        gamma=TRANSFER_GAMMA,
        learning_starts=min(TRANSFER_LEARNING_STARTS, decisions // 4),
        buffer_size=max(decisions, 1000),
        seed=seed,
        verbose=0,
    )
    model.learn(decisions)
    eval_env = OptionEnv(gym.make(POINT_MAZE_TRANSFER_ID), "scripted:corridor", gamma=TRANSFER_GAMMA, record_transitions=True)
    route_steps, reached_goal, first_segments, goal = [], [], [], None
    try:
        maze = MazeGraph.from_env(eval_env)
        for episode in range(n_episodes):
            obs, _ = eval_env.reset(seed=10_000 + 100 * seed + episode)
            if goal is None:
                goal = np.asarray(eval_env.unwrapped.goal, dtype=float).copy()
            segments, steps, done, reached = [], 0, False, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = eval_env.step(action)
                steps += int(info["option_duration"])
                segments.append((int(action), np.asarray(info["primitive_transitions"]["states"])[:, :2]))
                reached = bool(terminated and float(reward) > 0)
                done = terminated or truncated
            reached_goal.append(reached)
            route_steps.append(steps)
            if episode == 0:
                first_segments = segments
    finally:
        eval_env.close()
        train_env.close()
    return TransferResult(
        decisions=int(decisions),
        primitive_steps=int(model.primitive_steps),
        successes=int(sum(reached_goal)),
        episodes=int(n_episodes),
        route_steps=route_steps,
        reached=reached_goal,
        segments=first_segments,
        seconds=time.time() - start,
        model=model,
        maze=maze,
        goal=goal,
    )


def segment_steps(trips: list[dict[str, Any]]) -> float:
    """Mean steps an option runs on the segmented trips of :func:`held_out_trips` (steps / segments).

    :param trips: the trips
    """
    steps = sum(len(t["options"]) for t in trips)
    segments = sum(len(t["switches"]) + 1 for t in trips)
    return steps / segments if segments else float("nan")


def quickstart_verdict(
    untrained: dict[str, float],
    trained: dict[str, float],
    trips: list[dict[str, Any]] | None = None,
    transfer: TransferResult | None = None,
) -> tuple[bool, str]:
    """Whether the quickstart did its job, as one line: options learnt from the data (held-out BC at least 0.2 above
    the untrained options'), temporally extended (an option runs 5 steps or more on the segmented held-out trips, or
    without trips a switch rate below 0.2) and, when the transfer stage ran, a controller over options that solves
    the transfer maze (greedy success >= 0.8).

    :param untrained: held-out metrics of the options before training (``bc``)
    :param trained: held-out metrics after training (``bc``, ``switch_rate``)
    :param trips: the segmented held-out trips of :func:`held_out_trips`
    :param transfer: the transfer stage's result (``None``: skipped)
    :return: ``(passed, line)``
    """
    bc_before, bc_after = float(untrained["bc"]), float(trained["bc"])
    bc_text = f"held-out BC {bc_before:.2f} untrained -> {bc_after:.2f}"
    checks = [
        (
            bc_after - bc_before >= MIN_BC_GAIN,
            f"the options imitate the data ({bc_text})",
            f"the options barely imitate the data ({bc_text}: train longer, --train-steps)",
        )
    ]
    if trips:
        steps = segment_steps(trips)
        checks.append(
            (
                steps >= MIN_SEGMENT_STEPS,
                f"each runs {steps:.0f} steps on average on held-out trips (option_switches.png)",
                f"they switch every {steps:.1f} steps on held-out trips (expected {MIN_SEGMENT_STEPS} or more: "
                "train longer, --train-steps)",
            )
        )
    else:
        rate = float(trained["switch_rate"])
        checks.append(
            (
                rate < EXTENDED_SWITCH_RATE,
                f"they are temporally extended (switch rate {rate:.3f})",
                f"they switch nearly every step (switch rate {rate:.3f}, expected below {EXTENDED_SWITCH_RATE}: "
                "train longer, --train-steps)",
            )
        )
    if transfer is not None:
        score = f"{transfer.successes} of {transfer.episodes} greedy episodes reach the goal within 800 steps"
        checks.append(
            (
                transfer.success_rate >= MIN_TRANSFER_SUCCESS,
                f"MPO over the corridor options solves the transfer maze ({score}; transfer.png)",
                f"MPO over the corridor options has not solved the transfer maze yet ({score}: "
                "give it more --transfer-decisions)",
            )
        )
    passed = all(ok for ok, _, _ in checks)
    if passed:
        return True, "verdict: it worked: " + "; ".join(good for _, good, _ in checks) + "."
    failed = "; ".join(bad for ok, _, bad in checks if not ok)
    held = "; ".join(good for ok, good, _ in checks if ok)
    return False, "verdict: not there yet: " + failed + (f". What worked: {held}." if held else ".")


def expectation_line(train_steps: int, batch_size: int) -> str:
    """One line on what the quickstart's compute can show and what it cannot.

    :param train_steps: gradient steps trained
    :param batch_size: snippets per gradient step
    """
    share = train_steps * batch_size / (1_000_000 * 256)
    return (
        f"what to expect at this compute ({train_steps} gradient steps x {batch_size} snippets, {100 * share:.2g}% of "
        "the paper's 1e6 x 256): options that each run 10-30 steps and imitate the data, but whose switches are not "
        "yet at the junctions (junction_lift 0.7-1.0; above 1 would be bottleneck options); MPO over learnt options "
        "needs ~60k decisions (an hour or more on one core), over the corridor options 3k."
    )
