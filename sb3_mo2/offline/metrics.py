"""Metrics of learnt options (docs/metrics.md): switch rate, BC, CE(p~T), the bottleneck (junction, doorway) and turn
lifts, and the exploration metrics of a transfer task (random-controller depth, stalled options).

Which ones apply depends on what the data and the env offer, not on their names (:func:`metric_applicability`):
switch rate, BC and p~T's NLL apply to any dataset; CE(p~T) and the option durations need the source env
(rollouts); the lifts need a grid geometry of the env (:func:`sb3_mo2.data.geometry.geometry_of`) and the position in
the option state (the observation spec's ``position_dims``); the exploration metrics also a transfer task with a grid.

All posterior-based metrics use the unconstrained posterior (``max_switches=None``) for every method: the switch
limit of HO2-lim is a training-time device, the options run without a counter at transfer.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from sb3_mo2.offline.metric_descriptions import METRIC_DESCRIPTIONS
from sb3_mo2.offline.objectives import tran_objective
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.rollout import rollout_options
from sb3_mo2.options.transition_model import TransitionModel

__all__ = [
    "METRIC_DESCRIPTIONS",
    "evaluate_options",
    "format_metrics_report",
    "format_metrics_table",
    "metric_applicability",
    "posterior_metrics",
    "rollout_metrics",
]

# metrics that are counts (means over episodes): shown without decimals when whole, else with one
_COUNT_METRICS = {"transitions_per_episode", "episode_length", "exploration_depth_max", "stalled_options"}


@torch.no_grad()
def posterior_metrics(
    options: OptionPolicy,
    transition_model: TransitionModel | None,
    batches: Iterable[Any],
    maze: Any | None = None,
    max_switches: int | None = None,
    seed: int = 0,
    position_dims: tuple[int, int] | None = None,
) -> dict[str, float]:
    """Metrics on held-out snippets.

    - ``switch_rate``: mean ``init_prob`` over t >= 1 (paper Table 1a);
    - ``bc``: mean ``log pi(a_t | h_t)`` (paper Table 1b);
    - ``tran_nll``: p~T's negative O_tran on the snippets (terminations sampled, censored targets dropped);
    - with a grid geometry ``maze`` (:class:`~sb3_mo2.data.geometry.CellGeometry`, e.g. a
      :class:`~sb3_mo2.data.maze.MazeGraph`, whose bottlenecks are junctions): ``<name>_lift`` = (init_prob-weighted
      share of states s_t, t >= 1, that lie in a bottleneck cell) / (share of those states in one), plus both shares,
      ``<name>`` the geometry's ``bottleneck_name`` (``junction_lift`` in mazes); and the same for turn cells when the
      geometry has ``in_turn`` (``turn_lift``, ``turn_visit_share``, ``turn_termination_share``).

    :param options: the options
    :param transition_model: p~T, or ``None`` to skip ``tran_nll``
    :param batches: snippet batches (``SnippetBatch`` or anything with ``states`` / ``actions``)
    :param maze: the grid geometry for the bottleneck and turn lifts (``None``: none)
    :param max_switches: the posterior's switch cap (``None`` for the metrics of docs/metrics.md)
    :param seed: seeds the sampling inside ``tran_nll``
    :param position_dims: the option-state dims of the position (default: the options' observation spec's; the
        lifts need them)
    """
    device = next(options.parameters()).device
    generator = torch.Generator(device=device).manual_seed(seed)
    sums = {"init": 0.0, "steps": 0, "bc": 0.0, "bc_steps": 0, "tran": 0.0, "tran_batches": 0}
    junction_weight = junction_visits = total_weight = 0.0
    turn_weight = turn_visits = 0.0
    visits = 0
    if position_dims is None and maze is not None:
        position_dims = _position_dims(options)
        if position_dims is None:
            maze = None  # no position in the option state: no lift
    in_turn_fn = getattr(maze, "in_turn", None)
    # a grid geometry's bottleneck mask (an object with only the earlier in_junction is a maze)
    in_bottleneck: Any = getattr(maze, "in_bottleneck", None) or getattr(maze, "in_junction", None)
    position_index = None if position_dims is None else torch.as_tensor(position_dims, device=device)
    for batch in batches:
        states = batch.states.to(device)
        actions = batch.actions.to(device)
        posterior, outputs = options.posterior(states, actions, max_switches=max_switches)
        sums["bc"] += float(posterior.log_likelihood.sum())
        sums["bc_steps"] += posterior.log_likelihood.numel()
        init = posterior.init_prob[:, 1:]
        sums["init"] += float(init.sum())
        sums["steps"] += init.numel()
        if transition_model is not None:
            o_tran, _ = tran_objective(posterior, outputs, states, actions, transition_model, "drop", generator)
            sums["tran"] += float(o_tran)
            sums["tran_batches"] += 1
        if maze is not None and init.numel() > 0:
            xy = states[:, 1:].index_select(-1, position_index).reshape(-1, 2).cpu().numpy()
            in_junction = np.asarray(in_bottleneck(xy), dtype=np.float64)
            weight = init.reshape(-1).double().cpu().numpy()
            junction_weight += float((weight * in_junction).sum())
            total_weight += float(weight.sum())
            junction_visits += float(in_junction.sum())
            visits += in_junction.size
            if in_turn_fn is not None:
                in_turn = np.asarray(in_turn_fn(xy), dtype=np.float64)
                turn_weight += float((weight * in_turn).sum())
                turn_visits += float(in_turn.sum())
    if sums["bc_steps"] == 0:
        raise ValueError("posterior_metrics needs at least one batch")
    result = {
        "switch_rate": sums["init"] / max(sums["steps"], 1),
        "bc": sums["bc"] / sums["bc_steps"],
    }
    if sums["tran_batches"]:
        result["tran_nll"] = -sums["tran"] / sums["tran_batches"]
    if maze is not None and visits:
        name = str(getattr(maze, "bottleneck_name", "junction"))
        visit_share = junction_visits / visits
        term_share = junction_weight / total_weight if total_weight > 0 else float("nan")
        result[f"{name}_visit_share"] = visit_share
        result[f"{name}_termination_share"] = term_share
        result[f"{name}_lift"] = term_share / visit_share if visit_share > 0 else float("nan")
        if in_turn_fn is not None:
            turn_visit_share = turn_visits / visits
            turn_term_share = turn_weight / total_weight if total_weight > 0 else float("nan")
            result["turn_visit_share"] = turn_visit_share
            result["turn_termination_share"] = turn_term_share
            result["turn_lift"] = turn_term_share / turn_visit_share if turn_visit_share > 0 else float("nan")
    return result


def rollout_metrics(
    options: OptionPolicy,
    transition_model: TransitionModel,
    env: Any,
    n_episodes: int = 2,
    max_steps: int | None = None,
    seed: int = 0,
    deterministic: bool | None = None,
) -> dict[str, float]:
    """CE(p~T) (paper eq. 8): call-and-return rollouts of the frozen options in the source env.

    pi^C picks an option, which runs until a termination drawn with beta(s, o) fires at a new state; each such
    option transition n (start state s_n, option o_n, its first action a_n, end state s_{n+1}) adds
    ``-log p~T(s_{n+1} | s_n, o_n, a_n)``. The segment cut by the episode's end counts as a transition ending in
    the last state (otherwise options that never terminate would score a perfect 0). CE is the mean per-episode sum.

    :param options: the options
    :param transition_model: p~T
    :param env: the source maze env
    :param n_episodes: rollouts
    :param max_steps: cap on the steps of an episode (default: the env's own time limit)
    :param seed: seeds the env resets, the option choices, the actions and the terminations
    :param deterministic: use pi^L's mean actions (``None``: the options' own ``execute_mean``)
    :return: ``ce``, ``transitions_per_episode``, ``episode_length``, ``rollout_switch_rate``
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    rng = np.random.default_rng(seed)
    device = next(transition_model.parameters()).device
    eye = torch.eye(options.num_options)
    ce_per_episode, transitions, lengths = [], [], []
    for episode in range(n_episodes):
        rollout = rollout_options(
            options, env, rng, seed=int(seed) * 1000 + episode, max_steps=max_steps, deterministic=deterministic
        )
        starts, ends = rollout.start_steps, rollout.end_steps
        s_n = torch.as_tensor(rollout.states[starts], device=device)
        o_n = eye[rollout.options[starts]].to(device)
        a_n = torch.as_tensor(rollout.actions[starts], device=device)
        s_next = torch.as_tensor(rollout.states[ends], device=device)
        with torch.no_grad():
            log_p = transition_model.log_prob(s_next, s_n, o_n, a_n)
        ce_per_episode.append(-float(log_p.sum()))
        transitions.append(len(starts))
        lengths.append(len(rollout.actions))
    return {
        "ce": float(np.mean(ce_per_episode)),
        "transitions_per_episode": float(np.mean(transitions)),
        "episode_length": float(np.mean(lengths)),
        "rollout_switch_rate": float((np.sum(transitions) - n_episodes) / max(np.sum(lengths), 1)),
    }


