"""Each job imports only what it uses (issue 9 item 5).

Every case runs `pvtol_design.cli.app.main` in a fresh interpreter and lists the top-level
packages loaded afterwards. python-control itself imports scipy and matplotlib.pyplot, so a
job that builds blocks loads those; what is checked is what this package adds: no sympy
without symbols, no dask without an executor, no numba for numpy runs and design queries, and
no heavy import at all before a bad value is refused.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import pvtol_design

_SCRIPT = """
import json, sys
from pvtol_design.cli.app import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "modules": sorted({m.split('.')[0] for m in sys.modules})}))
"""

HEAVY = {"control", "numba", "sympy", "matplotlib", "scipy", "dask", "llvmlite"}


def _loaded(argv: list[str], **env: str) -> tuple[int, set[str]]:
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, *argv], capture_output=True, text=True,
                          env=dict(os.environ, **env), timeout=300)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    return result["code"], set(result["modules"])


def test_the_design_query_loads_numpy_only():
    code, modules = _loaded(["--poles", "-1,-1,-1,-1"])
    assert code == 0 and not modules & HEAVY


def test_cache_info_loads_nothing_heavy():
    code, modules = _loaded(["cache", "--info"])
    assert code == 0 and not modules & HEAVY


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--t-final", "-1"],
        ["simulate", "--mass", "0"],
        ["simulate", "--algorithm", "7"],
        ["simulate", "--gimbal-limit", "-3"],
        ["basin", "--grid", "0x3"],
        ["montecarlo", "--n", "0"],
        ["compare", "--gimbal-limit", "-3"],
        ["track", "--duration", "-1"],
        ["table1", "--bogus"],
        ["--poles", "-1,abc"],
    ],
)
def test_a_bad_value_is_refused_before_any_heavy_import(argv):
    code, modules = _loaded(argv)
    assert code == 2 and not modules & HEAVY, modules & HEAVY


def test_a_numpy_simulation_loads_neither_sympy_nor_numba_nor_dask():
    code, modules = _loaded(["simulate", "--algorithm", "1", "--t-final", "2", "--accelerator", "numpy"])
    assert code == 0 and not modules & {"sympy", "numba", "llvmlite", "dask"}


def test_a_local_sweep_loads_no_dask_and_no_sympy():
    code, modules = _loaded(["basin", "--algorithm", "1", "--grid", "3x3", "--t-final", "1", "--accelerator", "numpy", "--json"])
    assert code == 0 and not modules & {"sympy", "dask"}


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--algorithm", "3", "--t-final", "5", "--accelerator", "numpy"],
        ["table1", "--fast"],
        ["basin", "--algorithm", "1", "--grid", "3x3", "--t-final", "1", "--accelerator", "numpy", "--json"],
    ],
)
def test_a_second_run_of_a_paper_loop_needs_no_python_control(argv, tmp_path):
    """The first run records the fused loop (simulation.light); the next one runs without
    importing python-control (or sympy)."""
    first, modules = _loaded(argv, PVTOL_DESIGN_CACHE_DIR=str(tmp_path))
    assert first == 0 and "control" in modules
    again, modules = _loaded(argv, PVTOL_DESIGN_CACHE_DIR=str(tmp_path))
    assert again == 0 and not modules & {"control", "sympy", "matplotlib"}, modules & {"control", "sympy", "matplotlib"}


def _import_graph():
    """Module -> the package modules it imports anywhere in its source (module level or inside
    a function: a lazy import is still a dependency), from the source text by `ast`."""
    import ast

    root = Path(pvtol_design.__file__).parent
    modules = {}
    for path in root.rglob("*.py"):
        name = ".".join(("pvtol_design",) + path.relative_to(root).with_suffix("").parts)
        modules[name.removesuffix(".__init__")] = path
    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("pvtol_design"):
                found |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                          for a in node.names}
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names if a.name.startswith("pvtol_design")}
        graph[name] = {m for m in found if m in modules and m not in (name, "pvtol_design")}
    return graph


def _cycle(graph):
    """One import cycle of `graph` as a list of modules, or None (depth-first search)."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_package_has_no_import_cycle():
    """Imports go one way (issue 20 item 4): no module imports, even lazily inside a function,
    a module that imports it back. The package root's lazy exports are left out (it imports
    everything by name on demand)."""
    assert _cycle(_import_graph()) is None, " -> ".join(_cycle(_import_graph()))


def test_the_cycle_search_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
