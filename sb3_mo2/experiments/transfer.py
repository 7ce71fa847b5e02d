"""The online transfer experiment (paper Figure 4): a new categorical MPO controller over frozen options, and flat baselines.

The commands run as ``sb3-mo2 transfer run|flat|routes|summarise|plot`` (and, unchanged, as
``python benchmarks/transfer_experiment.py ...``, a thin script over this module); the examples below use the script.

One run per call, each in its own directory, so runs can go in parallel; a finished run (its ``summary.json`` exists) is
skipped. ``run`` trains ``sb3_mo2.MPO`` on ``sb3_mo2.OptionEnv`` (``Monitor`` inside) over frozen options on a transfer
maze, with the hyperparameters of the maze's entry in ``zoo_configs/mpo.yml`` and the command line's overrides; ``flat``
trains SAC or TQC (sb3-contrib) on the raw goal-conditioned maze. Both evaluate every ``--eval-freq`` agent steps (option
decisions for ``run``, env steps for ``flat``) on a separate env with the registered time limit (800 steps point,
1000 ant): ``--eval-episodes`` greedy episodes (``deterministic=True``) and as many stochastic ones, with the same reset
seeds at every evaluation. An episode is a success when it terminates (at the goal) with a return > 0. ``summarise``
prints a markdown table over seeds and draws success rate vs primitive env steps; ``plot`` draws only the figure, one
curve per run group (or per ``--group``), its seeds as a band. ``--flip-termination`` (ant only)
ends training episodes when the ant flips over (``sb3_mo2.ant.FlipTermination``: a flipped ant almost never gets up, so
the rest of the episode is worth about 0); the evaluation env is the task's, unchanged.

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
online, acting call-and-return) on the maze's option state (``sb3_mo2.ho2_online.OptionStateObservation``), with the
same evaluation; ``docs/ho2_online.md`` has the settings that were run.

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
import csv
import inspect
import json
import math
import os
import re
import shlex
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_mo2.common.configs import CONFIG_DIR
from sb3_mo2.common.defaults import DEFAULT_GAMMA
from sb3_mo2.common.hyperparams import load_zoo_entry, parse_value, resolve_hyperparams
from sb3_mo2.common.registration import TRANSFER_ENV_IDS

__all__ = [
    "CURVE_COLUMNS",
    "DEFAULT_ZOO_CONFIG",
    "ENV_IDS",
    "TransferEvalCallback",
    "aggregate",
    "build_parser",
    "current_eta",
    "default_group_name",
    "load_runs",
    "load_zoo_hyperparams",
    "main",
    "markdown_table",
    "options_provenance",
    "parse_hyperparams",
    "plot_success",
    "policy_entropy",
    "read_curve",
    "route_statistics",
    "run_episodes",
]

#: The rl-zoo3 hyperparameters of MPO (``zoo_configs/mpo.yml``); the transfer entries are keyed by the env ids below.
DEFAULT_ZOO_CONFIG = CONFIG_DIR / "mpo.yml"
#: ``--env`` -> the transfer maze's id.
ENV_IDS = dict(TRANSFER_ENV_IDS)
#: How the command lines recorded in ``summary.json`` start (``main(prog=...)`` replaces it).
SCRIPT_COMMAND = ("python", "benchmarks/transfer_experiment.py")
#: Hyperparameters with a command line flag of their own (``--hyperparams`` may not set them).
FLAG_KEYS = {
    "gamma": "--gamma",
    "learning_starts": "--learning-starts",
    "value_learning": "--value-learning",
    "seed": "--seed",
    "device": "--device",
}
#: Keyword arguments the harness itself passes (``--hyperparams`` may not set them either).
FIXED_KEYS = ("policy", "env", "verbose")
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


# ---------------------------------------------------------------------------------------------------- configuration


def parse_hyperparams(pairs: Sequence[str]) -> dict[str, Any]:
    """``["epsilon=0.5", "batch_size=16"]`` -> ``{"epsilon": 0.5, "batch_size": 16}``.

    :param pairs: ``key=value`` strings
    :return: the hyperparameters
    :raises ValueError: for an item without ``=``, a key with its own flag (``FLAG_KEYS``) or one in ``FIXED_KEYS``
    """
    parsed: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--hyperparams expects key=value items, got {pair!r}")
        if key in FLAG_KEYS:
            raise ValueError(f"--hyperparams {key}=...: use the {FLAG_KEYS[key]} flag instead")
        if key in FIXED_KEYS:
            raise ValueError(f"--hyperparams {key}=...: {key} is set by the harness")
        parsed[key] = parse_value(value)
    return parsed


def load_zoo_hyperparams(env_id: str, path: str | os.PathLike[str] = DEFAULT_ZOO_CONFIG) -> tuple[dict[str, Any], dict]:
    """The MPO keyword arguments of a zoo entry and the keyword arguments of its ``OptionEnv`` wrapper.

    :param env_id: the entry (``sb3_mo2/PointMazeTransfer-v0`` or ``sb3_mo2/AntMazeTransfer-v0``)
    :param path: the zoo yaml file
    :return: (hyperparameters without ``ZOO_ONLY_KEYS``, still in their yaml form; OptionEnv kwargs, may be empty)
    :raises KeyError: if the file has no entry for ``env_id``
    """
    entry = load_zoo_entry(env_id, path)
    return dict(entry.hyperparams), dict(entry.option_env)


def sanitize(text: str) -> str:
    """A file-name-safe form of ``text``: runs of characters other than letters, digits, ``_``, ``.``, ``-`` become ``-``.

    :param text: any string
    :return: the sanitised string
    """
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "x"


def options_label(spec: str) -> str:
    """The options part of a default run name: ``pretrained:pointmaze_mo2`` -> ``pretrained-pointmaze_mo2``,
    ``scripted:corridor`` -> ``scripted-corridor``, ``runs/mo2/options.pt`` -> ``runs-mo2-options``.

    :param spec: the ``--options`` argument
    :return: a file-name-safe label
    """
    if spec.endswith(".pt"):
        spec = spec[: -len(".pt")]
    return sanitize(spec)


def _jsonable(obj: Any) -> Any:
    """``json.dumps`` default: classes by qualified name, numpy scalars as numbers, anything else by repr."""
    if isinstance(obj, type):
        return f"{obj.__module__}.{obj.__qualname__}"
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def _command_line(argv: Sequence[str], prog: Sequence[str] = SCRIPT_COMMAND) -> str:
    """The command as typed (relative paths in it are relative to ``summary["cwd"]``).

    :param argv: the arguments after the program
    :param prog: the program, e.g. ``("sb3-mo2", "transfer")``
    """
    return shlex.join([*prog, *argv])


def _config_label(path: str | os.PathLike[str]) -> str:
    """A zoo config path as ``summary.json`` records it: ``zoo_configs/<name>`` for the project's own, else as given."""
    path = Path(path)
    if path.resolve().parent == DEFAULT_ZOO_CONFIG.resolve().parent:
        return f"zoo_configs/{path.name}"
    return os.fspath(path)