def evaluate_options(
    options: OptionPolicy,
    transition_model: TransitionModel | None,
    dataset: Any,
    env_id: str | None = None,
    n_val_batches: int = 8,
    batch_size: int = 64,
    n_rollout_episodes: int = 2,
    rollout_max_steps: int | None = 400,
    seed: int = 0,
    n_exploration_episodes: int | None = None,
    exploration_env_id: str | None = None,
    exploration_max_steps: int | None = None,
    n_stall_resets: int | None = None,
) -> dict[str, float]:
    """All metrics of docs/metrics.md for a set of options: switch rate, BC, p~T NLL, junction and turn lifts,
    CE(p~T), and the exploration metrics (random-controller depth and stalled options from the transfer spawn).

    :param options: the (frozen) options
    :param transition_model: p~T (``None``: no ``tran_nll`` and no CE)
    :param dataset: a :class:`~sb3_mo2.data.sequences.SequenceDataset`, a Minari dataset id or a Minari dataset;
        for the last two the split is rebuilt with the seq_len / val_fraction / seed saved in the options' metadata
        (defaults 100 / 0.05 / 0), so that the held-out episodes are the ones the trainer held out
    :param env_id: the source env for the maze graph and the rollouts (default: the dataset's env id)
    :param n_val_batches: held-out batches for the posterior metrics
    :param batch_size: snippets per held-out batch
    :param n_rollout_episodes: CE rollouts (0 to skip)
    :param rollout_max_steps: step cap per rollout episode (``None``: the env's time limit)
    :param seed: seeds the held-out batches, the sampling, the rollouts and the exploration episodes
    :param n_exploration_episodes: random-controller episodes for ``exploration_depth`` / ``exploration_depth_max``
        (0 to skip; default: 10 in point mazes, 3 in the slower ant mazes; see
        :func:`sb3_mo2.envs.exploration.random_controller_depth`)
    :param exploration_env_id: the maze of the exploration metrics (default: the transfer maze of the options'
        family, ``sb3_mo2/PointMazeTransfer-v0`` or ``sb3_mo2/AntMazeTransfer-v0``)
    :param exploration_max_steps: primitive steps per exploration episode (default: the env's registered limit, 800
        on PointMazeTransfer and 1000 on AntMazeTransfer, as for the reference values of docs/metrics.md)
    :param n_stall_resets: spawn resets for ``stalled_options`` / ``stall_fraction`` (0 to skip; default: 5 in point
        mazes, 2 in ant mazes; see :func:`sb3_mo2.envs.exploration.option_stall_metrics`)
    :return: a flat dict of floats
    """
    from sb3_mo2.data.geometry import geometry_of
    from sb3_mo2.data.sequences import SequenceDataset

    if not isinstance(dataset, SequenceDataset):
        dataset = held_out_dataset(options, dataset)
    elif options.observation_spec is not None and dataset.observation_spec != options.observation_spec:
        raise ValueError(
            f"the dataset's option states ({dataset.observation_spec.describe()}) are not the options' "
            f"({options.observation_spec.describe()}); build the SequenceDataset with observation=options.observation_spec"
        )
    split = "val" if _has_snippets(dataset, "val") else "train"
    if split == "train":
        warnings.warn(f"{dataset!r} has no held-out episodes: metrics are computed on training snippets", stacklevel=2)
    env = source_env(dataset, env_id or options.env_id)
    try:
        geometry = None if env is None else geometry_of(env)
        batches = _held_out_batches(dataset, batch_size, n_val_batches, seed, split)
        was_training = options.training
        options.eval()
        result = posterior_metrics(options, transition_model, batches, maze=geometry, seed=seed)
        if env is not None and transition_model is not None and n_rollout_episodes > 0:
            result.update(
                rollout_metrics(options, transition_model, env, n_rollout_episodes, max_steps=rollout_max_steps, seed=seed)
            )
        options.train(was_training)
    finally:
        if env is not None:
            env.close()
    if exploration_env_id is None and (n_exploration_episodes != 0 or n_stall_resets != 0):
        from sb3_mo2.envs.exploration import default_exploration_env_id

        exploration_env_id = default_exploration_env_id(options)
        if exploration_env_id is None:  # no transfer task with a grid is known for these options
            n_exploration_episodes = n_stall_resets = 0
    if n_exploration_episodes != 0 or n_stall_resets != 0:
        from sb3_mo2.envs.exploration import exploration_metrics

        result.update(
            exploration_metrics(
                options,
                exploration_env_id,
                n_episodes=n_exploration_episodes,
                episode_steps=exploration_max_steps,
                n_stall_resets=n_stall_resets,
                seed=seed,
            )
        )
    return result


