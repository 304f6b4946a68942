"""``pvtol-design optimize``: a hover-to-hover transfer within the thrust and gimbal limits
(issue 18, item 3).

Plans with `pvtol_design.controllers.trajopt.optimize_transfer` (CasADi and IPOPT: the
``nmpc`` extra) a minimum-time transfer (``--mode min-time``, the default) or a fixed-time
minimum-effort one (``--mode min-effort --duration T``) that respects F <= --thrust-max,
|gamma| <= --gimbal-limit and the rates --thrust-rate and --gimbal-rate exactly, and puts
it beside the flat planner's unconstrained plan of the same duration (which ignores the
limits: the report says by how much it breaks each) and, for a minimum-time transfer, beside
the fastest flat plan that respects them (bisection on its duration).

JSON output (``--json``): ``start``, ``end``, ``mode``, ``limits`` (thrust_max [N],
gimbal_max_deg, thrust_rate [N/s], gimbal_rate_deg [deg/s], null when not given),
``params``, ``optimized`` (``status``, ``success``, ``duration`` [s], ``effort`` [s],
``thrust_peak`` [N], ``gimbal_peak_deg``, ``limit_ratios`` (peak / limit per limit),
``end_error`` [m and m/s: the plan flown by DOP853], ``solve_time`` [s]), ``flat_same_duration``
(``limit_ratios`` of the flat plan of the optimized duration) and ``fastest_flat`` (its
duration [s], or null for min-effort), ``plan_margin``, ``flights`` and ``files``.

``--fly tracking`` / ``--fly mpc`` (repeatable) fly the plan on the nonlinear plant with the
actuator's F, gamma and gimbal-rate limits in the loop (`controllers.transfer_flight`): the
tracking controller at 100 Hz or a tracking MPC (``--sample-time``, ``--horizon``). Each entry
of ``flights``: ``controller``, ``status``, ``max_position_error`` [m] (against the plan),
``final_error`` [m] (to the end hover), ``settle_time`` [s] (within 1 cm of the end for
good; null: never), ``command_ratios`` (peak / limit of F_cmd, |gamma_cmd| and their rates,
before the actuator), ``thrusting_ratios`` (the same, gamma counted where F_cmd >= 0.1 m g),
``exceeded`` (the limits a command broke) and ``saturation_time`` [s]; a failed MPC step
gives ``status`` "failed" and its ``message`` (time and state). ``--plan-margin F`` plans
within (1 - F) of each limit (of the thrust above m g) and flies with the full ones: a plan
on every limit (a minimum-time one) leaves the feedback nothing to correct with.

Exit status: 0 planned (whatever IPOPT's status: a failed solve says so); 1 an output file
could not be written; 2 bad input (nothing planned).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

from pvtol_design.cli import app as cli

#: The controllers ``--fly`` takes (`controllers.transfer_flight.FLY_CONTROLLERS`; a test keeps them equal).
FLY_CHOICES = ("tracking", "mpc")

_EPILOG = """\
examples:
  pvtol-design optimize --from 0,1 --to 5,3 --thrust-max 1.5 --gimbal-limit 10 --thrust-rate 2 --gimbal-rate 30
      the quickest transfer within F <= 1.5 N, |gamma| <= 10 deg, |dF/dt| <= 2 N/s and
      |dgamma/dt| <= 30 deg/s, beside the fastest flat plan that respects them
  pvtol-design optimize --from 0,1 --to 5,3 --mode min-effort --duration 20 --thrust-max 1.5 --csv plan.csv
      the least-effort transfer in 20 s, its nodes (t, states, F, gamma) written as CSV
  pvtol-design optimize --from 0,1 --to 5,3 --thrust-max 1.5 --gimbal-limit 10 --gimbal-rate 30 \
          --plan-margin 0.1 --fly tracking --fly mpc
      plan within 90 % of the limits, then fly the plan with the tracking controller and with
      a tracking MPC within the full limits: tracking error, time to 1 cm, command peaks