# ---------------------------------------------------------------------------------------------------- evaluation


def _monitor_outcome(info: dict[str, Any], terminated: bool, caller: str) -> tuple[float, int, bool]:
    """(undiscounted return, primitive length, success) of a finished episode, from Monitor's ``info["episode"]``.

    An episode is a success when it terminated (at the goal) with a return > 0.
    """
    episode = info.get("episode")
    if episode is None:
        raise RuntimeError(f"{caller}: the evaluation env needs a Monitor inside (no info['episode'])")
    episode_return = float(episode["r"])
    return episode_return, int(episode["l"]), bool(terminated) and episode_return > 0


def run_episodes(model: Any, env: Any, n_episodes: int, deterministic: bool, first_seed: int) -> dict[str, Any]:
    """Run ``n_episodes`` episodes with ``model.predict``; the env must have a ``Monitor`` inside.

    :param model: an SB3 model
    :param env: a gymnasium env (``OptionEnv`` over ``Monitor``, or ``Monitor``): undiscounted returns and primitive
        episode lengths are read from Monitor's ``info["episode"]``
    :param n_episodes: episodes to run
    :param deterministic: passed to ``model.predict``
    :param first_seed: episode i is reset with seed ``first_seed + i``
    :return: ``success`` (rate of episodes terminated with return > 0), ``mean_return``, ``mean_steps`` (primitive
        steps), ``observations`` (the observations the agent acted on) and ``action_masks`` (the options available at
        each of them, from ``info["action_mask"]``, when the env reported one for every observation; else None)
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
                episode_return, length, success = _monitor_outcome(info, terminated, "run_episodes")
                returns.append(episode_return)
                lengths.append(length)
                successes.append(success)
                break
    return {
        "success": float(np.mean(successes)),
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


class TransferEvalCallback(BaseCallback):
    """Periodic greedy and stochastic evaluation, one ``curve.csv`` row each, and the training counts of a run.

    Counts from the training infos: primitive steps (``info["option_duration"]``, 1 for a flat env), finished episodes
    (Monitor's ``info["episode"]``) and successes among them (return > 0, not a time-limit truncation), episodes ended by
    a flipped ant (``info["flipped"]``, ``--flip-termination``), the first step with a reward > 0, and the option
    executions shorter than 2 primitive steps.

    :param eval_env: the evaluation env (Monitor inside, the registered time limit)
    :param curve_path: where ``curve.csv`` goes (rewritten at training start, one flushed row per evaluation)
    :param eval_freq: evaluate every this many agent steps (``num_timesteps``)
    :param eval_episodes: episodes per mode (greedy and stochastic)
    :param eval_seed: first reset seed of the evaluation episodes (the same at every evaluation)
    :param label: run name for the progress lines
    :param verbose: 1 prints a progress line per evaluation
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
        self.primitive_steps = 0
        self.train_episodes = 0
        self.train_successes = 0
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
                self.train_successes += float(episode["r"]) > 0 and not info.get("TimeLimit.truncated", False)
                self.train_flips += bool(info.get("flipped", False))
        if self.num_timesteps - self._last_eval >= self.eval_freq:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["decisions"] != self.num_timesteps:
            self.evaluate()

    def evaluate(self) -> dict[str, Any]:
        """Evaluate greedy and stochastic, append a row to ``curve.csv`` and print a progress line.

        :return: the row
        """
        self._last_eval = self.num_timesteps
        eval_start = time.time()
        greedy = run_episodes(self.model, self.eval_env, self.eval_episodes, True, self.eval_seed)
        stochastic = run_episodes(self.model, self.eval_env, self.eval_episodes, False, self.eval_seed + self.eval_episodes)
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
            "train_successes": int(self.train_successes),
            "policy_entropy": entropy,
            "eta": current_eta(self.model),
        }
        self.rows.append(row)
        with self.curve_path.open("a", newline="") as f:
            csv.writer(f).writerow(["" if row[c] is None else row[c] for c in CURVE_COLUMNS])
        if self.verbose:
            entropy_text = "n/a" if entropy is None else f"{entropy:.3f}"
            eta_text = "n/a" if row["eta"] is None else f"{row['eta']:.3g}"
            print(
                f"{self.label} | decisions {row['decisions']} | primitive {row['primitive_steps']} | success greedy "
                f"{row['success_greedy']:.2f} stochastic {row['success_stochastic']:.2f} | return "
                f"{row['return_greedy']:.2f}/{row['return_stochastic']:.2f} | ep steps {row['ep_steps_greedy']:.0f}/"
                f"{row['ep_steps_stochastic']:.0f} | train episodes {row['train_episodes']} ({row['train_successes']} "
                f"successes) | entropy {entropy_text} | eta {eta_text} | {row['wall_s']:.0f} s",
                flush=True,
            )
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
            "train_successes": int(self.train_successes),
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


