"""Hindsight heading labels: a data-only signal that gives each option a direction of travel (beyond the paper).

On AntMaze the paper's objective at CPU compute learns options that carry almost no heading (the mutual information
between option and direction of travel is ~0.005 nats): pi^L can predict the walker's action from the state alone,
so nothing makes the posterior split the data by where the ant is going. The data say where it went, though: the
displacement of x, y over the next ``horizon`` steps (HIQL's subgoal spacing is 25 steps) is in the dataset's states.
Binned into M compass sectors it labels each step with a heading, without any privileged information (VALOR and
DIAYN decode skills from state changes in the same spirit).

Uses, all in :class:`~sb3_mo2.offline.trainer.OfflineOptionTrainer` and off by default:

- a warm start: for the first steps, option k's pi^L is cloned on the steps labelled k (the other losses off);
- a label term kept in the options loss, ``weight * mean log pi^L(a_t | s_t, o = label_t)`` over the labelled steps,
  constant or decaying linearly to 0. A warm start alone is washed out by the paper's objective within ~1500 steps;
  a term of weight 1 holds the heading (0.3-0.4 nats on AntMaze at 6000 steps, benchmarks/RESULTS.md);
- the same labels for pi^C and beta: ``mean log pi^C(label_t | s_t)`` (pi^C learns which headings the data takes
  where, so the ``controller`` availability rule of :mod:`sb3_mo2.options.availability` keeps a controller from
  starting an option into a wall) and the log-likelihood of "the heading changed" under beta,
  ``beta(s_t, o = label_{t-1})`` against ``[label_t != label_{t-1}]`` (options hand back control where the data turns).

Sector k is centred on the angle ``2 pi k / M`` (for M = 4: 0 east, 1 north, 2 west, 3 south, north being +y).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = [
    "HEADING_STILL_DISTANCE",
    "heading_controller_log_likelihood",
    "heading_label_log_likelihood",
    "heading_labels",
    "heading_termination_log_likelihood",
]

#: displacements shorter than this (env units: metres in both mazes) over the horizon get no label
HEADING_STILL_DISTANCE = 0.05


def heading_labels(
    xy: torch.Tensor, horizon: int, num_sectors: int, still_distance: float = HEADING_STILL_DISTANCE
) -> torch.Tensor:
    """The compass sector of ``xy[:, t + horizon] - xy[:, t]`` for every step of snippets ``[B, T, 2]``.

    :param xy: positions ``[B, T, 2]`` (unnormalised)
    :param horizon: steps ahead (>= 1)
    :param num_sectors: M, the number of sectors (one per option)
    :param still_distance: shorter displacements get no label
    :return: long ``[B, T]``: the sector in ``[0, M)``, or -1 where ``t + horizon`` lies beyond the snippet or the
        agent moved less than ``still_distance``
    """
    if xy.ndim != 3 or xy.shape[-1] != 2:
        raise ValueError(f"xy must have shape [B, T, 2], got {tuple(xy.shape)}")
    if horizon < 1 or num_sectors < 1:
        raise ValueError(f"need horizon >= 1 and num_sectors >= 1, got {horizon} and {num_sectors}")
    batch, seq_len, _ = xy.shape
    labels = torch.full((batch, seq_len), -1, dtype=torch.long, device=xy.device)
    if seq_len <= horizon:
        return labels
    d = (xy[:, horizon:] - xy[:, :-horizon]).double()
    angle = torch.atan2(d[..., 1], d[..., 0])  # (-pi, pi], 0 = east, pi / 2 = north
    width = 2 * math.pi / num_sectors
    sector = torch.remainder(torch.round(angle / width), num_sectors).long()
    moving = torch.linalg.vector_norm(d, dim=-1) >= still_distance
    labels[:, : seq_len - horizon] = torch.where(moving, sector, torch.full_like(sector, -1))
    return labels


def heading_label_log_likelihood(log_pi_low: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean of ``log pi^L(a_t | s_t, o = label_t)`` over the labelled steps (0 when no step has a label).

    :param log_pi_low: ``[B, T, M]`` the dataset actions' log-likelihood under each option
    :param labels: long ``[B, T]`` from :func:`heading_labels` (-1: no label)
    """
    if labels.shape != log_pi_low.shape[:-1]:
        raise ValueError(f"labels {tuple(labels.shape)} do not match log_pi_low {tuple(log_pi_low.shape)}")
    labelled = labels >= 0
    picked = log_pi_low.gather(-1, labels.clamp(min=0).unsqueeze(-1)).squeeze(-1)
    count = labelled.sum()
    return torch.where(labelled, picked, torch.zeros_like(picked)).sum() / count.clamp(min=1).to(picked.dtype)


def heading_controller_log_likelihood(controller_logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean of ``log pi^C(o = label_t | s_t)`` over the labelled steps (0 when none).

    :param controller_logits: ``[B, T, M]`` pi^C's logits
    :param labels: long ``[B, T]`` (-1: no label)
    """
    return heading_label_log_likelihood(torch.log_softmax(controller_logits, dim=-1), labels)


def heading_termination_log_likelihood(termination_logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean Bernoulli log-likelihood of ``[label_t != label_{t-1}]`` under ``beta(s_t, o = label_{t-1})``, over the
    steps t >= 1 whose label and previous label both exist (0 when none).

    :param termination_logits: ``[B, T, M]`` beta's logits (``beta(s_t, o)``: o, active at t-1, ends on reaching s_t)
    :param labels: long ``[B, T]`` (-1: no label)
    """
    if labels.shape != termination_logits.shape[:-1]:
        raise ValueError(f"labels {tuple(labels.shape)} do not match termination_logits {tuple(termination_logits.shape)}")
    previous, current = labels[:, :-1], labels[:, 1:]
    counted = (previous >= 0) & (current >= 0)
    logits = termination_logits[:, 1:].gather(-1, previous.clamp(min=0).unsqueeze(-1)).squeeze(-1)
    changed = (previous != current).to(logits.dtype)
    log_lik = changed * F.logsigmoid(logits) + (1.0 - changed) * F.logsigmoid(-logits)
    count = counted.sum().clamp(min=1).to(logits.dtype)
    return torch.where(counted, log_lik, torch.zeros_like(log_lik)).sum() / count