def held_out_dataset(options: Any, dataset: Any) -> Any:
    """The options' dataset with the split the trainer made (the seq_len / val_fraction / seed saved in the options'
    metadata, defaults 100 / 0.05 / 0) and their observation spec, so that the held-out episodes are the trainer's.

    :param options: the options
    :param dataset: a Minari dataset id or dataset
    :return: a :class:`~sb3_mo2.data.sequences.SequenceDataset`
    """
    from sb3_mo2.data.sequences import SequenceDataset

    meta = options.metadata
    return SequenceDataset(
        dataset,
        seq_len=int(meta.get("seq_len", 100)),
        val_fraction=float(meta.get("val_fraction", 0.05)),
        seed=int(meta.get("seed", 0)),
        observation=options.observation_spec,
    )


def _position_dims(options: Any) -> tuple[int, int] | None:
    spec = getattr(options, "observation_spec", None)
    dims = None if spec is None else spec.position_dims
    return None if dims is None else (int(dims[0]), int(dims[1]))


def source_env(dataset: Any, env_id: Any = None) -> Any:
    """The env a dataset was recorded in, for rollouts (CE) and its grid geometry; ``None`` when it cannot be made.

    :param dataset: a :class:`~sb3_mo2.data.sequences.SequenceDataset`
    :param env_id: an env id (or ``EnvSpec``) to use instead of the dataset's own spec
    :return: the env, or ``None`` (the dataset names no env, or it is not installed here: the metrics that need it
        do not apply, :func:`metric_applicability` says so)
    """
    from sb3_mo2.common.registration import make_env

    target = env_id
    if target is None:
        minari_dataset = getattr(dataset, "minari_dataset", None)
        target = getattr(minari_dataset, "env_spec", None) or getattr(dataset, "env_id", None)
    if target is None:
        return None
    try:
        return make_env(target)
    except Exception:  # an env of another machine (not installed, not registered): those metrics do not apply
        return None


