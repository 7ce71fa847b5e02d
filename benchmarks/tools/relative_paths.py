"""Make the commands recorded in result files rerunnable: machine-local paths become repository-relative ones.

A result file records the command that wrote it (``command``, ``argv``, ``cwd``; ``info_command`` / ``depth_command``
in some rows; ``source`` in sweep summaries). Run on the project's machine, those name folders that exist only there
(``/work/...``, ``/tmp/...``). This rewrites, in those fields only, every such path:

- ``cwd`` becomes ``.`` (the commands run from the repository root);
- the ``--json`` output of a file's own command becomes that file's path in the repository;
- a path inside the repository checkout (``/work/main/...``) becomes relative to it, and the numbered output folders
  (``benchmarks/output/transfer8``, ``offline_sweep13_ant``, ...) lose their number (``benchmarks/output/transfer``);
- an options file that was committed afterwards becomes its committed name (``KNOWN``: same sha256 as recorded in the
  runs' ``options_provenance``);
- a transfer run's output folder elsewhere becomes ``benchmarks/output/transfer``, and any other path ``OUT/<name>``
  (``OUT``: any output folder, as in benchmarks/RESULTS.md).

Other fields (``options``, ``name``, ``group``, the rows) are left as they are: the notebooks and the aggregation read
them. The JSON keeps its key order and its indentation. ::

    python benchmarks/tools/relative_paths.py            # rewrite benchmarks/results/**/*.json
    python benchmarks/tools/relative_paths.py --check    # list what is left, exit 1 if anything
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
#: the fields that hold a command line, or a part of one
COMMAND_FIELDS = {"command", "argv", "info_command", "depth_command", "source", "out"}
#: a machine-local absolute path inside a command line
LOCAL = re.compile(r"(?:/work|/tmp|/home|/root)/[^\s'\",;]*")
#: checkouts of this repository on the project's machine
CHECKOUT = re.compile(r"^/work/(?:main|snap\w*|exp\w*)(?:/|$)")
#: options files committed later under another name (sha256 checked against the runs' ``options_provenance``)
KNOWN = {
    "/work/runs/ant_small/options_s0.pt": "benchmarks/results/antmaze_fast/options_fast_seed0.pt",  # 2ab708d6...
    "/work/runs/ant_small/options_s1.pt": "pretrained:antmaze_mo2_heading_fast",  # b3ee7ebc...
    "/work/runs/s15/ho2_frame_s0/ho2_frame_s0.pt": "pretrained:antmaze_ho2_heading",  # 8c2cfae6...
    "/work/runs/s15/ho2lim_frame_s0/ho2lim_frame_s0.pt": "pretrained:antmaze_ho2-lim_heading",  # eec0feb2...
    "/tmp/sw_two": "runs/sweeps/two_node_smoke",  # the recorded two-node sweep's --out
}


#: an output folder of benchmarks/output named with a number (``transfer8``, ``offline_sweep13_ant``)
NUMBERED = re.compile(r"\bbenchmarks/output/([a-z_]*[a-z])\d+(?=[/_\s]|$)")


def unnumbered(text: str) -> str:
    """``text`` with the numbered output folders of ``benchmarks/output`` named without their number."""
    return NUMBERED.sub(r"benchmarks/output/\1", text)


def relative(path: str) -> str:
    """The rerunnable form of one machine-local path."""
    if path in KNOWN:
        return KNOWN[path]
    if CHECKOUT.match(path):
        return unnumbered(CHECKOUT.sub("", path) or ".")
    rest = re.sub(r"^/(?:work|tmp|home|root)/(?:runs/|data/)?(?:s\d+/)?", "", path)
    if re.match(r"^transfer(?:/|$)", rest) and "." not in rest.split("/")[-1]:
        return re.sub(r"^transfer", "benchmarks/output/transfer", rest)
    return f"OUT/{rest}" if rest else "OUT"


def rewrite_command(text: str, own: str | None) -> str:
    """A command line with its machine-local paths rewritten; ``own``: this file's path, for its ``--json`` output."""
    if own is not None:
        text = re.sub(r"(--json[ =])" + LOCAL.pattern, lambda m: m.group(1) + own, text)
    return unnumbered(LOCAL.sub(lambda m: relative(m.group(0)), text))


def rewrite(obj: Any, own: str, key: str | None = None, top: bool = True) -> Any:
    """``obj`` with the command fields rewritten (``top``: the file's own command, whose ``--json`` is this file)."""
    if isinstance(obj, dict):
        return {k: rewrite(v, own, k, top and k in ("command", "argv")) for k, v in obj.items()}
    if isinstance(obj, list):
        if key == "argv":
            out, after_json = [], False
            for item in obj:
                if isinstance(item, str) and LOCAL.fullmatch(item):
                    item = own if (after_json and top) else relative(item)
                elif isinstance(item, str):
                    item = unnumbered(item)
                after_json = item == "--json"
                out.append(item)
            return out
        return [rewrite(v, own, key, False) for v in obj]
    if isinstance(obj, str) and key == "cwd" and LOCAL.fullmatch(obj):
        return "."
    if isinstance(obj, str) and key in COMMAND_FIELDS:
        return rewrite_command(obj, own if top else None)
    return obj


def leftovers(obj: Any, key: str | None = None) -> list[str]:
    """The machine-local paths still in the command fields of ``obj``."""
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in leftovers(v, k)]
    if isinstance(obj, list):
        return [p for v in obj for p in leftovers(v, key)]
    if isinstance(obj, str) and (key in COMMAND_FIELDS or key == "cwd"):
        return LOCAL.findall(obj) + NUMBERED.findall(obj)
    return []


def dump_like(obj: Any, raw: str) -> str:
    """``obj`` as JSON in the layout of ``raw`` (its indentation and final newline)."""
    original = json.loads(raw)
    for indent in (2, 1, 4, None):
        for newline in ("\n", ""):
            if json.dumps(original, indent=indent, ensure_ascii=False) + newline == raw:
                return json.dumps(obj, indent=indent, ensure_ascii=False) + newline
    raise ValueError("unknown JSON layout")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", nargs="?", default=str(REPO / "benchmarks" / "results"), help="folder of result files")
    parser.add_argument("--check", action="store_true", help="only list the machine-local paths left; exit 1 if any")
    args = parser.parse_args(argv)
    changed, left = 0, 0
    for path in sorted(Path(args.root).rglob("*.json")):
        raw = path.read_text()
        obj = json.loads(raw)
        if args.check:
            for found in leftovers(obj):
                print(f"{path.relative_to(REPO)}: {found}")
                left += 1
            continue
        new = rewrite(obj, str(path.resolve().relative_to(REPO)))
        if new != obj:
            text = dump_like(new, raw)
            assert json.loads(text) == new
            path.write_text(text)
            changed += 1
    if args.check:
        return 1 if left else 0
    print(f"{changed} files rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
