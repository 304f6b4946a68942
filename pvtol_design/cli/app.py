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

    register_subcommand("simulate", _add_simulate_arguments, _run_simulate, "simulate a loop",
                        check=_check_simulate)

``check`` (optional) validates the parsed options before ``run`` is called, with no heavy
import: every value and limit that can be checked without computing is refused there.

Errors the user can fix are reported as one line ``pvtol-design: error: <message>`` on
stderr with exit status 2: argparse's own errors, and any `ValueError` / `TypeError` raised
by a ``check`` or by the core inside a ``with core_errors():`` block.

Exit status, the same for every job (`EXIT_STATUS_RULE`, printed by ``--help``):

- 0: the job ran and printed its result. A physical outcome is a result, not a failure: a
  simulation that diverged, a loop without margins, a Monte Carlo where nothing converged;
  the summary says so.
- 1: the job ran but could not deliver all of it: an output file could not be written (the
  summary of the run is still printed, and the error names the file), or an internal error
  (a bug: one line naming the exception, no traceback; set PVTOL_DESIGN_TRACEBACK=1 to see
  it).
- 2: the request was refused: bad input, a limit exceeded (duration, samples, grid size:
  the message gives the limit and why), or a request that cannot be met (a manoeuvre that
  cannot be flown within the limits, poles the design cannot place in double precision).
  Nothing is written.
- 130: interrupted (Ctrl-C, SIGINT) while it ran: one line; a sweep with ``--checkpoint``
  says that the finished chunks are kept and how to resume.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import textwrap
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
#: Exit status of a job that ran and printed its result.
EXIT_OK = 0
#: Exit status of a job that ran but could not write an output (or hit an internal error).
EXIT_FAILED = 1
#: Exit status for bad input (as argparse uses).
EXIT_USAGE = 2
#: Exit status of a job stopped by Ctrl-C (the shell's 128 + SIGINT).
EXIT_INTERRUPTED = 130
#: The exit-status rule of every job, for the help texts (module docstring).
EXIT_STATUS_RULE = (
    "exit status (every job): 0 the job ran and printed its result (a diverged run or an "
    "unstable loop is a result); 1 it ran but an output file could not be written (the "
    "summary is still printed) or an internal error; 2 the request was refused before any "
    "output: bad input, a limit exceeded, or a request that cannot be met (one line "
    '"pvtol-design: error: ..." on stderr); 130 interrupted by Ctrl-C.'
)
#: Files larger than this are announced on stderr before they are written [bytes].
LARGE_FILE_BYTES = 10_000_000
#: Longest run a job starts, by its own estimate of the wall time [s]: longer requests are
#: refused up front with the estimate (a run is never left to hang or to exhaust memory).
MAX_RUN_SECONDS = 600.0


