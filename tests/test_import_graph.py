"""The import graph of sb3_mo2: no circle between modules or between subpackages, lazy (in-function) imports included,
and the light entry points import no torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_mo2"


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    nodes: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            nodes.update(id(n) for n in ast.walk(node))
    return nodes


def import_graph() -> dict[str, set[str]]:
    """Module -> the sb3_mo2 modules it imports anywhere in its file (``TYPE_CHECKING`` blocks left out)."""
    modules = _modules()

    def resolve(name: str) -> str:
        while name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        return name if name in modules else ""

    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _type_checking_nodes(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{alias.name}" for alias in node.names]
            else:
                continue
            for target in targets:
                if target.split(".")[0] == "sb3_mo2" and (resolved := resolve(target)) and resolved != name:
                    graph[name].add(resolved)
    return graph


def subpackage_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The same between subpackages (``sb3_mo2.data``, ``sb3_mo2.options``, ...), the root package left out (it
    re-exports everything lazily)."""

    def floor(module: str) -> str:
        return ".".join(module.split(".")[:2])

    packages: dict[str, set[str]] = {floor(m): set() for m in graph if m != "sb3_mo2"}
    for module, targets in graph.items():
        if module == "sb3_mo2":
            continue
        packages[floor(module)].update(floor(t) for t in targets if t != "sb3_mo2" and floor(t) != floor(module))
    return packages


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_the_circle_finder_finds_circles():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []
    # the old data.collect <-> ant.collect circle, as the graph saw it: a lazy import inside a function counts
    tree = {"sb3_mo2.data.collect": {"sb3_mo2.ant.collect"}, "sb3_mo2.ant.collect": {"sb3_mo2.data.collect"}}
    assert circles(tree) == [["sb3_mo2.ant.collect", "sb3_mo2.data.collect"]]


def test_no_module_imports_itself_back():
    graph = import_graph()
    assert "sb3_mo2.common.registration" in graph and "sb3_mo2.experiments.transfer" in graph
    assert "sb3_mo2.data.collect" in graph["sb3_mo2.ant.collect"]  # edges are found, lazy ones too
    assert "sb3_mo2.common.outputs" in graph["sb3_mo2.options.policy"]
    assert circles(graph) == []


def test_no_subpackage_imports_itself_back():
    packages = subpackage_graph(import_graph())
    assert circles(packages) == [], packages
    assert packages["sb3_mo2.common"] == set()  # the ground floor imports no other layer
    assert "sb3_mo2.offline" not in packages["sb3_mo2.options"]  # the options' file format writes through common
    assert "sb3_mo2.ant" not in packages["sb3_mo2.options"]  # the ant's frame and walker come through registries


def test_the_light_entry_points_import_no_torch():
    code = "import sys, sb3_mo2.cli, sb3_mo2.data, sb3_mo2.common.collectors; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


def test_the_ant_registers_its_frame_and_walker_by_entry_point():
    code = (
        "import sys, sb3_mo2; from sb3_mo2.common.input_transforms import FRAME_TRANSFORMS; "
        "from sb3_mo2.common.walkers import WALKERS; "
        "print(FRAME_TRANSFORMS.names(), WALKERS.names(), 'torch' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "('heading_frame',) ('ant',) False"
    from sb3_mo2.ant.frames import HEADING_FRAME
    from sb3_mo2.common.input_transforms import frame_transform

    assert frame_transform("heading_frame") is HEADING_FRAME
    try:
        frame_transform("nowhere")
    except ValueError as error:
        assert "no frame transform 'nowhere' is registered (registered: heading_frame)" in str(error)
    else:
        raise AssertionError("an unknown frame transform was found")
