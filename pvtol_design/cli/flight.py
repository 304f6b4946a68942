"""The flight-computer runs of ``simulate``, ``compare`` and ``montecarlo`` (``--gust``,
``--noise``, ``--estimator``; `pvtol_design.cli.open_air_options`).

Each prints one summary (text, or one JSON object with ``--json``): the run's status, the
RMS deviation of x, y, theta from the same controller's still-air, noise-free flight, the
RMS regulation errors, and with an estimator its RMS estimation errors.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from pvtol_design.cli import app as cli
from pvtol_design.cli import open_air_options as air


def flight_summary(flight, clean, run: int = 0) -> dict[str, Any]:
    """Status, RMS deviations from `clean`, RMS regulation and estimation errors of one run."""
    from pvtol_design.simulation.open_air import OUTCOMES

    def one(table):
        return {k: float(v[run]) for k, v in table.items()}

    summary = {
        "status": OUTCOMES[int(flight.outcome[run])],
        "t_end": float(flight.t_end[run]),
        "sample_time": flight.conditions.period,
        "rms_deviation_from_still_air": one(flight.deviation_rms(clean)),
        "rms_regulation_error": one(flight.rms()),
        "final_state": dict(
            zip(("x", "xdot", "y", "ydot", "theta", "thetadot"), map(float, flight.states[run, :, -1]), strict=False)
        ),
    }
    if flight.conditions.estimator != "none":
        summary["rms_estimation_error"] = one(flight.estimation_rms())
    return summary


def _format(summary: dict[str, Any], title: str, conditions_line: str, files: dict[str, str | None]) -> str:
    lines = [title, conditions_line, f"  status: {summary['status']} (t_end {summary['t_end']:g} s), "
             f"flight computer every {summary['sample_time']:g} s", ""]
    lines.append(f"  {'RMS [m, m, rad]':<34} {'x':>10} {'y':>10} {'theta':>10}")
    for key, label in (("rms_deviation_from_still_air", "deviation from the still-air flight"),
                       ("rms_regulation_error", "regulation error (x, y - y_d, theta)"),
                       ("rms_estimation_error", "estimation error")):
        if key in summary:
            v = summary[key]
            lines.append(f"  {label:<34} {v['x']:>10.4g} {v['y']:>10.4g} {v['theta']:>10.4g}")
    written = [f"  {kind}: {path}" for kind, path in files.items() if path]
    if written:
        lines += ["wrote:", *written]
    return "\n".join(lines)


def write_flight_csv(path: str, flight, run: int = 0) -> None:
    """One row per sample: t, the true states, their estimates, f, tau, d_x, d_y, d_tau (atomic)."""
    from pvtol_design.outputs.files import atomic_open

    names = ("x", "xdot", "y", "ydot", "theta", "thetadot")
    header = ["t", *names, *(f"{n}_hat" for n in names), "f", "tau", "d_x", "d_y", "d_tau"]
    table = np.column_stack([flight.t, flight.states[run].T, flight.estimates[run].T,
                             flight.commands[run].T, flight.disturbances[run].T])
    with atomic_open(path, "w") as handle:
        handle.write(",".join(header) + "\n")
        np.savetxt(handle, table, delimiter=",", fmt="%.10g")


def run_simulate_flight(args: argparse.Namespace, controller, params, run_options: dict[str, Any]) -> int:
    """``simulate`` with --gust/--noise/--estimator: one flight of seed --seed."""
    from pvtol_design.simulation.open_air import fly

    with cli.core_errors():
        conditions = air.conditions_from_args(args, getattr(args, "sample_time", None))
        flight = fly(controller, params=params, conditions=conditions, seed=args.seed, **run_options)
        clean = fly(controller, params=params, conditions=conditions.still(), **run_options)
    summary = {**flight_summary(flight, clean), "open_air": air.describe(args), "algorithm": args.algorithm}
    files = {"csv": args.csv, "plot": args.plot}

    def plot():
        from pvtol_design.outputs.open_air_plots import plot_flight
        from pvtol_design.outputs.plotting import save_figure

        save_figure(plot_flight(flight), args.plot)

    failure = cli.write_outputs([
        ("--csv", "csv", args.csv, lambda: write_flight_csv(args.csv, flight)),
        ("--plot", "plot", args.plot, plot),
    ], files)
    if args.json:
        print(json.dumps({**summary, "files": files}, allow_nan=False))
    else:
        title = {"lqr": "LQR", "mpc": "MPC", "nmpc": "NMPC"}.get(
            args.algorithm, f"Algorithm {args.algorithm}"
        ) + " flight computer"
        print(_format(summary, title, air.describe_line(air.describe(args)), files))
    if failure is not None:
        cli.error(failure)
        return cli.EXIT_FAILED
    return 0


def run_compare_flights(args: argparse.Namespace, controllers: dict[str, Any], params, run_options: dict[str, Any]) -> int:
    """``compare`` with --gust/--noise/--estimator: each controller flown, one table."""
    from pvtol_design.simulation.open_air import fly

    rows = {}
    with cli.core_errors():
        conditions = air.conditions_from_args(args, getattr(args, "sample_time", None))
        for name, controller in controllers.items():
            flight = fly(controller, params=params, conditions=conditions, seed=args.seed, **run_options)
            clean = fly(controller, params=params, conditions=conditions.still(), **run_options)
            rows[name] = flight_summary(flight, clean)
    desc = air.describe(args)
    if args.json:
        print(json.dumps({"open_air": desc, "controllers": rows}, allow_nan=False))
        return 0
    lines = ["controllers in the open air (one flight each, the same seed)", air.describe_line(desc), "",
             f"  {'controller':<12} {'status':<9} {'RMS dev x':>10} {'y':>9} {'theta':>9} {'est x':>9} {'y':>9} {'theta':>9}"]
    for name, s in rows.items():
        d, e = s["rms_deviation_from_still_air"], s.get("rms_estimation_error")
        est = f"{e['x']:>9.3g} {e['y']:>9.3g} {e['theta']:>9.3g}" if e else f"{'-':>9} {'-':>9} {'-':>9}"
        lines.append(f"  {name:<12} {s['status']:<9} {d['x']:>10.3g} {d['y']:>9.3g} {d['theta']:>9.3g} {est}")
    lines += ["", "RMS deviation: of the true x [m], y [m], theta [rad] from the controller's still-air, "
              "noise-free flight; est: RMS estimate minus true state."]
    print("\n".join(lines))
    return 0


def run_noise_montecarlo(args: argparse.Namespace, algorithm: str, params, t_final: float | None, *,
                         x0=None, y_d=None, controller_options=None, runner=None) -> int:
    """``montecarlo`` with --gust/--noise/--estimator: --n noise seeds on the nominal plant,
    each run its scenario's duration capped at `t_final`. `runner(function, **kwargs)` runs
    the sweep (the montecarlo job's: its --workers pool, Ctrl-C and worker-death handling);
    default: here, in this process."""
    from pvtol_design.analysis.open_air import noise_montecarlo

    with cli.core_errors():
        conditions = air.conditions_from_args(args, getattr(args, "sample_time", None))
        kwargs = dict(n=args.n, seed=args.seed, params=params, t_final=t_final, x0=x0, y_d=y_d,
                      controller_options=controller_options, checkpoint=getattr(args, "checkpoint", None))
        if runner is None:
            result = noise_montecarlo(str(algorithm), conditions, **kwargs)
        else:
            result = runner(noise_montecarlo, str(algorithm), conditions, **kwargs)
    counts = {name: int(np.sum(result.outcome == i)) for i, name in enumerate(("ok", "diverged", "singular"))}
    summary = {"algorithm": algorithm, "n": args.n, "seed": args.seed, "open_air": air.describe(args),
               "counts": counts, "rms": result.summary(), "t_final": result.t_final}
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return 0
    lines = [f"Algorithm {algorithm} noise Monte Carlo: {args.n} seeds from {args.seed} (nominal plant), "
             f"{result.t_final:g} s each", air.describe_line(summary["open_air"]),
             "  " + ", ".join(f"{k} {v}" for k, v in counts.items()), "",
             f"  {'RMS per run':<28} {'mean':>10} {'sd':>10} {'95 %':>10}"]
    for key, v in summary["rms"].items():
        label = key.replace("est_rms_", "estimation error ").replace("rms_", "deviation ")
        lines.append(f"  {label:<28} {v['mean']:>10.4g} {v['std']:>10.4g} {v['p95']:>10.4g}")
    lines.append("")
    lines.append("deviation: RMS of the true x, y [m], theta [rad] minus the still-air, noise-free flight's")
    print("\n".join(lines))
    return 0


__all__ = ["flight_summary", "run_simulate_flight", "run_compare_flights", "run_noise_montecarlo",
           "write_flight_csv"]
