"""The ``pvtol-design`` command line: argument parsing and printing only.

``pvtol-design --poles -1,-1,-1,-1`` (no subcommand) places the poles of the Algorithm 1
theta-x loop and prints the gains. Further jobs are subcommands, ``pvtol-design NAME ...``:
each is registered in `SUBCOMMANDS` with a function that adds its options to an
`argparse.ArgumentParser` and a function that runs it, for example::

    def _add_simulate_arguments(parser):
        add_plant_options(parser)
        parser.add_argument("--x0", ...)          # a list option, listed in LIST_OPTIONS

    def _run_simulate(args):
        from pvtol_design.simulation.simulate import simulate           # import heavy modules inside run
        with core_errors():
            params = params_from_args(args)
            ...
        return 0

    register_subcommand("simulate", _add_simulate_arguments, _run_simulate, "simulate a loop")

Errors the user can fix are reported as one line ``pvtol-design: error: <message>`` on
stderr with exit status 2: argparse's own errors, and any `ValueError` / `TypeError` raised
by the core inside a ``with core_errors():`` block.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, NamedTuple, Sequence

from pvtol_design.model.params import PVTOLParams

if TYPE_CHECKING:
    from pvtol_design.controllers.design import Design

PROG = "pvtol-design"
#: Options whose value is a comma-separated list that may start with '-' (see `join_list_options`).
LIST_OPTIONS: frozenset[str] = frozenset({"--poles", "--x0", "--vary"})
#: Plant parameter options -> PVTOLParams field.
PLANT_OPTIONS: dict[str, str] = {
    "--mass": "mass",
    "--gravity": "gravity",
    "--inertia": "inertia",
    "--arm": "arm_length",
}
#: Options whose value may start with '-': joined to ``--opt=value`` before parsing.
DASH_VALUE_OPTIONS: frozenset[str] = LIST_OPTIONS | frozenset(PLANT_OPTIONS)
#: Exit status for bad input (as argparse uses).
EXIT_USAGE = 2


class CLIError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise `CLIError`: one line, not the usage and a line."""

    def error(self, message: str):
        raise CLIError(message)


class Subcommand(NamedTuple):
    """A registered job: how to add its options, how to run it, and its one-line help."""

    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    help: str


#: Registered subcommands, name -> Subcommand. Without a subcommand the design job runs.
SUBCOMMANDS: dict[str, Subcommand] = {}

#: Modules that register subcommands when imported (each imports its heavy dependencies only
#: inside its run functions, so loading them costs little).
COMMAND_MODULES: tuple[str, ...] = (
    "pvtol_design.cli.simulate",  # simulate, table1
    "pvtol_design.cli.sweeps",  # basin, montecarlo
    "pvtol_design.cli.compare",  # compare
    "pvtol_design.cli.track",  # track
    "pvtol_design.cli.cache",  # cache
    "pvtol_design.cli.margins",  # margins
    "pvtol_design.cli.codegen",  # codegen
)


def load_commands() -> None:
    """Import every module of `COMMAND_MODULES` that exists (each registers its subcommands)."""
    import importlib
    import importlib.util

    for module in COMMAND_MODULES:
        if module not in sys.modules and importlib.util.find_spec(module) is not None:
            importlib.import_module(module)


def register_subcommand(
    name: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
    help: str,
) -> None:
    """Register a subcommand ``pvtol-design NAME ...`` (see the module docstring)."""
    if name in SUBCOMMANDS or name.startswith("-"):
        raise ValueError(f"cannot register subcommand {name!r}")
    SUBCOMMANDS[name] = Subcommand(add_arguments, run, help)


def value_options(parser: argparse.ArgumentParser) -> frozenset[str]:
    """The option strings of `parser` that take exactly one value (not flags, not lists)."""
    return frozenset(
        option
        for action in parser._actions  # argparse keeps no public list of its actions
        for option in action.option_strings
        if action.nargs is None and option.startswith("--")
    )