# ---------------------------------------------------------------------------------------------------- commands


def default_group_name(
    env: str,
    options: str,
    availability: str | None,
    stall: Sequence[float] | None,
    value_learning: str,
    decision_cost: float | None = None,
    flip_termination: bool = False,
) -> str:
    """The run group of ``run`` without ``--name``.

    ``<env>_<options>[-avail-<rule>][-stall<W>][-cost<c>][-flip]_<value_learning>``.

    :param env: ``point`` or ``ant``
    :param options: the options spec
    :param availability: the availability rule (None or ``"none"``: off)
    :param stall: the stall termination ``(window, distance)`` (None: off)
    :param value_learning: ``smdp`` or ``mdp``
    :param decision_cost: OptionEnv's ``decision_cost`` (None or 0: off)
    :param flip_termination: training episodes end when the ant flips (``--flip-termination``)
    """
    mask = "" if availability in (None, "none") else f"-avail-{sanitize(str(availability))}"
    stall_label = f"-stall{int(stall[0])}" if stall else ""
    cost_label = f"-cost{float(decision_cost):g}" if decision_cost else ""
    flip_label = "-flip" if flip_termination else ""
    return f"{env}_{options_label(options)}{mask}{stall_label}{cost_label}{flip_label}_{value_learning}"


def _run_dir(args: argparse.Namespace, default_name: str) -> tuple[str, Path]:
    """The run's group and folder, ``<out>/<group>_seed<seed>``.

    A ``--name`` that already ends in ``_seed<seed>`` (the run's own seed) names the folder itself rather than getting
    a second suffix; one that ends in another seed is refused, since ``summarise`` groups runs by the part before
    ``_seed``.
    """
    group = args.name or default_name
    ending = re.search(r"_seed(\d+)$", group)
    if ending is not None:
        if int(ending.group(1)) != int(args.seed):
            raise SystemExit(
                f"--name {group!r} ends in _seed{ending.group(1)} but --seed is {args.seed}: "
                "give the group name without the seed (the folder is <name>_seed<seed>)"
            )
        group = group[: ending.start()]
    name = f"{group}_seed{args.seed}"
    return group, Path(args.out) / name


def _eval_callback(eval_env: Any, run_dir: Path, args: argparse.Namespace) -> TransferEvalCallback:
    """The periodic evaluation of a run (its reset seeds depend on the run's seed only)."""
    return TransferEvalCallback(
        eval_env, run_dir / "curve.csv", args.eval_freq, args.eval_episodes, EVAL_SEED_OFFSET + 1000 * args.seed, run_dir.name
    )


def _summary_header(
    args: argparse.Namespace,
    argv: Sequence[str],
    run_dir: Path,
    group: str,
    kind: str,
    algo: str,
    env_id: str,
    options: str | None,
    value_learning: str | None,
) -> dict[str, Any]:
    """The identifying fields of a run's ``summary.json`` (``run`` and ``flat`` alike)."""
    return {
        "name": run_dir.name,
        "group": group,
        "kind": kind,
        "algo": algo,
        "env": args.env,
        "env_id": env_id,
        "options": options,
        "value_learning": value_learning,
        "seed": args.seed,
        "command": _command_line(argv, args.prog),
        "argv": list(argv),
        "cwd": os.getcwd(),
    }


