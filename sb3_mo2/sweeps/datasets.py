"""The datasets of an offline sweep: checked before any trial starts, and made where the sweep file says how.

A sweep file may say how to make a dataset that is missing (a collector of ``sb3-mo2 collect`` and its flags)::

    datasets:
      sb3_mo2_test/pointmaze-tiny-v0: {collect: pointmaze-large, steps: 20000, seed: 0, noise: 0.5}

so that it runs on a fresh machine, where no Minari dataset exists yet. On this machine the sweep makes such datasets
before Ray starts and refuses, in one line naming each and the command that makes it, a dataset that is missing and
has no recipe; on a cluster (``--address``) each trial makes its own where it runs (under a lock, so that trials on
one node collect it once).
"""

from __future__ import annotations

import hashlib
import os
import shlex
import tempfile
from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = ["RECIPE_KEYS", "check_recipes", "collect_command", "ensure_datasets", "missing_datasets"]

#: The keys of a dataset recipe: the collector (``sb3-mo2 collect`` NAME), then its flags.
RECIPE_KEYS = ("collect", "steps", "seed", "noise", "max_episode_steps")
_INT_KEYS = ("steps", "seed", "max_episode_steps")


def check_recipes(datasets: Any, fail: Callable[[str], Any]) -> dict[str, dict[str, Any]]:
    """The ``datasets`` entry of a sweep file, checked (no collector module is imported).

    :param datasets: dataset id -> recipe (None: none)
    :param fail: called with a one-line message for a bad entry (it raises)
    :return: dataset id -> recipe
    """
    from sb3_mo2.common.collectors import COLLECTORS

    if datasets is None:
        return {}
    if not isinstance(datasets, Mapping):
        fail(f"datasets must map a Minari id to how to make it ({{collect: NAME, steps: N, ...}}), got {datasets!r}")
    checked: dict[str, dict[str, Any]] = {}
    for dataset_id, recipe in datasets.items():
        where = f"datasets: {dataset_id}"
        if not isinstance(recipe, Mapping) or "collect" not in recipe:
            fail(f"{where}: needs a collector, e.g. {{collect: pointmaze-large, steps: 20000, seed: 0}}, got {recipe!r}")
        unknown = sorted(set(recipe) - set(RECIPE_KEYS))
        if unknown:
            fail(f"{where}: unknown key(s) {unknown}; allowed: {', '.join(RECIPE_KEYS)}")
        if recipe["collect"] not in COLLECTORS:
            fail(f"{where}: no collector {recipe['collect']!r}; supported: {', '.join(sorted(COLLECTORS))}")
        for key in _INT_KEYS:
            value, minimum = recipe.get(key), 0 if key == "seed" else 1
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < minimum):
                fail(f"{where}: {key} must be an integer >= {minimum}, got {value!r}")
        noise = recipe.get("noise")
        if noise is not None and (isinstance(noise, bool) or not isinstance(noise, (int, float)) or noise < 0):
            fail(f"{where}: noise must be a number >= 0, got {noise!r}")
        checked[str(dataset_id)] = dict(recipe)
    return checked


def collect_command(dataset_id: str, recipe: Mapping[str, Any] | None = None) -> str:
    """The ``sb3-mo2 collect`` command that makes a dataset.

    :param dataset_id: the Minari id
    :param recipe: its recipe (None: the collector whose default dataset it is, else the point maze's at 1M steps)
    """
    from sb3_mo2.common.collectors import COLLECTORS

    if recipe is None:
        name = next((n for n, spec in COLLECTORS.items() if spec.dataset_id == dataset_id), "pointmaze-large")
        recipe = {"collect": name, "steps": 1_000_000, "seed": 0}
    parts = ["sb3-mo2", "collect", str(recipe["collect"])]
    for key in ("steps", "seed", "noise", "max_episode_steps"):
        if recipe.get(key) is not None:
            parts += [f"--{key.replace('_', '-')}", f"{recipe[key]:g}" if key == "noise" else str(recipe[key])]
    return shlex.join([*parts, "--dataset-id", dataset_id])


def missing_datasets(dataset_ids: Sequence[str]) -> list[str]:
    """The ids among ``dataset_ids`` that are not in the local Minari root (``MINARI_DATASETS_PATH``), sorted."""
    import minari

    local = set(minari.list_local_datasets())
    return sorted({str(d) for d in dataset_ids} - local)


def _collect(dataset_id: str, recipe: Mapping[str, Any], verbose: bool) -> None:
    """Collect one dataset under a lock of this machine, unless another process made it meanwhile."""
    import fcntl

    from sb3_mo2.common.collectors import collect
    from sb3_mo2.data.collect import datasets_root

    root = datasets_root()
    key = hashlib.sha256(f"{os.path.realpath(root)}\n{dataset_id}".encode()).hexdigest()[:16]
    lock = os.path.join(tempfile.gettempdir(), f"sb3_mo2_collect_{key}.lock")
    with open(lock, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        if not missing_datasets([dataset_id]):
            return
        if verbose:
            print(f"{dataset_id} is not in {root}: making it ({collect_command(dataset_id, recipe)})", flush=True)
        kwargs: dict[str, Any] = {"dataset_id": dataset_id, "progress_bar": False}
        for key, argument in (("steps", "n_steps"), ("seed", "seed"), ("noise", "noise"), ("max_episode_steps", None)):
            if recipe.get(key) is not None:
                kwargs[argument or key] = recipe[key]
        collect(str(recipe["collect"]), **kwargs)


def ensure_datasets(
    dataset_ids: Sequence[str], recipes: Mapping[str, Mapping[str, Any]] | None = None, verbose: bool = True
) -> list[str]:
    """Make the missing datasets that have a recipe; refuse the missing ones without, in one line.

    :param dataset_ids: the datasets the trials train on
    :param recipes: dataset id -> how to make it (a sweep file's ``datasets``)
    :param verbose: print a line for each dataset made
    :return: the ids of the datasets made
    :raises ~sb3_mo2.data.datasets.DatasetNotFoundError: datasets that are missing and have no recipe (all of them
        named, with the commands that make them), before any is made
    """
    from sb3_mo2.data.collect import datasets_root
    from sb3_mo2.data.datasets import DatasetNotFoundError

    recipes = recipes or {}
    missing = missing_datasets(dataset_ids)
    unmade = [d for d in missing if d not in recipes]
    if unmade:
        names = ", ".join(repr(d) for d in unmade)
        verb = "is" if len(unmade) == 1 else "are"
        commands = "; ".join(collect_command(d) for d in unmade)
        raise DatasetNotFoundError(
            f"Minari dataset{'s' * (len(unmade) > 1)} {names} {verb} not in {datasets_root()} (MINARI_DATASETS_PATH "
            f"sets the folder); collect {'it' if len(unmade) == 1 else 'them'} first with: {commands} (or add a "
            "recipe under datasets: in the sweep file)"
        )
    for dataset_id in missing:
        _collect(dataset_id, recipes[dataset_id], verbose)
    return missing
