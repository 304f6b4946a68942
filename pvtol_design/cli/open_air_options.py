"""The open-air options of ``simulate``, ``compare`` and ``montecarlo`` (issue 12).

``--drag C``, ``--wind FX,FY``, ``--gust INTENSITY,TIME_CONSTANT``,
``--noise SIGMA_X,SIGMA_Y,SIGMA_THETA``, ``--estimator {none,kf,ekf}``, ``--process-psd WX,WY,WTAU``
(the process noise the filter assumes) and ``--seed``.
With none of them a job runs exactly as before. ``--drag`` and ``--wind`` alone keep the
deterministic, continuous-time path (`pvtol_design.simulation.simulate.simulate`);
``--gust``, ``--noise`` or an estimator fly the sampled-data flight computer of
`pvtol_design.simulation.open_air.fly`, at the rate of ``--sample-time`` (default 0.01 s).
Checked here before any heavy import (`check_open_air`).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from pvtol_design.cli import app as cli

#: The options this module adds, for the help texts and the "ignored option" checks.
OPEN_AIR_OPTIONS: tuple[str, ...] = ("--drag", "--wind", "--gust", "--noise", "--estimator", "--process-psd", "--seed")
#: The flight computer's period when ``--sample-time`` is not given [s].
DEFAULT_FLIGHT_PERIOD = 0.01

OPEN_AIR_HELP = """\
open air: --drag C adds the viscous drag -C (xdot, ydot) [N s/m]; --wind FX,FY a constant force
[N]; --gust S,T an Ornstein-Uhlenbeck gust force on x and y with standard deviation S [N] and
correlation time T [s] (exact discretization, seeded by --seed); --noise SX,SY,STH additive
Gaussian noise on the measured x, y [m] and theta [rad], sampled every --sample-time (default
0.01 s); --estimator kf (steady-state Kalman filter on the hover linearization) or ekf
(extended Kalman filter on the nonlinear model) gives the controller the estimate; --process-psd
WX,WY,WTAU the PSD of the white process noise the filter assumes on d_x, d_y [N^2 s] and d_tau
[N^2 m^2 s] (default: the gust's low-frequency PSD 2 S^2 T on x and y, plus 1e-6 on each).
--gust, --noise or --estimator run the sampled-data flight computer (sense, estimate, command, hold).
"""


def add_open_air_options(parser: argparse.ArgumentParser, *, seed: bool = True) -> None:
    """Add the open-air options (`OPEN_AIR_OPTIONS`; ``--seed`` unless the job has its own)."""
    group = parser.add_argument_group("open air: drag, wind, gust, sensor noise, estimator (default: still air, exact state)")
    group.add_argument("--drag", type=cli._number, metavar="C",
                       help="viscous drag coefficient c >= 0 [N s/m]: force -c (xdot, ydot) (default 0)")
    group.add_argument("--wind", metavar="FX,FY", help="constant wind force (d_x, d_y) [N]")
    group.add_argument("--gust", metavar="INTENSITY,TIME_CONSTANT",
                       help="stochastic gust: standard deviation of d_x, d_y [N] and correlation time > 0 [s]")
    group.add_argument("--noise", metavar="SIGMA_X,SIGMA_Y,SIGMA_THETA",
                       help="sensor noise standard deviations >= 0 of the measured x, y [m] and theta [rad] "
                       "(or 9 numbers: their 3x3 covariance, row by row, positive semidefinite)")
    group.add_argument("--estimator", choices=("none", "kf", "ekf"),
                       help="state estimator of the flight computer (default none; kf or ekf needs --noise)")
    group.add_argument("--process-psd", metavar="WX,WY,WTAU",
                       help="two-sided PSD > 0 of the white process noise the kf or ekf assumes on the disturbances "
                       "d_x, d_y [N^2 s] and d_tau [N^2 m^2 s] (default: the --gust's 2 S^2 T on d_x and d_y, "
                       "plus 1e-6 on each of the three)")
    if seed:
        group.add_argument("--seed", type=int, default=0, help="seed of the gust and the sensor noise (default 0)")


def _floats(option: str, text: str | None, n: int | tuple[int, ...]) -> tuple[float, ...] | None:
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    counts = (n,) if isinstance(n, int) else n
    if len(parts) not in counts:
        wanted = " or ".join(str(c) for c in counts)
        raise cli.CLIError(f"{option} takes {wanted} comma-separated numbers, got {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise cli.CLIError(f"{option}: not a number in {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise cli.CLIError(f"{option} values must be finite, got {text!r}")
    return values


def parsed_open_air(args: argparse.Namespace) -> dict[str, Any]:
    """The open-air options checked: drag, wind, gust, noise, estimator (`CLIError` names the option)."""
    drag = getattr(args, "drag", None)
    if drag is not None and not (math.isfinite(drag) and drag >= 0):
        raise cli.CLIError(f"--drag must be a finite number >= 0 [N s/m], got {drag:g}")
    wind = _floats("--wind", getattr(args, "wind", None), 2)
    gust = _floats("--gust", getattr(args, "gust", None), 2)
    if gust is not None:
        if gust[0] < 0:
            raise cli.CLIError(f"--gust intensity must be >= 0 [N], got {gust[0]:g}")
        if gust[1] <= 0:
            raise cli.CLIError(f"--gust time constant must be > 0 [s], got {gust[1]:g}")
    noise = _noise(getattr(args, "noise", None))
    estimator = getattr(args, "estimator", None)
    if estimator in ("kf", "ekf") and noise is None:
        raise cli.CLIError(f"--estimator {estimator} needs measurements to filter: give --noise SIGMA_X,SIGMA_Y,SIGMA_THETA")
    if estimator in ("kf", "ekf") and noise is not None and _smallest_eigenvalue(noise) <= 0:
        raise cli.CLIError(f"--estimator {estimator} needs positive sensor noise on x, y and theta, got --noise {args.noise}")
    if noise is not None and estimator in (None, "none"):
        raise cli.CLIError(
            "--noise measures only x, y and theta: the controllers need all six states, so give --estimator kf or ekf"
        )
    psd = _process_psd(getattr(args, "process_psd", None), estimator)
    return {"drag": drag, "wind": wind, "gust": gust, "noise": noise, "estimator": estimator, "process_psd": psd}


def _process_psd(text: str | None, estimator: str | None) -> tuple[float, ...] | None:
    """--process-psd: three PSDs > 0 (d_x, d_y, d_tau), only for a filter (kf or ekf)."""
    values = _floats("--process-psd", text, 3)
    if values is None:
        return None
    if estimator not in ("kf", "ekf"):
        raise cli.CLIError("--process-psd is the process noise a filter assumes: give --estimator kf or ekf with it")
    if min(values) <= 0:
        raise cli.CLIError(f"--process-psd values must be > 0 (for almost no process noise on a channel give a "
                           f"small value such as the default floor 1e-6), got {text}")
    return values


def _noise(text: str | None) -> tuple[float, ...] | None:
    """--noise: 3 standard deviations, or a 3x3 covariance row by row (9 numbers), as a
    flattened covariance; a covariance must be symmetric positive semidefinite."""
    values = _floats("--noise", text, (3, 9))
    if values is None:
        return None
    if len(values) == 3:
        if min(values) < 0:
            raise cli.CLIError(f"--noise standard deviations must be >= 0, got {text}")
        return (values[0] ** 2, 0.0, 0.0, 0.0, values[1] ** 2, 0.0, 0.0, 0.0, values[2] ** 2)
    import numpy as np

    cov = np.array(values).reshape(3, 3)
    if not np.allclose(cov, cov.T, rtol=1e-12, atol=0.0):
        raise cli.CLIError(f"--noise covariance is not symmetric: {text}")
    low = _smallest_eigenvalue(values)
    if low < -1e-12 * max(1.0, float(np.abs(cov).max())):
        raise cli.CLIError(f"--noise covariance is not positive semidefinite (smallest eigenvalue {low:.3g}): {text}")
    return values


def _smallest_eigenvalue(flat: tuple[float, ...]) -> float:
    import numpy as np

    return float(np.linalg.eigvalsh(np.array(flat).reshape(3, 3)).min())


def is_flight(args: argparse.Namespace) -> bool:
    """Whether the options ask for the sampled-data flight computer (gust, noise or estimator)."""
    opts = parsed_open_air(args)
    return opts["gust"] is not None or opts["noise"] is not None or opts["estimator"] not in (None, "none")


def is_open_air(args: argparse.Namespace) -> bool:
    """Whether any open-air option is given."""
    opts = parsed_open_air(args)
    return is_flight(args) or opts["drag"] is not None or opts["wind"] is not None


#: Options a flight (--gust, --noise, --estimator) does not use, with the value that means
#: "not given": a flight integrates with its own fixed-step RK4 at the flight computer's rate.
FLIGHT_IGNORES: dict[str, tuple[str, Any]] = {
    "--delay": ("delay", None), "--dt": ("dt", None), "--rtol": ("rtol", None), "--atol": ("atol", None),
    "--backend": ("backend", "fast"), "--accelerator": ("accelerator", "auto"), "--animate": ("animate", None),
    "--gimbal-limit": ("gimbal_limit", None), "--thrust-max": ("thrust_max", None),
    "--gimbal-rate": ("gimbal_rate", None), "--servo-tau": ("servo_tau", None),
    "--sampling-limits": ("sampling_limits", False),
    "--no-metrics": ("no_metrics", False), "--csv": ("csv", None), "--plot": ("plot", None),
}
#: Seconds of wall time per flight-computer sample of one run (measured on a 2-core AMD EPYC:
#: 0.44 ms without an estimator, 0.50 ms with the KF, 1.4 ms with the EKF; with a margin),
#: for the run-time limit. The still-air reference flight adds the first.
FLIGHT_SECONDS_PER_SAMPLE: dict[str, float] = {"none": 6e-4, "kf": 7e-4, "ekf": 2e-3}
#: The same per run of a noise Monte Carlo, whose runs fly side by side in one array (measured
#: there, 20 s flights, 50 to 250 seeds: 22 us without an estimator, 24 us with the KF, 55 us
#: with the EKF per sample and run; with a margin).
BATCH_SECONDS_PER_SAMPLE: dict[str, float] = {"none": 3.5e-5, "kf": 4e-5, "ekf": 8e-5}
#: The same per run of the compiled flight loop (`pvtol_design.simulation.flight_kernel`,
#: numba), single or batched (runs fly one by one there, in parallel: measured in
#: benchmarks/flights.py on a loaded 2-core AMD EPYC: see its results; with a margin).
COMPILED_SECONDS_PER_SAMPLE: dict[str, float] = {"none": 2e-5, "kf": 3e-5, "ekf": 8e-5}


#: Largest magnitude of a force, torque or noise value [SI]: beyond it the model's terms
#: overflow double precision long before a run could mean anything.
MAX_MAGNITUDE = 1e12
#: RK45 takes about one step per (m / c) / STIFF_STEP_SCALE seconds once the drag's time
#: constant m / c is the loop's fastest (measured: c / m = 1e4 costs 240x the nominal time).
STIFF_STEP_SCALE = 40.0
#: The flight computer's RK4 step h must keep h c / m below this (RK4 is stable on the
#: negative real axis up to 2.78; half of it keeps the drag mode's error small).
RK4_DRAG_LIMIT = 1.4


def stiffness_factor(args: argparse.Namespace, params) -> float:
    """How much the drag multiplies an adaptive solver's work: max(1, (c / m) / STIFF_STEP_SCALE)."""
    drag = parsed_open_air(args)["drag"] or 0.0
    return max(1.0, drag / params.mass / STIFF_STEP_SCALE)


def check_magnitudes(args: argparse.Namespace) -> None:
    """`CLIError` for a drag, force or noise beyond `MAX_MAGNITUDE` (after `parsed_open_air`'s checks)."""
    _check_magnitudes(parsed_open_air(args))


def _check_magnitudes(opts: dict[str, Any]) -> None:
    for option, key in (("--drag", "drag"), ("--wind", "wind"), ("--gust", "gust"), ("--noise", "noise"),
                        ("--process-psd", "process_psd")):
        values = opts[key]
        if values is None:
            continue
        values = values if isinstance(values, tuple) else (values,)
        if key in ("noise", "process_psd"):
            values = tuple(abs(v) ** 0.5 for v in values)  # standard deviations (square roots of PSDs)
        if max(abs(v) for v in values) > MAX_MAGNITUDE:
            raise cli.CLIError(f"{option} {max(abs(v) for v in values):g} is beyond {MAX_MAGNITUDE:g}: "
                               "the model's terms would overflow double precision")


def check_open_air(args: argparse.Namespace, *, defaults: dict[str, Any] | None = None,
                   allowed: tuple[str, ...] = (), params=None) -> None:
    """The checks of `parsed_open_air`, magnitudes, the drag against a flight's RK4 step (with
    `params`), and no option a flight would ignore (`FLIGHT_IGNORES`, less `allowed`;
    `defaults` maps a destination to this job's default where it has one)."""
    opts = parsed_open_air(args)
    _check_magnitudes(opts)
    if not is_flight(args):
        return
    if params is not None and opts["drag"]:
        period = getattr(args, "sample_time", None) or DEFAULT_FLIGHT_PERIOD
        step = period / 2  # fly's default two RK4 steps per period
        if step * opts["drag"] / params.mass > RK4_DRAG_LIMIT:
            raise cli.CLIError(
                f"--drag {opts['drag']:g} on a mass of {params.mass:g} kg has a time constant m/c = "
                f"{params.mass / opts['drag']:.3g} s, too short for the flight computer's RK4 step of {step:g} s "
                f"(h c / m must stay below {RK4_DRAG_LIMIT:g}): use a smaller --sample-time or less drag"
            )
    for option, (dest, unset) in FLIGHT_IGNORES.items():
        if option in allowed or not hasattr(args, dest):
            continue
        value = getattr(args, dest)
        unset = (defaults or {}).get(dest, unset)
        if value != unset and value is not None and value is not False:
            raise cli.CLIError(
                f"{option} does not apply to a flight (--gust, --noise or --estimator): the flight computer "
                "integrates with fixed-step RK4 at its own rate and an ideal actuator; leave it out"
            )


def flight_compiles(args: argparse.Namespace) -> bool:
    """Whether `fly`'s auto loop can be the compiled one (`simulation.flight_kernel`): numba is
    installed and the controller is not an MPC (which flies on numpy with its solver)."""
    from pvtol_design.cli import mpc_options

    return cli.have_numba() and not mpc_options.is_mpc(args)


def flight_seconds(estimator: str, samples: float, runs: int = 1, batched: bool = False,
                   compiles: bool = False) -> float:
    """Estimated wall time of `runs` flights of `samples` samples and their still-air reference.

    On numpy (`FLIGHT_SECONDS_PER_SAMPLE`, `BATCH_SECONDS_PER_SAMPLE`); with `compiles` the
    cheaper of that and the compiled loop (`COMPILED_SECONDS_PER_SAMPLE` per run, plus the
    compile, ``compile_cache.COMPILE_SECONDS["flight"]``, should it compile): `fly`'s auto
    takes numba when numpy would take longer than compiling (`flight_kernel.resolve`).
    """
    # compile_cache imports the standard library only: cheap before the heavy imports
    from pvtol_design.simulation.compile_cache import COMPILE_SECONDS

    per_run = (BATCH_SECONDS_PER_SAMPLE if batched else FLIGHT_SECONDS_PER_SAMPLE)[estimator]
    numpy_cost = samples * (runs * per_run + FLIGHT_SECONDS_PER_SAMPLE["none"])
    if not compiles:
        return numpy_cost
    compiled = COMPILE_SECONDS["flight"] + samples * (runs * COMPILED_SECONDS_PER_SAMPLE[estimator]
                                                   + COMPILED_SECONDS_PER_SAMPLE["none"])
    return min(numpy_cost, compiled)


def check_flight_time(args: argparse.Namespace, t_final: float, runs: int = 1, batched: bool = False) -> None:
    """`cli.CLIError` when `runs` flights of `t_final` s (and a reference) would take over the time limit.

    `batched`: the runs fly side by side in one array (a noise Monte Carlo), one after the other
    otherwise. With numba the estimate knows the compiled loop's cost (`flight_seconds`).
    """
    if not is_flight(args):
        return
    period = getattr(args, "sample_time", None) or DEFAULT_FLIGHT_PERIOD
    estimator = parsed_open_air(args)["estimator"] or "none"
    samples = t_final / period
    compiles = flight_compiles(args)
    cost = flight_seconds(estimator, samples, runs, batched, compiles)
    numpy_cost = flight_seconds(estimator, samples, runs, batched, False)
    per_run = (BATCH_SECONDS_PER_SAMPLE if batched else FLIGHT_SECONDS_PER_SAMPLE)[estimator]
    if cost < numpy_cost:
        per_run = COMPILED_SECONDS_PER_SAMPLE[estimator]
    how = "compiled" if cost < numpy_cost else "numpy"
    what = f"a flight of {t_final:g} s" if runs == 1 else f"{runs} flights of {t_final:g} s"
    cli.check_run_time(
        f"{what} at --sample-time {period:g} s", cost,
        f"{samples:.3g} samples at about {per_run * 1e3:.3g} ms each{' per run' if runs > 1 else ''} ({how} loop)",
        "use a shorter --t-final or a larger --sample-time" + (" or a smaller --n" if batched else ""),
    )


def deterministic_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``drag`` and ``wind`` keyword arguments of `simulate` (empty when neither is given)."""
    opts = parsed_open_air(args)
    out: dict[str, Any] = {}
    if opts["drag"] is not None:
        out["drag"] = opts["drag"]
    if opts["wind"] is not None:
        from pvtol_design.model.environment import constant_wind

        out["wind"] = constant_wind(opts["wind"])
    return out


def conditions_from_args(args: argparse.Namespace, sample_time: float | None = None):
    """The `Conditions` of a flight from the options."""
    from pvtol_design.model.environment import Gust, Wind, constant_wind
    from pvtol_design.simulation.open_air import Conditions

    opts = parsed_open_air(args)
    period = DEFAULT_FLIGHT_PERIOD if sample_time is None else sample_time
    measurements = None
    if opts["noise"] is not None:
        import numpy as np

        from pvtol_design.controllers.estimators import Measurements

        cov = np.array(opts["noise"]).reshape(3, 3)
        measurements = Measurements(names=("x", "y", "theta"), covariance=cov, sample_time=period)
    return Conditions(
        drag=opts["drag"] or 0.0,
        wind=constant_wind(opts["wind"]) if opts["wind"] is not None else Wind(),
        gust=Gust((opts["gust"][0], opts["gust"][0], 0.0), opts["gust"][1]) if opts["gust"] is not None else None,
        measurements=measurements,
        estimator=opts["estimator"] or "none",
        process_psd=opts["process_psd"],
        sample_time=period,
    )


def describe(args: argparse.Namespace) -> dict[str, Any]:
    """The open-air options as given, for text and JSON summaries."""
    opts = parsed_open_air(args)
    return {
        "drag": opts["drag"] or 0.0,
        "wind": list(opts["wind"]) if opts["wind"] else None,
        "gust": {"intensity": opts["gust"][0], "time_constant": opts["gust"][1]} if opts["gust"] else None,
        "noise_covariance": list(opts["noise"]) if opts["noise"] else None,
        "estimator": opts["estimator"] or "none",
        **({"process_psd": list(opts["process_psd"])} if opts["process_psd"] is not None else {}),
        "seed": getattr(args, "seed", None),
    }


def describe_line(desc: dict[str, Any]) -> str:
    """One line of the open-air conditions."""
    parts = [f"drag {desc['drag']:g}"]
    parts.append("wind " + (",".join(f"{v:g}" for v in desc["wind"]) + " N" if desc["wind"] else "none"))
    gust = desc["gust"]
    parts.append(f"gust {gust['intensity']:g} N, T {gust['time_constant']:g} s" if gust else "gust none")
    cov = desc["noise_covariance"]
    parts.append("noise sd " + (",".join(f"{math.sqrt(max(cov[i], 0.0)):g}" for i in (0, 4, 8)) if cov else "none"))
    parts.append(f"estimator {desc['estimator']}")
    if desc.get("process_psd") is not None:
        parts.append("process PSD " + ",".join(f"{v:g}" for v in desc["process_psd"]))
    if desc.get("seed") is not None and (gust or cov):
        parts.append(f"seed {desc['seed']}")
    return "  open air: " + "; ".join(parts)
