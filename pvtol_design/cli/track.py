"""``pvtol-design track``: plan a hover-to-hover manoeuvre and track it (issue 6, item 4).

Plans with `pvtol_design.model.flat.plan_point_to_point`, tracks with
`pvtol_design.controllers.tracking.track` (flat feedforward plus hover LQR in flat-point coordinates,
with integral action) on the nonlinear plant, which may be heavier or lighter than the
controller's model (``--mass-mismatch``), and prints the plan's feasibility and the
tracking errors. Loaded by `pvtol_design.cli.app` (`cli.COMMAND_MODULES`); heavy modules are
imported inside `_run_track` only.

``--from`` and ``--to`` take ``x,y``, which may start with '-' (``--from -1,2``):
`cli.main` joins every one-value option with its value (``--from=-1,2``) before parsing.

JSON output (``--json``): one object with the keys

- ``start``, ``end``: [x, y] [m]; ``duration``, ``hold`` [s]; ``basis``, ``n_basis``;
- ``params``: the nominal model (planner and controller), ``plant_params``: the simulated
  vehicle, ``mass_mismatch``: plant mass / nominal mass - 1;
- ``plan``: ``feasible`` (the flat map is regular along the plan, fbar > 0, and the limits
  given are kept: see `plan_warnings` for what it does not promise), ``thrust_peak`` [N],
  ``gimbal_peak`` [rad], ``gimbal_peak_deg``, ``fbar_min`` [m/s^2], ``theta_peak`` [rad],
  ``points`` (of the dense check), ``warnings`` (list of strings, `plan_warnings`),
  ``thrust_max`` [N] and ``gimbal_max`` [rad]
  (the limits asked for, or null), ``violations`` (list of strings), ``solver_success``
  (null when no optimizer ran), ``solver_message``;
- ``tracking``: ``status`` ("ok", "diverged", "singular", "failed"), ``t_end`` [s],
  ``max_position_error``, ``rms_position_error``, ``final_position_error`` [m] (centre of
  mass vs reference, over the manoeuvre and the hold), ``max_state_error`` (max over time
  and states of |s_i - s_ref,i|), ``max_flat_error`` [m] (flat point), ``thrust_peak`` [N],
  ``gimbal_peak`` [rad] and ``gimbal_peak_deg`` of the commands the plant received;
- ``controller``: ``law`` (a description), ``gain_columns``, ``gain_rows`` and ``gains``
  (the 2 x 8 matrix K);
- ``files``: ``plot``, ``csv`` and ``animation``, the paths written or null.

Exit status (the rule of every job, `pvtol_design.cli.app`): 0 when the manoeuvre was
planned and tracked, whatever the tracking outcome (a run that stopped early says so in its
status, and in a warning line); 1 when an output file could not be written (the report is
still printed); 2 for bad input, a limit exceeded (`MIN_DURATION` .. `MAX_DURATION`,
`MAX_SAMPLES`, the time estimate), or a plan that cannot be flown within the limits (the
one error line gives the peaks and the limits, the gimbal angle in degrees): nothing is
tracked or written then.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from pvtol_design.cli import app as cli
from pvtol_design.model.params import INPUTS
from pvtol_design.outputs.files import atomic_open

#: Manoeuvre durations the planner handles [s] (`flat.MIN_DURATION`, `flat.MAX_DURATION`;
#: repeated here so that the check needs no import of the planner; a test keeps them equal).
MIN_DURATION = 0.1
MAX_DURATION = 3000.0
#: Output spacing of the tracking run [s] (`tracking.track`'s default dt).
TRACK_DT = 0.01
#: Most output samples of a tracking run, (duration + hold) / dt: memory (the run, its
#: reference, flat points and errors: about 0.5 kB per sample, 0.25 GB at this limit).
MAX_SAMPLES = 500_000
#: Wall time per simulated second of the tracking loop [s/s] (numpy: 18 s for 1005 s; numba
#: after its compile: 11 s for 13,000 s), with a margin.
SECONDS_PER_SIMULATED_SECOND: dict[str, float] = {"numba": 2e-3, "numpy": 2.5e-2}

#: A plan asking for a peak thrust above this many times the weight m g gets a warning when no
#: --thrust-max is given (real vehicles give 1.2-2 m g; the flat map has no thrust limit).
THRUST_WARN_RATIO = 10.0
#: ... and one asking for a gimbal angle above this [deg] when no --gimbal-limit is given (the
#: flat map allows anything below 90 deg; real gimbals give 5-15 deg).
GIMBAL_WARN_DEG = 45.0

_EPILOG = f"""\
examples:
  pvtol-design track --from 0,1 --to 5,3 --duration 10
      the issue's manoeuvre: hover at (0, 1) to hover at (5, 3) in 10 s, tracked on the
      nominal plant (error ~1e-10 m: the feedforward is exact)
  pvtol-design track --from 0,1 --to 5,3 --duration 10 --mass-mismatch 0.1 --plot track.png
      the same with a plant 10 % heavier than the controller's model, and a figure
  pvtol-design track --from -1,2 --to 3,2 --duration 10 --gimbal-limit 20 --thrust-max 1.5 --json
      a planned trajectory within |gamma| <= 20 deg and F <= 1.5 N, JSON on stdout