def join_list_options(
    argv: Sequence[str], options: frozenset[str] = DASH_VALUE_OPTIONS
) -> list[str]:
    """Join ``--opt VALUE`` into ``--opt=VALUE`` for `options` whose value starts with '-'.

    Stock argparse takes ``-1,-1,-1,-1`` for an option flag (it is not a plain negative
    number) and rejects ``--poles -1,-1,-1,-1``; the ``--poles=-1,-1,-1,-1`` spelling is
    unambiguous. The default set is the list options (`LIST_OPTIONS`) and the plant
    parameters (so that ``--mass -inf`` reaches the range check). A next token that starts
    with ``--`` is left alone: it is another option.
    """
    out: list[str] = []
    tokens = list(argv)
    i = 0
    while i < len(tokens):
        token = tokens[i]
        nxt = tokens[i + 1] if i + 1 < len(tokens) else None
        if token in options and nxt is not None and nxt.startswith("-") and not nxt.startswith("--"):
            out.append(f"{token}={nxt}")
            i += 2
        else:
            out.append(token)
            i += 1
    return out


def _number(text: str) -> float:
    """argparse type for a real number; range checks are left to the core (PVTOLParams)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def add_plant_options(parser: argparse.ArgumentParser) -> None:
    """Add --mass, --gravity, --inertia, --arm with the paper's defaults (PVTOLParams())."""
    defaults = PVTOLParams()
    group = parser.add_argument_group("plant parameters (defaults: the paper's m g = 1, I = l = 1)")
    units = {"mass": "kg", "gravity": "m/s^2", "inertia": "kg m^2", "arm_length": "m"}
    what = {
        "mass": "mass m",
        "gravity": "gravitational acceleration g",
        "inertia": "moment of inertia I about the centre of mass",
        "arm_length": "distance l from the centre of mass to the thruster",
    }
    for option, field in PLANT_OPTIONS.items():
        group.add_argument(
            option,
            type=_number,
            default=getattr(defaults, field),
            metavar=option[2:].upper(),
            help=f"{what[field]} [{units[field]}], > 0 (default: {getattr(defaults, field):g})",
        )


def _dest(option: str) -> str:
    """The argparse destination of an option, e.g. '--allow-unstable' -> 'allow_unstable'."""
    return option.lstrip("-").replace("-", "_")


def params_from_args(args: argparse.Namespace) -> PVTOLParams:
    """PVTOLParams from the plant options; `ValueError` names a bad value."""
    return PVTOLParams(**{field: getattr(args, _dest(opt)) for opt, field in PLANT_OPTIONS.items()})


def error(message: str) -> int:
    """Print one error line to stderr and return the usage exit status (2)."""
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    return EXIT_USAGE


def warn(message: str) -> None:
    """Print one warning line to stderr."""
    print(f"{PROG}: warning: {' '.join(str(message).split())}", file=sys.stderr)


#: Figure formats every ``--plot`` option accepts (by extension).
PLOT_SUFFIXES: tuple[str, ...] = (".png", ".pdf")


def check_output_path(option: str, path: str, suffixes: Sequence[str] | None = None) -> Path:
    """Fail (`CLIError`) before any work if `path` cannot be written or has the wrong extension."""
    target = Path(path)
    if suffixes is not None and target.suffix.lower() not in suffixes:
        shown = target.suffix or "no extension"
        raise CLIError(f"{option} {path}: unsupported file type {shown!r}; use {' or '.join(suffixes)}")
    directory = target.parent
    if not directory.is_dir():
        raise CLIError(f"{option} {path}: directory {str(directory)!r} does not exist")
    if target.is_dir():
        raise CLIError(f"{option} {path}: is a directory")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise CLIError(f"{option} {path}: directory {str(directory)!r} is not writable")
    return target


def check_csv_and_plot(args: argparse.Namespace) -> None:
    """Check the ``--csv`` and ``--plot`` destinations of `args` (either may be None)."""
    if args.plot is not None:
        check_output_path("--plot", args.plot, PLOT_SUFFIXES)
    if args.csv is not None:
        check_output_path("--csv", args.csv)
    if args.csv is not None and args.plot is not None and Path(args.csv).resolve() == Path(args.plot).resolve():
        raise CLIError("--csv and --plot name the same file")


