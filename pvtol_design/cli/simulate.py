"""``pvtol-design simulate`` and ``pvtol-design table1``: argument parsing and printing only.

``pvtol-design simulate --algorithm {1,2,3}`` runs the paper's scenario of that algorithm
(sections 2.1.1, 2.2.1, 2.3.1) through `pvtol_design.simulation.simulate.simulate`, with any of its
initial state, reference, duration, controller tuning and plant parameters changed from
the command line, and prints a summary (text or ``--json``); ``--csv`` and ``--plot`` write
the trajectory and its figure. ``pvtol-design table1`` prints Table 1, ours next to the
paper's (`pvtol_design.analysis.table1.table1`).

Both register themselves with `pvtol_design.cli.app` on import and import the simulation stack
only when they run.

Exit status: 0 when the simulation ran, whatever its outcome (a run that diverged or hit
the cos(theta) = 0 singularity still exits 0 and says so in its summary: ``status``,
``diverged``, ``t_diverged``); 2 for bad input (one line on stderr, checked before
simulating, including the output paths); 1 when an output file could not be written after
the run (one line on stderr; no partial file is left behind).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import textwrap
from pathlib import Path
from typing import Any

from pvtol_design.cli import app as cli
from pvtol_design.model.params import INPUTS, STATES, THRUST_SIGNALS
from pvtol_design.outputs.files import atomic_open, atomic_write_text  # noqa: F401  (part of this module's API)

__all__ = [
    "CSV_COLUMNS",
    "CONTROLLER_OPTIONS",
    "atomic_open",
    "atomic_write_text",
    "check_output_steps",
    "output_steps",
    "parse_x0",
    "simulation_summary",
    "write_csv",
]

#: Columns of ``--csv``, in order (the header row).
CSV_COLUMNS: tuple[str, ...] = ("t",) + STATES + INPUTS + THRUST_SIGNALS
#: Columns added with an actuator in the loop: the controller's own commands before it.
ACTUATOR_CSV_COLUMNS: tuple[str, ...] = ("F_cmd", "gamma_cmd")
#: Controller options: CLI option -> keyword of `controllers.make_controller`.
CONTROLLER_OPTIONS: dict[str, str] = {
    "--a": "a",
    "--b": "b",
    "--kp": "kp",
    "--damping": "damping",
    "--c": "c",
    "--x-weight": "x_weight",
}
#: Figure formats of ``--plot`` (by extension, as `plotting.save_figure` writes them).
PLOT_SUFFIXES = cli.PLOT_SUFFIXES
#: Largest number of output samples a run may ask for after the one at t = 0 (t_final / dt,
#: `output_steps`), to fail early and clearly instead of running out of memory.
MAX_SAMPLES = 2_000_000
#: Average length of one CSV value with its comma [bytes] (for the notice of a large file).
CSV_BYTES_PER_VALUE = 20
#: Default ``--tolerance``: the final state counts as converged within this of hover at y_d.
DEFAULT_TOLERANCE = 1e-3
#: Exit status for an output file that could not be written after the run.
EXIT_WRITE_FAILED = 1

_SECTIONS = {1: "2.1.1", 2: "2.2.1", 3: "2.3.1"}


# ---------------------------------------------------------------------------------------
# atomic files


def write_csv(path: str | os.PathLike, response: Any) -> Path:
    """Write a simulated trajectory to `path` as CSV, atomically.

    One header row ``t,x,xdot,y,ydot,theta,thetadot,f,tau,F,gamma`` (`CSV_COLUMNS`; with an
    actuator in the loop also ``F_cmd,gamma_cmd``, the controller's commands before it), then
    one row per output sample, each value printed as Python's shortest repr of the float
    (it reads back as exactly the same float). For a run that stopped early the rows end at the last
    sample before the stop (``response.t_end``).

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    response : PVTOLResponse
        A result of `pvtol_design.simulation.simulate.simulate` (``signal(name)`` for every column).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OSError
        Naming `path` (not the temporary file). A file larger than `cli.LARGE_FILE_BYTES`
        is announced on stderr first.
    """
    import numpy as np

    extra = getattr(response, "extra_outputs", {}) or {}
    columns = CSV_COLUMNS + tuple(c for c in ACTUATOR_CSV_COLUMNS if c in extra)
    data = np.column_stack([np.asarray(response.signal(name) if name in CSV_COLUMNS else extra[name], dtype=float)
                            for name in columns])
    cli.announce_large_file("--csv", path, data.size * CSV_BYTES_PER_VALUE, f"{data.shape[0]} rows")
    try:
        with atomic_open(path, "w") as handle:
            handle.write(",".join(columns) + "\n")
            handle.writelines(",".join(map(repr, row)) + "\n" for row in data.tolist())
    except OSError as exc:  # name the user's file, not the temporary one the atomic write used
        raise OSError(exc.errno, exc.strerror or str(exc), os.fspath(path)) from None
    return Path(path)


# ---------------------------------------------------------------------------------------
# parsing


def parse_x0(text: str) -> tuple[float, ...]:
    """The six comma-separated numbers of ``--x0`` (x, xdot, y, ydot, theta, thetadot).

    Range checks (finite values) are the core's (`scenarios.Scenario`).

    Raises
    ------
    ValueError
        For a value that is not a number or a count other than six.
    """
    parts = [part.strip() for part in str(text).split(",")]
    values = []
    for part in parts:
        try:
            values.append(float(part))
        except ValueError:
            raise ValueError(f"--x0: not a number: {part!r}") from None
    if len(values) != len(STATES):
        raise ValueError(
            f"--x0 needs {len(STATES)} comma-separated values ({', '.join(STATES)}), "
            f"got {len(values)}"
        )
    return tuple(values)


# ---------------------------------------------------------------------------------------
# simulate

_SIMULATE_EPILOG = f"""\
examples:
  pvtol-design simulate --algorithm 1
      the paper's Algorithm 1 scenario (sec 2.1.1, Figs 3-4): x0 = (0.1, 0.2, 0.1, 0.2,
      0.1, 0.12), y_d = 1, 30 s
  pvtol-design simulate --algorithm 1 --x0 -0.1,0.2,0.1,0.2,0.1,0.12 --poles -2,-2,-1,-1
      another initial state and another pole placement
  pvtol-design simulate --algorithm 3 --t-final 300 --csv alg3.csv --plot alg3.png
      the first 300 s of the Algorithm 3 scenario (sec 2.3.1), trajectory and figure
  pvtol-design simulate --algorithm 2 --a 0.05 --json
      Algorithm 2 with a smaller saturation sigma_a, the summary as one JSON object

