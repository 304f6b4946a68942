"""Write `pvtol_design.model.generated` from the sympy model (the only lambdify of the package).

sympy is the source of truth: every numeric function of the model (the plant's right-hand
side, the hover linearization, the theta-x design model, the det A_CL coefficient map, the
thrust map of eqs 4-6 and the flat-output maps) is printed from `pvtol_design.model.symbolic`
and `pvtol_design.model.flat` into plain numpy source, checked into the package as
``generated.py``. Later processes import that module and never import sympy.

``python -m pvtol_design.model.generate`` rewrites the file; ``--check`` exits 1 when it is
stale. ``tests/test_generated.py`` requires `generated_source()` to reproduce the checked-in
file exactly (the freshness test).
"""

from __future__ import annotations

import argparse
import inspect
import os
import re
import sys
from pathlib import Path

HEADER = '''"""Numeric functions of the PVTOL model, generated from its sympy derivation. Do not edit.

Written by `pvtol_design.model.generate` from `pvtol_design.model.symbolic` and
`pvtol_design.model.flat` (``python -m pvtol_design.model.generate``); a test checks that
regenerating it reproduces this file exactly. Parameter vectors ``p`` are (m, g, I, l), and
(m, g, I, l, c) for the open_air_ functions (c: viscous drag).
Functions of scalars accept numpy arrays of N values in their place (N points at once).
"""

import numpy

'''


def _printer():
    from sympy.printing.numpy import NumPyPrinter

    return NumPyPrinter(
        {"fully_qualified_modules": True, "inline": True, "allow_unknown_functions": True, "user_functions": {}}
    )


def _function_source(name: str, doc: str, args, expr) -> str:
    """Source of ``def name(args): return expr`` printed by sympy's lambdify, made reproducible."""
    import sympy as sp

    func = sp.lambdify(args, expr, modules="numpy", cse=True, printer=_printer())
    source = inspect.getsource(func)
    dummies: dict[str, str] = {}
    for dummy in re.findall(r"_Dummy_\d+", source):
        dummies.setdefault(dummy, f"_arg{len(dummies)}")
    source = re.sub(r"_Dummy_\d+", lambda m: dummies[m.group(0)], source)
    head, body = source.split("\n", 1)
    head = head.replace("def _lambdifygenerated(", f"def {name}(", 1)
    return f'{head}\n    """{doc}"""\n{body.rstrip()}\n'


def _functions() -> list[tuple[str, str, tuple, object]]:
    import sympy as sp

    from pvtol_design.model import flat, symbolic

    model = symbolic.derive_model()
    t = sp.Symbol("t", real=True)
    hover_a, hover_b = symbolic.linearize_hover(model)
    theta_x_a, theta_x_b, _ = symbolic.theta_x_subsystem(model)
    coeffs = symbolic.closed_loop_polynomial(model).all_coeffs()[1:]  # s^3 .. s^0 (s^4 has 1)
    char_m, char_rhs = sp.linear_eq_to_matrix(coeffs, symbolic.gain_symbols())  # coeffs = M k - rhs
    f, tau, arm = sp.symbols("f tau l", real=True)
    out = flat.flat_output_expressions()
    rev = flat.flag_reverse_expressions()
    params = (model.params,)
    air = symbolic.derive_open_air_model()
    air_a, air_b = symbolic.linearize_hover(air)
    air_jac = air.rhs.jacobian(sp.Matrix(air.states))
    air_params = (air.params,)
    return [
        (
            "plant_rhs",
            "Derivatives of (x, xdot, y, ydot, theta, thetadot) for inputs (f, tau): eqs 1-3 (a block kernel; t unused).",
            (t, model.states, model.inputs, model.params),
            tuple(model.rhs),
        ),
        ("hover_a", "A (6x6) of the plant linearized about hover.", params, hover_a),
        ("hover_b", "B (6x2) of the plant linearized about hover.", params, hover_b),
        ("theta_x_a", "A (4x4) of the Algorithm 1 design model, z = (theta, thetadot, x, xdot) (eqs 19-22).", params, theta_x_a),
        ("theta_x_b", "B (4x1) of the Algorithm 1 design model (eqs 19-22).", params, theta_x_b),
        ("char_poly_m", "M (4x4) of coeffs(det A_CL) = M k + c (eq 25), coeffs = (c3, c2, c1, c0).", params, char_m),
        ("char_poly_c", "c (4x1) of coeffs(det A_CL) = M k + c (eq 25).", params, -char_rhs),
        (
            "thrust",
            "(F, gamma) of the thrust vector for inputs (f, tau) and arm length l (eqs 4-6).",
            (f, tau, arm),
            symbolic.thrust_from_inputs(f, tau, arm),
        ),
        (
            "flag_forward",
            "The 10 flat flag entries (xbar0..xbar4, ybar0..ybar4) from state, inputs and input rates.",
            (model.states, model.inputs, out.input_rates, model.params),
            tuple(out.flag),
        ),
        (
            "flag_reverse",
            "x, xdot, y, ydot, theta, thetadot, f, tau, fbar from the 10 flag entries (a block kernel).",
            (list(flat.flag_symbols()), model.params),
            tuple(rev[key] for key in flat.REVERSE_KEYS),
        ),
        (
            "open_air_rhs",
            "Derivatives of the state for inputs (f, tau, d_x, d_y, d_tau) with drag c, p = (m, g, I, l, c) (a block kernel; t unused).",  # noqa: E501
            (t, air.states, air.inputs, air.params),
            tuple(air.rhs),
        ),
        (
            "open_air_jacobian",
            "d open_air_rhs / d state as 6 rows of 6 entries (a tuple of tuples, so that entries may be arrays), p = (m, g, I, l, c).",  # noqa: E501
            (air.states, air.inputs, air.params),
            tuple(tuple(air_jac.row(i)) for i in range(air_jac.rows)),
        ),
        ("open_air_hover_a", "A (6x6) of the open-air plant linearized about hover, p = (m, g, I, l, c).", air_params, air_a),
        (
            "open_air_hover_b",
            "B (6x5) of the open-air plant about hover, columns f, tau, d_x, d_y, d_tau, p = (m, g, I, l, c).",
            air_params,
            air_b,
        ),
    ]


def generated_source() -> str:
    """The text of ``generated.py`` as the current sympy model prints it."""
    parts = [HEADER]
    for name, doc, args, expr in _functions():
        parts.append("\n" + _function_source(name, doc, args, expr))
    return "\n".join(parts).rstrip() + "\n"


def generated_path() -> Path:
    """Where the checked-in module lives."""
    return Path(__file__).with_name("generated.py")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pvtol_design.model.generate", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if generated.py is stale; write nothing")
    args = parser.parse_args(argv)
    text = generated_source()
    path = generated_path()
    if args.check:
        stale = not path.exists() or path.read_text() != text
        print(f"{path}: {'stale' if stale else 'up to date'}")
        return 1 if stale else 0
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)  # atomic: a failed write never leaves half a module
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
