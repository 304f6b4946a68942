"""``pvtol-design compare``: every controller from the same initial state, one table, one figure.

The actuator options it shares with the other subcommands live in `cli.actuator_options`
(re-exported here: `add_actuator_options`, `actuator_from_args`, `actuator_spec_from_args`).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from pvtol_design.cli import app as cli
from pvtol_design.cli.actuator_options import (  # noqa: F401  (re-exported)
    ACTUATOR_OPTIONS,
    actuator_from_args,
    actuator_spec_from_args,
    add_actuator_options,
    parse_number,
)

_COMPARE_EPILOG = """\
examples:
  pvtol-design compare
      Algorithms 1, 2, 3 and the LQR from Algorithm 1's initial state (sec 2.1.1), y_d = 1,
      1000 s, ideal actuator
  pvtol-design compare --gimbal-limit 15 --thrust-max 2 --plot compare.png
      the same with |gamma| <= 15 deg and F <= 2 m g, and the figure of all responses
  pvtol-design compare --controllers 1,lqr --gimbal-limit 10 --gimbal-rate 30 --servo-tau 0.05 --json
  pvtol-design compare --controllers 1,2,3,lqr,mpc,nmpc --x0 0.4,0.1,0.3,0.2,0.1,0.5 --y-d 20 \\
      --t-final 300 --thrust-max 1.5 --gimbal-limit 10
      Algorithm 3's climb within F <= 1.5 N, |gamma| <= 10 deg: the paper's controllers and the
      LQR clipped by the actuator, the MPCs (sampled at Ts = 0.05 s) with the limits in their
      optimization, the same actuator block in every loop

MPC rows (mpc, nmpc): the actuator options are their hard limits, the MPC options (--horizon,
--q, --r, --theta-max, --y-min, --thrust-rate; --relinearize: the mpc row) apply to them only; they are sampled at their
Ts (--sample-time, default 0.05 s, which then samples every controller), and the table says
which rows are sampled and at what Ts.

Convergence: every state within --tolerance of hover at y_d at t_final (Algorithm 2 ends on
a limit cycle, sec 2.2, and never converges in x). Bad input prints one line
"pvtol-design: error: ..." and exits with status 2.

limits (refused up front): at most 2e6 output samples after t = 0 per controller (t_final / 0.01 s:
t_final <= 2e4 s; memory) and an estimated run time of at most 10 minutes (the controllers
one after the other, t_final x the per-second cost of `pvtol-design simulate --help`).
"""


def _floats(option: str, text: str, n: int) -> tuple[float, ...]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != n:
        raise ValueError(f"{option} needs {n} comma-separated values, got {len(parts)}")
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{option}: not a number in {text!r}") from None


def _controllers(text: str) -> tuple[Any, ...]:
    from pvtol_design.simulation.scenarios import parse_algorithm

    items = [p.strip() for p in text.split(",") if p.strip()]
    if not items:
        raise ValueError("--controllers needs at least one of 1, 2, 3, lqr, mpc, nmpc")
    controllers = tuple(parse_algorithm(item) for item in items)
    if len(set(controllers)) != len(controllers):
        raise ValueError(f"--controllers names a controller twice: {text!r}")
    return controllers


def _mpc_kinds(controllers) -> tuple[str, ...]:
    return tuple(c for c in controllers if c in ("mpc", "nmpc"))


def _as_mpc(args: argparse.Namespace, kind: str) -> argparse.Namespace:
    """`args` as `cli.mpc_options` reads them for one MPC row (``--algorithm kind``);
    --relinearize is the mpc row's (the NMPC predicts with the nonlinear model)."""
    values = {**vars(args), "algorithm": kind}
    if kind == "nmpc":
        values["relinearize"] = None
    return argparse.Namespace(**values)