"""


def _point(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected X,Y (two comma-separated numbers), got {text!r}")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y (two numbers), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y, got {text!r}")
    return x, y


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--from", dest="start", type=_point, required=True, metavar="X,Y", help="start hover [m]")
    parser.add_argument("--to", dest="end", type=_point, required=True, metavar="X,Y", help="end hover [m]")
    parser.add_argument("--mode", choices=("min-time", "min-effort"), default="min-time",
                        help="shortest transfer (default), or least effort in --duration")
    parser.add_argument("--duration", type=cli._number, default=None, metavar="T",
                        help="[s] min-effort: the transfer time (required); min-time: the first guess "
                        "(default 2 + 2 sqrt(distance / 1 m))")
    parser.add_argument("--thrust-max", type=cli._number, default=None, metavar="F", help="F <= this [N] (> m g)")
    parser.add_argument("--gimbal-limit", type=cli._number, default=None, metavar="DEG",
                        help="|gamma| <= DEG degrees (0 < DEG < 90)")
    parser.add_argument("--thrust-rate", type=cli._number, default=None, metavar="N_PER_S", help="|dF/dt| <= this [N/s]")
    parser.add_argument("--gimbal-rate", type=cli._number, default=None, metavar="DEG_PER_S",
                        help="|dgamma/dt| <= this [deg/s]")
    parser.add_argument("--intervals", type=int, default=60, metavar="N",
                        help="shooting intervals (4 <= N <= 400, default 60)")
    fly = parser.add_argument_group(
        "flying the plan (on the nonlinear plant, the actuator's F, gamma and gimbal-rate limits in the loop)")
    fly.add_argument("--fly", action="append", choices=FLY_CHOICES, default=None,
                     help="fly the plan with the tracking controller (flat feedforward + hover LQR, 100 Hz) or a "
                     "tracking MPC (the linear MPC about the plan, --sample-time, --horizon); repeat for both")
    fly.add_argument("--plan-margin", type=cli._number, default=0.0, metavar="FRACTION",
                     help="plan within (1 - FRACTION) of each limit (of the thrust above m g for --thrust-max) and "
                     "fly with the full limits: the feedback's headroom (default 0; 0 <= FRACTION < 1)")
    fly.add_argument("--hold", type=cli._number, default=5.0, metavar="S",
                     help="time flown after the plan ends [s] (default 5)")
    fly.add_argument("--sample-time", type=cli._number, default=None, metavar="TS",
                     help="--fly mpc: the MPC's period [s] (default 0.05, a multiple of 0.01)")
    fly.add_argument("--horizon", type=int, default=None, metavar="N", help="--fly mpc: predicted periods (default 20)")
    cli.add_plant_options(parser)
    parser.add_argument("--csv", metavar="PATH", default=None, help="write the plan's nodes (t, states, F, gamma)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (keys in the module docstring)")


def _limits(args, weight: float | None = None, margin: float = 0.0):
    """The limits of the options; with a `margin`, each shrunk by (1 - margin) (the thrust's
    headroom above the weight m g for thrust_max)."""
    from pvtol_design.controllers.trajopt import TransferLimits

    keep = 1.0 - margin
    shrink = lambda v: None if v is None else keep * v  # noqa: E731
    thrust_max = args.thrust_max
    if thrust_max is not None and margin:
        thrust_max = weight + keep * (thrust_max - weight)
    return TransferLimits(
        thrust_max=thrust_max,
        gimbal_max=None if args.gimbal_limit is None else shrink(math.radians(args.gimbal_limit)),
        thrust_rate=shrink(args.thrust_rate),
        gimbal_rate=None if args.gimbal_rate is None else shrink(math.radians(args.gimbal_rate)),
    )


def _check_fly(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.plan_margin) and 0 <= args.plan_margin < 1):
        raise cli.CLIError(f"--plan-margin must lie in [0, 1), got {args.plan_margin:g}")
    if not (math.isfinite(args.hold) and args.hold >= 0):
        raise cli.CLIError(f"--hold must be a finite number >= 0 [s], got {args.hold:g}")
    flies_mpc = args.fly is not None and "mpc" in args.fly
    for option in ("sample_time", "horizon"):
        if getattr(args, option) is not None and not flies_mpc:
            raise cli.CLIError(f"--{option.replace('_', '-')} applies to --fly mpc only")
    if args.horizon is not None and not 1 <= args.horizon <= 400:
        raise cli.CLIError(f"--horizon must lie in 1..400, got {args.horizon}")
    if args.sample_time is not None:
        steps = args.sample_time / 0.01
        if not (math.isfinite(args.sample_time) and args.sample_time > 0 and abs(steps - round(steps)) < 1e-9):
            raise cli.CLIError(f"--sample-time must be a positive multiple of 0.01 s, got {args.sample_time:g}")


def _check(args: argparse.Namespace) -> None:
    if args.mode == "min-effort" and args.duration is None:
        raise cli.CLIError("--mode min-effort needs --duration")
    if not 4 <= args.intervals <= 400:
        raise cli.CLIError(f"--intervals must be between 4 and 400, got {args.intervals}")
    if args.gimbal_limit is not None and not 0 < args.gimbal_limit < 90:
        raise cli.CLIError(f"--gimbal-limit must be between 0 and 90 degrees, got {args.gimbal_limit:g}")
    for option in ("thrust_max", "thrust_rate", "gimbal_rate", "duration"):
        value = getattr(args, option)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise cli.CLIError(f"--{option.replace('_', '-')} must be a finite number > 0, got {value:g}")
    params = cli.params_from_args(args)
    weight = params.mass * params.gravity
    if args.thrust_max is not None and args.thrust_max <= weight:
        raise cli.CLIError(f"--thrust-max {args.thrust_max:g} N cannot hold the vehicle: it must exceed m g = {weight:g} N")
    if args.mode == "min-time" and args.thrust_max is None and args.thrust_rate is None:
        raise cli.CLIError("--mode min-time needs --thrust-max or --thrust-rate: without a thrust limit there is no minimum")
    _check_fly(args)
    if args.csv is not None:
        cli.check_output_path("--csv", args.csv, (".csv",))
    try:
        import casadi  # noqa: F401
    except ImportError:
        raise cli.CLIError("optimize needs CasADi: pip install 'pvtol_design[nmpc]'") from None


def _peaks(transfer) -> dict:
    return {"thrust_peak": float(transfer.thrust.max()), "gimbal_peak_deg": math.degrees(float(abs(transfer.gamma).max()))}


def _summary(args, transfer, same, fastest) -> dict:
    limits = transfer.limits
    deg = lambda v: None if v is None else math.degrees(v)  # noqa: E731
    return {
        "start": list(args.start), "end": list(args.end), "mode": args.mode,
        "limits": {"thrust_max": limits.thrust_max, "gimbal_max_deg": deg(limits.gimbal_max),
                   "thrust_rate": limits.thrust_rate, "gimbal_rate_deg": deg(limits.gimbal_rate)},
        "params": {name: getattr(transfer.params, name) for name in ("mass", "gravity", "inertia", "arm_length")},
        "optimized": {"status": transfer.status, "success": transfer.success, "duration": transfer.duration,
                      "effort": transfer.effort, **_peaks(transfer),
                      "limit_ratios": limits.excess(transfer.time, transfer.thrust, transfer.gamma),
                      "end_error": transfer.end_error, "solve_time": transfer.solve_time},
        "flat_same_duration": {"limit_ratios": same},
        "fastest_flat": None if fastest is None else {"duration": fastest},
    }


def _format(summary: dict) -> str:
    o = summary["optimized"]
    lines = [f"{summary['mode']} transfer from ({summary['start'][0]:g}, {summary['start'][1]:g}) to "
             f"({summary['end'][0]:g}, {summary['end'][1]:g})",
             f"  IPOPT: {o['status']} in {o['solve_time']:.3g} s",
             f"  duration {o['duration']:.6g} s, effort {o['effort']:.6g} s, peak F {o['thrust_peak']:.6g} N, "
             f"peak |gamma| {o['gimbal_peak_deg']:.6g} deg",
             f"  the plan flown on the model (DOP853) ends {o['end_error']:.3g} from the end hover",
             "", f"  {'limit':<14} {'optimized':>12} {'flat plan, same T':>18}   (peak / limit)"]
    for name, ratio in o["limit_ratios"].items():
        flat = summary["flat_same_duration"]["limit_ratios"].get(name, math.nan)
        lines.append(f"  {name:<14} {ratio:>12.6g} {flat:>18.6g}")
    if summary["fastest_flat"] is not None:
        flat = summary["fastest_flat"]["duration"]
        lines += ["", f"  fastest flat plan within the limits: {flat:.6g} s "
                  f"(the optimized transfer takes {o['duration'] / flat:.3g} of it)"]
    return "\n".join(lines)


def _flights(args: argparse.Namespace, transfer) -> list[dict]:
    """Each --fly flight's report (`transfer_flight.TransferFlight.to_dict`)."""
    if not args.fly:
        return []
    from pvtol_design.controllers.mpc import MPCSolveError
    from pvtol_design.controllers.transfer_flight import fly_transfer

    out = []
    for controller in dict.fromkeys(args.fly):
        options = {"sample_time": args.sample_time or 0.05, "horizon": args.horizon or 20}
        try:
            with cli.core_errors():
                out.append(fly_transfer(transfer, controller, hold=args.hold, **options).to_dict())
        except MPCSolveError as exc:  # reported with its time and state, never replaced
            cli.warn(str(exc))
            out.append({"controller": controller, "status": "failed", "message": str(exc)})
    return out


