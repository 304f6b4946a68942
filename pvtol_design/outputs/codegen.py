"""C99 code for the controllers, generated from the laws the simulator runs (issue 11, item 4).

`generate_c(controller)` turns a controller block of `controllers.algorithms.make_controller`
(Algorithms 1, 2, 3 or the LQR) into a self-contained C99 header and source: one function

    void <prefix>_control(const double state[6], double y_d,
                          const <prefix>_params *params, <prefix>_command *command);

that takes the six states (x, xdot, y, ydot, theta, thetadot) and the desired altitude y_d
and writes f and tau (eqs 1-3) and the thrust magnitude F and gimbal angle gamma of
eqs 4-6 (F = sqrt(f^2 + (tau/l)^2), gamma = atan2(tau/l, f), with the controller's nominal
l) into ``*command``. The gains and the nominal model are fields of the struct
``<prefix>_params`` (names: the law's parameter vector, `controllers.algorithms.LAW_PARAMETERS`
and `controllers.lqr.LQR_PARAMETERS`), and the header defines its generated default
initializer ``<PREFIX>_PARAMS_DEFAULT``, the values of the block the code was generated
from::

    #include "pvtol_alg1.h"
    pvtol_alg1_params params = PVTOL_ALG1_PARAMS_DEFAULT;   /* C99 designated initializer */
    pvtol_alg1_command command;
    pvtol_alg1_control(state, 1.0, &params, &command);

No dynamic memory, no static state, nothing but ``math.h`` (sin, cos, fabs, fmin, fmax,
copysign, sqrt, pow, atan2); link with ``-lm``.

One source of truth: the code is not a second copy of the laws. The block's kernel
(`model.blocks.kernel_of(controller).output`, the same function the python-control block
and the fused simulator call) is *traced*: it is called once on sympy symbols, with the
name ``np`` in its module rebound to `SYMPY_NUMPY`, a stand-in whose ``sin``, ``cos``,
``abs``, ``minimum``, ``maximum`` and ``copysign`` are sympy functions (see
`trace_law`). The law's arithmetic runs unchanged on the symbols, so the expressions are
exactly those the simulator evaluates, operation for operation; sympy's common
subexpression elimination (`sympy.cse`) and its C99 printer (`C99CodePrinter`, 17
significant digits for constants, so every double reads back exactly) write them out. A
law that calls a numpy function the stand-in lacks, or branches on a state value, cannot be
traced and raises a `ValueError` naming it, instead of generating wrong code.

Differences from numpy are rounding only: sympy reorders sums and products and cse
factors common terms, and libm's sin, cos, atan2 differ from numpy's by under one unit in
the last place; `tests/test_codegen.py` bounds the difference on 10,000 random states. For
NaN inputs C's fmin/fmax return the other argument where numpy propagates the NaN.
"""

from __future__ import annotations

import re
import types
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

from pvtol_design.model.params import INPUTS, REFERENCE, STATES, THRUST_SIGNALS

__all__ = [
    "SYMPY_NUMPY",
    "GeneratedCode",
    "SymbolicLaw",
    "copysign",
    "generate_c",
    "trace_law",
]

