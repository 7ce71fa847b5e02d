"""The periodic evaluation of a transfer run: greedy and stochastic episodes, the policy's entropy, the training counts.

An episode's success follows the run's ``success`` setting (:func:`episode_success`): by default the env's own
``info["is_success"]`` or ``info["success"]`` at the episode's last step (the transfer mazes report ``success``: the
goal reached, which also ends the episode), and none at all for an env that reports neither (its ``curve.csv`` success
cells stay empty; returns are always recorded).
"""

from __future__ import annotations

import csv
import inspect
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

__all__ = [
    "CURVE_COLUMNS",
    "EVAL_SEED_OFFSET",
    "MAX_ENTROPY_STATES",
    "SUCCESS_KEYS",
    "TransferEvalCallback",
    "current_eta",
    "episode_success",
    "eval_seed",
    "monitor_outcome",
    "policy_entropy",
    "run_episodes",
]

#: The columns of ``curve.csv``.
CURVE_COLUMNS = (
    "decisions",
    "primitive_steps",
    "wall_s",
    "success_greedy",
    "success_stochastic",
    "return_greedy",
    "return_stochastic",
    "ep_steps_greedy",
    "ep_steps_stochastic",
    "train_episodes",
    "train_successes",
    "policy_entropy",
    "eta",
)
#: At most this many visited observations enter the policy entropy of an evaluation.
MAX_ENTROPY_STATES = 8192
#: Reset seeds of the evaluation episodes: EVAL_SEED_OFFSET + 1000 * seed + episode index.
EVAL_SEED_OFFSET = 1_000_000
#: The info keys an env reports its own success under, in the order they are looked for (SB3's, gymnasium-robotics').
SUCCESS_KEYS = ("is_success", "success")


def eval_seed(seed: int) -> int:
    """The first reset seed of a run's evaluation episodes (the same at every evaluation).

    :param seed: the run's seed
    """
    return EVAL_SEED_OFFSET + 1000 * int(seed)


def episode_success(info: Mapping[str, Any], terminated: bool, episode_return: float, rule: str = "auto") -> bool | None:
    """Whether a finished episode succeeded.

    :param info: the info of the episode's last step
    :param terminated: whether it terminated (rather than being truncated)
    :param episode_return: its undiscounted return
    :param rule: ``"auto"``: the env's ``info["is_success"]`` or ``info["success"]`` (None when it reports neither);
        ``"positive_return"``: terminated with a return > 0 (a sparse-reward goal task)
    :return: the success, or None where the rule gives none
    """
    if rule == "positive_return":
        return bool(terminated) and episode_return > 0
    for key in SUCCESS_KEYS:
        if key in info:
            return bool(info[key])
    return None


def monitor_outcome(info: dict[str, Any], terminated: bool, caller: str, rule: str = "auto") -> tuple[float, int, bool | None]:
    """(undiscounted return, primitive length, success) of a finished episode, from Monitor's ``info["episode"]``.

    :param info: the info of the episode's last step
    :param terminated: whether it terminated
    :param caller: named in the error when the env has no Monitor inside
    :param rule: the success rule (:func:`episode_success`)
    """
    episode = info.get("episode")
    if episode is None:
        raise RuntimeError(f"{caller}: the evaluation env needs a Monitor inside (no info['episode'])")
    episode_return = float(episode["r"])
    return episode_return, int(episode["l"]), episode_success(info, terminated, episode_return, rule)


