"""The package-level import graph of futureduet has no cycle between packages that must stay apart.

Every `import` / `from ... import` statement of every module counts, at module level or inside a
function (a lazy import is still a dependency: data/dataset.py importing targets/ inside a
function was the data <-> targets cycle). A module `futureduet/<pkg>/...` belongs to node `<pkg>`;
a top-level module `futureduet/<name>.py` is node `<name>`; the package's own `__init__` is
node `futureduet`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "futureduet"
ROOT = "futureduet"


def _node(module: str, src: Path) -> str | None:
    """Package-level node of a dotted module name inside futureduet, else None."""
    parts = module.split(".")
    if parts[0] != ROOT:
        return None
    if len(parts) == 1:
        return ROOT
    first = parts[1]
    return first if (src / first).is_dir() or (src / f"{first}.py").is_file() else ROOT


def _module_name(path: Path, src: Path) -> str:
    rel = path.relative_to(src.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, src: Path = SRC) -> set[str]:
    """Dotted names of every module `path` imports (relative imports resolved; for `from P import
    n`, P.n where that is a module of the package, else P)."""
    me = _module_name(path, src)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            for a in node.names:
                sub = f"{base}.{a.name}"
                rel = Path(*sub.split(".")[1:]) if sub.startswith(ROOT + ".") else None
                is_mod = rel is not None and ((src / rel).is_dir() or (src / rel).with_suffix(".py").is_file())
                out.add(sub if is_mod else base)
    return out


def package_graph(src: Path = SRC) -> dict[str, set[str]]:
    """node -> the nodes it imports (self-edges dropped)."""
    graph: dict[str, set[str]] = {}
    for path in sorted(src.rglob("*.py")):
        me = _node(_module_name(path, src), src)
        deps = graph.setdefault(me, set())
        for mod in imported_modules(path, src):
            n = _node(mod, src)
            if n is not None and n != me:
                deps.add(n)
    return graph


def path_between(graph: dict[str, set[str]], start: str, goal: str) -> list[str] | None:
    """One import chain start -> ... -> goal (breadth first), or None."""
    prev: dict[str, str | None] = {start: None}
    queue = [start]
    while queue:
        cur = queue.pop(0)
        if cur == goal:
            chain = [cur]
            while prev[chain[-1]] is not None:
                chain.append(prev[chain[-1]])
            return chain[::-1]
        for nxt in sorted(graph.get(cur, ())):
            if nxt not in prev:
                prev[nxt] = cur
                queue.append(nxt)
    return None


def assert_no_cycle(graph: dict[str, set[str]], a: str, b: str) -> None:
    """Fail, naming both chains, if a reaches b and b reaches a (directly or through others)."""
    there, back = path_between(graph, a, b), path_between(graph, b, a)
    assert there is None or back is None, f"import cycle {a} <-> {b}: {' -> '.join(there)} and {' -> '.join(back)}"


GRAPH = package_graph()


def test_the_graph_sees_the_packages():
    assert {"data", "targets", "policy", "serving", "client", "configs", "samples"} <= set(GRAPH)
    assert "data" in GRAPH["targets"]  # targets/build.py reads datasets


def test_no_cycle_between_data_and_targets():
    assert_no_cycle(GRAPH, "data", "targets")


def test_no_cycle_between_policy_and_serving():
    assert_no_cycle(GRAPH, "policy", "serving")


def test_the_client_package_imports_no_other_futureduet_package():
    # futureduet.client is what torch-free venvs install; policy/ and serving/ may use it, not the reverse.
    assert GRAPH["client"] <= {"futureduet"}, GRAPH["client"]
    assert "client" in GRAPH["serving"] and "policy" in GRAPH["serving"]


def test_a_lazy_import_counts_and_a_cycle_is_caught(tmp_path):
    pkg = tmp_path / ROOT
    (pkg / "data").mkdir(parents=True)
    (pkg / "targets").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "data" / "__init__.py").write_text("")
    (pkg / "targets" / "__init__.py").write_text("")
    (pkg / "targets" / "build.py").write_text("from futureduet.data import windows\n")
    (pkg / "data" / "windows.py").write_text("def f():\n    from ..targets.build import g\n")
    graph = package_graph(pkg)
    assert graph["data"] == {"targets"} and graph["targets"] == {"data"}
    with pytest.raises(AssertionError, match="data -> targets"):
        assert_no_cycle(graph, "data", "targets")