def _check_mpc_rows(args: argparse.Namespace, controllers, params) -> None:
    """MPC options without an MPC row, bad MPC options, an MPC flight without --sample-time."""
    from pvtol_design.cli import mpc_options
    from pvtol_design.simulation.scenarios import paper_scenario

    kinds = _mpc_kinds(controllers)
    given = [o for o in mpc_options.MPC_OPTIONS if getattr(args, cli._dest(o), None) is not None]
    if given and not kinds:
        raise cli.CLIError(f"{given[0]} applies to the MPC rows only: put mpc or nmpc among --controllers")
    if getattr(args, "relinearize", None) and "mpc" not in kinds:
        raise cli.CLIError("--relinearize applies to the mpc row (the NMPC predicts with the nonlinear model): "
                           "put mpc among --controllers")
    y_d = args.y_d if args.y_d is not None else paper_scenario(1).y_d
    for kind in kinds:
        mpc_options.check_mpc_args(_as_mpc(args, kind), params, y_d)
    if kinds and args.sampling_limits:
        raise cli.CLIError("--sampling-limits applies to the continuous controllers: an MPC is designed for its Ts "
                           "(leave mpc and nmpc out of --controllers)")
    from pvtol_design.cli import open_air_options as air

    if kinds and air.is_flight(args) and args.sample_time is None:
        raise cli.CLIError("compare flies every controller on one flight computer: with mpc or nmpc among "
                           "--controllers give --sample-time (its period, and the MPCs' Ts)")


def _mpc_cost(args: argparse.Namespace, controllers) -> float:
    """Estimated wall time per simulated second of the MPC rows [s/s] (a QP or an NLP per sample)."""
    from pvtol_design.cli.mpc_options import DEFAULT_MPC_PERIOD
    from pvtol_design.cli.simulate import SECONDS_PER_SIMULATED_SECOND

    ts = args.sample_time if args.sample_time is not None else DEFAULT_MPC_PERIOD
    return sum(SECONDS_PER_SIMULATED_SECOND[k] * DEFAULT_MPC_PERIOD / ts for k in _mpc_kinds(controllers))


def _add_compare_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _COMPARE_EPILOG
    run = parser.add_argument_group(
        "scenario (default: Algorithm 1's initial state and y_d of sec 2.1.1, 1000 s)"
    )
    run.add_argument(
        "--x0", metavar="X,XDOT,Y,YDOT,THETA,THETADOT",
        help="initial state, 6 comma-separated values [m, m/s, m, m/s, rad, rad/s]",
    )
    run.add_argument("--y-d", type=parse_number, metavar="Y_D", help="desired altitude y_d [m]")
    run.add_argument("--t-final", type=parse_number, metavar="T", help="duration [s], > 0")
    run.add_argument(
        "--controllers", default="1,2,3,lqr", metavar="LIST",
        help="comma-separated controllers among 1, 2, 3 (the paper's), lqr, and mpc, nmpc (the linear and "
        "nonlinear MPC, which know the actuator limits; sampled at Ts) (default: 1,2,3,lqr)",
    )
    run.add_argument(
        "--lqr-q", metavar="Q1,...,Q6",
        help="LQR state weights, the diagonal of Q in the order x, xdot, y, ydot, theta, "
        "thetadot, each >= 0 (default: 1,1,1,1,1,1)",
    )
    run.add_argument(
        "--lqr-r", metavar="R1,R2",
        help="LQR input weights, the diagonal of R for f, tau, each > 0 (default: 1,1)",
    )
    cli.add_plant_options(parser)
    add_actuator_options(parser)
    from pvtol_design.cli.simulate import add_sampling_options

    add_sampling_options(parser)
    from pvtol_design.cli.mpc_options import DEFAULT_MPC_PERIOD, add_mpc_options

    add_mpc_options(parser, title=(
        "MPC rows (mpc, nmpc among --controllers; --sample-time is their Ts, default "
        f"{DEFAULT_MPC_PERIOD:g} s; the actuator options are their hard input limits)"))
    from pvtol_design.cli.open_air_options import add_open_air_options

    add_open_air_options(parser)
    parser.add_argument(
        "--sampling-limits", action="store_true",
        help="also bisect, for each controller on its paper scenario, the largest sample time and the "
        "largest delay (at --sample-time, default 0.01 s) at which it converges, next to the linear "
        "delay margin (tens of simulations per controller)",
    )
    out = parser.add_argument_group("output")
    out.add_argument(
        "--tolerance", type=parse_number, default=1e-3,
        help="converged: every state within this of hover at y_d at t_final (default 1e-3)",
    )
    out.add_argument("--backend", choices=("fast", "python-control"), default="fast",
                     help="integration back end (default fast)")
    out.add_argument("--json", action="store_true",
                     help="print one JSON object (scenario, actuator, params, controllers) instead of the table")
    out.add_argument("--plot", metavar="PATH", help="write the figure of all responses (.png or .pdf)")
    from pvtol_design.cli.animate_options import add_animation_options

    add_animation_options(parser)