def run_episodes(
    model: Any, env: Any, n_episodes: int, deterministic: bool, first_seed: int, success: str = "auto"
) -> dict[str, Any]:
    """Run ``n_episodes`` episodes with ``model.predict``; the env must have a ``Monitor`` inside.

    :param model: an SB3 model
    :param env: a gymnasium env (``OptionEnv`` over ``Monitor``, or ``Monitor``): undiscounted returns and primitive
        episode lengths are read from Monitor's ``info["episode"]``
    :param n_episodes: episodes to run
    :param deterministic: passed to ``model.predict``
    :param first_seed: episode i is reset with seed ``first_seed + i``
    :param success: the success rule (:func:`episode_success`)
    :return: ``success`` (the rate of successful episodes; None where the rule gives no success), ``mean_return``,
        ``mean_steps`` (primitive steps), ``observations`` (the observations the agent acted on) and ``action_masks``
        (the options available at each of them, from ``info["action_mask"]``, when the env reported one for every
        observation; else None)
    """
    successes, returns, lengths, observations, masks = [], [], [], [], []
    # SB3's recurrent convention where predict takes it (every SB3 model does): a model with an acting state
    # (HO2Online's executing option) gets it back and learns where an episode starts; MPO, SAC, TQC pass it through
    recurrent = "episode_start" in inspect.signature(model.predict).parameters
    for i in range(n_episodes):
        obs, info = env.reset(seed=first_seed + i)
        state, start = None, True
        while True:
            observations.append(obs)
            masks.append(info.get("action_mask"))
            if recurrent:
                action, state = model.predict(obs, state=state, episode_start=np.array([start]), deterministic=deterministic)
            else:
                action, _ = model.predict(obs, deterministic=deterministic)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                episode_return, length, succeeded = monitor_outcome(info, terminated, "run_episodes", success)
                returns.append(episode_return)
                lengths.append(length)
                successes.append(succeeded)
                break
    return {
        "success": None if any(s is None for s in successes) else float(np.mean([bool(s) for s in successes])),
        "mean_return": float(np.mean(returns)),
        "mean_steps": float(np.mean(lengths)),
        "observations": observations,
        "action_masks": None if any(m is None for m in masks) else masks,
    }


def _stack_observations(observations: list[Any]) -> Any:
    if isinstance(observations[0], dict):
        return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}
    return np.stack(observations)


def policy_entropy(model: Any, observations: list[Any], action_masks: list[np.ndarray] | None = None) -> float | None:
    """Mean policy entropy over observations: exact for MPO's categorical controller (``action_probabilities``, restricted
    to the available options and renormalised when ``action_masks`` are given, as the masked policy acts), a one-sample
    Monte Carlo estimate ``-log pi(a|s)`` of the squashed Gaussian for SAC/TQC.

    :param model: an MPO, SAC or TQC model
    :param observations: observations as the env returns them (at most ``MAX_ENTROPY_STATES`` are used, evenly spaced)
    :param action_masks: bool [num_options] per observation (True: available), or None for no mask
    :return: the mean entropy in nats, or None without observations or for another kind of model
    """
    import torch as th

    if not observations:
        return None
    if action_masks is not None and len(action_masks) != len(observations):
        raise ValueError(f"policy_entropy: {len(action_masks)} action masks for {len(observations)} observations")
    if len(observations) > MAX_ENTROPY_STATES:
        keep = np.linspace(0, len(observations) - 1, MAX_ENTROPY_STATES).round().astype(int)
        observations = [observations[i] for i in keep]
        action_masks = None if action_masks is None else [action_masks[i] for i in keep]
    obs_tensor, _ = model.policy.obs_to_tensor(_stack_observations(observations))
    with th.no_grad():
        if hasattr(model.policy, "action_probabilities"):
            probs = model.policy.action_probabilities(obs_tensor)
            if action_masks is not None:
                # From the logits (pi = softmax(actor logits)), so that tiny available probabilities do not underflow.
                mask = th.as_tensor(np.stack(action_masks), dtype=th.bool, device=probs.device).reshape(probs.shape)
                probs = th.softmax(model.policy.actor(obs_tensor).masked_fill(~mask, float("-inf")), dim=-1)
            return float(th.special.entr(probs).sum(-1).mean())
        actor = getattr(model, "actor", None)
        if actor is not None and hasattr(actor, "action_log_prob"):
            _, log_prob = actor.action_log_prob(obs_tensor)
            return float(-log_prob.mean())
    return None


def current_eta(model: Any) -> float | None:
    """MPO's temperature eta, or the entropy coefficient of SAC/TQC.

    :param model: an SB3 model
    :return: the value, or None if the model has neither
    """
    if hasattr(model, "temperature"):
        return float(model.temperature)
    log_ent_coef = getattr(model, "log_ent_coef", None)
    if log_ent_coef is not None:
        return float(log_ent_coef.detach().exp().item())
    ent_coef = getattr(model, "ent_coef_tensor", None)
    return None if ent_coef is None else float(ent_coef)