#: Prefix of a controller block's params keys (`controllers.algorithms.PARAM_PREFIX`).
_PARAM_PREFIX = "ctrl_"
#: Physical meaning of the parameters the C struct documents (others: a gain).
_PARAM_DOC = {
    "mass": "nominal mass m [kg]",
    "gravity": "nominal gravitational acceleration g [m/s^2]",
    "inertia": "nominal moment of inertia I [kg m^2]",
    "arm_length": "nominal distance l from the centre of mass to the thruster [m]",
    "y_kp": "altitude stiffness [1/s^2] (eqs 17, 32, 42)",
    "y_kd": "altitude damping [1/s] (eqs 17, 32, 42)",
    "k1": "gain on theta in u1 = k1 theta + k2 thetadot + k3 x + k4 xdot (eq 23)",
    "k2": "gain on thetadot in u1 (eq 23)",
    "k3": "gain on x in u1 (eq 23)",
    "k4": "gain on xdot in u1 (eq 23)",
    "a": "saturation limit of sigma_a(xdot + x) (eqs 34, 35)",
    "b": "saturation limit of sigma_b(xdot) (eqs 34, 35)",
    "kp": "theta stiffness [1/s^2] (eqs 34, 43)",
    "damping": "theta damping [1/s] (eqs 34, 43)",
    "c": "saturation limit of sigma_c(x_weight x + xdot) (eq 43)",
    "x_weight": "weight of x inside sigma_c (eq 43)",
}
_COMMAND_DOC = {
    "f": "force along the body axis [N] (eqs 1-3)",
    "tau": "torque [N m] (eqs 1-3)",
    "F": "thrust magnitude sqrt(f^2 + (tau/l)^2) [N] (eqs 4-6)",
    "gamma": "gimbal angle atan2(tau/l, f) [rad] (eqs 4-6)",
}
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class copysign(sp.Function):  # noqa: N801  (named as the C99 and numpy function it stands for)
    """|magnitude| with the sign of `sign`: C99 ``copysign`` and ``numpy.copysign`` as a sympy function.

    Evaluates on numbers (``copysign(2, -0.5) == -2``); left unevaluated on symbols, and
    printed as ``copysign(a, b)`` by `generate_c`.
    """

    nargs = 2

    @classmethod
    def eval(cls, magnitude, sign):
        if magnitude.is_number and sign.is_number:
            return sp.Abs(magnitude) * (-1 if sign.is_negative else 1)
        return None


class _SympyNumpy:
    """The numpy functions the laws call, as sympy functions: the stand-in for ``np`` in `trace_law`."""

    sin = staticmethod(sp.sin)
    cos = staticmethod(sp.cos)
    tan = staticmethod(sp.tan)
    sqrt = staticmethod(sp.sqrt)
    exp = staticmethod(sp.exp)
    tanh = staticmethod(sp.tanh)
    arctan2 = staticmethod(sp.atan2)
    abs = staticmethod(sp.Abs)
    fabs = staticmethod(sp.Abs)
    absolute = staticmethod(sp.Abs)
    minimum = staticmethod(sp.Min)
    maximum = staticmethod(sp.Max)
    fmin = staticmethod(sp.Min)
    fmax = staticmethod(sp.Max)
    copysign = staticmethod(copysign)
    pi = sp.pi

    def __getattr__(self, name: str):
        raise AttributeError(
            f"numpy.{name} has no sympy counterpart in pvtol_design.outputs.codegen.SYMPY_NUMPY: "
            "the law cannot be traced"
        )


#: The stand-in for ``np`` while a law is traced (`trace_law`).
SYMPY_NUMPY = _SympyNumpy()


@dataclass(frozen=True)
class SymbolicLaw:
    """A controller law as sympy expressions (`trace_law`).

    Attributes
    ----------
    states : tuple of sympy.Symbol
        x, xdot, y, ydot, theta, thetadot.
    reference : sympy.Symbol
        y_d.
    params : tuple of sympy.Symbol
        The law's parameter vector (names without the ``ctrl_`` prefix).
    values : tuple of float
        The block's values of `params`.
    outputs : tuple of sympy.Expr
        f and tau.
    label : str
        Which controller.
    """

    states: tuple[sp.Symbol, ...]
    reference: sp.Symbol
    params: tuple[sp.Symbol, ...]
    values: tuple[float, ...]
    outputs: tuple[sp.Expr, ...]
    label: str


def _traced_copy(func: types.FunctionType) -> types.FunctionType:
    """`func` with ``np`` of its module replaced by `SYMPY_NUMPY`, and so every function of that module it calls."""
    module = func.__globals__
    namespace = dict(module)
    namespace["np"] = SYMPY_NUMPY
    for name, value in module.items():
        if isinstance(value, types.FunctionType) and value.__globals__ is module:
            namespace[name] = types.FunctionType(
                value.__code__, namespace, value.__name__, value.__defaults__, value.__closure__
            )
    return types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__, func.__closure__)


