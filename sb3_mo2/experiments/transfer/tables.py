"""The markdown table of aggregated transfer runs (``sb3-mo2 transfer summarise``)."""

from __future__ import annotations

from typing import Any

__all__ = ["format_mean_std", "markdown_table"]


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

    :param table: from :func:`~sb3_mo2.experiments.transfer.aggregation.aggregate`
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
