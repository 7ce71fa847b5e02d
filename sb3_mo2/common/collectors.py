"""The registry of dataset collectors behind ``sb3-mo2 collect <name>`` (no torch, no gymnasium until one runs).

A collector is named by an entry point string, as gymnasium names env constructors, so that the registry imports no
collector module: ``sb3_mo2.data.collect`` (the point maze) and ``sb3_mo2.ant.collect`` (the ant maze, which builds
on the point maze's helpers) register here and neither imports the other's dispatcher. Another package can add its
own with :func:`register_collector`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

__all__ = ["COLLECTORS", "CollectorSpec", "collect", "collector", "register_collector"]


@dataclass(frozen=True)
class CollectorSpec:
    """One collector of ``sb3-mo2 collect``.

    :param name: the command-line name, e.g. ``pointmaze-large``
    :param entry_point: ``"module:function"``; the function takes the collector's keyword arguments and returns
        the Minari dataset it wrote
    :param env_id: the source env the data come from
    :param dataset_id: the Minari id it writes by default
    :param noise: its default std of the Gaussian action noise
    """

    name: str
    entry_point: str
    env_id: str
    dataset_id: str
    noise: float

    def load(self) -> Any:
        """The collector function (imports its module)."""
        module, _, function = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), function)


#: name -> spec, in registration order
COLLECTORS: dict[str, CollectorSpec] = {}


def register_collector(name: str, entry_point: str, env_id: str, dataset_id: str, noise: float) -> CollectorSpec:
    """Add (or replace) a collector; see :class:`CollectorSpec` for the parameters.

    :return: the spec
    :raises ValueError: an entry point without ``module:function``
    """
    if ":" not in entry_point:
        raise ValueError(f"collector {name!r}: entry_point must be 'module:function', got {entry_point!r}")
    spec = CollectorSpec(name, entry_point, env_id, dataset_id, float(noise))
    COLLECTORS[name] = spec
    return spec


def collector(name: str) -> CollectorSpec:
    """The spec of a collector.

    :param name: its command-line name
    :raises ValueError: no collector has that name (the message lists them)
    """
    if name not in COLLECTORS:
        raise ValueError(f"no collector for {name!r}; supported: {', '.join(sorted(COLLECTORS))}")
    return COLLECTORS[name]


def collect(name: str, **kwargs: Any) -> Any:
    """Run the collector of that name.

    :param name: one of :data:`COLLECTORS`
    :param kwargs: passed to the collector
    :return: the Minari dataset it wrote
    """
    return collector(name).load()(**kwargs)


register_collector(
    "pointmaze-large",
    "sb3_mo2.data.collect:collect_pointmaze_dataset",
    env_id="PointMaze_Large-v3",
    dataset_id="sb3_mo2/pointmaze-large-v0",
    noise=0.5,
)
register_collector(
    "antmaze-large-diverse",
    "sb3_mo2.ant.collect:collect_antmaze_dataset",
    env_id="AntMaze_Large_Diverse_GR-v5",
    dataset_id="sb3_mo2/antmaze-large-diverse-v0",
    noise=0.1,
)
register_collector(
    "fourrooms",
    "sb3_mo2.fourrooms.collect:collect_fourrooms_dataset",
    env_id="sb3_mo2/FourRooms-v0",
    dataset_id="sb3_mo2/fourrooms-v0",
    noise=0.1,
)