@contextlib.contextmanager
def core_errors() -> Iterator[None]:
    """Turn `ValueError` / `TypeError` from the core into `CLIError`, and warnings into lines.

    `UserWarning`s raised inside the block (e.g. for --allow-unstable) are printed to stderr
    as ``pvtol-design: warning: ...``; other warnings (deprecations from libraries) are
    re-issued unchanged, under the caller's warning filters.
    """
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
    except (ValueError, TypeError) as exc:
        raise CLIError(str(exc)) from None
    finally:
        for item in caught:
            if issubclass(item.category, UserWarning):
                warn(item.message)
            else:
                warnings.warn_explicit(item.message, item.category, item.filename, item.lineno)


# ---------------------------------------------------------------------------------------
# number and polynomial formatting


def _num(value: float) -> str:
    """A real number, compactly (6 significant digits, no '-0')."""
    text = f"{value:.6g}"
    return "0" if text in ("-0", "0") else text


def _complex(value: complex) -> str:
    if abs(value.imag) == 0:
        return _num(value.real)
    sign = "-" if value.imag < 0 else "+"
    return f"{_num(value.real)} {sign} {_num(abs(value.imag))}j"


def format_linear_law(gains: dict[str, float]) -> str:
    """``u1 = 8 theta + 8 thetadot + 1 x + 4 xdot`` (eq 23), with signs handled."""
    signals = ("theta", "thetadot", "x", "xdot")
    values = list(gains.values())
    text = f"u1 = {_num(values[0])} {signals[0]}"
    for value, signal in zip(values[1:], signals[1:]):
        sign = "-" if _num(value).startswith("-") else "+"
        text += f" {sign} {_num(abs(value))} {signal}"
    return text


def format_polynomial(coeffs: Sequence[float], var: str = "s") -> str:
    """Coefficients, highest power first, as ``s^4 + 4 s^3 + 6 s^2 + 4 s + 1``.

    Coefficients below 1e-12 of the largest are round-off and printed as absent terms.
    """
    degree = len(coeffs) - 1
    tiny = 1e-12 * max(abs(c) for c in coeffs)
    terms: list[tuple[str, str]] = []
    for power, coeff in zip(range(degree, -1, -1), coeffs):
        if abs(coeff) <= tiny:
            continue
        magnitude = _num(abs(coeff))
        monomial = {0: "", 1: var}.get(power, f"{var}^{power}")
        if monomial and magnitude == "1":
            body = monomial
        else:
            body = f"{magnitude} {monomial}".strip()
        terms.append(("-" if coeff < 0 else "+", body))
    if not terms:
        return "0"
    first_sign, first = terms[0]
    text = ("-" if first_sign == "-" else "") + first
    for sign, body in terms[1:]:
        text += f" {sign} {body}"
    return text


# ---------------------------------------------------------------------------------------
# the design job (no subcommand)

_DESIGN_EPILOG = """\
examples:
  pvtol-design --poles -1,-1,-1,-1
      the paper's design (sec 2.1): four poles at -1 with m g = 1 gives k = (8, 8, 1, 4)
  pvtol-design --poles=-1+2j,-1-2j,-2,-3 --mass 2 --gravity 9.81 --inertia 0.3 --arm 0.5
      a complex-conjugate pair and physical units
  pvtol-design --poles -1,-1,-1,-1 --method control --json
      the python-control route, one JSON object on stdout

The design model is the linear theta-x subsystem of Algorithm 1 (eqs 21-22),
theta'' = (l/I)(m g theta - u1), x'' = u1/m, with u1 = k1 theta + k2 thetadot + k3 x + k4 xdot
(eq 23). Bad input prints one line "pvtol-design: error: ..." and exits with status 2.
"""


