"""The options file format: its tags and versions, plain-Python metadata, and loading a torch file safely.

:class:`~sb3_mo2.options.policy.OptionPolicy` writes and reads this format (``to_payload`` / ``from_payload``);
trainer checkpoints (:mod:`sb3_mo2.offline.trainer`) hold an options payload and share :func:`load_torch_file`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

__all__ = ["CHECKPOINT_FORMAT", "OPTIONS_FORMAT", "OPTIONS_FORMAT_VERSION", "load_torch_file", "to_safe_metadata"]

OPTIONS_FORMAT = "sb3_mo2.options"
OPTIONS_FORMAT_VERSION = 4
# version 2 added pi^L's ``likelihood`` and ``mean_range``; version 3 pi^L's torso, inputs and std mode and
# ``execute_mean``; version 4 the ``observation_spec`` of options trained on any observation space (the two maze
# presets keep version <= 3's ``state_layout``) and the categorical pi^L of Discrete actions (``action_type``). A file
# is written with the lowest version that holds its settings (the paper's Gaussian model is version 1, without those
# keys), so that older sb3-mo2 releases keep loading what they can represent
# trainer checkpoints hold an options payload under "options"; OptionPolicy.load accepts them too
CHECKPOINT_FORMAT = "sb3_mo2.offline_checkpoint"


def to_safe_metadata(value: Any) -> Any:
    """Turn a value into plain Python types that ``torch.load(weights_only=True)`` accepts (numpy -> lists/floats)."""
    if isinstance(value, Mapping):
        return {str(k): to_safe_metadata(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_safe_metadata(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().tolist()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def load_torch_file(path: str | os.PathLike, device: str | torch.device = "cpu") -> dict[str, Any]:
    """``torch.load`` with ``weights_only=True`` (nothing in the file is executed); a file that cannot be an sb3-mo2
    file gets one line that names it and says what is wrong with it (empty, text, truncated, not a torch file, ...).

    :param path: the file
    :param device: where to map the tensors
    :return: the loaded dict
    :raises FileNotFoundError: when there is no such file
    :raises ValueError: ``'<path>' is not an sb3-mo2 file: <what is wrong>``
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path!r}")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except OSError:  # unreadable (permissions, I/O): the OS's one-line message names the file
        raise
    except Exception as exc:  # pickle, zip and unsupported-global errors, whose torch messages span many lines
        import re

        size = os.path.getsize(path)
        with open(path, "rb") as handle:
            head = handle.read(64)
        text = None
        for cut in range(4):  # the 64 bytes may end inside a multi-byte character
            try:
                text = head[: len(head) - cut].decode("utf-8")
                break
            except UnicodeDecodeError:
                continue
        unsafe = re.search(r"GLOBAL ([\w.]+)", str(exc))
        if size == 0:
            problem = "the file is empty (0 bytes)"
        elif unsafe:
            problem = (
                f"it holds a Python object of type {unsafe.group(1)}, which sb3-mo2 files never do "
                "(not loaded: unpickling it could run arbitrary code)"
            )
        elif head.startswith(b"PK\x03\x04"):
            problem = f"it is a torch file (zip archive) that is truncated or corrupted ({size} bytes): copy or write it again"
        elif text is not None and all(c.isprintable() or c in "\t\r\n" for c in text):
            problem = f"it is a text file, not a torch file (it starts with {text.strip()[:30]!r})"
        else:
            problem = f"it is not a torch file ({size} bytes that are neither a torch zip archive nor text)"
        raise ValueError(f"{path!r} is not an sb3-mo2 file: {problem}") from None
    if not isinstance(payload, dict):
        raise ValueError(f"{path!r} is not an sb3-mo2 file: it holds a {type(payload).__name__}, not a dict")
    return payload