def _label(controller) -> str:
    info = getattr(controller, "pvtol_info", None)
    algorithm = getattr(info, "algorithm", None)
    if algorithm is None:
        return str(controller.name)
    return "LQR" if algorithm == "lqr" else f"Algorithm {algorithm}"


def trace_law(controller) -> SymbolicLaw:
    """The law of a static controller block as sympy expressions of its states, y_d and parameters.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        A static block made by `controllers.algorithms.make_controller` (Algorithms 1-3,
        ``"lqr"``): inputs ``x .. thetadot, y_d``, outputs ``f, tau``.

    Returns
    -------
    SymbolicLaw

    Raises
    ------
    ValueError
        If the block is not one of the package's static controllers, or its law cannot be
        traced (it calls a numpy function `SYMPY_NUMPY` lacks, or branches on a value).

    Notes
    -----
    The block's kernel output function ``output(t, x, u, p)`` (`model.blocks.Kernel`) is
    called with t = 0, no state, u the seven input symbols and p the parameter symbols, in
    a copy of its module namespace where ``np`` is `SYMPY_NUMPY` (module docstring). The
    module itself is not touched, so tracing is safe while other threads simulate.
    """
    from pvtol_design.model.blocks import kernel_of

    kernel = kernel_of(controller)
    if not kernel.native or kernel.update is not None or kernel.output is None:
        raise ValueError(
            f"{controller.name}: C code is generated for the static controllers of make_controller "
            "(Algorithms 1, 2, 3 and lqr) only"
        )
    if tuple(controller.input_labels) != STATES + (REFERENCE,) or tuple(controller.output_labels) != INPUTS:
        raise ValueError(f"{controller.name}: inputs must be {', '.join(STATES + (REFERENCE,))}, outputs f, tau")
    names = tuple(key[len(_PARAM_PREFIX):] if key.startswith(_PARAM_PREFIX) else key for key in kernel.param_names)
    states = sp.symbols(STATES, real=True)
    reference = sp.Symbol(REFERENCE, real=True)
    params = sp.symbols(names, real=True)
    try:
        outputs = _traced_copy(kernel.output)(0.0, (), tuple(states) + (reference,), list(params))
    except (AttributeError, TypeError) as exc:
        raise ValueError(f"{controller.name}: the law cannot be traced symbolically: {exc}") from None
    outputs = tuple(sp.sympify(out) for out in outputs)
    allowed = set(states) | {reference} | set(params)
    stray = set().union(*(out.free_symbols for out in outputs)) - allowed
    if len(outputs) != len(INPUTS) or stray:
        raise ValueError(
            f"{controller.name}: the traced law has unexpected outputs or symbols {sorted(map(str, stray))}"
        )
    values = tuple(float(controller.params[key]) for key in kernel.param_names)
    return SymbolicLaw(tuple(states), reference, tuple(params), values, outputs, _label(controller))


# ---------------------------------------------------------------------------------------
# C text


@dataclass(frozen=True)
class GeneratedCode:
    """A generated C99 header and source (`generate_c`).

    Attributes
    ----------
    prefix : str
        C identifier prefix: the function is ``<prefix>_control``, the structs
        ``<prefix>_params`` and ``<prefix>_command``, the files ``<prefix>.h`` and
        ``<prefix>.c``.
    header, source : str
        The two files' text.
    param_names : tuple of str
        Fields of ``<prefix>_params``, in order (all ``double``).
    param_values : tuple of float
        Their default values (``<PREFIX>_PARAMS_DEFAULT``).
    label : str
        Which controller.
    """

    prefix: str
    header: str
    source: str
    param_names: tuple[str, ...]
    param_values: tuple[float, ...]
    label: str

    @property
    def function_name(self) -> str:
        """``<prefix>_control``."""
        return f"{self.prefix}_control"

    @property
    def file_names(self) -> tuple[str, str]:
        """(``<prefix>.h``, ``<prefix>.c``)."""
        return f"{self.prefix}.h", f"{self.prefix}.c"

    def write(self, directory) -> tuple[Path, Path]:
        """Write the header and the source into `directory`, each atomically (temporary file, then rename).

        Raises
        ------
        OSError
            If `directory` does not exist or cannot be written (no partial file is left).
        """
        from pvtol_design.outputs.files import atomic_write_text

        directory = Path(directory)
        if not directory.is_dir():
            raise FileNotFoundError(f"directory {str(directory)!r} does not exist")
        header_name, source_name = self.file_names
        return atomic_write_text(directory / header_name, self.header), atomic_write_text(
            directory / source_name, self.source
        )


