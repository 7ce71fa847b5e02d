"""The earlier home of :mod:`sb3_mo2.common.outputs` (checked, atomic output files), kept as a re-export."""

from sb3_mo2.common.outputs import (
    OutputError,
    atomic_torch_save,
    check_free_space,
    check_output_dir,
    check_output_file,
    first_line,
    periodic_checkpoints,
    prune_checkpoints,
)

__all__ = [
    "OutputError",
    "atomic_torch_save",
    "check_free_space",
    "check_output_dir",
    "check_output_file",
    "first_line",
    "periodic_checkpoints",
    "prune_checkpoints",
]