def _run_settings(args: argparse.Namespace, eval_env: Any, callback: TransferEvalCallback, model: Any) -> dict[str, Any]:
    """The time limits, evaluation and machine settings shared by every run's ``summary["config"]``."""
    return {
        "train_time_limit": args.train_time_limit,
        "flip_termination": bool(args.flip_termination),
        "eval_time_limit": eval_env.spec.max_episode_steps if eval_env.spec is not None else None,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "eval_seed": callback.eval_seed,
        "threads": args.threads,
        "device": str(model.device),
    }


#: The options' metadata keys copied into a run's ``summary.json`` (which offline run the options came from).
OPTIONS_PROVENANCE_KEYS = (
    "method",
    "alpha",
    "max_switches",
    "seed",
    "num_steps",
    "likelihood",
    "dataset_id",
    "selection",
)


def options_provenance(spec: str, options: Any) -> dict[str, Any] | None:
    """Where a run's options came from, for ``summary.json``: the file's sha256 and the offline run's metadata.

    A packaged name such as ``pretrained:pointmaze_mo2`` is retrained from time to time, so the name alone does not say
    which options a committed result used.

    :param spec: the ``--options`` argument
    :param options: the options object ``OptionEnv`` loaded (its ``metadata``, when it has one, is read)
    :return: ``{"sha256": ..., "metadata": {...}}``, or None for scripted options
    """
    import hashlib

    if spec.startswith("scripted:"):
        return None
    from sb3_mo2.options.pretrained import resolve_options_path

    path = resolve_options_path(spec)
    metadata = getattr(options, "metadata", None) or {}
    return {
        "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest() if Path(path).is_file() else None,
        "metadata": {k: metadata[k] for k in OPTIONS_PROVENANCE_KEYS if k in metadata},
    }


