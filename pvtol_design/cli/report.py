"""``pvtol-design report``: one self-contained HTML report of a design and its scenario (issue 13, item 3).

Argument parsing and printing only, over `pvtol_design.outputs.report.write_report` (what the
report holds: its module docstring). The controller options are those of ``pvtol-design
margins`` (`pvtol_design.cli.controller_options`, ``--algorithm`` defaulting to 1 here), the
scenario options those of ``simulate`` (``--x0``, ``--y-d``, ``--t-final``), the actuator
options those of ``compare``. Registers itself with `pvtol_design.cli.app` on import; the
simulation stack and matplotlib are imported inside `_run_report`.

Exit status (the rule of every job, `pvtol_design.cli.app`): 0 when the report was written
(also for a run that diverged: the report says so); 2 for bad input (one line
``pvtol-design: error: ...`` on stderr, checked before anything is simulated: paths, values,
misplaced options, an estimated run time above the limit of `cli.check_run_time`); 1 when the
file could not be written after the work.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex

from pvtol_design.cli import app as cli
from pvtol_design.cli.controller_options import TUNING_OPTIONS, add_controller_options, controller_from_args

#: Controllers the report takes.
REPORT_CONTROLLERS: tuple[str, ...] = ("1", "2", "3", "lqr", "mpc", "nmpc")
#: The model predictive controllers among them.
MPC_CONTROLLERS: tuple[str, ...] = ("mpc", "nmpc")
#: Extensions of ``--out``.
REPORT_SUFFIXES: tuple[str, ...] = (".html", ".htm")
#: Exit status when the report could not be written after the work (`cli.app` rule).
EXIT_WRITE_FAILED = getattr(cli, "EXIT_FAILED", 1)

_EPILOG = """\
examples:
  pvtol-design report --out report.html
      Algorithm 1 with the paper's poles (four at -1) on its paper scenario (sec 2.1.1)
  pvtol-design report --poles=-1+1j,-1-1j,-2,-2 --mass 2 --gravity 9.81 --out alg1.html
  pvtol-design report --algorithm 3 --gimbal-limit 10 --thrust-max 2 --basin-grid 21x21 --out alg3.html
  pvtol-design report --algorithm 2 --t-final 200 --no-basin --no-animation --out alg2.html
  pvtol-design report --algorithm mpc --thrust-max 1.5 --gimbal-limit 10 --x0 0.4,0.1,0.3,0.2,0.1,0.5 \\
      --y-d 20 --t-final 100 --out mpc.html
      the linear MPC (Ts = 0.05 s, N = 20) within the limits on Algorithm 3's climb

