"""Output files that are checked before a long job starts and written so that a failure loses nothing.

- :func:`check_output_dir` / :func:`check_output_file`: before training or collecting, make sure a directory can be
  created and written (a probe file is created and removed, which catches read-only mounts and pseudo file systems
  such as ``/proc``), that a path is not under a regular file, and that an existing result is only replaced on request.
- :func:`atomic_torch_save`: ``torch.save`` to a temporary file next to the target, then ``os.replace``; on any
  failure the temporary file is removed and the error names the file and the reason in one line.
- :func:`periodic_checkpoints` / :func:`prune_checkpoints`: the trainer's periodic checkpoints of a run name
  (``<name>_checkpoint_<step>_steps.pt``), and keeping only the latest N of them.

This module imports torch only inside :func:`atomic_torch_save`, so that the command line's parser stays fast.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
from pathlib import Path
from typing import Any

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


class OutputError(OSError):
    """An output path that cannot be written (or a write that failed); the message is one line."""


def first_line(exc: BaseException) -> str:
    """The first non-empty line of an exception's message (torch's writer errors span several lines).

    :param exc: the exception
    """
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    for line in str(exc).splitlines():
        if line.strip():
            return line.strip()
    return type(exc).__name__


def check_output_dir(directory: str | os.PathLike, what: str = "output directory", create: bool = True) -> Path:
    """Check that files can be written in ``directory``, creating it (with parents) if ``create``.

    Without ``create`` nothing is left on disk: the probe goes into the nearest existing parent, where the missing
    folders would be created later.

    :param directory: the directory
    :param what: how to name it in error messages (e.g. ``"--output-dir"``)
    :param create: create the directory now
    :return: the directory as a :class:`~pathlib.Path`
    :raises OutputError: when a part of the path is a file, or the directory cannot be created or written
    """
    path = Path(directory)
    existing = Path(".")
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{what} {os.fspath(path)!r} cannot be created: {os.fspath(parent)!r} is a file")
            existing = parent
            break
    if create:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{what} {os.fspath(path)!r} cannot be created: {first_line(exc)}") from None
        existing = path
    probe = existing / f".sb3_mo2_write_probe_{os.getpid()}"
    try:
        with open(probe, "wb") as handle:
            handle.write(b"0")
    except OSError as exc:
        where = "" if existing == path else f" (its existing parent {os.fspath(existing)!r} is not)"
        raise OutputError(f"{what} {os.fspath(path)!r} is not writable{where}: {first_line(exc)}") from None
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
    return path


def check_output_file(
    path: str | os.PathLike, what: str = "output file", overwrite: bool = True, overwrite_hint: str = "--overwrite"
) -> Path:
    """Check that ``path`` can be written: its directory is writable, it is not a directory, and (unless
    ``overwrite``) it does not exist yet.

    :param path: the file to be written later
    :param what: how to name it in error messages (e.g. ``"--save-path"``)
    :param overwrite: allow replacing an existing file
    :param overwrite_hint: what the user passes to allow replacing (named in the error)
    :return: the path as a :class:`~pathlib.Path`
    :raises OutputError: when the file cannot be written
    :raises FileExistsError: when it exists and ``overwrite`` is false
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {os.fspath(path)!r} is a directory, not a file")
    try:
        check_output_dir(path.parent, what="directory", create=False)
    except OutputError as exc:
        raise OutputError(f"{what} {os.fspath(path)!r} cannot be written: {exc}") from None
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"{what} {os.fspath(path)!r} exists already (an earlier run's result); pass {overwrite_hint} to replace it"
        )
    return path


def check_free_space(directory: str | os.PathLike, needed_bytes: int, what: str = "output") -> None:
    """Raise when the file system of ``directory`` has less than ``needed_bytes`` free.

    :param directory: an existing directory
    :param needed_bytes: the bytes the outputs will take (an estimate)
    :param what: how to name the outputs in the error
    """
    try:
        free = shutil.disk_usage(directory).free
    except OSError:  # unknown: let the write itself report
        return
    if free < needed_bytes:
        raise OutputError(
            f"not enough free space for the {what} in {os.fspath(directory)!r}: "
            f"{free / 1e6:.2f} MB free, about {needed_bytes / 1e6:.2f} MB needed"
        )


def _space_hint(path: str) -> str:
    """`` (disk full: N kB free)`` when the file system of ``path`` is (nearly) full, else nothing."""
    try:
        free = shutil.disk_usage(os.path.dirname(os.path.abspath(path))).free
    except OSError:
        return ""
    return f" (disk full? {free / 1e3:.0f} kB free there)" if free < 10_000_000 else ""


def atomic_torch_save(payload: Any, path: str | os.PathLike, what: str = "file") -> str:
    """``torch.save`` to ``<path>.tmp<pid>`` and ``os.replace`` it onto ``path``; nothing is left behind on failure.

    :param payload: what to save
    :param path: the destination
    :param what: how to name the file in the error (e.g. ``"trainer checkpoint"``)
    :return: ``path`` as a string
    :raises OutputError: one line naming the file and the reason (disk full, not writable, ...)
    """
    import torch

    path = os.fspath(path)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        torch.save(payload, tmp)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise OutputError(f"could not write the {what} {path!r}: {first_line(exc)}{_space_hint(path)}") from exc
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise
    return path


def periodic_checkpoints(directory: str | os.PathLike, run_name: str) -> list[tuple[int, Path]]:
    """The periodic checkpoints ``<run_name>_checkpoint_<step>_steps.pt`` in ``directory``, oldest first.

    :param directory: the checkpoint directory (missing: no checkpoints)
    :param run_name: the trainer's run name (``tb_log_name``, by default the method)
    :return: ``(step, path)`` pairs sorted by step
    """
    directory = Path(directory)
    if not directory.is_dir():
        return []
    pattern = re.compile(rf"{re.escape(run_name)}_checkpoint_(\d+)_steps\.pt")
    found = [(int(m.group(1)), path) for path in directory.iterdir() if (m := pattern.fullmatch(path.name))]
    return sorted(found)


def prune_checkpoints(directory: str | os.PathLike, run_name: str, keep: int, up_to_step: int) -> list[Path]:
    """Delete all but the ``keep`` latest periodic checkpoints of ``run_name`` at steps up to ``up_to_step``.

    Checkpoints beyond ``up_to_step`` (an earlier, longer run that this one is writing over) are left alone.

    :param directory: the checkpoint directory
    :param run_name: the trainer's run name
    :param keep: how many to keep (>= 1)
    :param up_to_step: the current step of the run
    :return: the deleted paths
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    candidates = [path for step, path in periodic_checkpoints(directory, run_name) if step <= up_to_step]
    deleted = []
    for path in candidates[:-keep]:
        with contextlib.suppress(OSError):  # a checkpoint that cannot be deleted costs disk space, not the run
            path.unlink()
            deleted.append(path)
    return deleted