#: Output spacing of `analysis.compare.compare` [s].
COMPARE_DT = 0.01


def _check_compare(args: argparse.Namespace) -> None:
    """Everything compare can be refused for before running (no heavy import)."""
    from pvtol_design.cli import open_air_options as air
    from pvtol_design.cli.simulate import MAX_SAMPLES, SECONDS_PER_SIMULATED_SECOND, output_steps

    air.check_open_air(args, params=cli.params_from_args(args))
    actuator_spec_from_args(args)
    if args.plot is not None:
        cli.check_output_path("--plot", args.plot, cli.PLOT_SUFFIXES)
    from pvtol_design.cli.animate_options import check_animation_args

    check_animation_args(args)
    for option, text, n in (("--x0", args.x0, 6), ("--lqr-q", args.lqr_q, 6), ("--lqr-r", args.lqr_r, 2)):
        if text is not None:
            values = _floats(option, text, n)
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{option} must be finite, got {text!r}")
    if args.lqr_q is not None and any(v < 0 for v in _floats("--lqr-q", args.lqr_q, 6)):
        raise ValueError(f"--lqr-q: each weight must be >= 0, got {args.lqr_q!r}")
    if args.lqr_r is not None and any(v <= 0 for v in _floats("--lqr-r", args.lqr_r, 2)):
        raise ValueError(f"--lqr-r: each weight must be > 0, got {args.lqr_r!r}")
    if args.y_d is not None and not math.isfinite(args.y_d):
        raise ValueError(f"--y-d must be finite, got {args.y_d}")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ValueError(f"--t-final must be a finite number > 0 [s], got {args.t_final:g}")
    t_final = 1000.0 if args.t_final is None else args.t_final
    controllers = _controllers(args.controllers)
    _check_mpc_rows(args, controllers, cli.params_from_args(args))
    n = len(controllers) - len(_mpc_kinds(controllers))
    samples = output_steps(t_final, COMPARE_DT)
    if samples > MAX_SAMPLES:
        raise cli.CLIError(
            f"--t-final {t_final:.10g} s gives {samples:.7g} output samples per controller at {COMPARE_DT:g} s; "
            f"at most {MAX_SAMPLES:g} after t = 0 (memory): use a shorter --t-final"
        )
    route = "python-control" if args.backend == "python-control" else ("numba" if cli.have_numba() else "numpy")
    from pvtol_design.cli.open_air_options import stiffness_factor

    stiff = stiffness_factor(args, cli.params_from_args(args))
    if stiff > 1 and route == "numba":
        route = "numpy"  # auto runs a cold loop on numpy, and its cost estimate knows no stiffness
    cost = SECONDS_PER_SIMULATED_SECOND[route] * stiff
    mpc_cost = _mpc_cost(args, controllers)
    how = f"{cost:g} s per simulated second with {route}" + (
        f", {mpc_cost:g} s for the MPC rows together" if mpc_cost else "")
    cli.check_run_time(f"{len(controllers)} controllers over --t-final {t_final:g} s", t_final * (n * cost + mpc_cost),
                       how, "use a shorter --t-final or fewer --controllers")
    thrust_max = args.thrust_max
    params = cli.params_from_args(args)
    if thrust_max is not None and math.isfinite(thrust_max) and 0 < thrust_max < params.weight:
        cli.warn(f"--thrust-max {thrust_max:g} N is below the weight m g = {params.weight:g} N: the vehicle "
                 "cannot hover, no controller can converge")
    from pvtol_design.cli import open_air_options as air

    air.check_flight_time(args, t_final, runs=len(controllers))