"plan: feasible" means that the flat map is regular along the whole plan (checked on 1001
points: fbar = f / m - eps thetadot^2 > 0, so the states and inputs follow from the flat
outputs) and that the plan keeps the limits given (--thrust-max, --gimbal-limit). It does not
mean that a vehicle could fly it: without limits the plan may ask for any thrust. A feasible
plan that asks for a peak thrust above {THRUST_WARN_RATIO:g} m g (without --thrust-max), a
gimbal angle above {GIMBAL_WARN_DEG:g} deg (without --gimbal-limit) or a body angle |theta|
beyond 90 deg (upside down) gets one warning line on stderr, and is still tracked (exit 0).
A plan that cannot be flown within --gimbal-limit / --thrust-max (or that needs fbar <= 0,
free fall) is refused: one error line with its peaks and the limits, exit status 2, nothing
tracked; try a longer --duration or looser limits.

limits (refused up front): {MIN_DURATION:g} s <= --duration <= {MAX_DURATION:g} s (the planner's
polynomial basis is singular to double precision beyond them); (--duration + --hold) / {TRACK_DT:g} s
<= {MAX_SAMPLES:g} samples (memory); an estimated run time of at most 10 minutes
({SECONDS_PER_SIMULATED_SECOND["numpy"]:g} s per simulated second with numpy, {SECONDS_PER_SIMULATED_SECOND["numba"]:g} with numba).
"""  # noqa: E501 (help text: its lines print as written)


def _point(text: str) -> tuple[float, float]:
    """argparse type for 'x,y'."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers x,y, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"x,y must be finite, got {text!r}")
    return x, y


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _add_track_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _EPILOG
    parser.add_argument("--from", dest="start", type=_point, required=True, metavar="X,Y",
                        help="start hover (x, y) [m]; --from -1,2 and --from=-1,2 both work")
    parser.add_argument("--to", dest="end", type=_point, required=True, metavar="X,Y",
                        help="end hover (x, y) [m]")
    parser.add_argument("--duration", type=_number, required=True, metavar="T",
                        help=f"manoeuvre time T [s], {MIN_DURATION:g} <= T <= {MAX_DURATION:g}")
    parser.add_argument("--hold", type=_number, default=5.0, metavar="SECONDS",
                        help="time simulated after the manoeuvre, holding the end hover "
                        "(>= 0, default 5)")
    parser.add_argument("--mass-mismatch", type=_number, default=0.0, metavar="FRACTION",
                        help="plant mass = (1 + FRACTION) x the nominal --mass; the planner and "
                        "the controller keep the nominal model (> -1, default 0)")
    parser.add_argument("--gimbal-limit", type=_number, default=None, metavar="DEG",
                        help="plan with |gamma| <= DEG degrees (0 < DEG < 90)")
    parser.add_argument("--thrust-max", type=_number, default=None, metavar="F",
                        help="plan with thrust magnitude F <= this [N] (> the weight m g)")
    parser.add_argument("--basis", choices=("polynomial", "bezier"), default="polynomial",
                        help="flat-output basis of the planner (default polynomial)")
    cli.add_plant_options(parser)
    parser.add_argument("--accelerator", choices=("auto", "numba", "numpy"), default="numpy",
                        help="fast back end: numpy (default: no compilation, about 1 s per run) "
                        "or numba (about 10 s to compile, then milliseconds)")
    parser.add_argument("--plot", metavar="PATH", default=None,
                        help="write a figure (path, position error, gimbal angle, thrust) to "
                        "PATH (.png or .pdf)")
    parser.add_argument("--csv", metavar="PATH", default=None,
                        help="write the run (t, states, inputs, F, gamma, references, flat "
                        "points, position error) to PATH as CSV")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object instead of the text report (keys in "
                        "the module docstring of pvtol_design.cli.track)")
    from pvtol_design.cli.animate_options import add_animation_options

    add_animation_options(parser)