def _text(value: float | None, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


class TransferEvalCallback(BaseCallback):
    """Periodic greedy and stochastic evaluation, one ``curve.csv`` row each, and the training counts of a run.

    Counts from the training infos: primitive steps (``info["option_duration"]``, 1 for a flat env), finished episodes
    (Monitor's ``info["episode"]``) and successes among them (:func:`episode_success`; None for an env that reports
    none), episodes ended by a flipped ant (``info["flipped"]``, flip termination), the first step with a reward > 0,
    and the option executions shorter than 2 primitive steps.

    :param eval_env: the evaluation env (Monitor inside, the registered time limit)
    :param curve_path: where ``curve.csv`` goes (rewritten at training start, one flushed row per evaluation)
    :param eval_freq: evaluate every this many agent steps (``num_timesteps``)
    :param eval_episodes: episodes per mode (greedy and stochastic)
    :param eval_seed: first reset seed of the evaluation episodes (the same at every evaluation)
    :param label: run name for the progress lines
    :param verbose: 1 prints a progress line per evaluation
    :param success: the success rule (:func:`episode_success`)
    :param on_evaluation: called with each row once it is in ``curve.csv`` (e.g. to report it to a sweep)
    """

    def __init__(
        self,
        eval_env: Any,
        curve_path: Path,
        eval_freq: int,
        eval_episodes: int,
        eval_seed: int,
        label: str,
        verbose: int = 1,
        success: str = "auto",
        on_evaluation: Callable[[dict[str, Any]], Any] | None = None,
    ) -> None:
        super().__init__(verbose=verbose)
        if eval_freq < 1 or eval_episodes < 1:
            raise ValueError(f"eval_freq and eval_episodes must be >= 1, got {eval_freq} and {eval_episodes}")
        self.eval_env = eval_env
        self.curve_path = Path(curve_path)
        self.eval_freq = int(eval_freq)
        self.eval_episodes = int(eval_episodes)
        self.eval_seed = int(eval_seed)
        self.label = label
        self.success = success
        self.on_evaluation = on_evaluation
        self.primitive_steps = 0
        self.train_episodes = 0
        self.train_successes = 0
        self.train_success_reported = True  # False once a finished training episode had no success signal
        self.train_flips = 0
        self.option_executions = 0
        self.short_option_executions = 0
        self.first_rewarded_decision: int | None = None
        self.first_rewarded_primitive_step: int | None = None
        self.rows: list[dict[str, Any]] = []
        self.eval_wall_s = 0.0
        self._last_eval = 0
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = time.time()
        self._last_eval = self.num_timesteps
        self.curve_path.parent.mkdir(parents=True, exist_ok=True)
        with self.curve_path.open("w", newline="") as f:
            csv.writer(f).writerow(CURVE_COLUMNS)

    def _on_step(self) -> bool:
        infos: list[dict[str, Any]] = self.locals["infos"]
        rewards = np.asarray(self.locals["rewards"], dtype=float).reshape(-1)
        for info, reward in zip(infos, rewards):
            duration = info.get("option_duration")
            if duration is not None:
                self.option_executions += 1
                self.short_option_executions += int(duration) < 2
            self.primitive_steps += 1 if duration is None else int(duration)
            # The maze reward comes at the goal, which ends the episode and so the option: its last primitive step.
            if reward > 0 and self.first_rewarded_decision is None:
                self.first_rewarded_decision = int(self.num_timesteps)
                self.first_rewarded_primitive_step = int(self.primitive_steps)
            episode = info.get("episode")
            if episode is not None:
                self.train_episodes += 1
                # SB3's VecEnv marks a time-limit end; any other end of an episode is a termination
                terminated = not info.get("TimeLimit.truncated", False)
                succeeded = episode_success(info, terminated, float(episode["r"]), self.success)
                if succeeded is None:
                    self.train_success_reported = False
                self.train_successes += bool(succeeded)
                self.train_flips += bool(info.get("flipped", False))
        if self.num_timesteps - self._last_eval >= self.eval_freq:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["decisions"] != self.num_timesteps:
            self.evaluate()

    @property
    def train_success_count(self) -> int | None:
        """The successful training episodes (None when the env reported no success for some of them)."""
        return int(self.train_successes) if self.train_success_reported else None

    def evaluate(self) -> dict[str, Any]:
        """Evaluate greedy and stochastic, append a row to ``curve.csv``, print a progress line and pass the row on.

        :return: the row
        """
        self._last_eval = self.num_timesteps
        eval_start = time.time()
        episodes = self.eval_episodes
        greedy = run_episodes(self.model, self.eval_env, episodes, True, self.eval_seed, self.success)
        stochastic = run_episodes(self.model, self.eval_env, episodes, False, self.eval_seed + episodes, self.success)
        masks = None
        if greedy["action_masks"] is not None and stochastic["action_masks"] is not None:
            masks = greedy["action_masks"] + stochastic["action_masks"]
        entropy = policy_entropy(self.model, greedy["observations"] + stochastic["observations"], masks)
        self.eval_wall_s += time.time() - eval_start
        row = {
            "decisions": int(self.num_timesteps),
            "primitive_steps": int(self.primitive_steps),
            "wall_s": round(time.time() - self._start, 3),
            "success_greedy": greedy["success"],
            "success_stochastic": stochastic["success"],
            "return_greedy": greedy["mean_return"],
            "return_stochastic": stochastic["mean_return"],
            "ep_steps_greedy": greedy["mean_steps"],
            "ep_steps_stochastic": stochastic["mean_steps"],
            "train_episodes": self.train_episodes,
            "train_successes": self.train_success_count,
            "policy_entropy": entropy,
            "eta": current_eta(self.model),
        }
        self.rows.append(row)
        with self.curve_path.open("a", newline="") as f:
            csv.writer(f).writerow(["" if row[c] is None else row[c] for c in CURVE_COLUMNS])
        if self.verbose:
            successes = "no success signal" if row["train_successes"] is None else f"{row['train_successes']} successes"
            print(
                f"{self.label} | decisions {row['decisions']} | primitive {row['primitive_steps']} | success greedy "
                f"{_text(row['success_greedy'], '.2f')} stochastic {_text(row['success_stochastic'], '.2f')} | return "
                f"{row['return_greedy']:.2f}/{row['return_stochastic']:.2f} | ep steps {row['ep_steps_greedy']:.0f}/"
                f"{row['ep_steps_stochastic']:.0f} | train episodes {row['train_episodes']} ({successes}) | entropy "
                f"{_text(entropy, '.3f')} | eta {_text(row['eta'], '.3g')} | {row['wall_s']:.0f} s",
                flush=True,
            )
        if self.on_evaluation is not None:
            self.on_evaluation(dict(row))
        return row

    def summary(self) -> dict[str, Any]:
        """The training counts and the last evaluation, for ``summary.json``."""
        last = self.rows[-1] if self.rows else {}
        return {
            "decisions": int(self.num_timesteps),
            "primitive_steps": int(self.primitive_steps),
            "first_rewarded_decision": self.first_rewarded_decision,
            "first_rewarded_primitive_step": self.first_rewarded_primitive_step,
            "train_episodes": self.train_episodes,
            "train_successes": self.train_success_count,
            "train_flips": self.train_flips,
            "n_evaluations": len(self.rows),
            "final_success_greedy": last.get("success_greedy"),
            "final_success_stochastic": last.get("success_stochastic"),
            "final_return_greedy": last.get("return_greedy"),
            "final_return_stochastic": last.get("return_stochastic"),
            "final_policy_entropy": last.get("policy_entropy"),
            "final_eta": last.get("eta"),
            "option_executions": self.option_executions,
            "short_option_fraction": (
                self.short_option_executions / self.option_executions if self.option_executions else None
            ),
            "eval_wall_s": round(self.eval_wall_s, 3),
        }
