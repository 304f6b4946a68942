"""The house rules of issue 20 item 4, checked on the source: no function longer than
`MAX_FUNCTION_LINES` lines of code, outside generated code.

A function's length counts its lines from ``def`` to its last statement without its docstring:
the numpydoc docstring of a function with twenty parameters is its manual, not a long room
(`simulate`'s is 148 lines over a 58-line body). Generated code (`model/generated.py`, the
numba loop templates and the fused loops written at run time) is left out.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pvtol_design

MAX_FUNCTION_LINES = 100
#: Written by a program, not by hand: `model/generate.py` prints generated.py from sympy; the
#: templates are filled in by `simulation/compile_cache.py`.
GENERATED = {"model/generated.py", "simulation/rk45_template.py", "simulation/flight_template.py"}


def function_lengths(source: str):
    """(name, first line, lines of code without the docstring) of every function in `source`."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            lines = node.end_lineno - node.lineno + 1
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                lines -= first.end_lineno - first.lineno + 1
            out.append((node.name, node.lineno, lines))
    return out


def test_no_function_is_longer_than_100_lines():
    root = Path(pvtol_design.__file__).parent
    long = []
    for path in sorted(root.rglob("*.py")):
        relative = path.relative_to(root).as_posix()
        if relative in GENERATED:
            continue
        long += [f"{relative}:{line} {name} ({n} lines)" for name, line, n in function_lengths(path.read_text())
                 if n > MAX_FUNCTION_LINES]
    assert not long, "functions over 100 lines: " + "; ".join(long)


def test_the_length_counts_code_not_the_docstring():
    body = "\n".join(f"    x{i} = {i}" for i in range(3))
    source = f'def f():\n    """One\n    two\n    three."""\n{body}\n\ndef g():\n{body}\n'
    assert function_lengths(source) == [("f", 1, 4), ("g", 9, 4)]