def _make_env(env_id: str, max_episode_steps: int | None, flip_termination: bool = False) -> Any:
    """The maze env with its time limit, optionally ``FlipTermination`` (ant), inside a ``Monitor``."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    import sb3_mo2  # noqa: F401  (registers the transfer mazes)

    kwargs = {} if max_episode_steps is None else {"max_episode_steps": int(max_episode_steps)}
    env = gym.make(env_id, **kwargs)
    if flip_termination:
        from sb3_mo2.ant.flip_termination import FlipTermination

        env = FlipTermination(env)
    return Monitor(env)


def _finish(
    model: Any,
    callback: TransferEvalCallback,
    run_dir: Path,
    summary: dict[str, Any],
    start: float,
    total_steps: int,
) -> dict[str, Any]:
    model.learn(total_timesteps=int(total_steps), callback=callback)
    summary.update(callback.summary())
    summary["wall_s"] = round(time.time() - start, 3)
    model.save(run_dir / "model.zip")
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_jsonable))
    print(
        f"{summary['name']}: final success greedy {summary['final_success_greedy']} stochastic "
        f"{summary['final_success_stochastic']}, {summary['train_successes']} training successes, "
        f"{summary['wall_s']:.0f} s -> {run_dir}"
    )
    return summary


def run(args: argparse.Namespace, argv: Sequence[str]) -> None:
    """The ``run`` command: MPO over frozen options on a transfer maze (see the module docstring).

    :param args: the parsed ``run`` arguments
    :param argv: the command line (recorded in ``summary.json``)
    """
    import torch

    from sb3_mo2 import MPO, OptionEnv

    torch.set_num_threads(args.threads)
    env_id = ENV_IDS[args.env]
    zoo_hyperparams, zoo_option_env = load_zoo_hyperparams(env_id, args.zoo_config)
    options = args.options or zoo_option_env.get("options")
    if options is None:
        raise SystemExit(f"--options is needed: {args.zoo_config} names no options for {env_id}")
    availability = zoo_option_env.get("availability") if args.availability is None else args.availability
    availability = None if availability in (None, "none") else str(availability)
    stall = None
    if args.stall_termination:
        from sb3_mo2.options.stall import parse_stall_termination

        stall = list(parse_stall_termination(args.stall_termination))
    decision_cost = float(zoo_option_env.get("decision_cost", 0.0) if args.decision_cost is None else args.decision_cost)
    group, run_dir = _run_dir(
        args,
        default_group_name(args.env, options, availability, stall, args.value_learning, decision_cost, args.flip_termination),
    )
    if (run_dir / "summary.json").exists():
        print(f"{run_dir / 'summary.json'} exists: nothing to do")
        return
    run_dir.mkdir(parents=True, exist_ok=True)

    hyperparams = dict(zoo_hyperparams)
    hyperparams["value_learning"] = args.value_learning
    if args.gamma is not None:
        hyperparams["gamma"] = args.gamma
    if args.learning_starts is not None:
        hyperparams["learning_starts"] = args.learning_starts
    hyperparams.update(parse_hyperparams(args.hyperparams))
    gamma = float(hyperparams.get("gamma", DEFAULT_GAMMA))
    from sb3_mo2.envs.option_env import DEFAULT_MAX_OPTION_STEPS

    max_option_steps = int(args.max_option_steps or zoo_option_env.get("max_option_steps", DEFAULT_MAX_OPTION_STEPS))
    option_env_kwargs = {
        **zoo_option_env,
        "options": options,
        "gamma": gamma,
        "max_option_steps": max_option_steps,
        "availability": availability,
    }
    if stall is not None:
        option_env_kwargs["stall_termination"] = stall
    # the zoo entry's terminate_unavailable goes with its availability rule: --availability none turns both off
    zoo_terminate = zoo_option_env.get("terminate_unavailable") and args.availability != "none"
    option_env_kwargs.pop("terminate_unavailable", None)
    if args.terminate_unavailable or zoo_terminate:
        if availability is None:
            raise SystemExit("--terminate-unavailable needs an availability rule (--availability), which is off")
        option_env_kwargs["terminate_unavailable"] = True
    if decision_cost:
        option_env_kwargs["decision_cost"] = decision_cost
    else:
        option_env_kwargs.pop("decision_cost", None)

    start = time.time()
    train_env = OptionEnv(_make_env(env_id, args.train_time_limit, args.flip_termination), **option_env_kwargs)
    eval_env = OptionEnv(_make_env(env_id, None), **option_env_kwargs)
    model = MPO("MlpPolicy", train_env, seed=args.seed, device=args.device, verbose=0, **resolve_hyperparams(hyperparams))
    callback = _eval_callback(eval_env, run_dir, args)
    summary = _summary_header(args, argv, run_dir, group, "transfer", "mpo", env_id, options, args.value_learning)
    summary["options_provenance"] = options_provenance(str(options), getattr(eval_env, "options", None))
    summary["config"] = {
        "hyperparams": hyperparams,
        "option_env": option_env_kwargs,
        "zoo_config": _config_label(args.zoo_config),
        "total_decisions": args.decisions,
        **_run_settings(args, eval_env, callback, model),
    }
    summary = _finish(model, callback, run_dir, summary, start, args.decisions)
    if int(model.primitive_steps) != summary["primitive_steps"]:
        print(f"warning: MPO counted {model.primitive_steps} primitive steps, the callback {summary['primitive_steps']}")


def flat(args: argparse.Namespace, argv: Sequence[str]) -> None:
    """The ``flat`` command: SAC or TQC on the raw goal-conditioned maze (see the module docstring).

    :param args: the parsed ``flat`` arguments
    :param argv: the command line (recorded in ``summary.json``)
    """
    import torch

    torch.set_num_threads(args.threads)
    if args.algo == "sac":
        from stable_baselines3 import SAC as algo_class
    elif args.algo == "tqc":
        from sb3_contrib import TQC as algo_class
    else:  # HO2 from scratch: options learnt online, acting call-and-return on the option state
        from sb3_mo2.ho2_online import HO2Online as algo_class
        from sb3_mo2.ho2_online import OptionStateObservation
    env_id = ENV_IDS[args.env]
    group, run_dir = _run_dir(args, f"{args.env}_flat-{args.algo}{'-flip' if args.flip_termination else ''}")
    if (run_dir / "summary.json").exists():
        print(f"{run_dir / 'summary.json'} exists: nothing to do")
        return
    run_dir.mkdir(parents=True, exist_ok=True)

    hyperparams: dict[str, Any] = {}
    if args.gamma is not None:
        hyperparams["gamma"] = args.gamma
    if args.learning_starts is not None:
        hyperparams["learning_starts"] = args.learning_starts
    hyperparams.update(parse_hyperparams(args.hyperparams))

    start = time.time()
    train_env = _make_env(env_id, args.train_time_limit, args.flip_termination)
    eval_env = _make_env(env_id, None)
    policy = "MultiInputPolicy"
    if args.algo == "ho2":
        # the option state of the maze preset (x, y, vx, vy / xy + proprioception), as OptionEnv gives the option runs
        train_env = OptionStateObservation(train_env, observation=args.env)
        eval_env, policy = OptionStateObservation(eval_env, observation=args.env), "MlpPolicy"
    model = algo_class(policy, train_env, seed=args.seed, device=args.device, verbose=0, **resolve_hyperparams(hyperparams))
    callback = _eval_callback(eval_env, run_dir, args)
    summary = _summary_header(args, argv, run_dir, group, "flat", args.algo, env_id, None, None)
    summary["config"] = {
        "hyperparams": hyperparams,
        "gamma": float(model.gamma),
        "learning_starts": int(model.learning_starts),
        "total_steps": args.steps,
        **_run_settings(args, eval_env, callback, model),
    }
    _finish(model, callback, run_dir, summary, start, args.steps)


# ---------------------------------------------------------------------------------------------------- summary


def read_curve(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """A ``curve.csv`` as float columns (empty cells are NaN).

    :param path: the file
    :return: column name -> values
    """
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    columns = rows[0].keys() if rows else CURVE_COLUMNS
    return {c: np.array([float(r[c]) if r.get(c) not in (None, "") else np.nan for r in rows]) for c in columns}


def read_curve_empty() -> dict[str, np.ndarray]:
    """An empty curve (a run whose ``curve.csv`` is missing)."""
    return {c: np.zeros(0) for c in CURVE_COLUMNS}


def load_runs(out: str | os.PathLike[str]) -> dict[str, list[dict[str, Any]]]:
    """The finished runs under ``out``, grouped by run name without the seed (sorted by seed).

    :param out: the ``--out`` directory of the runs
    :return: group -> list of ``summary.json`` dicts, each with its curve under ``"curve"``
    """
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted(Path(out).glob("*/summary.json")):
        summary = json.loads(path.read_text())
        curve_path = path.parent / "curve.csv"
        summary["curve"] = read_curve(curve_path) if curve_path.exists() else read_curve_empty()
        group = summary.get("group") or path.parent.name.rsplit("_seed", 1)[0]
        groups[group].append(summary)
    for runs in groups.values():
        runs.sort(key=lambda r: r.get("seed", 0))
    return dict(sorted(groups.items()))


def _mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    finite = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return None, None
    return float(finite.mean()), float(finite.std())


def _last(curve: dict[str, np.ndarray], column: str, n: int = 1) -> np.ndarray:
    values = curve.get(column, np.zeros(0))
    return values[-n:]


def aggregate(groups: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per group: means and spreads over seeds of the last evaluation, the mean and the minimum over the last
    5, the first rewarded primitive step (over the seeds that found a reward) and the wall time.

    :param groups: from :func:`load_runs`
    :return: the rows (JSON-ready)
    """
    table = []
    for group, runs in groups.items():
        row: dict[str, Any] = {
            "group": group,
            "kind": runs[0].get("kind"),
            "algo": runs[0].get("algo"),
            "options": runs[0].get("options"),
            "value_learning": runs[0].get("value_learning"),
            "seeds": [r.get("seed") for r in runs],
            "primitive_steps": _mean_std([r.get("primitive_steps") for r in runs])[0],
            "decisions": _mean_std([r.get("decisions") for r in runs])[0],
        }
        for mode in ("greedy", "stochastic"):
            last = [float(v[0]) if (v := _last(r["curve"], f"success_{mode}")).size else None for r in runs]
            min5 = [float(v.min()) if (v := _last(r["curve"], f"success_{mode}", 5)).size else None for r in runs]
            mean5 = [float(v.mean()) if (v := _last(r["curve"], f"success_{mode}", 5)).size else None for r in runs]
            row[f"success_{mode}"], row[f"success_{mode}_std"] = _mean_std(last)
            row[f"success_{mode}_mean5"], row[f"success_{mode}_mean5_std"] = _mean_std(mean5)
            row[f"success_{mode}_mean5_per_seed"] = mean5
            row[f"success_{mode}_min5"], row[f"success_{mode}_min5_std"] = _mean_std(min5)
            row[f"success_{mode}_per_seed"] = last
        first = [r.get("first_rewarded_primitive_step") for r in runs]
        row["first_rewarded_step"], row["first_rewarded_step_std"] = _mean_std(first)
        row["runs_rewarded"] = sum(f is not None for f in first)
        row["first_rewarded_step_per_seed"] = first
        row["wall_s"], row["wall_s_std"] = _mean_std([r.get("wall_s") for r in runs])
        row["final_policy_entropy"] = _mean_std([r.get("final_policy_entropy") for r in runs])[0]
        row["short_option_fraction"] = _mean_std([r.get("short_option_fraction") for r in runs])[0]
        table.append(row)
    return table