def _format_flights(summary: dict) -> str:
    flights = summary["flights"]
    if not flights:
        return ""
    margin = summary["plan_margin"]
    lines = ["", "", "flown on the nonlinear plant, the actuator's limits in the loop"
             + (f" (planned within {1 - margin:.3g} of each limit)" if margin else "") + ":",
             f"  {'controller':<10} {'status':<8} {'max |pos err| m':>15} {'final err m':>12} {'within 1 cm at s':>17} "
             f"{'saturated s':>11}  commands peak / limit (F, gamma, rates; gamma where F >= 0.1 m g)"]
    for f in flights:
        if f["status"] == "failed":
            lines.append(f"  {f['controller']:<10} failed: {f['message']}")
            continue
        settle = "never" if f["settle_time"] is None else f"{f['settle_time']:.4g}"
        ratios = ", ".join(f"{k} {v:.4g}" + (f" ({f['thrusting_ratios'][k]:.4g})" if k.startswith("gimbal") else "")
                           for k, v in f["command_ratios"].items())
        lines.append(f"  {f['controller']:<10} {f['status']:<8} {f['max_position_error']:>15.4g} {f['final_error']:>12.4g} "
                     f"{settle:>17} {f['saturation_time']:>11.4g}  {ratios or '-'}")
        if f["exceeded"]:
            lines.append(f"  {'':<10} commands exceeded: {', '.join(f['exceeded'])} (the actuator clipped them)")
    return "\n".join(lines)