outcome: the summary gives the status of the run: "ok" (it reached t_final),
"diverged" (a state left |state| <= 1e4 or became non-finite, or |theta| exceeded pi:
the vehicle tumbled, as basin and montecarlo count it), "singular" (|theta|
reached pi/2 under Algorithm 2 or 3, which divide by cos theta) or "failed" (the solver
gave up). diverged / t_diverged (JSON) say whether and when it stopped early (any status
but "ok"). converged says whether it reached t_final with every state within
--tolerance of hover at y_d (x = 0, y = y_d, theta = 0, rates 0). A run that stopped
early still writes --csv and --plot with the samples up to the stop.

metrics (pvtol_design.analysis.metrics): y as a step response measured from 0 to y_d (10-90 %
rise time, 2 % settling time, overshoot, steady-state error y_d - y(t_end)); x and
theta as signals regulated to 0 (peak deviation and its time, decay time to 10 % of the
peak, settling time into 2 % of the peak, steady-state error, IAE).

exit status: 0 when the simulation ran, whatever its outcome; 2 for bad input (one line
"pvtol-design: error: ..." on stderr, checked before simulating); {EXIT_WRITE_FAILED} when an
output file could not be written after the run. Files are written atomically (temporary
file, then rename): a failed write leaves no partial file and keeps an existing one.