def _run_compare(args: argparse.Namespace) -> int:
    with cli.core_errors():  # every check before the heavy imports
        params = cli.params_from_args(args)
        actuator = actuator_spec_from_args(args)
        x0 = _floats("--x0", args.x0, 6) if args.x0 is not None else None
        q = _floats("--lqr-q", args.lqr_q, 6) if args.lqr_q is not None else None
        r = _floats("--lqr-r", args.lqr_r, 2) if args.lqr_r is not None else None
        controllers = _controllers(args.controllers)
        if (q is not None or r is not None) and "lqr" not in controllers:
            raise ValueError("--lqr-q and --lqr-r need lqr among --controllers")
        if args.tolerance is None or not math.isfinite(args.tolerance) or args.tolerance <= 0:
            raise ValueError(f"--tolerance must be a finite number > 0, got {args.tolerance}")
        if args.plot is not None:
            from pathlib import Path

            path = Path(args.plot)
            if path.suffix.lower() not in (".png", ".pdf"):
                raise ValueError(
                    f"--plot: cannot save a figure as {path.suffix or 'a file without extension'!r}: use .png or .pdf"
                )
            if not path.parent.is_dir():
                raise ValueError(f"--plot: directory {str(path.parent)!r} does not exist")
        from pvtol_design.analysis.compare import compare
        from pvtol_design.cli import open_air_options as air
        from pvtol_design.cli.simulate import sampling_from_args

        sampling = sampling_from_args(args)
        mpc = _mpc_rows(args, controllers, params)
        if air.is_flight(args):
            return _compare_flights(args, controllers, params, q, r, x0, mpc)
        open_air = air.deterministic_kwargs(args)
        result = _solve_or_report(lambda: compare(
            x0=x0, y_d=args.y_d, t_final=args.t_final, controllers=controllers, actuator=actuator,
            params=params, state_weight=q, input_weight=r, tol=args.tolerance, backend=args.backend,
            mpc=mpc, **sampling, **open_air,
        ), controllers)
        if result is None:
            return cli.EXIT_FAILED
        limits = _sampling_limits(controllers, params, args.sample_time or 0.01) if args.sampling_limits else None
    failure = None
    if args.plot is not None:
        from pvtol_design.outputs.plotting import save_figure

        try:
            save_figure(result.figure(), args.plot)
        except OSError as exc:  # the run succeeded: its table is still printed (status 1)
            failure = cli.write_failure("--plot", args.plot, exc)
    if args.animate is not None and failure is None:
        from pvtol_design.cli.animate_options import write_animation

        try:
            write_animation(args, result.responses, kind="many")
        except OSError as exc:
            failure = cli.write_failure("--animate", args.animate, exc)
    if args.json:
        extra = {"open_air": air.describe(args)} if open_air else {}
        print(json.dumps({**result.to_dict(), "sampling": sampling or None, "sampling_limits": limits, **extra},
                         allow_nan=False))
    else:
        print(result.format())
        if open_air:
            print("\n" + air.describe_line(air.describe(args)).strip())
        if sampling:
            print(f"\nevery controller sampled every {sampling['sample_time']:g} s (zero-order hold), "
                  f"delay {sampling['delay']:g} s")
        if limits is not None:
            print("\n" + _format_limits(limits))
        written = [f"  {kind}: {path}" for kind, path in (("plot", args.plot), ("animation", args.animate))
                   if path is not None and failure is None]
        if written:  # as simulate prints them
            print("\nwrote:\n" + "\n".join(written))
    if failure is not None:
        cli.error(failure)
        return cli.EXIT_FAILED
    return 0