def have_numba() -> bool:
    """Whether numba is installed (without importing it)."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def check_run_time(what: str, seconds: float, how: str, advice: str) -> None:
    """`CLIError` when the estimated wall time `seconds` of `what` exceeds `MAX_RUN_SECONDS`."""
    if not seconds <= MAX_RUN_SECONDS:  # also nan and inf
        shown = f"{seconds / 3600:.3g} hours" if seconds < 1e9 else f"{seconds / 3.15e7:.3g} years"
        raise CLIError(
            f"{what} would take about {shown} ({how}); the limit is {MAX_RUN_SECONDS / 60:g} minutes: {advice}"
        )


class CLIError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise `CLIError`: one line, not the usage and a line.

    Options must be spelled out (no abbreviations: ``--pole`` is an unknown option with
    ``--poles`` suggested, rather than a prefix whose list value ``-1,...`` would not parse).
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        raise CLIError(message)


class Subcommand(NamedTuple):
    """A registered job: how to add its options, how to run it, its one-line help, and
    how to check its options before running (no heavy import; None: no check)."""

    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    help: str
    check: Callable[[argparse.Namespace], None] | None = None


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
    "pvtol_design.cli.report",  # report
    "pvtol_design.cli.optimize",  # optimize
    "pvtol_design.cli.certify",  # certify
)


def load_commands() -> None:
    """Import every module of `COMMAND_MODULES` that exists (each registers its subcommands)."""
    import importlib
    import importlib.util

    for module in COMMAND_MODULES:
        if module not in sys.modules and importlib.util.find_spec(module) is not None:
            importlib.import_module(module)
    # the jobs in the order of COMMAND_MODULES (then as registered), whichever module an
    # earlier import happened to load first: the help and the docs list them the same way
    rank = {module: i for i, module in enumerate(COMMAND_MODULES)}
    ordered = sorted(SUBCOMMANDS.items(), key=lambda item: rank.get(item[1].run.__module__, len(rank)))
    SUBCOMMANDS.clear()
    SUBCOMMANDS.update(ordered)


def register_subcommand(
    name: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
    help: str,
    *,
    check: Callable[[argparse.Namespace], None] | None = None,
) -> None:
    """Register a subcommand ``pvtol-design NAME ...`` (see the module docstring)."""
    if name in SUBCOMMANDS or name.startswith("-") or name == "help":
        raise ValueError(f"cannot register subcommand {name!r}")
    SUBCOMMANDS[name] = Subcommand(add_arguments, run, help, check)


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


#: Warning lines held back while a job runs (None: print at once; `main` prints them when
#: the job is done): a request that is refused gets its one error line only.
_HELD_WARNINGS: list[str] | None = None


def warn(message: str) -> None:
    """Print one warning line to stderr (held back until the job is done, see `main`)."""
    line = f"{PROG}: warning: {' '.join(str(message).split())}"
    if _HELD_WARNINGS is not None:
        _HELD_WARNINGS.append(line)
    else:
        print(line, file=sys.stderr)


@contextlib.contextmanager
def _holding_warnings() -> Iterator[None]:
    """Hold `warn` lines inside the block; print them if it succeeds, drop them if it raises."""
    global _HELD_WARNINGS
    outer, _HELD_WARNINGS = _HELD_WARNINGS, []
    try:
        yield
        held = _HELD_WARNINGS
    finally:
        _HELD_WARNINGS = outer
    for line in held:
        print(line, file=sys.stderr) if outer is None else outer.append(line)


def write_failure(option: str, path: str | os.PathLike, exc: BaseException) -> str:
    """The one-line message of a failed write of `option` to the user's `path`.

    Names the user's path, not the temporary file the atomic write used (`outputs.files`),
    and the reason without the errno and file names of the OSError.
    """
    reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return f"could not write {option} {path}: {reason} (no partial file left; an existing file is unchanged)"


def write_outputs(steps, files: dict) -> str | None:
    """Write a job's files in order after its run: `steps` are ``(option, key, path, write)``;
    each with a path is written by ``write()`` and recorded as ``files[key] = path``. The first
    `OSError` stops the writing, sets ``files[key] = None`` and returns its `write_failure`
    line (the caller still prints the run's summary, then the line, status 1); None when all
    were written."""
    for option, key, path, write in steps:
        if path is None:
            continue
        try:
            write()
        except OSError as exc:
            files[key] = None
            return write_failure(option, path, exc)
        files[key] = path
    return None


def announce_large_file(option: str, path: str | os.PathLike, size_bytes: float, what: str = "") -> None:
    """Print a notice on stderr before writing a file larger than `LARGE_FILE_BYTES`."""
    if size_bytes > LARGE_FILE_BYTES:
        extra = f", {what}" if what else ""
        print(f"{PROG}: writing {option} {path}: about {size_bytes / 1e6:.0f} MB{extra}", file=sys.stderr)


#: Figure formats every ``--plot`` option accepts (by extension).
PLOT_SUFFIXES: tuple[str, ...] = (".png", ".pdf")


def check_output_path(option: str, path: str, suffixes: Sequence[str] | None = None) -> Path:
    """Fail (`CLIError`) before any work if `path` cannot be written or has the wrong extension."""
    target = Path(path)
    if len(os.fsencode(target.name)) > 255:
        raise CLIError(f"{option} {str(path)[:40]}...: file name too long (at most 255 bytes)")
    try:
        return _check_output_path(option, path, target, suffixes)
    except OSError as exc:  # e.g. a path too long for the system
        raise CLIError(f"{option} {str(path)[:80]}: {exc.strerror or exc}") from None


def _check_output_path(option: str, path: str, target: Path, suffixes: Sequence[str] | None) -> Path:
    if suffixes is not None and target.suffix.lower() not in suffixes:
        shown = target.suffix or "no extension"
        raise CLIError(f"{option} {path}: unsupported file type {shown!r}; use {' or '.join(suffixes)}")
    directory = target.parent
    if not directory.is_dir():
        blocker = next((d for d in [directory, *directory.parents] if d.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise CLIError(f"{option} {path}: {str(blocker)!r} is not a directory (a regular file)")
        raise CLIError(f"{option} {path}: directory {str(directory)!r} does not exist")
    if target.is_dir():
        raise CLIError(f"{option} {path}: is a directory")
    check_writable_directory(option, str(path), directory)
    return target


def check_writable_directory(option: str, path: str, directory: Path) -> None:
    """Fail (`CLIError`) unless a file can really be created in `directory`.

    Permission bits are not enough (root passes `os.access` everywhere, and /proc or a
    read-only mount refuse files whatever the bits say): a temporary file is created in
    `directory` and removed at once, as the atomic writers of `outputs.files` will do.
    """
    import tempfile

    if not os.access(directory, os.W_OK | os.X_OK):
        raise CLIError(f"{option} {path}: directory {str(directory)!r} is not writable")
    try:
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".pvtol-design-probe-", suffix=".tmp")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise CLIError(f"{option} {path}: cannot create a file in {str(directory)!r}: {reason}") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


def check_csv_and_plot(args: argparse.Namespace) -> None:
    """Check the ``--csv`` and ``--plot`` destinations of `args` (either may be None)."""
    if args.plot is not None:
        check_output_path("--plot", args.plot, PLOT_SUFFIXES)
    if args.csv is not None:
        check_output_path("--csv", args.csv)
    if args.csv is not None and args.plot is not None and Path(args.csv).resolve() == Path(args.plot).resolve():
        raise CLIError("--csv and --plot name the same file")


#: Python spellings in core messages -> the command line's (`cli_names`): the user typed
#: options, so messages name options.
CLI_NAMES: tuple[tuple[str, str], ...] = (
    (r"\(allow_unstable=True accepts them\)", "(--allow-unstable accepts them)"),
    (r"allow_unstable=True", "--allow-unstable"),
    (r"input_weight R", "--lqr-r"),
    (r"state_weight Q", "--lqr-q"),
    (r"input_weight", "--lqr-r"),
    (r"state_weight", "--lqr-q"),
    (r"t_final", "--t-final"),
    (r"x0 is already beyond state_bound =", "--x0 is already beyond the state bound"),
    (r"thrust_max", "--thrust-max"),
    (r"mass_mismatch", "--mass-mismatch"),
    (r"(mass|gravity|inertia|duration|hold|rtol|atol|dt|tolerance)(?= must)", r"--\1"),
    (r"y_d(?= must)", "--y-d"),
    (r"arm_length(?= must)", "--arm"),
)


def is_interrupt(exc: BaseException | None) -> bool:
    """Whether `exc` is a Ctrl-C: a KeyboardInterrupt, or an error raised because one arrived
    inside compiled code (numba's dispatcher then raises ``SystemError: CPUDispatcher(...)
    returned a result with an exception set`` from the KeyboardInterrupt)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def interrupted(checkpoint: str | os.PathLike | None = None) -> int:
    """Print the one line of a job stopped by Ctrl-C and return `EXIT_INTERRUPTED` (130).

    With a sweep's `checkpoint` path the line says the finished chunks are kept and how to
    resume (run the same command again).
    """
    if checkpoint and not Path(checkpoint).exists():
        line = f"interrupted before the checkpoint {checkpoint} was created (nothing was kept)"
    elif checkpoint:
        line = (f"interrupted: the checkpoint {checkpoint} holds every finished chunk; "
                "run the same command again to resume")
    else:
        line = "interrupted (no --checkpoint: nothing was kept)"
    print(f"{PROG}: {line}", file=sys.stderr, flush=True)
    return EXIT_INTERRUPTED


def cli_names(message: str) -> str:
    """`message` with the Python names of `CLI_NAMES` replaced by the options' names."""
    import re

    text = str(message)
    for pattern, option in CLI_NAMES:  # whole words only, and not already an option
        text = re.sub(r"(?<![\w-])" + pattern + r"(?![\w-])", option, text)
    return text


@contextlib.contextmanager
def core_errors() -> Iterator[None]:
    """Turn `ValueError` / `TypeError` from the core into `CLIError`, and warnings into lines.

    Messages name options, not Python names (`cli_names`). `UserWarning`s raised inside
    the block (e.g. for --allow-unstable) and numpy's `RuntimeWarning`s (overflow, invalid
    value) are printed to stderr as one line ``pvtol-design: warning: ...``; other
    warnings (deprecations from libraries) are re-issued unchanged, under the caller's
    warning filters. An `ArithmeticError` (overflow) is bad input too.
    """
    failed = True
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
        failed = False
    except (ValueError, TypeError) as exc:
        raise CLIError(cli_names(str(exc))) from None
    except ArithmeticError as exc:
        raise CLIError(f"the input is out of the numeric range: {exc}") from None
    finally:
        seen = set()
        for item in caught:
            if failed and issubclass(item.category, Warning):  # refused: the error line only
                continue
            if issubclass(item.category, UserWarning):
                warn(cli_names(str(item.message)))
            elif issubclass(item.category, RuntimeWarning):
                text = f"numerical trouble ({item.message}): the input is near the limits of double precision"
                if text not in seen:
                    seen.add(text)
                    warn(text)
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
    for value, signal in zip(values[1:], signals[1:], strict=False):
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
    for power, coeff in zip(range(degree, -1, -1), coeffs, strict=False):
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
(eq 23). Bad input prints one line "pvtol-design: error: ..." and exits with status 2; so
do poles the design cannot place in double precision (a warning says when a design is
ill-conditioned: the accuracy it guarantees is in the Notes of place_gains).
"""


def _add_design_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--poles",
        metavar="P1,P2,P3,P4",
        help="(required) the four closed-loop poles, comma separated; complex poles as -1+2j,-1-2j "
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


def _subcommand_list() -> str:
    return ", ".join(SUBCOMMANDS)


def _no_job_message() -> str:
    return (
        "no job given: pvtol-design --poles P1,P2,P3,P4 places the Algorithm 1 poles; "
        f"pvtol-design NAME runs the job NAME, one of {_subcommand_list()} "
        "(pvtol-design --help, pvtol-design NAME --help)"
    )


def _check_design(args: argparse.Namespace) -> None:
    if args.poles is None:
        raise CLIError(
            "the design job needs --poles P1,P2,P3,P4 (e.g. pvtol-design --poles -1,-1,-1,-1); "
            f"the other jobs are pvtol-design NAME with NAME one of {_subcommand_list()}"
        )


def _version() -> str:
    from pvtol_design import __version__

    return f"{PROG} {__version__}"


def build_parser(name: str = "") -> argparse.ArgumentParser:
    """The parser whose help ``pvtol-design NAME --help`` prints (``""``: the design job).

    A hook for tools that document or wrap the CLI (`pvtol_design.cli.reference`, the docs'
    CLI reference); ValueError for an unknown job.
    """
    load_commands()
    if name and name not in SUBCOMMANDS:
        raise ValueError(str(_unknown_job(name)))
    return _subcommand_parser(name) if name else _design_parser()


def _design_parser() -> argparse.ArgumentParser:
    epilog = _DESIGN_EPILOG
    if SUBCOMMANDS:
        width = max(len(name) for name in SUBCOMMANDS)
        listed = "\n".join(f"  {name:<{width}}  {sub.help}" for name, sub in SUBCOMMANDS.items())
        epilog += f"\nother jobs (pvtol-design NAME --help, or pvtol-design help NAME):\n{listed}\n"
    epilog += "\n" + "\n".join(textwrap.wrap(EXIT_STATUS_RULE, 88, break_on_hyphens=False)) + "\n"
    parser = _Parser(
        prog=PROG,
        description="Gains k1..k4 of Algorithm 1 (Lozano et al. 2024, sec 2.1) that place the\n"
        "four closed-loop poles of the PVTOL's linear theta-x subsystem.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_design_arguments(parser)
    parser.add_argument("--version", action="version", version=_version(), help="print the version and exit")
    return parser


def _subcommand_parser(name: str) -> argparse.ArgumentParser:
    sub = SUBCOMMANDS[name]
    parser = _Parser(
        prog=f"{PROG} {name}",
        description=sub.help,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub.add_arguments(parser)
    rule = "\n".join(textwrap.wrap(EXIT_STATUS_RULE, 88, break_on_hyphens=False))
    if rule not in (parser.epilog or ""):
        parser.epilog = (parser.epilog.rstrip("\n") + "\n\n" if parser.epilog else "") + rule + "\n"
    return parser


def _option_strings(parser: argparse.ArgumentParser) -> list[str]:
    return [option for action in parser._actions for option in action.option_strings]


def check_unknown_options(parser: argparse.ArgumentParser, argv: Sequence[str], job: str) -> None:
    """`CLIError` for an option `parser` does not know, with the nearest one it does.

    Checked before parsing, so that ``--bogus`` is reported as such (argparse would first
    report a missing required option). A token counts as an option when it starts with
    ``--`` (or is ``-`` and a letter); a unique prefix of a known option is accepted, as
    argparse accepts it.
    """
    import difflib

    known = _option_strings(parser)
    for token in argv:
        if token == "--":
            return
        if not (token.startswith("--") and len(token) > 2) and not (
            len(token) == 2 and token[0] == "-" and token[1].isalpha()
        ):
            continue
        name = token.split("=", 1)[0]
        if name in known:
            continue
        longs = {k[2:]: k for k in known if k.startswith("--")}
        near = difflib.get_close_matches(name.lstrip("-"), list(longs), n=1, cutoff=0.7)
        hint = f"; did you mean {longs[near[0]]}?" if near else ""
        where = f"{PROG} {job} --help" if job else f"{PROG} --help"
        if not job:
            hint += f" (the design job takes --poles; other jobs: {_subcommand_list()})"
        raise CLIError(f"unrecognized option {name}{hint} (options: {where})")


def _unknown_job(name: str) -> CLIError:
    import difflib

    near = difflib.get_close_matches(name, list(SUBCOMMANDS) + ["help"], n=1, cutoff=0.5)
    hint = f"did you mean {near[0]!r}? " if near else ""
    return CLIError(f"unknown job {name!r}: {hint}the jobs are {_subcommand_list()}, and --poles for the design")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pvtol-design`` with `argv` (default: ``sys.argv[1:]``); return the exit status.

    The status follows one rule for every job (module docstring): 0 result printed, 1 an
    output could not be written or an internal error, 2 refused, 130 interrupted by Ctrl-C
    (`interrupted`). Never a traceback.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = None
    try:
        load_commands()
        if argv and argv[0] == "help":  # pvtol-design help [NAME]
            if len(argv) > 2 or (len(argv) == 2 and argv[1] not in SUBCOMMANDS):
                raise _unknown_job(argv[1]) if len(argv) == 2 else CLIError("usage: pvtol-design help [NAME]")
            parser = _subcommand_parser(argv[1]) if len(argv) == 2 else _design_parser()
            parser.print_help()
            return EXIT_OK
        if not argv:
            raise CLIError(_no_job_message())
        if argv[0] in SUBCOMMANDS:
            name = argv[0]
            sub = SUBCOMMANDS[name]
            parser, run, check, rest = _subcommand_parser(name), sub.run, sub.check, argv[1:]
        elif not argv[0].startswith("-"):
            raise _unknown_job(argv[0])
        else:
            name, parser, run, check, rest = "", _design_parser(), _run_design, _check_design, argv
        # every one-value option, so that `--y-d -1e3` or `--x0 -0.1,...` parse like `--y-d=-1e3`
        tokens = join_list_options(rest, DASH_VALUE_OPTIONS | value_options(parser))
        check_unknown_options(parser, tokens, name)
        args = parser.parse_args(tokens)
        # warnings are printed once the job is done, and dropped if it is refused (status 2:
        # the one error line only)
        with _holding_warnings():
            if check is not None:
                with core_errors():
                    check(args)
            status = run(args)
        return status
    except CLIError as exc:
        return error(str(exc))
    except SystemExit as exc:  # --help and --version exit through argparse
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    except KeyboardInterrupt:  # Ctrl-C: one line, status 130 (a sweep's names its checkpoint)
        return interrupted(getattr(args, "checkpoint", None))
    except BrokenPipeError:  # e.g. `pvtol-design ... | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_FAILED
    except Exception as exc:  # a bug: one line, never a traceback (PVTOL_DESIGN_TRACEBACK=1 shows it)
        if is_interrupt(exc):  # a Ctrl-C that compiled code wrapped in another error
            return interrupted(getattr(args, "checkpoint", None))
        if os.environ.get("PVTOL_DESIGN_TRACEBACK"):
            raise
        text = " ".join(str(exc).split())[:300]
        print(f"{PROG}: internal error: {type(exc).__name__}: {text} (a bug: please report it with the "
              "command line; PVTOL_DESIGN_TRACEBACK=1 shows the traceback)", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


def console() -> None:
    """The ``pvtol-design`` console script and ``python -m pvtol_design``: `main`, then exit
    with its status. After Ctrl-C (status 130: the line is printed, the checkpoint is on disk)
    it leaves without the interpreter's finalization, which an interrupt inside an import or a
    compile can leave unable to finish (it aborted, or died of the signal, instead of exiting 130)."""
    import os

    status = main()
    if status == EXIT_INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)
