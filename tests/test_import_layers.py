"""The package's imports run one way: no module of ``akgvp`` reaches itself through imports.

Every ``import`` statement counts, wherever it stands: at the top of a module, inside a function
(an import placed there only to break a loop is the loop) or under ``TYPE_CHECKING``. The graph is
read from the source with :mod:`ast`, so nothing of the package is imported or run.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

PACKAGE = Path(__file__).resolve().parents[1] / "akgvp"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(node: ast.Import | ast.ImportFrom, here: str, is_package: bool, modules: set[str]) -> set[str]:
    """The package's modules that ``node`` (in module ``here``) names."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in modules}
    if node.level:
        base = here.split(".") if is_package else here.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join([*base, *([node.module] if node.module else [])])
    else:
        target = node.module or ""
    subs = {f"{target}.{a.name}" for a in node.names} & modules  # ``from pkg import module``
    return subs | ({target} & modules if len(subs) < len(node.names) else set())


def import_graph() -> nx.DiGraph:
    files = sorted(PACKAGE.rglob("*.py"))
    modules = {module_name(f) for f in files}
    graph = nx.DiGraph()
    graph.add_nodes_from(modules)
    for f in files:
        here = module_name(f)
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                graph.add_edges_from((here, m) for m in imported(node, here, f.name == "__init__.py", modules) if m != here)
    return graph


def test_the_graph_sees_function_level_and_package_imports():
    g = import_graph()
    assert g.has_edge("akgvp.harness.cli", "akgvp.harness.runner")  # inside cmd_run
    assert g.has_edge("akgvp.harness.cli", "akgvp.harness.tables")  # ``from . import tables``
    assert g.has_edge("akgvp.harness.runner", "akgvp.spec")  # at the top


def test_no_import_circle_in_the_package():
    knots = sorted(sorted(c) for c in nx.strongly_connected_components(import_graph()) if len(c) > 1)
    assert not knots, "modules that reach each other through imports (function-level ones count):\n" + "\n".join(", ".join(k) for k in knots)


def test_the_harness_docstring_lists_its_files_in_import_order():
    """``akgvp/harness/__init__.py`` names every file of the harness, from the ground up, and a file
    imports only files named before it: the layer picture a newcomer reads is the code's."""
    import re

    import akgvp.harness

    listed = list(dict.fromkeys(re.findall(r"``(\w+)\.py``", akgvp.harness.__doc__)))
    files = {f.stem for f in (PACKAGE / "harness").glob("*.py")} - {"__init__"}
    assert sorted(listed) == sorted(files)
    where = {f"akgvp.harness.{name}": i for i, name in enumerate(listed)}
    upward = [(a, b) for a, b in import_graph().edges if a in where and b in where and where[b] >= where[a]]
    assert not upward, f"imports of a file listed later (or of itself): {upward}"