def _printer():
    from sympy.printing.c import C99CodePrinter

    return C99CodePrinter({"user_functions": {"copysign": "copysign"}})


def _c_double(value: float) -> str:
    """A C double literal that reads back as exactly `value` (Python's shortest repr)."""
    text = repr(float(value))
    return text if any(c in text for c in ".eE") else text + ".0"


def _body(law: SymbolicLaw, prefix: str) -> list[str]:
    """Statements of ``<prefix>_control``: inputs unpacked, cse temporaries, outputs."""
    from pvtol_design.model import symbolic

    printer = _printer()
    f_sym, tau_sym = sp.symbols(INPUTS, real=True)
    arm = law.params[list(map(str, law.params)).index("arm_length")]
    thrust, gimbal = symbolic.thrust_from_inputs(f_sym, tau_sym, arm)  # eqs 4-6, as numeric.thrust_map
    temporaries, reduced = sp.cse(list(law.outputs), symbols=sp.numbered_symbols("cse"), optimizations=None)
    used = set().union(*(e.free_symbols for e in reduced + [v for _, v in temporaries])) | {arm}
    lines = [f"    const double {s} = state[{i}];" for i, s in enumerate(law.states) if s in used]
    if law.reference not in used:
        lines.append("    (void)y_d;")
    lines += [f"    const double {p} = params->{p};" for p in law.params if p in used]
    lines += [f"    const double {name} = {printer.doprint(value)};" for name, value in temporaries]
    lines += [f"    const double {name} = {printer.doprint(value)};" for name, value in zip(INPUTS, reduced, strict=False)]
    outputs = dict(zip(INPUTS + THRUST_SIGNALS, (f_sym, tau_sym, thrust, gimbal), strict=False))
    lines += [f"    command->{name} = {printer.doprint(value)};" for name, value in outputs.items()]
    return lines


def _param_doc(name: str) -> str:
    """The comment of a field of the params struct."""
    if name in _PARAM_DOC:
        return _PARAM_DOC[name]
    parts = name.split("_", 2)
    if len(parts) == 3 and parts[0] == "k" and parts[1] in INPUTS:  # LQR: k_<input>_<state>
        return f"LQR gain K[{parts[1]}, {parts[2]}]: (f, tau) = (m g, 0) - K (state - hover)"
    return "law parameter"