time: with --backend fast the first run in a process compiles the loop with numba (about
5-8 s per algorithm); --accelerator numpy skips the compile (slower per run).
"""


def add_sampling_options(parser: argparse.ArgumentParser) -> None:
    """``--sample-time S`` and ``--delay S``: run the controller as a sampled-data law."""
    group = parser.add_argument_group("sampled-data controller (the flight computer)")
    group.add_argument(
        "--sample-time", type=cli._number, metavar="S",
        help="sample the state every S seconds and hold the command (zero-order hold); default: continuous",
    )
    group.add_argument(
        "--delay", type=cli._number, metavar="S",
        help="computation delay: each command applies S seconds after its sample (0 <= S <= 1000 "
        "sample periods; needs --sample-time)",
    )


def sampling_from_args(args: argparse.Namespace) -> dict:
    """The ``sample_time``/``delay`` keywords of `simulate` from the options (ValueError if bad)."""
    ts, delay = getattr(args, "sample_time", None), getattr(args, "delay", None)
    if ts is None:
        if delay is not None:
            raise ValueError("--delay needs --sample-time (a continuous controller has no sample to delay)")
        return {}
    if not math.isfinite(ts) or ts <= 0:
        raise ValueError(f"--sample-time must be a finite number > 0 [s], got {ts:g}")
    delay = 0.0 if delay is None else delay
    if not math.isfinite(delay) or delay < 0:
        raise ValueError(f"--delay must be a finite number >= 0 [s], got {delay:g}")
    if delay > 1000 * ts:
        raise ValueError(f"--delay {delay:g} s is more than 1000 sample periods of {ts:g} s")
    return {"sample_time": ts, "delay": delay}


def _add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _SIMULATE_EPILOG + "\n" + _LIMITS_HELP
    parser.add_argument(
        "--algorithm",
        required=True,
        choices=("1", "2", "3", "lqr", "mpc", "nmpc"),
        help="the paper's controller: 1 change of inputs and pole placement (sec 2.1), "
        "2 two saturations (sec 2.2), 3 one saturation (sec 2.3); or lqr, an LQR on the hover "
        "linearization (default weights, on Algorithm 1's scenario); or mpc / nmpc, the linear / "
        "nonlinear model predictive controller within the actuator limits (on Algorithm 1's "
        "scenario; options below); runs its paper scenario unless changed by the options below",
    )
    run = parser.add_argument_group("scenario (default: the paper's for the algorithm)")
    run.add_argument(
        "--x0",
        metavar="X,XDOT,Y,YDOT,THETA,THETADOT",
        help="initial state, 6 comma-separated values [m, m/s, m, m/s, rad, rad/s]; may "
        "start with '-' (--x0 -0.1,0,0,0,0,0)",
    )
    run.add_argument("--y-d", type=cli._number, metavar="Y_D", help="desired altitude y_d [m]")
    run.add_argument("--t-final", type=cli._number, metavar="T", help="duration [s], > 0")
    run.add_argument(
        "--dt",
        type=cli._number,
        metavar="DT",
        help=f"spacing of the output samples [s] (the solver's steps are adaptive; default "
        f"0.01; at most {MAX_SAMPLES:g} samples after t = 0, t_final / dt; above {COARSE_DT:g} s the metrics are not meaningful)",
    )

    from pvtol_design.cli.controller_options import add_tuning_options

    add_tuning_options(parser)
    cli.add_plant_options(parser)
    from pvtol_design.cli.actuator_options import add_actuator_options

    add_actuator_options(parser)

    _add_integration_options(parser)
    add_sampling_options(parser)
    from pvtol_design.cli.mpc_options import add_mpc_options

    add_mpc_options(parser)
    from pvtol_design.cli.open_air_options import add_open_air_options

    add_open_air_options(parser)

    _add_output_options(parser)
    from pvtol_design.cli.animate_options import add_animation_options

    add_animation_options(parser)


def _add_integration_options(parser: argparse.ArgumentParser) -> None:
    num = parser.add_argument_group("integration")
    num.add_argument(
        "--backend",
        choices=("fast", "python-control"),
        default="fast",
        help="fast: one fused right-hand side of the same blocks, RK45 compiled with numba "
        "when installed (default); python-control: control.input_output_response, the "
        "slow reference",
    )
    num.add_argument(
        "--accelerator",
        choices=("auto", "numba", "numpy"),
        default="auto",
        help="for --backend fast: numba (auto: when installed) or numpy with "
        "scipy.integrate.solve_ivp (no compile time)",
    )
    num.add_argument("--rtol", type=cli._number, help="relative tolerance (default 1e-9)")
    num.add_argument("--atol", type=cli._number, help="absolute tolerance (default 1e-11)")


def _add_output_options(parser: argparse.ArgumentParser) -> None:
    out = parser.add_argument_group("output")
    out.add_argument(
        "--tolerance",
        type=cli._number,
        default=DEFAULT_TOLERANCE,
        help="the run counts as converged when every final state is within this of hover "
        f"at y_d (default {DEFAULT_TOLERANCE:g})",
    )
    out.add_argument(
        "--csv",
        metavar="PATH",
        help="write the trajectory as CSV, header t,x,xdot,y,ydot,theta,thetadot,f,tau,F,gamma",
    )
    out.add_argument("--plot", metavar="PATH", help="write the figure of states and inputs (.png or .pdf)")
    out.add_argument(
        "--json",
        action="store_true",
        help="print the summary as one JSON object (scenario, status, message, t_end, "
        "diverged, t_diverged, converged, final_state, metrics, ...) instead of text",
    )


def _controller_kwargs(args: argparse.Namespace, algorithm: int | str, params: Any) -> dict[str, Any]:
    """Keyword arguments of make_controller from the options; CLIError for a misplaced one.

    --poles become the gains (`design.place_gains` for the plant's parameters, which are
    also the controller's nominal model).
    """
    from pvtol_design.controllers.algorithms import LAW_PARAMETERS
    from pvtol_design.controllers.design import parse_poles, place_gains

    applicable = set(LAW_PARAMETERS.get(algorithm, ()))  # the LQR takes none of them
    kwargs: dict[str, Any] = {}
    for option, key in CONTROLLER_OPTIONS.items():
        value = getattr(args, key)
        if value is None:
            continue
        if key not in applicable:
            takes = [o for o, k in CONTROLLER_OPTIONS.items() if k in applicable]
            if takes:
                also = f" (it takes {', '.join(takes)})"
            else:
                also = " (it takes --poles)" if algorithm == 1 else " (it takes none of the tuning options)"
            raise cli.CLIError(f"{option} does not apply to Algorithm {algorithm}{also}")
        kwargs[key] = value
    if args.poles is not None or args.allow_unstable:
        option = "--poles" if args.poles is not None else "--allow-unstable"
        if algorithm != 1:
            raise cli.CLIError(f"{option} applies to Algorithm 1 only, not Algorithm {algorithm}")
    if args.poles is not None:
        kwargs["gains"] = place_gains(
            parse_poles(args.poles), params, allow_unstable=args.allow_unstable
        )
    return kwargs


def _json_float(value: Any) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _metrics(response: Any) -> tuple[dict[str, Any], dict[str, str]]:
    """`metrics.response_metrics` of the run; a signal that cannot be measured gets a reason.

    response_metrics needs two samples and a step to measure (y_d != 0, the step's
    start); when it refuses, x and theta are still measured (same definitions) and y's
    reason is given instead.
    """
    from pvtol_design.analysis.metrics import regulation_metrics, response_metrics

    if response.t.size < 2:
        reason = f"the run stopped after {response.t.size} sample(s): nothing to measure"
        return {}, {name: reason for name in ("y", "x", "theta")}
    try:
        return response_metrics(response), {}
    except ValueError as exc:
        notes = {"y": str(exc)}
    t = response.t
    found = {name: regulation_metrics(t, response.signal(name)) for name in ("x", "theta")}
    return found, notes


def simulation_summary(response: Any, *, tolerance: float = DEFAULT_TOLERANCE) -> dict[str, Any]:
    """The summary of one run as a JSON-ready dict (what ``simulate --json`` prints).

    Parameters
    ----------
    response : PVTOLResponse
        A result of `pvtol_design.simulation.simulate.simulate`.
    tolerance : float
        Final-state tolerance of ``converged``.

    Returns
    -------
    dict
        ``scenario`` (name, algorithm, paper_section, x0 by state name, y_d, t_final),
        ``algorithm``, ``backend``, ``status``, ``message``, ``t_end``, ``diverged`` (the run
        stopped early: status "diverged", "singular" or "failed"), ``t_diverged`` (t_end when
        it did, else None), ``converged`` (status "ok" and every final state within
        `tolerance` of hover at y_d), ``tolerance``, ``final_error`` (the largest deviation
        of the final state from that hover), ``final_time`` (time of the last sample),
        ``final_state`` (by state name), ``final_inputs`` (f, tau, F, gamma), ``samples``,
        ``metrics`` (`metrics.response_metrics` as dicts, nan as None), ``metrics_notes``
        (why a signal has no metrics, if any), ``controller`` and ``plant`` (their
        parameters), ``actuator`` (its limits) and ``saturation`` (with an actuator: the
        seconds and share of samples it changed the command: thrust, gimbal, rate, any).
    """
    from pvtol_design.analysis.metrics import metrics_to_dict

    scenario = response.scenario
    final = response.final_state()
    target = {name: 0.0 for name in STATES}
    target["y"] = float(response.y_d)
    final_error = max(abs(final[name] - target[name]) for name in STATES)
    stopped = response.status != "ok"
    metrics, notes = _metrics(response)
    params = dict(response.params)
    controller = {k[len("ctrl_"):]: float(v) for k, v in params.items() if k.startswith("ctrl_")}
    plant = {k: float(v) for k, v in params.items() if not k.startswith(("ctrl_", "actuator_", "wind_")) and k != "drag"}
    # limits that are off are infinite: null in JSON
    actuator = {k[len("actuator_"):]: _json_float(v) for k, v in params.items() if k.startswith("actuator_")}
    algorithm = response.algorithm
    paper = scenario.name == f"paper-alg{algorithm}"
    return {
        "scenario": {
            "name": scenario.name,
            "algorithm": scenario.algorithm,
            "paper_section": _SECTIONS.get(algorithm) if paper else None,
            "x0": scenario.initial_state(),
            "y_d": scenario.y_d,
            "t_final": scenario.t_final,
        },
        "algorithm": algorithm,
        "backend": response.backend,
        "sampling": None if getattr(response, "sample_time", None) is None else
        {"sample_time": response.sample_time, "delay": response.delay},
        "status": response.status,
        "message": response.message,
        "t_end": response.t_end,
        "diverged": stopped,
        "t_diverged": response.t_end if stopped else None,
        "converged": (not stopped) and math.isfinite(final_error) and final_error <= tolerance,
        "tolerance": tolerance,
        "final_error": _json_float(final_error),
        "final_time": float(response.t[-1]),
        "final_state": {k: _json_float(v) for k, v in final.items()},
        "final_inputs": {k: _json_float(response.signal(k)[-1]) for k in INPUTS + THRUST_SIGNALS},
        "samples": int(response.t.size),
        "metrics": metrics_to_dict(metrics),
        "metrics_notes": notes,
        "controller": controller,
        "plant": plant,
        "actuator": actuator or None,
        "saturation": _saturation(response),
    }


def _saturation(response: Any) -> dict[str, Any] | None:
    """Time the actuator spent changing the command (None without an actuator): per flag
    (thrust F, gimbal gamma, gimbal rate) and any, in seconds (a flag holds from its sample to
    the next) and as a share of the samples."""
    import numpy as np

    extra = getattr(response, "extra_outputs", {}) or {}
    if "F_saturated" not in extra:
        return None
    t = np.asarray(response.t, dtype=float)
    flags = {"thrust": extra["F_saturated"], "gimbal": extra["gamma_saturated"], "rate": extra["rate_saturated"]}
    flags = {k: np.asarray(v, dtype=float) > 0.5 for k, v in flags.items()}
    flags["any"] = flags["thrust"] | flags["gimbal"] | flags["rate"]
    steps = np.diff(t)
    return {name: {"seconds": float(np.sum(steps[flag[:-1]])), "fraction": float(np.mean(flag))}
            for name, flag in flags.items()}


def parse_cli_algorithm(text: str) -> int | str:
    """--algorithm's value: 1, 2, 3 as ints, "lqr", "mpc", "nmpc" as they are."""
    return text if text in ("lqr", "mpc", "nmpc") else int(text)


def controller_title(algorithm: int | str) -> str:
    """"Algorithm 1" .. "Algorithm 3", "LQR", "MPC", "NMPC"."""
    return {"lqr": "LQR", "mpc": "MPC", "nmpc": "NMPC"}.get(algorithm, f"Algorithm {algorithm}")


def _g(value: float | None, unit: str = "") -> str:
    if value is None:
        return "n/a"
    return f"{value:.6g}{unit}"


def _format_summary(summary: dict[str, Any], files: dict[str, str | None]) -> str:
    sc = summary["scenario"]
    where = f" (the paper's, sec {sc['paper_section']})" if sc["paper_section"] else ""
    x0 = ", ".join(f"{k} {v:g}" for k, v in sc["x0"].items())
    ctrl = ", ".join(f"{k} {v:g}" for k, v in summary["controller"].items()
                     if k not in ("mass", "gravity", "inertia", "arm_length"))
    plant = ", ".join(f"{k} {v:g}" for k, v in summary["plant"].items())
    lines = [
        f"{controller_title(summary['algorithm'])}"
        f"{' relinearized about its prediction' if summary.get('mpc', {}).get('relinearize') else ''}, "
        f"scenario {sc['name']}{where}",
        f"  x0:         {x0}",
        f"  y_d:        {sc['y_d']:g} m, t_final {sc['t_final']:g} s",
        f"  controller: {ctrl}",
        f"  plant:      {plant}",
    ]
    if summary["actuator"]:
        limits = ", ".join(f"{k} {'off' if v is None else format(v, 'g')}" for k, v in summary["actuator"].items())
        lines.append(f"  actuator:   {limits}")
    if summary.get("open_air"):
        from pvtol_design.cli.open_air_options import describe_line

        lines.append(describe_line(summary["open_air"]).replace("  open air: ", "  open air:   "))
    if summary.get("sampling"):
        lines.append(f"  sampling:   every {_g(summary['sampling']['sample_time'], ' s')} (zero-order hold), "
                     f"delay {_g(summary['sampling']['delay'], ' s')}")
    lines += [f"  backend:    {summary['backend']}", ""]
    if summary["diverged"]:
        lines.append(f"outcome: STOPPED EARLY, status {summary['status']}: {summary['message']}")
    else:
        verdict = (
            "converged" if summary["converged"] else "not converged"
        ) + f": final state within {summary['final_error']:.3g} of hover at y_d " \
            f"(tolerance {summary['tolerance']:g})"
        lines.append(f"outcome: completed (status ok, t_end = {summary['t_end']:g} s); {verdict}")
    lines += ["", f"final state (t = {summary['final_time']:g} s):"]
    lines += [f"  {k:<9} {_g(v)}" for k, v in summary["final_state"].items()]
    lines.append("  " + ", ".join(f"{k} {_g(v)}" for k, v in summary["final_inputs"].items()))
    lines += [
        "",
        f"metrics over the record, t = 0 to {summary['final_time']:g} s (definitions: "
        "pvtol-design simulate --help):",
    ]
    m = summary["metrics"]
    entries: list[tuple[str, str]] = []
    if "y" in m:
        y = m["y"]
        entries.append((
            f"y (step {y['y_initial']:g} -> {y['y_final']:g})",
            f"rise time (10-90 %) {_g(y['rise_time'], ' s')}, settling time (2 %) "
            f"{_g(y['settling_time'], ' s')}, overshoot {_g(y['overshoot'], ' %')}, "
            f"steady-state error {_g(y['steady_state_error'])}",
        ))
    for name in ("x", "theta"):
        if name in m:
            r = m[name]
            entries.append((
                f"{name} (regulated to 0)",
                f"peak |{name}| {_g(r['peak_deviation'])} at {_g(r['peak_time'], ' s')}, "
                f"decay time (10 % of peak) {_g(r['decay_time'], ' s')}, settling time "
                f"(2 % of peak) {_g(r['settling_time'], ' s')}, steady-state error "
                f"{_g(r['steady_state_error'])}, IAE {_g(r['iae'])}",
            ))
    entries += [(name, f"no metrics: {reason}") for name, reason in summary["metrics_notes"].items()]
    width = max((len(label) for label, _ in entries), default=0) + 4
    for label, text in entries:
        wrapped = textwrap.wrap(text, 96 - width) or [""]
        lines.append(f"  {label:<{width - 2}}{wrapped[0]}")
        lines += [" " * width + more for more in wrapped[1:]]
    written = [f"  {kind}: {path}" for kind, path in files.items() if path]
    if written:
        lines += ["", "wrote:", *written]
    return "\n".join(lines)


def _run_simulate(args: argparse.Namespace) -> int:
    # the output paths, --tolerance, --t-final, --dt and the number of samples were checked
    # by `_check_simulate` (registered as this subcommand's check, run first: exit 2)
    from pvtol_design.cli.actuator_options import actuator_spec_from_args

    algorithm = parse_cli_algorithm(args.algorithm)
    tolerance = args.tolerance
    with cli.core_errors():
        params = cli.params_from_args(args)
        actuator = actuator_spec_from_args(args)
        kwargs = _controller_kwargs(args, algorithm, params)
        x0 = parse_x0(args.x0) if args.x0 is not None else None
        options = {
            name: getattr(args, name)
            for name in ("y_d", "t_final", "dt", "rtol", "atol")
            if getattr(args, name) is not None
        }
        from pvtol_design.cli import mpc_options

        if mpc_options.is_mpc(args):  # the MPC is sampled at its own Ts (--sample-time)
            kwargs.update(mpc_options.mpc_kwargs(args, params))
            sampling = {"sample_time": kwargs["mpc"]["sample_time"], "delay": args.delay or 0.0}
        else:
            sampling = sampling_from_args(args)
        from pvtol_design.cli import open_air_options as air

        if air.is_flight(args):
            from pvtol_design.cli.flight import run_simulate_flight
            from pvtol_design.controllers.algorithms import make_controller

            run = {"x0": x0, "y_d": options.get("y_d"), "t_final": options.get("t_final")}
            if mpc_options.is_mpc(args):  # the flight computer runs at the MPC's period
                args.sample_time = kwargs["mpc"]["sample_time"]
            return run_simulate_flight(args, make_controller(algorithm, params=params, **kwargs), params, run)
        open_air = air.deterministic_kwargs(args)
        response = None
        quick = (args.plot is None and args.animate is None and args.backend == "fast" and actuator is None
                 and not sampling and not open_air)
        if quick and algorithm in (1, 2, 3):
            response = _quick_run(algorithm, params, kwargs, x0, args.accelerator, options)
        if response is None:  # the full path (it records the loop for the quick path of later runs)
            from pvtol_design.controllers.algorithms import make_controller
            from pvtol_design.simulation.simulate import simulate

            controller = make_controller(algorithm, params=params, **kwargs)
            response = simulate(
                controller, x0=x0, params=params, backend=args.backend,
                accelerator=args.accelerator, actuator=actuator, **options, **sampling, **open_air,
            )
    summary = simulation_summary(response, tolerance=tolerance)
    if open_air:
        summary["open_air"] = air.describe(args)
    if mpc_options.is_mpc(args):
        summary["mpc"] = mpc_options.describe(args, params)
        summary["controller"] = {k: v for k, v in summary["mpc"].items()
                                 if isinstance(v, (int, float)) and not isinstance(v, bool)}

    files = {"csv": args.csv, "plot": args.plot}

    def plot():
        from pvtol_design.outputs.plotting import plot_response, save_figure

        save_figure(plot_response(response), args.plot)

    def animate():
        from pvtol_design.cli.animate_options import write_animation

        write_animation(args, response)

    # the run succeeded: a failed write still prints its summary (status 1)
    failure = cli.write_outputs([
        ("--csv", "csv", args.csv, lambda: write_csv(args.csv, response)),
        ("--plot", "plot", args.plot, plot),
        ("--animate", "animation", args.animate, animate),
    ], files)
    if args.json:
        print(json.dumps({**summary, "files": files}, allow_nan=False))
    else:
        print(_format_summary(summary, files))
    if failure is not None:
        cli.error(failure)
        return EXIT_WRITE_FAILED
    return 0


#: Default --dt of `simulate` [s].
DEFAULT_DT = 0.01
#: Memory per output sample [bytes] (measured: 2e6 samples of Algorithm 1 take 0.46 GB).
BYTES_PER_SAMPLE = 250
#: Wall time per simulated second [s/s], the worst of the paper loops (Algorithm 2's limit
#: cycle keeps the solver's steps short), measured on a 2-core AMD EPYC, with a margin.
SECONDS_PER_SIMULATED_SECOND: dict[str, float] = {"numba": 3e-5, "numpy": 6e-3, "python-control": 2.5e-2,
                                                  # a QP (mpc) or an NLP (nmpc) per 0.05 s sample, measured
                                                  # under load: 0.1 s and 0.5 s per simulated second
                                                  "mpc": 0.2, "nmpc": 1.0}
#: Output spacing above which the metrics (read from the samples) lose their meaning [s]:
#: the paper loops' rise and decay times are 3-50 s, their time constants about 1 s.
COARSE_DT = 0.1
#: Relative tolerances --rtol accepts: below ~100 u double precision cannot resolve a step,
#: at 1 and above the error control accepts anything.
RTOL_RANGE = (2.3e-14, 1.0)
#: Tolerances above which the outcome and the metrics are unreliable (a warning).
LOOSE_RTOL = 1e-3
LOOSE_ATOL = 1e-3

_LIMITS_HELP = f"""\
limits (refused up front, one line saying why): at most {MAX_SAMPLES:g} output samples
after the one at t = 0, t_final / dt rounded up (memory: about {BYTES_PER_SAMPLE} bytes each, {MAX_SAMPLES * BYTES_PER_SAMPLE / 1e9:.2g} GB;
with the default dt {DEFAULT_DT:g} s, t_final <= {MAX_SAMPLES * DEFAULT_DT:g} s); and an estimated run time of at
most 10 minutes, t_final x {SECONDS_PER_SIMULATED_SECOND["numba"]:g} s per simulated second compiled (numba),
{SECONDS_PER_SIMULATED_SECOND["numpy"]:g} with --accelerator numpy, {SECONDS_PER_SIMULATED_SECOND["python-control"]:g} with --backend python-control
(t_final up to about 2e7, 1e5 and 2.4e4 s). --rtol must lie in [{RTOL_RANGE[0]:g}, {RTOL_RANGE[1]:g});
above {LOOSE_RTOL:g} (--atol above {LOOSE_ATOL:g}) a warning says the result is unreliable; so does a
--dt above {COARSE_DT:g} s (the metrics are read from the samples) and a --thrust-max below the
weight m g (the vehicle cannot hover).
"""  # noqa: E501 (help text: its lines print as written)


def output_steps(t_final: float, dt: float) -> int:
    """Output samples of a run after the one at t = 0: ``len(outcome.time_grid(t_final, dt)) - 1``.

    t_final / dt rounded up (a last, shorter step ends exactly at t_final), with the same
    1e-9 slack as `pvtol_design.simulation.outcome.time_grid`, computed without building the grid.
    """
    n = math.floor(t_final / dt + 1e-9)
    return n + (1 if t_final - n * dt > 1e-9 * max(1.0, t_final) else 0)


def check_output_steps(t_final: float, dt: float) -> None:
    """Refuse (`cli.CLIError`, one line) a run of more than `MAX_SAMPLES` samples after t = 0."""
    steps = output_steps(t_final, dt)
    if steps > MAX_SAMPLES:
        raise cli.CLIError(
            f"--t-final {t_final:.10g} s at --dt {dt:.10g} s gives {steps:.7g} output samples; at most "
            f"{MAX_SAMPLES:g} after t = 0 (memory: about {(steps + 1) * BYTES_PER_SAMPLE / 1e9:.3g} GB at "
            f"{BYTES_PER_SAMPLE} bytes per sample): use a larger --dt or a shorter --t-final"
        )


def _estimate_backend(args: argparse.Namespace) -> str:
    if args.backend == "python-control":
        return "python-control"
    if args.accelerator == "numpy" or (args.accelerator == "auto" and not cli.have_numba()):
        return "numpy"
    return "numba"


def _check_simulate(args: argparse.Namespace) -> None:
    """Everything `_run_simulate` can be refused for without simulating, before any heavy import.

    Raises `cli.CLIError` / `ValueError` (one line, status 2) and prints warnings for
    requests whose answer would look valid but is not (coarse --dt, loose tolerances, a
    thrust limit below the weight).
    """
    from pvtol_design.simulation.scenarios import paper_scenario

    cli.check_csv_and_plot(args)
    from pvtol_design.cli.animate_options import check_animation_args

    check_animation_args(args)
    params = cli.params_from_args(args)
    algorithm = parse_cli_algorithm(args.algorithm)
    _positive("--tolerance", args.tolerance)
    t_final = _positive("--t-final", args.t_final) if args.t_final is not None else paper_scenario(algorithm).t_final
    dt = _positive("--dt", args.dt) if args.dt is not None else DEFAULT_DT
    if args.x0 is not None:
        x0 = parse_x0(args.x0)
        bad = [name for name, v in zip(("x", "xdot", "y", "ydot", "theta", "thetadot"), x0, strict=False) if not math.isfinite(v)]
        if bad:
            raise ValueError(
                f"--x0 must be finite, got {bad[0]} = {x0[('x', 'xdot', 'y', 'ydot', 'theta', 'thetadot').index(bad[0])]}"
            )
    if args.y_d is not None and not math.isfinite(args.y_d):
        raise ValueError(f"--y-d must be finite, got {args.y_d}")
    check_output_steps(t_final, dt)
    from pvtol_design.cli import open_air_options as air

    air.check_open_air(args, allowed=("--csv", "--plot"), params=params)
    from pvtol_design.cli import mpc_options

    y_d = args.y_d if args.y_d is not None else paper_scenario(algorithm).y_d
    mpc_options.check_mpc_args(args, params, y_d)
    route = _estimate_backend(args)
    if mpc_options.is_mpc(args):
        route = args.algorithm  # a QP or an NLP every sample: its cost dominates
    if air.stiffness_factor(args, params) > 1 and route == "numba" and args.accelerator == "auto":
        route = "numpy"  # auto runs a cold loop on numpy, and its cost estimate knows no stiffness
    cost = SECONDS_PER_SIMULATED_SECOND[route] * air.stiffness_factor(args, params)
    cli.check_run_time(
        f"--t-final {t_final:g} s",
        t_final * cost,
        f"{cost:g} s per simulated second with {route}"
        + (" (the drag makes the loop stiff)" if air.stiffness_factor(args, params) > 1 else ""),
        "use a shorter --t-final" + (", or --backend fast" if route != "numba" else ""),
    )

    air.check_flight_time(args, t_final)
    sample_time = getattr(args, "sample_time", None)
    if sample_time is None and mpc_options.is_mpc(args):
        sample_time = mpc_options.DEFAULT_MPC_PERIOD
    if args.delay is not None and args.sample_time is None and mpc_options.is_mpc(args):
        sampling_from_args(argparse.Namespace(sample_time=sample_time, delay=args.delay))
    if sample_time is not None and math.isfinite(sample_time) and sample_time > 0 and t_final / sample_time > MAX_SAMPLES:
        raise cli.CLIError(
            f"--sample-time {sample_time:g} s gives {t_final / sample_time:.3g} controller samples over "
            f"{t_final:g} s; at most {MAX_SAMPLES:g} (time: the integration restarts at each): use a "
            "larger --sample-time or a shorter --t-final"
        )
    for option, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if value is not None:
            _positive(option, value)
    if args.rtol is not None and not RTOL_RANGE[0] <= args.rtol < RTOL_RANGE[1]:
        raise ValueError(
            f"--rtol must lie in [{RTOL_RANGE[0]:g}, {RTOL_RANGE[1]:g}), got {args.rtol:g} (a relative "
            "tolerance: at 1 or more the solver accepts any step; below ~100 u double precision cannot meet it)"
        )
    if args.rtol is not None and args.rtol > LOOSE_RTOL:
        cli.warn(f"--rtol {args.rtol:g} is loose: the trajectory, its outcome and metrics may be off by "
                 f"that much relative (default 1e-9; at most {LOOSE_RTOL:g} is advised)")
    if args.atol is not None and args.atol > LOOSE_ATOL:
        cli.warn(f"--atol {args.atol:g} is loose: states smaller than that are not resolved "
                 f"(default 1e-11; at most {LOOSE_ATOL:g} is advised)")
    if args.backend == "python-control" and args.accelerator != "auto":
        raise cli.CLIError(
            f"--accelerator {args.accelerator} applies to --backend fast only "
            "(--backend python-control integrates with scipy's solve_ivp)"
        )
    if args.allow_unstable and args.poles is None and algorithm == 1:
        raise cli.CLIError("--allow-unstable applies to --poles: give the poles it should accept")
    if dt > COARSE_DT:
        cli.warn(
            f"--dt {dt:g} s gives {output_steps(t_final, dt) + 1} samples over {t_final:g} s: the metrics are read from the "
            f"samples (peaks, crossings interpolated between them) and are not meaningful this coarse; "
            f"use --dt <= {COARSE_DT:g} s for metrics"
        )
    thrust_max = getattr(args, "thrust_max", None)
    if thrust_max is not None and math.isfinite(thrust_max) and 0 < thrust_max < params.weight and not mpc_options.is_mpc(args):
        cli.warn(
            f"--thrust-max {thrust_max:g} N is below the weight m g = {params.weight:g} N: the vehicle "
            "cannot hover and falls whatever the controller does"
        )


def _quick_run(algorithm: int, params: Any, kwargs: dict, x0, accelerator: str, options: dict):
    """`light.simulate_light` (no python-control import), or None when its loop record is missing."""
    from pvtol_design.controllers.algorithms import controller_params
    from pvtol_design.simulation.light import simulate_light

    controller = controller_params(algorithm, params=params, **kwargs)
    return simulate_light(algorithm, params=params, controller=controller, x0=x0, accelerator=accelerator, **options)


def _positive(option: str, value: float) -> float:
    """`value` if finite and > 0, else ValueError naming the option."""
    if not math.isfinite(value):
        raise ValueError(f"{option} must be finite, got {value}")
    if value <= 0:
        raise ValueError(f"{option} must be positive, got {value:g}")
    return value


# ---------------------------------------------------------------------------------------
# table1

_TABLE1_EPILOG = """\
Simulates the paper's three scenarios (secs 2.1.1, 2.2.1, 2.3.1: 30, 1000 and 1500 s) and
prints, for each algorithm, signal (x, y, theta) and metric (rise time, settling time,
steady-state error), our value next to the paper's, with our definition and a note on
every difference. --fast shortens the Algorithm 2 and 3 runs to 120 s (marked not
comparable with the paper).
"""


def _add_table1_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _TABLE1_EPILOG
    parser.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (fast, comparable, garbling_note, runs, rows: algorithm, "
        "signal, metric, ours, paper, agrees, definition, note) instead of the text table",
    )
    parser.add_argument(
        "--fast",
        action="store_true",
        help="shortened Algorithm 2 and 3 runs (120 s), not comparable with the paper",
    )


def _run_table1(args: argparse.Namespace) -> int:
    from pvtol_design.analysis.table1 import shortened_t_final, table1
    from pvtol_design.simulation.light import simulate_light

    with cli.core_errors():
        responses = {}
        for algorithm in (1, 2, 3):  # the quick path when the loops are recorded (see simulate)
            responses[algorithm] = simulate_light(algorithm, t_final=shortened_t_final(algorithm, args.fast))
        result = table1(fast=args.fast, responses=None if None in responses.values() else responses)
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
    else:
        print(result.format())
    return 0


def _run_simulate_job(args: argparse.Namespace) -> int:
    """`_run_simulate`; an MPC step whose QP or NLP fails ends the job with one line naming its
    time and state and exit status 1 (the run is not silently continued another way)."""
    from pvtol_design.cli import mpc_options

    if not mpc_options.is_mpc(args):
        return _run_simulate(args)
    from pvtol_design.controllers.mpc import MPCSolveError

    try:
        return _run_simulate(args)
    except MPCSolveError as exc:
        cli.error(str(exc))
        return cli.EXIT_FAILED


cli.register_subcommand(
    "simulate", _add_simulate_arguments, _run_simulate_job,
    "simulate a closed loop (the paper's scenarios by default); summary, --csv, --plot, --json",
    check=_check_simulate,
)
cli.register_subcommand(
    "table1", _add_table1_arguments, _run_table1,
    "Table 1 of the paper: our rise/settling times and steady-state errors next to its",
)