def format_mean_std(mean: float | None, std: float | None, fmt: str = ".2f") -> str:
    """``"0.41 ± 0.15"``, or ``"n/a"`` without a mean.

    :param mean: the mean (None: no value)
    :param std: the spread
    :param fmt: the number format
    """
    return "n/a" if mean is None else f"{mean:{fmt}} ± {std:{fmt}}"


_pm = format_mean_std


def markdown_table(table: list[dict[str, Any]]) -> str:
    """The aggregated rows as a markdown table.

    :param table: from :func:`aggregate`
    :return: the table text
    """
    lines = [
        "| run | seeds | primitive steps | success greedy | success stochastic | mean last 5 greedy | "
        "min last 5 greedy | min last 5 stochastic | first rewarded step | wall min |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in table:
        seeds = ",".join(str(s) for s in row["seeds"])
        steps = "n/a" if row["primitive_steps"] is None else f"{row['primitive_steps']:.0f}"
        first = (
            "never"
            if row["first_rewarded_step"] is None
            else f"{row['first_rewarded_step']:.0f} ({row['runs_rewarded']}/{len(row['seeds'])})"
        )
        wall = "n/a" if row["wall_s"] is None else f"{row['wall_s'] / 60:.1f}"
        lines.append(
            f"| {row['group']} | {seeds} | {steps} | {_pm(row['success_greedy'], row['success_greedy_std'])} | "
            f"{_pm(row['success_stochastic'], row['success_stochastic_std'])} | "
            f"{_pm(row['success_greedy_mean5'], row['success_greedy_mean5_std'])} | "
            f"{_pm(row['success_greedy_min5'], row['success_greedy_min5_std'])} | "
            f"{_pm(row['success_stochastic_min5'], row['success_stochastic_min5_std'])} | {first} | {wall} |"
        )
    return "\n".join(lines)


def plot_success(
    groups: dict[str, list[dict[str, Any]]],
    path: str | os.PathLike[str],
    mode: str = "greedy",
    labels: dict[str, str] | None = None,
) -> Path:
    """Figure 4: success rate vs primitive env steps, one panel per maze, one curve per label (its seeds as a band).

    See :func:`sb3_mo2.experiments.figures.plot_transfer_curves`, which draws it.

    :param groups: from :func:`load_runs`
    :param path: the image file
    :param mode: ``"greedy"`` or ``"stochastic"`` evaluation
    :param labels: group -> the curve's label (groups with the same label are one curve); None: every group, by name
    :return: the path
    """
    from sb3_mo2.experiments.figures import plot_transfer_curves

    return plot_transfer_curves(groups, path, mode=mode, labels=labels, titles=PANEL_TITLES)


#: Figure 4's panel titles.
PANEL_TITLES = {
    "point": "PointMaze transfer (sb3_mo2/PointMazeTransfer-v0)",
    "ant": "AntMaze transfer (sb3_mo2/AntMazeTransfer-v0)",
}


def parse_group_labels(items: Sequence[str]) -> dict[str, str]:
    """``["MO2=mo2_tr01_60k", "SAC=point_flat-sac_budget,ant_flat-sac-flip_budget"]`` -> group -> label.

    :param items: ``LABEL=GROUP[,GROUP...]`` strings (a bare ``GROUP`` is its own label)
    :return: group -> label, in the order given
    :raises ValueError: for an empty label or group, or a group given twice
    """
    labels: dict[str, str] = {}
    for item in items:
        label, sep, names = item.partition("=")
        if not sep:
            label, names = item, item
        label = label.strip()
        for group in (g.strip() for g in names.split(",")):
            if not label or not group:
                raise ValueError(f"--group expects LABEL=GROUP[,GROUP...], got {item!r}")
            if group in labels:
                raise ValueError(f"--group: {group!r} is given twice")
            labels[group] = label
    return labels


def plot(args: argparse.Namespace) -> Path:
    """The ``plot`` command: Figure 4 from the finished runs under ``--out`` (optionally only the ``--group`` ones).

    :param args: the parsed ``plot`` arguments
    :return: the image path
    """
    groups = load_runs(args.out)
    labels = parse_group_labels(args.group) if args.group else None
    if labels is not None:
        missing = [g for g in labels if g not in groups]
        if missing:
            raise SystemExit(f"no finished runs of group(s) {', '.join(missing)} under {args.out}")
    if not groups:
        raise SystemExit(f"no finished runs (summary.json) under {args.out}")
    path = plot_success(groups, args.figure, args.metric, labels)
    print(f"plot: {path}")
    return path


def summarise(args: argparse.Namespace) -> str:
    """The ``summarise`` command: print the markdown table and optionally write the plot and the JSON table.

    :param args: the parsed ``summarise`` arguments
    :return: the markdown table
    """
    groups = load_runs(args.out)
    if not groups:
        print(f"no finished runs (summary.json) under {args.out}")
        return ""
    table = aggregate(groups)
    text = markdown_table(table)
    print(text)
    if args.plot:
        print(f"plot: {plot_success(groups, args.plot, args.metric)}")
    if args.json:
        json_path = Path(args.json)
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps({"out": str(args.out), "metric_plotted": args.metric, "groups": table}, indent=2))
        print(f"json: {json_path}")
    return text