def _header(law: SymbolicLaw, prefix: str) -> str:
    guard, macro = f"{prefix.upper()}_H", f"{prefix.upper()}_PARAMS_DEFAULT"
    width = max(len(str(p)) for p in law.params) + 1
    fields = [f"    double {str(p) + ';':<{width}} /* {_param_doc(str(p))} */" for p in law.params]
    defaults = ", ".join(f".{p} = {_c_double(v)}" for p, v in zip(law.params, law.values, strict=False))
    commands = [f"    double {name + ';':<6} /* {_COMMAND_DOC[name]} */" for name in INPUTS + THRUST_SIGNALS]
    return "\n".join([
        f"/* {prefix}.h: {law.label} of the PVTOL with a vectored thruster (Lozano et al. 2024), C99.",
        "   Generated by pvtol_design.outputs.codegen from the law the simulator runs; do not edit. */",
        f"#ifndef {guard}", f"#define {guard}", "",
        "/* Gains and nominal model of the law. All doubles; units as commented. */",
        f"typedef struct {prefix}_params {{", *fields, f"}} {prefix}_params;", "",
        "/* Default values: those of the controller the code was generated from. Use as a C99",
        f"   initializer: {prefix}_params params = {macro}; */",
        f"#define {macro} {{ {defaults} }}", "",
        f"/* What {prefix}_control computes. */",
        f"typedef struct {prefix}_command {{", *commands, f"}} {prefix}_command;", "",
        "/* The control law: state = (x [m], xdot [m/s], y [m], ydot [m/s], theta [rad], thetadot [rad/s]),",
        "   y_d the desired altitude [m]; writes f, tau, F, gamma into *command. No memory is allocated",
        "   and nothing is kept between calls. */",
        f"void {prefix}_control(const double state[6], double y_d, const {prefix}_params *params,",
        f"{' ' * (len(prefix) + 14)}{prefix}_command *command);", "",
        f"#endif /* {guard} */", "",
    ])


def _source(law: SymbolicLaw, prefix: str) -> str:
    return "\n".join([
        f"/* {prefix}.c: {law.label} of the PVTOL with a vectored thruster (Lozano et al. 2024), C99.",
        "   Generated by pvtol_design.outputs.codegen: the expressions are those of the Python law",
        "   (traced with sympy, common subexpressions eliminated); do not edit. Link with -lm. */",
        "#include <math.h>", "", f'#include "{prefix}.h"', "",
        f"void {prefix}_control(const double state[6], double y_d, const {prefix}_params *params,",
        f"{' ' * (len(prefix) + 14)}{prefix}_command *command)",
        "{", *_body(law, prefix), "}", "",
    ])


def _default_prefix(label: str) -> str:
    return "pvtol_lqr" if label == "LQR" else "pvtol_alg" + label.rsplit(" ", 1)[-1]


def generate_c(controller, *, prefix: str | None = None) -> GeneratedCode:
    """Generate the C99 header and source of a controller block's law.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        A static controller of `controllers.algorithms.make_controller` (1, 2, 3, "lqr").
    prefix : str, optional
        C identifier prefix of the function, structs and files; default ``pvtol_alg1`` ..
        ``pvtol_alg3``, ``pvtol_lqr``.

    Returns
    -------
    GeneratedCode
        Nothing is written: see `GeneratedCode.write`.

    Raises
    ------
    ValueError
        A prefix that is not a C identifier, or a controller whose law cannot be traced
        (`trace_law`).

    Notes
    -----
    The laws are those of `controllers.algorithms.algorithm1_law` (eqs 12-17, 23),
    `algorithm2_law` (eqs 32, 34, 35), `algorithm3_law` (eqs 42, 43) and
    `controllers.lqr.lqr_law`, with F and gamma of eqs 4-6 from
    `model.symbolic.thrust_from_inputs` (the source of `model.numeric.thrust_map`).

    Examples
    --------
    >>> from pvtol_design import generate_c, make_controller
    >>> code = generate_c(make_controller(1), prefix="alg1")
    >>> {k: v for k, v in zip(code.param_names, code.param_values) if k.startswith("k")}   # eq 23
    {'k1': 8.0, 'k2': 8.0, 'k3': 1.0, 'k4': 4.0}
    >>> "alg1_control(" in code.header and "#include <math.h>" in code.source
    True
    """
    law = trace_law(controller)
    prefix = _default_prefix(law.label) if prefix is None else prefix
    if not isinstance(prefix, str) or not _IDENTIFIER.match(prefix):
        raise ValueError(
            f"prefix must be a C identifier (letters, digits, _; not starting with a digit), got {prefix!r}"
        )
    return GeneratedCode(
        prefix=prefix, header=_header(law, prefix), source=_source(law, prefix),
        param_names=tuple(map(str, law.params)), param_values=law.values, label=law.label,
    )