The page holds the design (poles, gains, polynomials; the tuning of Algorithms 2, 3 and the
LQR), the simulated response and its metrics, the control effort and the actuator table,
the basin of attraction, the stability margins about hover, an animation of the run, and the
command and package versions that produced it. Every image is embedded (base64): the file
opens offline as it is. For --algorithm mpc or nmpc (sampled at --sample-time, default 0.05 s;
the actuator options are their hard limits) the page states the limits, horizon and weights
and the unconstrained gain (the discrete LQR at Ts) and leaves out the basin map and the
margins, saying why (both handle continuous loops only).
"""


def _grid(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        n1, n2 = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N1xN2 (e.g. 41x41), got {text!r}") from None
    if n1 < 2 or n2 < 2:
        raise argparse.ArgumentTypeError(f"each grid size must be at least 2, got {text!r}")
    return n1, n2


def _add_report_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _EPILOG
    add_controller_options(parser, REPORT_CONTROLLERS)
    for action in parser._actions:  # argparse keeps no public list of its actions
        if "--algorithm" in action.option_strings:
            action.required = False
            action.default = "1"
            action.help = (action.help or "") + ", mpc / nmpc the linear / nonlinear MPC within the actuator limits (default 1)"
    run = parser.add_argument_group("scenario (default: the paper's for the algorithm; the LQR takes Algorithm 1's)")
    run.add_argument("--x0", metavar="X,XDOT,Y,YDOT,THETA,THETADOT",
                     help="initial state, 6 comma-separated values [m, m/s, m, m/s, rad, rad/s]")
    run.add_argument("--y-d", type=cli._number, metavar="Y_D", help="desired altitude y_d [m]")
    run.add_argument("--t-final", type=cli._number, metavar="T", help="duration [s], > 0")
    from pvtol_design.cli.actuator_options import add_actuator_options

    add_actuator_options(parser)
    from pvtol_design.cli.mpc_options import DEFAULT_MPC_PERIOD, add_mpc_options

    add_mpc_options(parser, title=(
        f"MPC (--algorithm mpc or nmpc; --sample-time is its period Ts, default {DEFAULT_MPC_PERIOD:g} s; "
        "the actuator options are its hard input limits)"))
    parser.add_argument("--sample-time", type=cli._number, metavar="S",
                        help=f"--algorithm mpc or nmpc: the MPC's period Ts [s] (default {DEFAULT_MPC_PERIOD:g})")
    out = parser.add_argument_group("report")
    out.add_argument("--out", required=True, metavar="PATH", help="the HTML file to write (.html)")
    out.add_argument("--basin-grid", type=_grid, metavar="N1xN2",
                     help="grid of the basin map over x(0) in [-10, 10] m, theta(0) in [-1.5, 1.5] rad (default "
                     "41x41; mpc 15x15, a QP per sample of each run; nmpc none unless given, an NLP per sample)")
    out.add_argument("--no-basin", action="store_true", help="leave the basin map out")
    out.add_argument("--no-margins", action="store_true", help="leave the stability margins out")
    out.add_argument("--no-animation", action="store_true", help="leave the animation out")
    out.add_argument("--max-frames", type=int, default=120, metavar="N",
                     help="frame cap of the embedded animation, 2..2400 (default 120; the file grows with it)")
    out.add_argument("--accelerator", choices=("auto", "numba", "numpy"), default="auto",
                     help="of the simulations and the basin sweep (default auto: numba when worth compiling)")
    out.add_argument("--json", action="store_true",
                     help="print one JSON object (path, size_bytes, sections, images, status, elapsed_s) "
                     "instead of the text lines")


def _x0(text: str) -> tuple[float, ...]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 6:
        raise ValueError(f"--x0 needs 6 comma-separated values (x, xdot, y, ydot, theta, thetadot), got {len(parts)}")
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--x0: not a number in {text!r}") from None


def _command(args: argparse.Namespace) -> str:
    """The command line, every option that was given or matters spelled out (in a fixed order)."""
    words = ["pvtol-design", "report", "--algorithm", str(args.algorithm)]
    if args.poles is not None:
        words.append(f"--poles={args.poles}")
    if args.allow_unstable:
        words.append("--allow-unstable")
    for option, key in TUNING_OPTIONS.items():
        if getattr(args, key) is not None:
            words += [option, f"{getattr(args, key):g}"]
    for option in cli.PLANT_OPTIONS:
        words.append(f"{option}={getattr(args, cli._dest(option)):g}")
    if args.x0 is not None:
        words.append(f"--x0={args.x0}")
    for option, key in (("--y-d", "y_d"), ("--t-final", "t_final"), ("--gimbal-limit", "gimbal_limit"),
                        ("--thrust-max", "thrust_max"), ("--gimbal-rate", "gimbal_rate"), ("--servo-tau", "servo_tau"),
                        ("--sample-time", "sample_time"), ("--y-min", "y_min"), ("--thrust-rate", "thrust_rate")):
        if getattr(args, key, None) is not None:
            words.append(f"{option}={getattr(args, key):g}")
    for option, key in (("--horizon", "horizon"), ("--q", "q"), ("--r", "r"), ("--theta-max", "theta_max")):
        if getattr(args, key, None) is not None:
            words.append(f"{option}={getattr(args, key)}")
    if getattr(args, "relinearize", None):
        words.append("--relinearize")
    grid = basin_grid(args)
    if grid is None:
        words.append("--no-basin")
    else:
        words += ["--basin-grid", f"{grid[0]}x{grid[1]}"]
    for flag in ("--no-margins", "--no-animation"):
        if getattr(args, cli._dest(flag)):
            words.append(flag)
    words += ["--max-frames", str(args.max_frames), "--accelerator", args.accelerator, "--out", args.out]
    return shlex.join(words)


#: Default basin grid of the report, by controller (None: no map unless --basin-grid is given).
DEFAULT_BASIN_GRID: dict[str, tuple[int, int] | None] = {"mpc": (15, 15), "nmpc": None}


def basin_grid(args: argparse.Namespace) -> tuple[int, int] | None:
    """The report's basin grid: --basin-grid, else the controller's default; None with --no-basin."""
    if args.no_basin:
        return None
    if args.basin_grid is not None:
        return args.basin_grid
    return DEFAULT_BASIN_GRID.get(str(args.algorithm), (41, 41))


#: Estimated wall time per simulated second of one basin run [s] (as ``pvtol-design basin``).
BASIN_SECONDS_PER_RUN_SECOND: dict[str, float] = {"numba": 3e-6, "numpy": 2.5e-5}
#: Estimated wall time per simulated second of the report's single run [s] (as ``simulate``).
SECONDS_PER_SIMULATED_SECOND: dict[str, float] = {"numba": 3e-5, "numpy": 6e-3}


def _check_report(args: argparse.Namespace) -> None:
    """Everything the report can be refused for, before any heavy import (one line, status 2)."""
    cli.check_output_path("--out", args.out, REPORT_SUFFIXES)
    from pvtol_design.cli.animate_options import FRAME_LIMIT

    if not 2 <= args.max_frames <= FRAME_LIMIT:
        raise cli.CLIError(f"--max-frames must lie in 2..{FRAME_LIMIT}, got {args.max_frames} (each frame takes "
                           f"about 0.15 s to draw and the report embeds every one)")
    cli.params_from_args(args)
    from pvtol_design.cli.actuator_options import actuator_spec_from_args

    actuator_spec_from_args(args)
    if args.x0 is not None:
        values = _x0(args.x0)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"--x0 must be finite, got {args.x0!r}")
    if args.y_d is not None and not math.isfinite(args.y_d):
        raise ValueError(f"--y-d must be finite, got {args.y_d}")
    if args.t_final is not None and (not math.isfinite(args.t_final) or args.t_final <= 0):
        raise ValueError(f"--t-final must be a finite number > 0, got {args.t_final:g}")
    # the paper scenarios' durations (secs 2.1.1, 2.2.1, 2.3.1), without importing the simulation
    t_final = args.t_final if args.t_final is not None else {"2": 1000.0, "3": 1500.0}.get(str(args.algorithm), 30.0)
    route = "numba" if args.accelerator != "numpy" and cli.have_numba() else "numpy"
    grid = basin_grid(args)
    runs = 0 if grid is None else grid[0] * grid[1]
    per_run = BASIN_SECONDS_PER_RUN_SECOND.get(route, 0.0)
    if _check_mpc(args):  # a QP or an NLP every sample of the run and of every basin run (analysis.mpc_sweeps)
        from pvtol_design.cli.sweeps import SECONDS_PER_RUN_SECOND

        route = args.algorithm
        per_run = SECONDS_PER_RUN_SECOND[route] * 0.05 / (args.sample_time or 0.05)
    seconds = t_final * (_seconds_per_second(route) + runs * per_run)
    cli.check_run_time(
        f"the report over {t_final:g} s" + (f" with a {grid[0]}x{grid[1]} basin map" if runs else ""),
        seconds, f"{route}", "use a shorter --t-final, a coarser --basin-grid or --no-basin",
    )


def _seconds_per_second(route: str) -> float:
    if route in MPC_CONTROLLERS:
        from pvtol_design.cli.simulate import SECONDS_PER_SIMULATED_SECOND as SIMULATE_COST

        return SIMULATE_COST[route]
    return SECONDS_PER_SIMULATED_SECOND[route]


def _check_mpc(args: argparse.Namespace) -> bool:
    """Whether the report is an MPC's; refuses tuning options for it, --sample-time for another
    controller, and bad MPC options (`cli.mpc_options.check_mpc_args`)."""
    from pvtol_design.cli import mpc_options

    is_mpc = args.algorithm in MPC_CONTROLLERS
    if not is_mpc:
        if args.sample_time is not None:
            raise cli.CLIError("--sample-time applies to --algorithm mpc or nmpc only (the report's other "
                               "controllers are continuous)")
    else:
        given = [o for o, key in TUNING_OPTIONS.items() if getattr(args, key) is not None]
        given += [o for o in ("--poles", "--allow-unstable") if getattr(args, cli._dest(o))]
        if given:
            raise cli.CLIError(f"{given[0]} does not apply to the {args.algorithm.upper()} (it takes the MPC options)")
    from pvtol_design.simulation.scenarios import paper_scenario

    y_d = args.y_d if args.y_d is not None else paper_scenario(args.algorithm).y_d
    mpc_options.check_mpc_args(args, cli.params_from_args(args), y_d)
    return is_mpc


def _write(args: argparse.Namespace, write, *positional, **keywords):
    """`write(...)`; for an MPC whose QP or NLP fails at run time, one line naming its time and
    state and None (as ``simulate --algorithm mpc``: never silently replaced)."""
    if args.algorithm not in MPC_CONTROLLERS:
        return write(*positional, **keywords)
    from pvtol_design.controllers.mpc import MPCSolveError

    try:
        return write(*positional, **keywords)
    except MPCSolveError as exc:
        cli.error(str(exc))
        return None


def _run_report(args: argparse.Namespace) -> int:
    _check_report(args)
    with cli.core_errors():  # misplaced tuning options, bad values: status 2, before the work
        is_mpc = args.algorithm in MPC_CONTROLLERS
        if not is_mpc:
            controller_from_args(args)
        from pvtol_design.cli.actuator_options import actuator_spec_from_args

        params = cli.params_from_args(args)
        actuator = actuator_spec_from_args(args)
        x0 = _x0(args.x0) if args.x0 is not None else None
        algorithm = args.algorithm if args.algorithm in ("lqr", *MPC_CONTROLLERS) else int(args.algorithm)
        poles = None
        if args.poles is not None:
            from pvtol_design.controllers.design import parse_poles

            poles = parse_poles(args.poles)
        tuning = {key: getattr(args, key) for key in TUNING_OPTIONS.values() if getattr(args, key) is not None}
        if is_mpc:
            from pvtol_design.cli.mpc_options import mpc_kwargs

            tuning = mpc_kwargs(args, params)
        from pvtol_design.outputs.report import write_report

        try:
            result = _write(args, write_report,
                args.out, poles=poles, params=params, algorithm=algorithm, controller_options=tuning or None,
                x0=x0, y_d=args.y_d, t_final=args.t_final, actuator=actuator,
                basin_grid=basin_grid(args), margins=not args.no_margins,
                animation=not args.no_animation, animation_frames=args.max_frames, accelerator=args.accelerator,
                allow_unstable=args.allow_unstable, command=_command(args),
            )
        except OSError as exc:  # the work was done but the file could not be written: status 1
            cli.error(cli.write_failure("--out", args.out, exc))
            return EXIT_WRITE_FAILED
        if result is None:  # an MPC step failed (one line said when and where): nothing written
            return cli.EXIT_FAILED
    summary = {
        "path": str(result.path), "size_bytes": result.size_bytes, "sections": list(result.sections),
        "images": result.images, "status": result.status, "elapsed_s": result.elapsed,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {result.path} ({result.size_bytes / 1e6:.2f} MB, {result.images} images; sections: "
              f"{', '.join(result.sections)}) in {result.elapsed:.1f} s; the run: {result.status}")
    return 0


cli.register_subcommand(
    "report", _add_report_arguments, _run_report, check=_check_report,
    help="write one self-contained HTML report of a design: gains, responses, basin, margins, animation",
)