def route_statistics(
    model: Any, env: Any, maze: Any, n_episodes: int, first_seed: int, stall_distance: float = 0.3
) -> dict[str, Any]:
    """Greedy episodes of a trained controller: how long its routes take, and where the primitive steps go.

    :param model: a trained ``MPO`` (loaded with ``env``, so that predict masks unavailable options)
    :param env: ``OptionEnv`` over ``Monitor`` (the time limit of the inner env bounds each episode)
    :param maze: the maze's ``MazeGraph`` (cells of the xy at each decision)
    :param n_episodes: episodes; episode i is reset with seed ``first_seed + i``
    :param first_seed: the first reset seed
    :param stall_distance: an execution that ends within this xy distance of where it started counts as not moving
    :return: ``success`` (rate), ``lengths`` (primitive steps of each episode), ``median_length``,
        ``success_within`` (the share of episodes that reached G within 800 / 1000 / 2000 primitive steps), and
        ``cells``: per maze cell (row, col) where decisions were taken, the share of all primitive steps spent in
        executions started there and the share spent in executions that did not move (sorted, largest first)
    """
    lengths, successes = [], []
    steps_by_cell: dict[tuple[int, int], int] = defaultdict(int)
    still_by_cell: dict[tuple[int, int], int] = defaultdict(int)
    for i in range(n_episodes):
        obs, _ = env.reset(seed=first_seed + i)
        while True:
            cell = tuple(int(v) for v in maze.xy_to_cell(obs[:2]))
            start = np.asarray(obs[:2], dtype=float).copy()
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            k = int(info["option_duration"])
            steps_by_cell[cell] += k
            if float(np.linalg.norm(np.asarray(obs[:2], dtype=float) - start)) < stall_distance:
                still_by_cell[cell] += k
            if terminated or truncated:
                _, length, success = _monitor_outcome(info, terminated, "route_statistics")
                lengths.append(length)
                successes.append(success)
                break
    total = max(1, sum(steps_by_cell.values()))
    cells = sorted(steps_by_cell, key=lambda c: -steps_by_cell[c])
    lengths_arr, success_arr = np.asarray(lengths), np.asarray(successes)
    return {
        "episodes": n_episodes,
        "success": float(success_arr.mean()),
        "lengths": lengths,
        "median_length": float(np.median(lengths_arr)),
        "success_within": {str(t): float(np.mean(success_arr & (lengths_arr <= t))) for t in (800, 1000, 2000)},
        "cells": [
            {"cell": list(c), "step_share": steps_by_cell[c] / total, "still_share": still_by_cell[c] / total} for c in cells
        ],
    }


