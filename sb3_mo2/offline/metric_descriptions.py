"""The one-line description of every metric column (``docs/metrics.md`` has the long form), importable without torch.

``sb3_mo2.offline.metrics`` re-exports :data:`METRIC_DESCRIPTIONS` for its tables, and ``sb3-mo2 evaluate-options
--help`` builds its column list from :func:`metrics_epilog`, so the table, the help text and the docs name the same
columns (``tests/test_data_safety.py`` checks the docs, ``tests/test_exploration_metrics.py`` the help text).
"""

from __future__ import annotations

import textwrap

#: One line per metric: what it measures and which way is better (docs/metrics.md has the long form). At most 74
#: characters each, so that the report of one run stays within 127 columns.
METRIC_DESCRIPTIONS: dict[str, str] = {
    "switch_rate": "switch probability per held-out step (lower: longer options)",
    "bc": "mean log-likelihood of the held-out actions (higher: better imitation)",
    "tran_nll": "p~T's NLL of where options end (lower: more predictable)",
    "junction_visit_share": "share of held-out states in a junction cell (the chance level)",
    "junction_termination_share": "share of the switch probability in junction cells (> visit share: good)",
    "junction_lift": "bottleneck lift: termination / visit share (> 1: switches at junctions)",
    "turn_visit_share": "share of held-out states in a turn cell (junction or corner; chance level)",
    "turn_termination_share": "share of the switch probability in turn cells (> visit share: good)",
    "turn_lift": "turn lift: termination / visit share (> 1: switches where paths turn)",
    "bc_capped": "HO2-lim: BC under the training switch cap (far below bc: a harsh cap)",
    "switch_rate_capped": "HO2-lim: switch rate under the training switch cap",
    "ce": "CE(p~T), per rollout episode (lower: more predictable options)",
    "transitions_per_episode": "option executions per rollout episode (mean; fewer: longer options)",
    "episode_length": "steps per rollout episode (mean; the cap unless episodes end earlier)",
    "rollout_switch_rate": "option switches per step in rollouts (near switch_rate: as on the data)",
    "exploration_depth": "random controller: mean deepest BFS distance from spawn (higher: explores)",
    "exploration_depth_max": "random controller: deepest BFS distance from spawn, best episode (higher)",
    "exploration_flip_fraction": "ant: random-controller episodes in which the ant flipped (lower; 0 best)",
    "stalled_options": "options moving < 5 cm in 50 steps without terminating (lower; 0 is best)",
    "stall_fraction": "share of single-option executions from spawn that stall (lower; 0 is best)",
}

#: The metric columns by where they are computed (the sections of docs/metrics.md), in table order.
METRIC_SECTIONS: dict[str, tuple[str, ...]] = {
    "posterior metrics, on held-out snippets of the dataset": (
        "switch_rate",
        "bc",
        "tran_nll",
        "junction_visit_share",
        "junction_termination_share",
        "junction_lift",
        "turn_visit_share",
        "turn_termination_share",
        "turn_lift",
    ),
    "rollout metrics, in the source maze (need p~T: a trainer checkpoint)": (
        "ce",
        "transitions_per_episode",
        "episode_length",
        "rollout_switch_rate",
    ),
    "exploration metrics, from the spawn of the transfer maze (--exploration-episodes, --stall-resets)": (
        "exploration_depth",
        "exploration_depth_max",
        "exploration_flip_fraction",
        "stalled_options",
        "stall_fraction",
    ),
    "trainer validation only (HO2-lim)": ("bc_capped", "switch_rate_capped"),
}


def metrics_epilog(width: int = 100) -> str:
    """A plain-text list of every metric column, by section, with its description (the ``--help`` epilog).

    :param width: wrap the descriptions to this many characters per line
    :return: the text (keep its line breaks: use ``argparse.RawDescriptionHelpFormatter``)
    """
    name_width = max(len(name) for name in METRIC_DESCRIPTIONS) + 2
    lines = textwrap.wrap(
        "metric columns (one row each in the table; the repository's docs/metrics.md defines them, with reference values):",
        width,
    )
    for section, names in METRIC_SECTIONS.items():
        lines += ["", *textwrap.wrap(f"{section}:", width, subsequent_indent="  ", break_on_hyphens=False)]
        for name in names:
            wrapped = textwrap.wrap(METRIC_DESCRIPTIONS[name], max(20, width - name_width - 2), break_on_hyphens=False)
            lines.append(f"  {name.ljust(name_width)}{wrapped[0]}")
            lines += [" " * (name_width + 2) + more for more in wrapped[1:]]
    return "\n".join(lines)


__all__ = ["METRIC_DESCRIPTIONS", "METRIC_SECTIONS", "metrics_epilog"]