def write_csv(path: Path, names, data) -> Path:
    """Write a table atomically (temporary file in the same directory, then os.replace)."""
    import numpy as np

    with atomic_open(path, "w") as handle:
        np.savetxt(handle, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    return path


def _finite(value):
    """`value` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(value, dict):
        return {key: _finite(val) for key, val in value.items()}
    if isinstance(value, list):
        return [_finite(val) for val in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.6g}"


def _report(summary: dict) -> str:
    plan, run = summary["plan"], summary["tracking"]
    start, end = summary["start"], summary["end"]
    lines = [
        f"trajectory: ({_num(start[0])}, {_num(start[1])}) -> ({_num(end[0])}, {_num(end[1])}) "
        f"in {_num(summary['duration'])} s, {summary['basis']} basis, "
        f"{summary['n_basis']} functions per flat output",
        f"plan (dense check, {plan['points']} points): "
        + (f"feasible: the flat map is regular (fbar > 0 throughout) and {_limits_text(plan)}"
           if plan["feasible"] else "INFEASIBLE"),
        f"  peak thrust F        {_num(plan['thrust_peak'])} N"
        + (f" (limit {_num(plan['thrust_max'])} N)" if plan["thrust_max"] is not None else ""),
        f"  peak gimbal |gamma|  {plan['gimbal_peak_deg']:.4g} deg"
        + (f" (limit {math.degrees(plan['gimbal_max']):.4g} deg)" if plan["gimbal_max"] is not None else ""),
        f"  peak body |theta|    {math.degrees(plan['theta_peak']):.4g} deg",
        f"  min fbar             {_num(plan['fbar_min'])} m/s^2 (> 0 needed)",
        *(f"  warning: {w}" for w in plan["warnings"]),
        *(f"  violation: {v}" for v in plan["violations"]),
        f"tracking on the nonlinear plant, mass {_num(summary['plant_params']['mass'])} kg "
        f"({summary['mass_mismatch']:+.1%} of nominal), {_num(summary['duration'])} s + "
        f"{_num(summary['hold'])} s hold: {run['status']}",
        f"  controller: {summary['controller']['law']}",
        f"  max position error   {_num(run['max_position_error'])} m",
        f"  RMS position error   {_num(run['rms_position_error'])} m",
        f"  final position error {_num(run['final_position_error'])} m",
        f"  max state error      {_num(run['max_state_error'])}",
        f"  peak thrust F        {_num(run['thrust_peak'])} N",
        f"  peak gimbal |gamma|  {run['gimbal_peak_deg']:.4g} deg",
    ]
    written = [f"  {kind}: {path}" for kind, path in summary["files"].items() if path]
    if written:  # as simulate prints them
        lines += ["wrote:", *written]
    return "\n".join(lines)


def _limits_text(plan: dict) -> str:
    given = []
    if plan["thrust_max"] is not None:
        given.append(f"F <= {_num(plan['thrust_max'])} N")
    if plan["gimbal_max"] is not None:
        given.append(f"|gamma| <= {math.degrees(plan['gimbal_max']):.4g} deg")
    return (
        f"within the limits given ({', '.join(given)})"
        if given
        else "no limits given (so it does not say that a vehicle could fly it)"
    )


def plan_warnings(traj, *, thrust_max: float | None = None, gimbal_limit_deg: float | None = None) -> list[str]:
    """What a feasible plan asks beyond what a vehicle could give, one phrase each.

    A peak thrust above `THRUST_WARN_RATIO` m g (when no `thrust_max` was given; above it the
    plan is infeasible), a peak gimbal angle above `GIMBAL_WARN_DEG` (when no
    `gimbal_limit_deg` was given) and a peak body angle |theta| beyond pi/2 (upside down).
    """
    weight = traj.params.weight
    feas = traj.feasibility
    out = []
    ratio = feas.thrust_peak / weight
    if thrust_max is None and ratio > THRUST_WARN_RATIO:
        out.append(f"peak thrust {feas.thrust_peak:.3g} N = {ratio:.3g} m g (above {THRUST_WARN_RATIO:g} m g; "
                   "vehicles give 1.2-2 m g: plan with --thrust-max)")
    gimbal = math.degrees(feas.gimbal_peak)
    if gimbal_limit_deg is None and gimbal > GIMBAL_WARN_DEG:
        out.append(f"peak gimbal {gimbal:.4g} deg (above {GIMBAL_WARN_DEG:g} deg; gimbals give 5-15 deg: "
                   "plan with --gimbal-limit)")
    theta = _theta_peak(traj)
    if theta > math.pi / 2:
        out.append(f"peak body angle |theta| {math.degrees(theta):.4g} deg (beyond 90 deg: upside down)")
    return out


def _theta_peak(traj) -> float:
    from pvtol_design.model.params import STATES

    return float(max(abs(v) for v in traj.states[STATES.index("theta")]))


def _check_track(args: argparse.Namespace) -> None:
    """Everything the track job can be refused for before planning (no heavy import)."""
    if args.plot:
        cli.check_output_path("--plot", args.plot, cli.PLOT_SUFFIXES)
    if args.csv:
        cli.check_output_path("--csv", args.csv)
    if args.plot and args.csv and Path(args.plot).resolve() == Path(args.csv).resolve():
        raise cli.CLIError("--csv and --plot name the same file")
    from pvtol_design.cli.animate_options import check_animation_args

    check_animation_args(args)
    params = cli.params_from_args(args)
    if not math.isfinite(args.duration) or args.duration <= 0:
        raise cli.CLIError(f"--duration must be a finite number > 0 [s], got {args.duration:g}")
    if not MIN_DURATION <= args.duration <= MAX_DURATION:
        raise cli.CLIError(
            f"--duration {args.duration:g} s is outside {MIN_DURATION:g}..{MAX_DURATION:g} s: the planner's "
            "polynomial basis in t / T is singular to double precision beyond that"
        )
    if not math.isfinite(args.mass_mismatch) or args.mass_mismatch <= -1:
        raise cli.CLIError(f"--mass-mismatch must be a finite number > -1, got {args.mass_mismatch:g}")
    if not math.isfinite(args.hold) or args.hold < 0:
        raise cli.CLIError(f"--hold must be a finite number >= 0, got {args.hold:g}")
    if args.gimbal_limit is not None and not (0 < args.gimbal_limit < 90):
        raise cli.CLIError(f"--gimbal-limit must be between 0 and 90 degrees, got {args.gimbal_limit:g}")
    if args.thrust_max is not None and not (math.isfinite(args.thrust_max) and args.thrust_max > params.weight):
        raise cli.CLIError(
            f"--thrust-max must be a finite number above the hover thrust m g = {params.weight:g} N, "
            f"got {args.thrust_max:g} N"
        )
    samples = (args.duration + args.hold) / TRACK_DT + 1
    if samples > MAX_SAMPLES:
        raise cli.CLIError(
            f"--duration {args.duration:g} s + --hold {args.hold:g} s at {TRACK_DT:g} s gives {samples:.3g} samples; "
            f"at most {MAX_SAMPLES:g} (memory: about 0.5 kB each): use a shorter --hold or --duration"
        )
    route = "numpy" if args.accelerator == "numpy" or (args.accelerator == "auto" and not cli.have_numba()) else "numba"
    cost = SECONDS_PER_SIMULATED_SECOND[route]
    total = args.duration + args.hold
    cli.check_run_time(f"tracking {total:g} s", total * cost, f"{cost:g} s per simulated second with {route}",
                       "use a shorter --hold or --duration" + (", or --accelerator numba" if route == "numpy" else ""))


def _violations(feas) -> list[str]:
    """The plan's violations in the user's units (the gimbal angle in degrees)."""
    out = []
    if feas.fbar_min <= 0:
        out.append(f"fbar reaches {feas.fbar_min:.3g} m/s^2 <= 0 (free fall / inverted thrust)")
    if feas.thrust_max is not None and feas.thrust_peak > feas.thrust_max * (1 + 1e-9):
        out.append(f"thrust F peaks at {feas.thrust_peak:.6g} N > --thrust-max {feas.thrust_max:.6g} N")
    if feas.gimbal_max is not None and feas.gimbal_peak > feas.gimbal_max * (1 + 1e-9):
        out.append(f"gimbal |gamma| peaks at {math.degrees(feas.gimbal_peak):.4g} deg > --gimbal-limit "
                   f"{math.degrees(feas.gimbal_max):.4g} deg")
    if not out and not feas.feasible:
        out = list(feas.violations)
    return out


def _run_track(args: argparse.Namespace) -> int:
    _check_track(args)  # also the registered check; cheap to repeat for direct callers
    from dataclasses import replace

    from pvtol_design.controllers import tracking

    with cli.core_errors():
        params = cli.params_from_args(args)
        plant_params = replace(params, mass=params.mass * (1.0 + args.mass_mismatch))
        traj, warnings = _plan(args, params)
        controller = tracking.make_tracking_controller(traj)
        result = tracking.track(
            traj, plant_params=plant_params, controller=controller, hold=args.hold,
            accelerator=args.accelerator,
        )
    files, failure = _write_track_files(args, result)
    summary = _track_summary(args, traj, warnings, params, plant_params, result, controller, files)
    if args.json:
        print(json.dumps(_finite(summary), allow_nan=False))
    else:
        print(_report(summary))
    if result.response.status != "ok":
        cli.warn(f"the tracking run stopped early: {result.response.message}")
    if failure is not None:
        cli.error(failure)
        return cli.EXIT_FAILED
    return cli.EXIT_OK


def _plan(args: argparse.Namespace, params):
    """The flat plan of the options and its warnings; `cli.CLIError` when it breaks the limits."""
    from pvtol_design.model import flat

    traj = flat.plan_point_to_point(
        args.start, args.end, args.duration, params=params, basis=args.basis, thrust_max=args.thrust_max,
        gimbal_max=None if args.gimbal_limit is None else math.radians(args.gimbal_limit),
    )
    feas = traj.feasibility
    if not feas.feasible:
        raise cli.CLIError(
            f"the manoeuvre cannot be flown within the limits in {args.duration:g} s: "
            + "; ".join(_violations(feas))
            + " (nothing tracked; try a longer --duration or looser limits)"
        )
    warnings = plan_warnings(traj, thrust_max=args.thrust_max, gimbal_limit_deg=args.gimbal_limit)
    if warnings:  # one line (cli.main prints the warnings when the job is done)
        cli.warn("the plan asks for more than a vehicle could give: " + "; ".join(warnings))
    return traj, warnings


def _write_track_files(args: argparse.Namespace, result) -> tuple[dict, str | None]:
    """Write --plot, --csv, --animate; (the files written, the one-line failure or None)."""
    from pvtol_design.controllers import tracking

    files = {"plot": None, "csv": None, "animation": None}
    failure = None
    try:
        if args.plot:
            from pvtol_design.outputs.plotting import save_figure

            failure = ("--plot", args.plot)
            save_figure(tracking.plot_tracking(result), Path(args.plot))
            files["plot"] = str(Path(args.plot))
        if args.csv:
            failure = ("--csv", args.csv)
            names, data = result.table()
            cli.announce_large_file("--csv", args.csv, data.size * 17, f"{data.shape[0]} rows")
            write_csv(Path(args.csv), names, data)
            files["csv"] = str(Path(args.csv))
        if args.animate is not None:
            from pvtol_design.cli.animate_options import write_animation

            failure = ("--animate", args.animate)
            write_animation(args, result, kind="tracking")
            files["animation"] = args.animate
        failure = None
    except OSError as exc:
        failure = cli.write_failure(failure[0], failure[1], exc)
    return files, failure


def _track_summary(args, traj, warnings, params, plant_params, result, controller, files) -> dict:
    """The JSON summary of a tracking run."""
    from pvtol_design.controllers import tracking

    feas, metrics, resp = traj.feasibility, result.metrics, result.response
    plan = {
        "feasible": feas.feasible, "thrust_peak": feas.thrust_peak, "gimbal_peak": feas.gimbal_peak,
        "gimbal_peak_deg": math.degrees(feas.gimbal_peak), "fbar_min": feas.fbar_min,
        "theta_peak": _theta_peak(traj), "points": int(len(traj.time)), "warnings": warnings,
        "thrust_max": feas.thrust_max, "gimbal_max": feas.gimbal_max, "violations": list(feas.violations),
        "solver_success": feas.solver_success, "solver_message": feas.solver_message,
    }
    return {
        "start": list(traj.start), "end": list(traj.end), "duration": traj.duration, "hold": float(args.hold),
        "basis": traj.basis, "n_basis": traj.n_basis, "params": params.as_dict(),
        "plant_params": plant_params.as_dict(), "mass_mismatch": float(args.mass_mismatch),
        "plan": plan,
        "tracking": {"status": resp.status, "t_end": resp.t_end, **metrics.to_dict(),
                     "gimbal_peak_deg": math.degrees(metrics.gimbal_peak)},
        "controller": {
            "law": "flat feedforward + hover LQR in flat-point coordinates, integral action",
            "gain_rows": list(INPUTS),
            "gain_columns": list(tracking.GAIN_COLUMNS),
            "gains": tracking.controller_gains(controller).tolist(),
        },
        "files": files,
    }


cli.register_subcommand(
    "track", _add_track_arguments, _run_track, "plan a hover-to-hover manoeuvre and track it",
    check=_check_track,
)
