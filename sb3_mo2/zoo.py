"""rl-zoo3 launcher with MPO and HO2Online registered: ``python -m sb3_mo2.zoo train|enjoy [rl-zoo3 arguments]``.

rl-zoo3 builds its ``--algo`` choices from its ``ALGOS`` dict when the script parses its arguments, so the only
way to add an algorithm is to put it in that dict first; this module does that (``"mpo"`` -> ``sb3_mo2.MPO``,
``"ho2online"`` -> ``sb3_mo2.HO2Online``), imports ``sb3_mo2`` so that the transfer envs are registered, and then runs
rl-zoo3's own ``train`` or ``enjoy``. ``--algo`` defaults to ``mpo``, and for ``train`` ``--conf-file`` defaults to the
project's file of that algorithm, ``zoo_configs/<algo>.yml`` (``sb3_mo2/configs/<algo>.yml`` inside the package: in a
clone a link to ``zoo_configs/``, in a wheel the file itself), so the launcher works from a wheel too.
Needs rl-zoo3: ``pip install "sb3-mo2[zoo]"``.

Example::

    python -m sb3_mo2.zoo train --env CartPole-v1 --seed 0
    python -m sb3_mo2.zoo enjoy --env CartPole-v1 -f logs/ --deterministic --no-render -n 5000
    python -m sb3_mo2.zoo train --algo ho2online --env Pendulum-v1 --seed 0
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sb3_mo2.common.configs import CONFIG_DIR

#: The ``--conf-file`` used for ``train`` when none is given: the project's rl-zoo3 hyperparameters for MPO.
DEFAULT_CONFIG = CONFIG_DIR / "mpo.yml"

_COMMANDS = ("train", "enjoy")


def register_with_rl_zoo() -> None:
    """Add ``"mpo"`` and ``"ho2online"`` to rl-zoo3's ``ALGOS`` (shared by its train, enjoy and experiment manager) and
    register the envs."""
    import rl_zoo3.utils

    import sb3_mo2  # noqa: F401  (registers sb3_mo2/PointMazeTransfer-v0 and sb3_mo2/AntMazeTransfer-v0)
    from sb3_mo2.common.registration import ensure_robotics_registered
    from sb3_mo2.ho2_online import HO2Online
    from sb3_mo2.mpo import MPO

    ensure_robotics_registered()  # so that PointMaze_Large-v3 and friends resolve too
    rl_zoo3.utils.ALGOS["mpo"] = MPO
    rl_zoo3.utils.ALGOS["ho2online"] = HO2Online


def _flag_value(args: Sequence[str], *names: str) -> str | None:
    for i, arg in enumerate(args):
        for name in names:
            if arg == name and i + 1 < len(args):
                return args[i + 1]
            if arg.startswith(name + "="):
                return arg.split("=", 1)[1]
    return None


def _has_flag(args: Sequence[str], *names: str) -> bool:
    return any(arg == name or arg.startswith(name + "=") for arg in args for name in names)


def main(argv: Sequence[str] | None = None) -> None:
    """Run rl-zoo3's ``train`` or ``enjoy`` with MPO and HO2Online available.

    :param argv: ``[command, *rl-zoo3 arguments]`` (default: ``sys.argv[1:]``)
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in _COMMANDS:
        raise SystemExit(f"usage: python -m sb3_mo2.zoo {{{'|'.join(_COMMANDS)}}} [rl-zoo3 arguments]  (got {args[:1]})")
    command, rest = args[0], args[1:]
    try:
        import rl_zoo3  # noqa: F401
    except ImportError:
        raise SystemExit('python -m sb3_mo2.zoo needs rl-zoo3, which is not installed: pip install "sb3-mo2[zoo]"') from None
    register_with_rl_zoo()
    if not _has_flag(rest, "--algo"):
        rest = ["--algo", "mpo", *rest]
    config = CONFIG_DIR / f"{_flag_value(rest, '--algo')}.yml"
    if command == "train" and not _has_flag(rest, "--conf-file", "-conf", "--conf") and config.is_file():
        rest = [*rest, "--conf-file", str(config)]

    sys.argv = [f"rl_zoo3 {command}", *rest]
    if command == "train":
        from rl_zoo3.train import train

        train()
    else:
        _allow_enjoy_without_requests()
        from rl_zoo3.enjoy import enjoy

        enjoy()


def _allow_enjoy_without_requests() -> None:
    """rl-zoo3's enjoy imports its Hugging Face downloader, which needs ``requests``; without it, stub the downloader.

    The downloader is only used when no local model is found, so local ``enjoy`` works unchanged.
    """
    import importlib.util
    import types

    if importlib.util.find_spec("requests") is not None or "rl_zoo3.load_from_hub" in sys.modules:
        return

    def download_from_hub(*args: object, **kwargs: object) -> None:
        raise ModuleNotFoundError("downloading a model from the Hugging Face hub needs `pip install requests`")

    stub = types.ModuleType("rl_zoo3.load_from_hub")
    stub.download_from_hub = download_from_hub  # type: ignore[attr-defined]
    sys.modules["rl_zoo3.load_from_hub"] = stub


if __name__ == "__main__":
    main()