def _add_design_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--poles",
        required=True,
        metavar="P1,P2,P3,P4",
        help="the four closed-loop poles, comma separated; complex poles as -1+2j,-1-2j "
        "(in conjugate pairs); each must have a negative real part unless --allow-unstable. "
        "Both --poles -1,-1,-1,-1 and --poles=-1,-1,-1,-1 work",
    )
    add_plant_options(parser)
    parser.add_argument(
        "--method",
        choices=("sympy", "control"),
        default="sympy",
        help="sympy: solve the coefficient equations of the symbolic det A_CL (eq 25); "
        "control: python-control's acker on the state-space theta-x model (default: sympy)",
    )
    parser.add_argument(
        "--allow-unstable",
        action="store_true",
        help="accept poles with non-negative real part (prints a warning on stderr)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (poles, params, method, gains, desired_char_poly, "
        "achieved_char_poly, char_poly, closed_loop_poles; complex numbers as [re, im], "
        "polynomials highest power first) instead of the text report",
    )


def _design_report(result: Design) -> str:
    params = result.params
    lines = [
        "Algorithm 1 pole placement, linear theta-x model (eqs 21-25)",
        f"parameters: mass {_num(params.mass)}, gravity {_num(params.gravity)}, "
        f"inertia {_num(params.inertia)}, arm_length {_num(params.arm_length)} "
        f"(m g = {_num(params.weight)})",
        f"poles:      {', '.join(_complex(p) for p in result.poles)}",
        f"method:     {result.method}",
        "",
        "gains (eq 23):",
        *(f"  {name} = {_num(value)}" for name, value in result.gains.as_dict().items()),
        "",
        "feedback law:",
        f"  {format_linear_law(result.gains.as_dict())}",
        "",
        "desired characteristic polynomial, prod(s - p):",
        f"  {format_polynomial(result.desired_char_poly)}",
        "achieved characteristic polynomial, det(sI - (A + B k)):",
        f"  {format_polynomial(result.achieved_char_poly)}",
        "achieved closed-loop poles, eig(A + B k):",
        *(f"  {_complex(p)}" for p in result.closed_loop_poles),
    ]
    if result.has_repeated_poles:
        lines.append(
            "  (the eigenvalues of a repeated root are ill-conditioned and scatter:"
            " compare the polynomials)"
        )
    return "\n".join(lines)


def _run_design(args: argparse.Namespace) -> int:
    from pvtol_design.controllers.design import design, parse_poles  # deferred so subcommands do not pay for sympy

    with core_errors():
        params = params_from_args(args)
        poles = parse_poles(args.poles)
        result = design(poles, params, method=args.method, allow_unstable=args.allow_unstable)
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
    else:
        print(_design_report(result))
    return 0


def _design_parser() -> argparse.ArgumentParser:
    epilog = _DESIGN_EPILOG
    if SUBCOMMANDS:
        width = max(len(name) for name in SUBCOMMANDS)
        listed = "\n".join(f"  {name:<{width}}  {sub.help}" for name, sub in SUBCOMMANDS.items())
        epilog += f"\nother jobs (pvtol-design NAME --help):\n{listed}\n"
    parser = _Parser(
        prog=PROG,
        description="Gains k1..k4 of Algorithm 1 (Lozano et al. 2024, sec 2.1) that place the\n"
        "four closed-loop poles of the PVTOL's linear theta-x subsystem.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_design_arguments(parser)
    return parser


def _subcommand_parser(name: str) -> argparse.ArgumentParser:
    sub = SUBCOMMANDS[name]
    parser = _Parser(
        prog=f"{PROG} {name}",
        description=sub.help,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub.add_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pvtol-design`` with `argv` (default: ``sys.argv[1:]``); return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    load_commands()
    if argv and argv[0] in SUBCOMMANDS:
        parser, run, rest = _subcommand_parser(argv[0]), SUBCOMMANDS[argv[0]].run, argv[1:]
    else:
        parser, run, rest = _design_parser(), _run_design, argv
    try:
        # every one-value option, so that `--y-d -1e3` or `--x0 -0.1,...` parse like `--y-d=-1e3`
        args = parser.parse_args(join_list_options(rest, DASH_VALUE_OPTIONS | value_options(parser)))
        return run(args)
    except CLIError as exc:
        return error(str(exc))
    except SystemExit as exc:  # --help and --version exit through argparse
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    except BrokenPipeError:  # e.g. `pvtol-design ... | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