def _write_csv(path: str, transfer) -> None:
    import numpy as np

    from pvtol_design.outputs.files import atomic_open

    table = np.column_stack([transfer.time, transfer.states.T, transfer.thrust, transfer.gamma])
    with atomic_open(path, "w") as handle:
        handle.write("t,x,xdot,y,ydot,theta,thetadot,F,gamma\n")
        np.savetxt(handle, table, delimiter=",", fmt="%.17g")


def _run(args: argparse.Namespace) -> int:
    from pvtol_design.controllers.trajopt import fastest_flat_plan, flat_limit_excess, optimize_transfer

    params = cli.params_from_args(args)
    with cli.core_errors():
        limits = _limits(args)
        planned = _limits(args, params.mass * params.gravity, args.plan_margin)
        transfer = optimize_transfer(args.start, args.end, params=params, limits=planned, mode=args.mode,
                                     duration=args.duration, intervals=args.intervals)
        transfer = dataclasses.replace(transfer, limits=limits)  # judged (and flown) against the full limits
        same = flat_limit_excess(args.start, args.end, transfer.duration, params=params, limits=limits)
        fastest = fastest_flat_plan(args.start, args.end, params=params, limits=limits) if args.mode == "min-time" else None
    summary = _summary(args, transfer, same, fastest)
    summary["plan_margin"] = args.plan_margin
    summary["flights"] = _flights(args, transfer) if transfer.success else []
    files = {"csv": None}
    summary["files"] = files
    if not transfer.success:  # IPOPT's last iterate is no plan: report it, write nothing
        cli.warn(f"no transfer found within the limits (IPOPT: {transfer.status}); the figures are its last "
                 "iterate" + ("; --csv not written" if args.csv else ""))
        args.csv = None
    failed = cli.write_outputs([("--csv", "csv", args.csv, lambda: _write_csv(args.csv, transfer))], files)
    if args.json:
        print(json.dumps(summary))
    else:
        print(_format(summary) + _format_flights(summary) + (f"\nwrote:\n  csv: {args.csv}" if files["csv"] else ""))
    if failed is not None:
        cli.error(failed)
        return cli.EXIT_FAILED
    return cli.EXIT_OK


cli.register_subcommand("optimize", _add_arguments, _run,
                        "a minimum-time or minimum-effort transfer within the thrust and gimbal limits", check=_check)
