"""``pvtol-design codegen``: C99 code of a controller (issue 11, item 4).

Argument parsing and printing only, over `pvtol_design.outputs.codegen.generate_c` (what the
code is and how it is generated: its module docstring). Registers itself with
`pvtol_design.cli.app` on import; sympy and control are imported inside `_run_codegen`.

Exit status (the rule of every job, `pvtol_design.cli.app`): 0 when both files were
written; 1 when a write failed after the code was generated (one line naming the file; no
partial file is left: each file is written to a temporary file, then renamed); 2 for bad
input, one line ``pvtol-design: error: ...`` on stderr: an option of another algorithm, a
non-positive parameter, a prefix that is not a C identifier, an output directory that does
not exist or cannot be written (checked before generating).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pvtol_design.cli import app as cli
from pvtol_design.cli.controller_options import add_controller_options, controller_from_args

#: Controllers ``--algorithm`` accepts (the static ones).
CODEGEN_CONTROLLERS: tuple[str, ...] = ("1", "2", "3", "lqr")

_EPILOG = """\
examples:
  pvtol-design codegen --algorithm 1 --out build/
      build/pvtol_alg1.h and build/pvtol_alg1.c: the paper's Algorithm 1 (poles at -1)
  pvtol-design codegen --algorithm 3 --c 0.05 --mass 2 --gravity 9.81 --out . --prefix rocket
      rocket.h, rocket.c with rocket_control(), rocket_params, ROCKET_PARAMS_DEFAULT

The function void <prefix>_control(const double state[6], double y_d, const <prefix>_params *,
<prefix>_command *) computes f, tau (eqs 1-3) and the thrust magnitude F and gimbal angle
gamma (eqs 4-6) from x, xdot, y, ydot, theta, thetadot and y_d. Gains and the nominal model
are fields of <prefix>_params; <PREFIX>_PARAMS_DEFAULT (in the header) initializes it with
the values given here. C99, math.h only (link with -lm), no dynamic memory. The code is
generated from the same Python law the simulator runs (traced with sympy).
"""


def _add_codegen_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _EPILOG
    add_controller_options(parser, CODEGEN_CONTROLLERS)
    out = parser.add_argument_group("output")
    out.add_argument("--out", required=True, metavar="DIR", help="existing, writable directory for the two files")
    out.add_argument("--prefix", metavar="NAME",
                     help="C identifier prefix of the function, structs and file names "
                     "(default pvtol_alg1, pvtol_alg2, pvtol_alg3 or pvtol_lqr)")
    out.add_argument("--json", action="store_true",
                     help="print one JSON object (controller, prefix, function, files, params) instead of text")


def _check_directory(path: str) -> Path:
    directory = Path(path)
    if not directory.is_dir():
        raise cli.CLIError(f"--out {path}: {'not a directory' if directory.exists() else 'directory does not exist'}")
    cli.check_writable_directory("--out", path, directory)  # a file can really be created there
    return directory


def _check_codegen(args: argparse.Namespace) -> None:
    """The checks before any heavy import: the output directory, the prefix and the plant."""
    import re

    _check_directory(args.out)
    if args.prefix is not None and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", args.prefix):
        raise cli.CLIError(f"--prefix {args.prefix!r} is not a C identifier (letters, digits, _; not a digit first)")
    cli.params_from_args(args)


def _run_codegen(args: argparse.Namespace) -> int:
    _check_codegen(args)
    directory = Path(args.out)
    from pvtol_design.outputs.codegen import generate_c

    with cli.core_errors():
        controller, _, _ = controller_from_args(args)
        code = generate_c(controller, prefix=args.prefix)
    try:
        files = code.write(directory)
    except OSError as exc:
        cli.error(cli.write_failure("--out", args.out, exc))
        return cli.EXIT_FAILED
    if args.json:
        print(json.dumps({
            "controller": code.label, "prefix": code.prefix, "function": code.function_name,
            "files": [str(f) for f in files], "params": dict(zip(code.param_names, code.param_values, strict=False)),
        }, allow_nan=False))
    else:
        print(f"{code.label}: C99 code of the control law")
        print(f"  function: void {code.function_name}(const double state[6], double y_d, "
              f"const {code.prefix}_params *params, {code.prefix}_command *command)")
        print(f"  defaults: {code.prefix}_params params = {code.prefix.upper()}_PARAMS_DEFAULT;")
        print("wrote:")
        for path in files:
            print(f"  {path}")
    return 0


cli.register_subcommand(
    "codegen", _add_codegen_arguments, _run_codegen, check=_check_codegen,
    help="write a controller's law as self-contained C99 code (header and source, math.h only)",
)