def metric_applicability(
    options: Any, dataset: Any, env_id: Any = None, exploration_env_id: str | None = None
) -> dict[str, str]:
    """Which metric groups apply to these options and data, and why (what ``sb3-mo2 evaluate-options`` prints).

    :param options: the options
    :param dataset: their dataset (a ``SequenceDataset``)
    :param env_id: the source env to use instead of the dataset's
    :param exploration_env_id: the transfer task of the exploration metrics (default: the one known for the options'
        observation preset, if any)
    :return: group -> ``"applies: ..."`` or ``"does not apply: ..."``
    """
    from sb3_mo2.data.geometry import geometry_of
    from sb3_mo2.envs.exploration import default_exploration_env_id

    notes = {"switch rate, BC, p~T NLL": "applies: any dataset (held-out snippets)"}
    env = source_env(dataset, env_id or getattr(options, "env_id", None))
    position = _position_dims(options)
    try:
        if env is None:
            notes["CE(p~T), rollout durations"] = "does not apply: the dataset's env cannot be made here (not installed?)"
            notes["bottleneck lifts"] = "does not apply: no env to read a grid from"
        else:
            notes["CE(p~T), rollout durations"] = f"applies: rollouts in {getattr(env.spec, 'id', 'the source env')}"
            geometry = geometry_of(env)
            if geometry is None:
                notes["bottleneck lifts"] = "does not apply: the env offers no grid geometry (option_geometry() or a maze)"
            elif position is None:
                notes["bottleneck lifts"] = "does not apply: the observation spec names no position_dims"
            else:
                notes["bottleneck lifts"] = f"applies: {geometry.bottleneck_name} cells, position dims {list(position)}"
    finally:
        if env is not None:
            env.close()
    target = exploration_env_id or default_exploration_env_id(options)
    if target is None:
        notes["exploration depth, stalled options"] = (
            "does not apply: no transfer task with a grid is known for these options (pass exploration_env_id)"
        )
    elif position is None:
        notes["exploration depth, stalled options"] = "does not apply: the observation spec names no position_dims"
    else:
        notes["exploration depth, stalled options"] = f"applies: random controller in {target}"
    return notes