def _mpc_rows(args: argparse.Namespace, controllers, params) -> dict | None:
    """`analysis.compare.compare`'s ``mpc``: each MPC row's `make_controller` keywords from the
    MPC and actuator options (`cli.mpc_options.mpc_kwargs`); None without an MPC row."""
    from pvtol_design.cli import mpc_options

    kinds = _mpc_kinds(controllers)
    return {kind: mpc_options.mpc_kwargs(_as_mpc(args, kind), params) for kind in kinds} or None


def _solve_or_report(run, controllers):
    """`run()`; an MPC step whose QP or NLP fails prints one line (its time and state) and gives
    None (exit status 1), as ``simulate --algorithm mpc`` does: never silently replaced."""
    if not _mpc_kinds(controllers):
        return run()
    from pvtol_design.controllers.mpc import MPCSolveError

    try:
        return run()
    except MPCSolveError as exc:
        cli.error(str(exc))
        return None


def _compare_flights(args: argparse.Namespace, controllers, params, q, r, x0, mpc=None) -> int:
    """compare with --gust/--noise/--estimator: every controller flown from the common scenario
    (an MPC at the flight computer's period, --sample-time)."""
    from pvtol_design.analysis.compare import COMMON_SCENARIO, controller_label
    from pvtol_design.cli.flight import run_compare_flights
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.simulation.scenarios import LQR, parse_algorithm

    blocks = {}
    for c in controllers:
        algorithm = parse_algorithm(c)
        options = {"state_weight": q, "input_weight": r} if algorithm == LQR else (mpc or {}).get(algorithm, {})
        blocks[controller_label(c)] = make_controller(algorithm, params=params, **options)
    run = {"x0": x0 if x0 is not None else COMMON_SCENARIO.x0,
           "y_d": args.y_d if args.y_d is not None else COMMON_SCENARIO.y_d,
           "t_final": args.t_final if args.t_final is not None else COMMON_SCENARIO.t_final}
    return run_compare_flights(args, blocks, params, run)


def _sampling_limits(controllers, params, sample_time: float) -> list[dict]:
    """Largest sample time and delay (bisection) and the linear delay margin of each controller."""
    from pvtol_design.analysis import sampling

    rows = []
    for controller in controllers:
        ts = sampling.largest_sample_time(controller, params=params)
        delay = sampling.largest_delay(controller, sample_time=sample_time, params=params)
        rows.append({"controller": str(controller), "largest_sample_time": ts.value,
                     "largest_delay": delay.value, "delay_at_sample_time": sample_time,
                     "linear_delay_margin": sampling.delay_margin(controller, params=params)})
    return rows


def _format_limits(rows: list[dict]) -> str:
    def g(v):
        return "none" if v is None else f"{v:.4g} s"

    lines = ["sampling limits on each controller's paper scenario (bisection to 1 %; linear: the "
             "smallest delay margin at f, tau about hover):",
             f"  {'controller':<10} {'largest Ts':>11} {'largest delay':>14} {'at Ts':>8} {'linear delay margin':>20}"]
    for r in rows:
        lines.append(f"  {r['controller']:<10} {g(r['largest_sample_time']):>11} {g(r['largest_delay']):>14} "
                     f"{g(r['delay_at_sample_time']):>8} {g(r['linear_delay_margin']):>20}")
    return "\n".join(lines)


cli.register_subcommand(
    "compare", _add_compare_arguments, _run_compare,
    "run every controller (Algorithms 1-3, LQR, MPC, NMPC) from the same initial state, with or without actuator limits",
    check=_check_compare,
)
