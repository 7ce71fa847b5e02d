"""The ``sb3-mo2`` command line: ``collect``, ``record``, ``quickstart``, ``train-options`` and ``evaluate-options`` (and
``transfer``, ``sweep``, which hand over to their own parsers).

One module per command or group of commands (:mod:`~sb3_mo2.cli.collect`: ``collect`` and ``record``;
:mod:`~sb3_mo2.cli.quickstart`; :mod:`~sb3_mo2.cli.train_options`; :mod:`~sb3_mo2.cli.evaluate_options`), what they
share in :mod:`~sb3_mo2.cli.common`, and the parser and :func:`main` in :mod:`~sb3_mo2.cli.dispatch`.

Building the parser imports nothing heavy (no torch, no Minari): each command imports what it needs when it runs.
Every output path is checked before the long part of a command starts (collection, training), and results of an
earlier run are only replaced with ``--overwrite``.
"""

from __future__ import annotations

from sb3_mo2.cli.dispatch import build_parser, main
from sb3_mo2.cli.quickstart import QUICKSTART_CONFIG, QUICKSTART_TRAINER_SETTINGS, quickstart_trainer_settings
from sb3_mo2.common.collectors import COLLECTORS

__all__ = [
    "DEFAULT_POINTMAZE_DATASET_ID",
    "QUICKSTART_CONFIG",
    "QUICKSTART_TRAINER_SETTINGS",
    "build_parser",
    "main",
    "quickstart_trainer_settings",
]

#: the point maze collector's dataset id (the registry imports no collector, so `sb3-mo2 --help` stays fast)
DEFAULT_POINTMAZE_DATASET_ID = COLLECTORS["pointmaze-large"].dataset_id