def _has_snippets(dataset: Any, split: str) -> bool:
    try:
        return dataset.num_snippets(split) > 0
    except ValueError:  # an empty split
        return False


def _held_out_batches(dataset: Any, batch_size: int, n_batches: int, seed: int, split: str) -> list[Any]:
    if split == "val":
        return dataset.validation_batches(batch_size, n_batches, seed=seed)
    rng = np.random.default_rng(seed)
    return [dataset.sample(batch_size, "train", generator=rng) for _ in range(n_batches)]


def format_metrics_table(rows: Mapping[str, Mapping[str, float]] | Sequence[Mapping[str, Any]], digits: int = 3) -> str:
    """A plain-text table of metrics, one row per run.

    :param rows: ``{run name: metrics dict}`` or a list of dicts that each have a ``"name"`` key
    :param digits: decimals shown
    :return: the table as a string (columns: the union of the metric names, in first-seen order)
    """
    if isinstance(rows, Mapping):
        items = [(str(name), dict(metrics)) for name, metrics in rows.items()]
    else:
        items = [(str(row.get("name", i)), {k: v for k, v in row.items() if k != "name"}) for i, row in enumerate(rows)]
    columns: list[str] = []
    for _, metrics in items:
        columns += [c for c in metrics if c not in columns]

    def fmt(value: Any) -> str:
        if isinstance(value, (float, np.floating)):
            return "nan" if math.isnan(value) else f"{value:.{digits}f}"
        return str(value)

    header = ["run", *columns]
    body = [[name, *(fmt(metrics.get(c, "")) for c in columns)] for name, metrics in items]
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = [" | ".join(h.ljust(w) for h, w in zip(header, widths)), "-+-".join("-" * w for w in widths)]
    lines += [" | ".join(cell.ljust(w) for cell, w in zip(row, widths)) for row in body]
    return "\n".join(lines)


def format_metrics_report(rows: Mapping[str, Mapping[str, float]], digits: int = 3, describe: bool = True) -> str:
    """The metrics of one or more runs as a narrow table: one line per metric, one column per run, and a short
    description of each metric (see ``docs/metrics.md``). Counts are shown as whole numbers when they are.

    :param rows: ``{run name: metrics dict}``
    :param digits: decimals shown for rates and log-likelihoods
    :param describe: add the description column
    :return: the table as a string
    """
    runs = [str(name) for name in rows]
    metrics: list[str] = []
    for values in rows.values():
        metrics += [m for m in values if m not in metrics]

    def fmt(metric: str, value: Any) -> str:
        if value is None or value == "":
            return "-"
        if isinstance(value, (int, np.integer)):
            return str(int(value))
        value = float(value)
        if math.isnan(value):
            return "nan"
        if metric in _COUNT_METRICS:
            return str(round(value)) if float(value).is_integer() else f"{value:.1f}"
        return f"{value:.{digits}f}"

    header = ["metric", *runs, *(["meaning"] if describe else [])]
    body = [
        [
            metric,
            *(fmt(metric, rows[name].get(metric)) for name in rows),
            *([METRIC_DESCRIPTIONS.get(metric, "")] if describe else []),
        ]
        for metric in metrics
    ]
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    lines = [" | ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip()]
    lines.append("-+-".join("-" * w for w in widths))
    lines += [" | ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in body]
    return "\n".join(lines)
