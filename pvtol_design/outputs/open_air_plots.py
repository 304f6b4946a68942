"""Figures of open-air flights (`pvtol_design.simulation.open_air.Flight`); nothing is shown.

- `plot_flight`: x, y, theta of one run, true and estimated, with the band of the true
  states over all runs (mean +- 2 standard deviations across noise seeds), and the
  estimation errors with their +- 2 sd band.
- `plot_disturbance`: the disturbance forces d_x, d_y and torque d_tau of one run.

Same conventions as `pvtol_design.outputs.plotting` (units on every axis, references grey).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from pvtol_design.outputs.plotting import AXIS_LABELS

_SHOWN = ("x", "y", "theta")
_ERROR_UNITS = {"x": "m", "y": "m", "theta": "rad"}


def _values(values, unit: str) -> str:
    """'0.1 N' for equal values, '0.1, 0.2 N' otherwise."""
    values = [float(v) for v in values]
    shown = values[:1] if all(v == values[0] for v in values) else values
    return ", ".join(f"{v:g}" for v in shown) + f" {unit}"


def _conditions_text(flight: Any) -> str:
    """The flight's conditions with their units: drag [N s/m], forces [N], noise [m, m, rad]."""
    c = flight.conditions
    parts = [f"drag {c.drag:g} N s/m", f"estimator {c.estimator}", f"Ts {c.period:g} s"]
    if c.gust is not None:
        parts.append(f"gust sd {_values(c.gust.intensity[:2], 'N')}, time constant {c.gust.time_constant:g} s")
    if not c.wind.is_still:
        fx, fy, torque = (float(v) for v in c.wind.constant)
        extra = " plus step / sine terms" if any(c.wind.step) or any(c.wind.amplitude) else ""
        parts.append(f"wind {fx:g}, {fy:g} N" + (f", {torque:g} N m" if torque else "") + extra)
    if c.measurements is not None:
        sx, sy, st = np.sqrt(np.diag(np.asarray(c.measurements.covariance)))
        parts.append(f"noise sd x {sx:g} m, y {sy:g} m, theta {st:g} rad")
    return "; ".join(parts)


def run_label(flight: Any, run: int) -> str:
    """The legend name of `run`: its seed (``seed 3``), with the run index when there are several."""
    seed = "unseeded" if flight.seed is None else f"seed {flight.seed}"
    return seed if flight.states.shape[0] == 1 else f"{seed}, run {run}"


def plot_flight(flight: Any, *, run: int = 0, title: str | None = None) -> Figure:
    """True vs estimated x, y, theta of `run`, bands over all runs, and estimation errors.

    Examples
    --------
    >>> from pvtol_design import Conditions, Measurements, fly, plot_flight
    >>> conditions = Conditions(measurements=Measurements.from_sigmas((0.01, 0.01, 0.005)), estimator="kf")
    >>> flight = fly(algorithm=1, t_final=2, conditions=conditions, n_runs=2)
    >>> fig = plot_flight(flight)
    >>> flight.states.shape[:2], len(fig.axes)
    ((2, 6), 6)
    """
    if not 0 <= run < flight.states.shape[0]:
        raise ValueError(f"run must be in 0..{flight.states.shape[0] - 1}, got {run}")
    with_estimate = flight.conditions.estimator != "none" or flight.conditions.measurements is not None
    fig = Figure(figsize=(12.0, 7.5), layout="constrained")
    axes = fig.subplots(len(_SHOWN), 2 if with_estimate else 1, sharex=True, squeeze=False)
    t = flight.t
    for row, name in enumerate(_SHOWN):
        ax = axes[row, 0]
        true = flight.signal(name)
        if true.shape[0] > 1:
            mean, sd = np.nanmean(true, axis=0), np.nanstd(true, axis=0)
            ax.fill_between(t, mean - 2 * sd, mean + 2 * sd, color="C0", alpha=0.2,
                            label=f"true, mean +- 2 sd of {true.shape[0]} runs")
        ax.plot(t, true[run], color="C0", lw=1.2, label=f"true ({run_label(flight, run)})")
        if with_estimate:
            ax.plot(t, flight.signal(name, estimate=True)[run], color="C1", lw=0.8, ls="--", label="estimate")
        if name == "y":
            ax.axhline(flight.y_d, color="0.5", ls=":", lw=1.0, label="$y_d$")
        ax.set_ylabel(AXIS_LABELS[name])
        ax.legend(fontsize="small", loc="best")
        if with_estimate:
            err = flight.signal(name, estimate=True) - true
            ex = axes[row, 1]
            if err.shape[0] > 1:
                sd = np.nanstd(err, axis=0)
                ex.fill_between(t, -2 * sd, 2 * sd, color="C1", alpha=0.2, label="+- 2 sd over runs")
            ex.plot(t, err[run], color="C1", lw=0.6, label=run_label(flight, run))
            ex.axhline(0.0, color="0.5", lw=0.8)
            ex.set_ylabel(f"estimation error of {name} [{_ERROR_UNITS[name]}]")
            ex.legend(fontsize="small", loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title or f"open-air flight: {_conditions_text(flight)}", fontsize="medium")
    return fig


def plot_disturbance(flight: Any, *, run: int = 0) -> Figure:
    """d_x, d_y [N] and d_tau [N m] of `run` against time."""
    fig = Figure(figsize=(9.0, 3.5), layout="constrained")
    ax = fig.subplots()
    for name, unit, color in (("d_x", "N", "C0"), ("d_y", "N", "C2"), ("d_tau", "N m", "C3")):
        ax.plot(flight.t, flight.signal(name)[run], color=color, lw=0.8, label=f"{name} [{unit}]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("disturbance [N, N m]")
    ax.legend(fontsize="small")
    ax.set_title(f"disturbances of run {run}: {_conditions_text(flight)}", fontsize="medium")
    return fig
