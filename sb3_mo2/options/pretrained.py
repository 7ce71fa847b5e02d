"""Options trained by the project and shipped with the package, addressed as ``"pretrained:<name>"``.

``OptionEnv(env, "pretrained:pointmaze_mo2")`` (and an rl-zoo3 ``env_wrapper`` entry with that string) loads
``sb3_mo2/options/pretrained/<name>.pt``. Each file's ``metadata`` records how it was trained; the files and the
commands that reproduce them are listed in ``sb3_mo2/options/pretrained/README.md``.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Where the packaged options files live.
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"

#: The prefix that marks a packaged options name instead of a file path.
PRETRAINED_PREFIX = "pretrained:"


def list_pretrained() -> list[str]:
    """The names of the packaged options files (without the ``.pt`` suffix)."""
    return sorted(path.stem for path in PRETRAINED_DIR.glob("*.pt"))


def resolve_options_path(path: str | os.PathLike[str]) -> Path:
    """A file path for an options argument: ``"pretrained:<name>"`` becomes the packaged file, anything else stays.

    :param path: a path, or ``"pretrained:<name>"`` with a name from :func:`list_pretrained`
    :raises FileNotFoundError: for an unknown packaged name (the message lists the known ones)
    """
    text = os.fspath(path)
    if not text.startswith(PRETRAINED_PREFIX):
        return Path(text)
    name = text[len(PRETRAINED_PREFIX) :]
    candidate = PRETRAINED_DIR / f"{name}.pt"
    if not candidate.is_file():
        raise FileNotFoundError(f"no packaged options named {name!r}; available: {', '.join(list_pretrained()) or 'none'}")
    return candidate


__all__ = ["PRETRAINED_DIR", "PRETRAINED_PREFIX", "list_pretrained", "resolve_options_path"]