def routes(args: argparse.Namespace, argv: Sequence[str]) -> dict[str, Any]:
    """The ``routes`` command: greedy route lengths of finished runs, at a long time limit (``route_statistics``).

    The periodic evaluations say whether a controller reaches G within the task's limit; this says how far from that
    limit its routes are, and which cells eat the steps. Writes ``<run>/routes.json`` per run and prints one line each.

    :param args: the parsed ``routes`` arguments
    :param argv: the command line (recorded in ``routes.json``)
    """
    import torch

    from sb3_mo2 import MPO, OptionEnv
    from sb3_mo2.data.maze import MazeGraph

    torch.set_num_threads(args.threads)
    results = {}
    for run_dir in map(Path, args.runs):
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("kind") != "transfer":
            raise SystemExit(f"{run_dir}: routes needs an option run (summary kind 'transfer'), not {summary.get('kind')!r}")
        env = OptionEnv(_make_env(summary["env_id"], args.time_limit), **summary["config"]["option_env"])
        model = MPO.load(run_dir / "model.zip", env=env, device="cpu")
        stats = route_statistics(model, env, MazeGraph.from_env(env), args.episodes, EVAL_SEED_OFFSET + 1000 * args.seed)
        stats.update(run=run_dir.name, time_limit=args.time_limit, command=_command_line(argv, args.prog))
        (run_dir / "routes.json").write_text(json.dumps(stats, indent=2))
        top = ", ".join(f"{tuple(c['cell'])} {c['step_share']:.0%}" for c in stats["cells"][:3])
        print(
            f"{run_dir.name}: success {stats['success']:.2f} at {args.time_limit} steps, median route "
            f"{stats['median_length']:.0f} steps, within 800: {stats['success_within']['800']:.2f}; most steps at {top}"
        )
        results[run_dir.name] = stats
    return results


# ---------------------------------------------------------------------------------------------------- command line


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env", choices=sorted(ENV_IDS), required=True)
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
        help="ant only: end training episodes when the ant flips (sb3_mo2.ant.FlipTermination; it almost never gets up); "
        "evaluation uses the task's env unchanged",
    )
    p.add_argument("--gamma", type=float, help="discount per primitive step (default: the zoo's / SB3's)")
    p.add_argument("--learning-starts", dest="learning_starts", type=int, help="agent steps before learning starts")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="algorithm keyword overrides")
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
    r.add_argument("--zoo-config", dest="zoo_config", default=str(DEFAULT_ZOO_CONFIG))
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
    f = sub.add_parser("flat", help="SAC / TQC on the raw maze, or HO2 from scratch (ho2) on its option state")
    _add_common(f)
    f.add_argument("--algo", choices=["sac", "tqc", "ho2"], required=True)
    f.add_argument("--steps", type=int, required=True, help="env steps to train for")
    t = sub.add_parser("routes", help="greedy route lengths of finished option runs at a long time limit")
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
    args.prog = prog
    if args.command in ("run", "flat"):
        try:
            parse_hyperparams(args.hyperparams)
        except ValueError as error:
            parser.error(str(error))
        if args.flip_termination and args.env != "ant":
            parser.error(f"--flip-termination is for the ant maze (--env ant), not --env {args.env}")
    if args.command == "run":
        run(args, argv)
    elif args.command == "flat":
        flat(args, argv)
    elif args.command == "routes":
        routes(args, argv)
    elif args.command == "plot":
        try:
            parse_group_labels(args.group)
        except ValueError as error:
            parser.error(str(error))
        plot(args)
    else:
        summarise(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
