"""Figures of simulated responses, like Figs 3-8 of the paper, and of the analyses; nothing is shown.

Every function returns a `matplotlib.figure.Figure` built without pyplot (no global figure
registry, so nothing leaks and no GUI backend is needed); `save_figure` writes one to PNG or
PDF atomically.

- `plot_states`: x, y, theta against time (Figs 3, 5, 7 for Algorithms 1, 2, 3).
- `plot_inputs`: tau, f against time (Figs 4, 6, 8).
- `plot_response`: both side by side, with the thrust magnitude F and the gimbal angle gamma
  (eqs 4-6), their commands, limits and saturation when an actuator is in the loop.
- `plot_compare`: every controller of `pvtol_design.analysis.compare.compare` on one figure.
- `plot_basin`: a region-of-attraction map (`analysis.sweeps.basin` or `analysis.compare.basin_map`).
- `plot_montecarlo`: the metric histograms of `analysis.sweeps.montecarlo`.

Conventions shared by every figure (so that figures can be shown side by side):

- every axis has its unit (`AXIS_LABELS`, SI units of `PVTOLParams`; angles in rad, the
  gimbal angle also in deg on a second scale, time in s);
- each controller has one colour and one line style in every figure and in the animations
  (`controller_color`, `controller_style`: Algorithm 1 blue, 2 orange, 3 green, the LQR
  red, the tracking controller purple), and the legend names the controller with its
  parameters (`controller_label`, e.g. "Algorithm 1 (k = 8, 8, 1, 4)");
- references (the set-point y_d, actuator limits) are grey and dashed or dotted, and in
  the legend;
- a run longer than `ZOOM_AFTER` (200 s) gets a zoomed panel of its first `ZOOM_SPAN`
  (30 s) next to each signal, so that the initial transient is not squeezed into a few
  pixels (``zoom=`` changes or turns it off);
- a run that stopped early says so in the title and, in comparisons, in the legend, with a
  cross where it stopped.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure

from pvtol_design.analysis.metrics import response_set_point, response_signal
from pvtol_design.outputs.files import atomic_open

__all__ = [
    "AXIS_LABELS",
    "CONTROLLER_COLORS",
    "OUTCOME_COLORS",
    "SIGNAL_LABELS",
    "UNITS",
    "ZOOM_AFTER",
    "ZOOM_SPAN",
    "controller_color",
    "controller_label",
    "controller_name",
    "controller_style",
    "paper_figures",
    "plot_basin",
    "plot_compare",
    "plot_inputs",
    "plot_montecarlo",
    "plot_response",
    "plot_states",
    "save_figure",
]

#: The paper's symbols of the signals (no units).
SIGNAL_LABELS: dict[str, str] = {
    "x": "$x$",
    "xdot": r"$\dot{x}$",
    "y": "$y$",
    "ydot": r"$\dot{y}$",
    "theta": r"$\theta$",
    "thetadot": r"$\dot{\theta}$",
    "f": "$f$",
    "tau": r"$\tau$",
    "F": "$F$",
    "gamma": r"$\gamma$",
}
#: SI unit of each signal (`PVTOLParams` is in SI units; angles in rad).
UNITS: dict[str, str] = {
    "x": "m",
    "xdot": "m/s",
    "y": "m",
    "ydot": "m/s",
    "theta": "rad",
    "thetadot": "rad/s",
    "f": "N",
    "tau": "N m",
    "F": "N",
    "gamma": "rad",
}
#: Axis labels: symbol and unit, e.g. ``"$x$ [m]"``.
AXIS_LABELS: dict[str, str] = {name: f"{SIGNAL_LABELS[name]} [{UNITS[name]}]" for name in SIGNAL_LABELS}
#: Colour of each controller, by `controller_name` (matplotlib's tab10 order).
CONTROLLER_COLORS: dict[str, str] = {
    "Algorithm 1": "#1f77b4",
    "Algorithm 2": "#ff7f0e",
    "Algorithm 3": "#2ca02c",
    "LQR": "#d62728",
    "tracking": "#9467bd",
}
#: Colours for controllers not in `CONTROLLER_COLORS`, in order of appearance.
_OTHER_COLORS: tuple[str, ...] = ("#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
#: Line style of each controller (so that overlapping lines stay visible).
CONTROLLER_STYLES: dict[str, str] = {
    "Algorithm 1": "-",
    "Algorithm 2": "--",
    "Algorithm 3": "-.",
    "LQR": ":",
    "tracking": "-",
}
#: Colour of the outcome classes of a region-of-attraction map (`analysis.sweeps.OUTCOMES` order).
OUTCOME_COLORS: dict[str, str] = {
    "converged": "#2ca02c",
    "diverged": "#d62728",
    "singular": "#9467bd",
    "undecided": "#bdbdbd",
}
#: Colour of references (set-point, limits).
REFERENCE_COLOR = "0.35"
#: Runs longer than this [s] get a zoomed panel of their start (``zoom="auto"``).
ZOOM_AFTER = 200.0
#: Width [s] of the zoomed panel of a long run.
ZOOM_SPAN = 30.0

#: Paper section of each algorithm's simulation.
_PAPER_SECTIONS = {1: "2.1.1", 2: "2.2.1", 3: "2.3.1"}
_SAVE_FORMATS = {".png": "png", ".pdf": "pdf"}
#: Tuning parameters named in the legend, per algorithm (the block's ``ctrl_`` params).
_LEGEND_PARAMETERS = {2: ("a", "b", "kp", "damping"), 3: ("c", "x_weight", "kp", "damping")}


# ---------------------------------------------------------------------------------------
# controller names, colours and legend labels


def _num(value: float) -> str:
    text = f"{float(value):.4g}"
    return "0" if text in ("-0", "0") else text


def controller_name(response: Any) -> str:
    """The controller of a run, without parameters: ``"Algorithm 1"`` ... ``"LQR"``, ``"MPC"``,
    ``"NMPC"``, ``"tracking"``.

    Read from ``response.algorithm`` (`simulate.PVTOLResponse`) and, for controllers not
    made by `make_controller`, from the loop's parameter names (the tracking controller's
    start with ``trk_``); else the response's ``sysname`` or ``"controller"``.
    """
    algorithm = getattr(response, "algorithm", None)
    if algorithm in (1, 2, 3):
        return f"Algorithm {algorithm}"
    if algorithm in ("lqr", "mpc", "nmpc"):
        return algorithm.upper()
    params = getattr(response, "params", None) or {}
    if any(str(key).startswith("trk_") for key in params):
        return "tracking"
    return str(getattr(response, "sysname", None) or "controller")


def controller_label(response: Any) -> str:
    """The controller of a run with its parameters, for legends.

    ``"Algorithm 1 (k = 8, 8, 1, 4)"`` (the gains of eq 23), ``"Algorithm 2 (a = 0.1, b = 1,
    kp = 1, damping = 10)"`` (eq 34), ``"Algorithm 3 (c = 0.1, x_weight = 0.01, kp = 1,
    damping = 10)"`` (eq 43), ``"LQR (hover linearization)"``, ``"tracking (flat feedforward +
    LQR)"``. The values come from the loop's parameters (``response.params``, the
    controller's ``ctrl_`` entries); without them the name alone (`controller_name`).
    """
    name = controller_name(response)
    params = getattr(response, "params", None) or {}
    algorithm = getattr(response, "algorithm", None)
    try:
        if algorithm == 1:
            gains = [params[f"ctrl_k{i}"] for i in range(1, 5)]
            return f"{name} (k = {', '.join(_num(k) for k in gains)})"
        if algorithm in _LEGEND_PARAMETERS:
            values = [f"{key} = {_num(params[f'ctrl_{key}'])}" for key in _LEGEND_PARAMETERS[algorithm]]
            return f"{name} ({', '.join(values)})"
    except (KeyError, TypeError, ValueError):
        return name
    if name == "LQR":
        return "LQR (hover linearization)"
    if name == "tracking":
        return "tracking (flat feedforward + LQR)"
    return name


def controller_color(name: str, index: int = 0) -> str:
    """The colour of a controller (`CONTROLLER_COLORS`); others by `index` in a fixed list."""
    return CONTROLLER_COLORS.get(name, _OTHER_COLORS[index % len(_OTHER_COLORS)])


def controller_style(name: str) -> str:
    """The line style of a controller (`CONTROLLER_STYLES`; solid for others)."""
    return CONTROLLER_STYLES.get(name, "-")


def _actuator_text(actuator: Any) -> str | None:
    if actuator is None:
        return None
    describe = getattr(actuator, "describe", None)
    text = describe() if callable(describe) else str(actuator)
    return text if text else None


# ---------------------------------------------------------------------------------------
# titles


def paper_figures(response: Any) -> tuple[int, int] | None:
    """Figure numbers (states, inputs) of the paper that `response` reproduces, if any.

    A response reproduces a paper figure when its ``scenario`` attribute is one of the
    paper's scenarios (same algorithm, initial state and set-point as
    `pvtol_design.simulation.scenarios.paper_scenario`): Algorithm k gives Figs 2k + 1 and 2k + 2.
    The final time may be shorter than the paper's (a fast run shows the start of the
    figure). Returns None for anything else.
    """
    scenario = getattr(response, "scenario", None)
    algorithm = getattr(scenario, "algorithm", None)
    if algorithm not in _PAPER_SECTIONS:
        return None
    try:
        from pvtol_design.simulation.scenarios import paper_scenario

        paper = paper_scenario(algorithm)
    except (ImportError, ValueError, TypeError):
        return None
    try:
        same = np.array_equal(
            np.asarray(scenario.x0, dtype=float), np.asarray(paper.x0, dtype=float)
        ) and float(scenario.y_d) == float(paper.y_d)
    except (AttributeError, TypeError, ValueError):
        return None
    return (2 * algorithm + 1, 2 * algorithm + 2) if same else None


def _caption(response: Any, what: str, which: int) -> str:
    """Figure title: the signals shown, the paper figure, the actuator, the run status."""
    figures = paper_figures(response)
    actuator = _actuator_text(getattr(response, "actuator", None))
    if figures is None:
        title = what
    else:
        algorithm = response.scenario.algorithm
        title = (
            f"Algorithm {algorithm}, paper scenario (sec {_PAPER_SECTIONS[algorithm]}):\n"
            f"{what} (cf. Fig. {figures[which]}"
            + (", ideal actuator)" if actuator is None else ")")
        )
    if actuator is not None:
        title += f"\nactuator limits: {actuator}"
    status = getattr(response, "status", "ok")
    if status not in (None, "ok"):
        t_end = getattr(response, "t_end", None)
        when = f" at t = {t_end:.4g} s" if isinstance(t_end, (int, float)) else ""
        title += f"\n[run {status}{when}]"
    return title


# ---------------------------------------------------------------------------------------
# axes


def _zoom_span(response: Any, zoom: Any) -> float | None:
    """Width [s] of the zoomed panel for `zoom` ("auto", None/False, or a span in s)."""
    t = np.asarray(response.time, dtype=float)
    duration = float(t[-1] - t[0]) if t.size else 0.0
    if zoom is None or zoom is False:
        return None
    if isinstance(zoom, str):
        if zoom != "auto":
            raise ValueError(f"zoom must be 'auto', None or a time span [s], got {zoom!r}")
        return ZOOM_SPAN if duration > ZOOM_AFTER else None
    if isinstance(zoom, bool) or not isinstance(zoom, (int, float)) or not math.isfinite(zoom) or zoom <= 0:
        raise ValueError(f"zoom must be 'auto', None or a time span [s] > 0, got {zoom!r}")
    return float(zoom) if float(zoom) < duration else None


def _axes_for(ax: Any, n: int, parent: Figure | SubFigure | None, span: float | None = None):
    """(main axes, zoom axes or None) to draw n signals on.

    New stacked axes (with a narrower zoom column when `span` is given), one given Axes
    (shared) or n given Axes. The main axes come first in the figure's ``axes``.
    """
    if ax is None:
        if span is None:
            axes = parent.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
            return list(axes), None
        grid = parent.add_gridspec(n, 2, width_ratios=(2.2, 1.0))
        main: list[Axes] = []
        for i in range(n):
            main.append(parent.add_subplot(grid[i, 0], sharex=main[0] if main else None))
        zoom: list[Axes] = []
        for i in range(n):
            zoom.append(parent.add_subplot(grid[i, 1], sharex=zoom[0] if zoom else None))
        for column in (main, zoom):
            for a in column[:-1]:
                a.tick_params(labelbottom=False)
        return main, zoom
    if isinstance(ax, Axes):
        return [ax] * n, None
    axes = list(np.ravel(np.asarray(ax, dtype=object)))
    if len(axes) != n or not all(isinstance(a, Axes) for a in axes):
        raise ValueError(
            f"ax must be one Axes or a sequence of {n} Axes, got {len(axes)} object(s)"
        )
    return axes, None


def _check_signals(signals: Any, response: Any) -> tuple[str, ...]:
    if isinstance(signals, str):
        raise TypeError(f"signals must be a sequence of names, not the string {signals!r}")
    signals = tuple(signals)
    if not signals:
        raise ValueError("signals must name at least one signal")
    labels = list(getattr(response, "output_labels", None) or [])
    missing = [s for s in signals if s not in labels]
    if missing:
        raise ValueError(f"response has no output named {missing[0]!r} (outputs: {labels})")
    return signals


def _fit_y_to_window(ax: Axes, t0: float, t1: float) -> None:
    """Set the y limits of `ax` to the data lines' range within t0 <= t <= t1 (5 % margin)."""
    lows, highs = [], []
    for ln in ax.get_lines():
        if ln.get_transform() is not ax.transData:
            continue  # axhline and friends: in axes coordinates along x
        x = np.asarray(ln.get_xdata(), dtype=float)
        y = np.asarray(ln.get_ydata(), dtype=float)
        inside = (x >= t0) & (x <= t1) & np.isfinite(y)
        if np.any(inside):
            lows.append(float(np.min(y[inside])))
            highs.append(float(np.max(y[inside])))
    for ln in ax.get_lines():  # horizontal references count too
        if ln.get_transform() is not ax.transData:
            y = np.asarray(ln.get_ydata(), dtype=float)
            if y.size and np.all(np.isfinite(y)):
                lows.append(float(np.min(y)))
                highs.append(float(np.max(y)))
    if not lows:
        return
    lo, hi = min(lows), max(highs)
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
    ax.set_ylim(lo - pad, hi + pad)


def _degrees_scale(ax: Axes) -> None:
    """A second y scale in degrees on the right of an axes in radians."""
    second = ax.secondary_yaxis("right", functions=(np.degrees, np.radians))
    second.set_ylabel("[deg]")


def _actuator_extras(response: Any, name: str, ax: Axes, t: np.ndarray) -> list[tuple[Any, str]]:
    """Commanded value, limit lines and saturation shading of F or gamma; legend entries."""
    extra = getattr(response, "extra_outputs", None) or {}
    spec = getattr(response, "actuator", None)
    entries: list[tuple[Any, str]] = []
    command = extra.get(f"{name}_cmd")
    if command is not None and len(command) == t.size:
        (ln,) = ax.plot(t, command, color=REFERENCE_COLOR, lw=0.8, ls="--", label=f"{name}_cmd")
        entries.append((ln, "commanded (before the limits)"))
    limit = None
    if spec is not None:
        limit = getattr(spec, "thrust_max" if name == "F" else "gimbal_max", None)
    if limit is not None:
        levels = (limit,) if name == "F" else (limit, -limit)
        for level in levels:
            ln = ax.axhline(level, color="k", lw=0.8, ls=":", label=f"{name}_limit")
        shown = f"{_num(limit)} N" if name == "F" else f"{_num(math.degrees(limit))} deg"
        entries.append((ln, f"limit ({shown})"))
    flag = extra.get(f"{name}_saturated")
    if flag is not None and len(flag) == t.size and np.any(np.asarray(flag) > 0.5):
        band = ax.fill_between(
            t, 0, 1, where=np.asarray(flag) > 0.5, transform=ax.get_xaxis_transform(),
            color="#d62728", alpha=0.15, linewidth=0, label=f"{name}_saturated",
        )
        entries.append((band, "at the limit"))
    return entries


def _draw(
    response: Any,
    signals: tuple[str, ...],
    axes: list[Axes],
    *,
    reference: bool,
    zoom_axes: list[Axes] | None = None,
    span: float | None = None,
) -> list[tuple[Any, str]]:
    """One line per signal, labelled by name, in the controller's colour, and the references.

    y also gets its set-point y_d dashed (artist label ``y_d``); F and gamma with an
    actuator their commands, limits and the intervals at the limit. Returns the legend
    entries (artist, text): the controller (`controller_label`) first, then every
    reference drawn. On one shared Axes the signals get a legend by name instead (and
    nothing is returned).
    """
    t = np.asarray(response.time, dtype=float)
    shared = len(set(map(id, axes))) == 1
    name_of = controller_name(response)
    color = controller_color(name_of)
    entries: list[tuple[Any, str]] = []
    seen: set[str] = set()

    def add(artist, text):
        if text not in seen:
            seen.add(text)
            entries.append((artist, text))

    for row, (name, ax) in enumerate(zip(signals, axes, strict=False)):
        targets = [ax] + ([zoom_axes[row]] if zoom_axes else [])
        for k, target in enumerate(targets):
            (ln,) = target.plot(t, response_signal(response, name), label=name,
                                color=None if shared else color, lw=1.3)
            if k == 0 and not shared and row == 0:
                add(ln, controller_label(response))
            if reference and name == "y":
                y_d = response_set_point(response)
                if y_d is not None:
                    ref = target.axhline(y_d, linestyle="--", color=REFERENCE_COLOR, linewidth=1.0, label="y_d")
                    add(ref, f"$y_d$ = {_num(y_d)} m (set-point)")
            if name in ("F", "gamma") and not shared:
                for artist, text in _actuator_extras(response, name, target, t):
                    add(artist, text)
            target.grid(True, alpha=0.3)
            if not shared:
                target.set_ylabel(AXIS_LABELS.get(name, name) if k == 0 else "")
            if name in ("gamma", "theta") and not shared and k == len(targets) - 1:
                _degrees_scale(target)
    if shared:
        handles, names = axes[0].get_legend_handles_labels()
        axes[0].legend(handles, [AXIS_LABELS.get(n, n) for n in names], fontsize="small")
        entries = []
    axes[-1].set_xlabel("time [s]")
    if zoom_axes:
        for ax, zax in zip(axes, zoom_axes, strict=False):
            ax.axvspan(float(t[0]), float(t[0]) + span, color="0.85", alpha=0.5, lw=0)
            zax.set_xlim(float(t[0]), float(t[0]) + span)
            _fit_y_to_window(zax, float(t[0]), float(t[0]) + span)
        zoom_axes[0].set_title(f"first {_num(span)} s (shaded)", fontsize="small")
        zoom_axes[-1].set_xlabel("time [s]")
    for row, (name, ax) in enumerate(zip(signals, axes, strict=False)):
        if name in ("F", "gamma") and not shared:
            for target in [ax] + ([zoom_axes[row]] if zoom_axes else []):
                _keep_limit_in_view(response, name, target)
    return entries


def _keep_limit_in_view(response: Any, name: str, ax: Axes) -> None:
    """With an actuator limit, keep the applied F or gamma readable: a far command goes off the axis."""
    spec = getattr(response, "actuator", None)
    limit = None if spec is None else getattr(spec, "thrust_max" if name == "F" else "gimbal_max", None)
    if limit is None:
        return
    lo, hi = ax.get_ylim()
    top = 2.5 * limit
    if hi > top or (name == "gamma" and lo < -top):
        ax.set_ylim(min(lo, 0.0) if name == "F" else -top, top)
        ax.text(0.99, 0.97, "commanded value beyond the axis", transform=ax.transAxes, ha="right", va="top",
                fontsize="x-small", color=REFERENCE_COLOR)


def _legend(parent: Figure | SubFigure | None, axes: list[Axes], entries: list[tuple[Any, str]]) -> None:
    """The legend entries below a new figure, or on the first given axes."""
    if not entries:
        return
    handles, texts = zip(*entries, strict=False)
    if parent is not None:
        parent.legend(handles, texts, loc="outside lower center", ncols=min(2, len(texts)), fontsize="small")
    else:
        axes[0].legend(handles, texts, fontsize="small")


def _figure_of(axes: list[Axes]) -> Figure:
    """The top-level Figure holding the axes (not a SubFigure)."""
    fig = axes[0].figure
    return fig.figure if isinstance(fig, SubFigure) else fig


def _plot(
    response: Any,
    signals: Any,
    ax: Any,
    *,
    what: str,
    which: int,
    reference: bool,
    parent: Figure | SubFigure | None = None,
    zoom: Any = "auto",
) -> Figure:
    signals = _check_signals(signals, response)
    span = _zoom_span(response, zoom) if ax is None else None
    if ax is None and parent is None:
        width = 7.0 if span is None else 10.0
        parent = Figure(figsize=(width, 1.0 + 2.0 * len(signals)), layout="constrained")
    axes, zoom_axes = _axes_for(ax, len(signals), parent, span)
    entries = _draw(response, signals, axes, reference=reference, zoom_axes=zoom_axes, span=span)
    _legend(parent if ax is None else None, axes, entries)
    title = _caption(response, f"{what} {', '.join(signals)}", which)
    if ax is None:
        parent.suptitle(title)
    else:
        axes[0].set_title(title)
    return _figure_of(axes)


def plot_states(
    response: Any, *, signals: Sequence[str] = ("x", "y", "theta"), ax: Any = None, zoom: Any = "auto"
) -> Figure:
    """Plot states against time, like Figs 3, 5 and 7 ("Evolution of states x, y, theta").

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation with named outputs (``response.time``, ``response.outputs``,
        ``response.output_labels``).
    signals : sequence of str
        Output names to plot, one stacked axes each (default x, y, theta).
    ax : matplotlib Axes or sequence of Axes, optional
        Draw on these instead of a new figure: one Axes (all signals on it, with a legend)
        or one Axes per signal.
    zoom : "auto", None or float, optional
        A zoomed panel of the first `ZOOM_SPAN` s next to each signal when the run is
        longer than `ZOOM_AFTER` ("auto", the default), of the first `zoom` seconds (a
        number), or none (None). Only on a new figure (not with `ax`).

    Returns
    -------
    matplotlib.figure.Figure
        The new figure, or the figure that holds `ax`. One line per signal with its name
        as label (the legend names the controller and its parameters, `controller_label`),
        in the controller's colour; y also gets the set-point y_d as a dashed line labelled
        ``y_d`` when the response records it. Axis labels carry the units (`AXIS_LABELS`),
        theta also in degrees on the right; time in s on the x axis. The main axes come
        first in ``fig.axes``, the zoomed panels after them.

    Notes
    -----
    When the response comes from one of the paper's scenarios (its ``scenario``, see
    `paper_figures`) the title cites the figure (Fig. 3, 5 or 7). A run that stopped
    early (``status`` not "ok") says so in the title, and so does an actuator with limits.

    Examples
    --------
    >>> from pvtol_design import plot_states, simulate
    >>> fig = plot_states(simulate(algorithm=1, t_final=5, accelerator="numpy"))
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['$x$ [m]', '$y$ [m]', '$\\\\theta$ [rad]']
    """
    return _plot(response, signals, ax, what="evolution of", which=0, reference=True, zoom=zoom)


def plot_inputs(
    response: Any, *, signals: Sequence[str] = ("tau", "f"), ax: Any = None, zoom: Any = "auto"
) -> Figure:
    """Plot the control inputs against time, like Figs 4, 6 and 8 ("Control inputs tau, f").

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation with named outputs.
    signals : sequence of str
        Output names to plot (default tau, f; F and gamma, eqs 4-6, are also outputs).
    ax : matplotlib Axes or sequence of Axes, optional
        As in `plot_states`.
    zoom : "auto", None or float, optional
        As in `plot_states`.

    Returns
    -------
    matplotlib.figure.Figure
        As in `plot_states`; the title cites Fig. 4, 6 or 8 for a paper scenario. With an
        actuator in the loop (``response.actuator``), F and gamma also show the commanded
        values (dashed), the limits (dotted) and the intervals at the limit (shaded).

    Examples
    --------
    >>> from pvtol_design import plot_inputs, simulate
    >>> fig = plot_inputs(simulate(algorithm=1, t_final=5, accelerator="numpy"))
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['$\\\\tau$ [N m]', '$f$ [N]']
    """
    return _plot(response, signals, ax, what="control inputs", which=1, reference=False, zoom=zoom)


def plot_response(response: Any, *, thrust: bool | None = None, zoom: Any = "auto") -> Figure:
    """States x, y, theta (left) and inputs tau, f (right) of one run in one figure.

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation with named outputs.
    thrust : bool, optional
        Also plot the thrust magnitude F and gimbal angle gamma (eqs 4-6) on the right.
        Default (None): when the run has an actuator (``response.actuator``), whose
        commands, limits and saturation are then drawn too.
    zoom : "auto", None or float, optional
        Zoomed panels of the start of a long run (see `plot_states`).

    Returns
    -------
    matplotlib.figure.Figure
        Two subfigures (``fig.subfigs``): the states as `plot_states` and the inputs as
        `plot_inputs`, each titled as those are (Figs 3/4, 5/6 or 7/8 for a paper
        scenario).

    Examples
    --------
    >>> from pvtol_design import plot_response, simulate
    >>> fig = plot_response(simulate(algorithm=1, t_final=5, accelerator="numpy"))
    >>> len(fig.axes) >= 2
    True
    >>> fig.savefig("alg1.png")
    """
    if thrust is None:
        thrust = getattr(response, "actuator", None) is not None
    if not isinstance(thrust, bool):
        raise TypeError(f"thrust must be a bool, got {thrust!r}")
    inputs = ("tau", "f", "F", "gamma") if thrust else ("tau", "f")
    span = _zoom_span(response, zoom)
    fig = Figure(figsize=(12.0 if span is None else 15.0, 7.0 if not thrust else 8.5), layout="constrained")
    left, right = fig.subfigures(1, 2)
    _plot(response, ("x", "y", "theta"), None, what="evolution of", which=0,
          reference=True, parent=left, zoom=zoom)
    _plot(response, inputs, None, what="control inputs", which=1, reference=False, parent=right, zoom=zoom)
    return fig


# ---------------------------------------------------------------------------------------
# every controller on one figure (analysis.compare)


def _clip_to_converged(axes: list[Axes], names: Sequence[str], good: list, bad: list) -> None:
    """Keep a diverging run from squashing the others: limit each axis to the converged runs' range."""
    if not good or not bad:
        return
    for ax, name in zip(axes, names, strict=False):
        lo = min(float(np.min(r.signal(name))) for r in good)
        hi = max(float(np.max(r.signal(name))) for r in good)
        span = max(hi - lo, 1e-9)
        far = max(float(np.max(np.abs(r.signal(name) - (lo + hi) / 2))) for r in bad)
        if far > 5 * span:
            ax.set_ylim(lo - 0.5 * span, hi + 0.5 * span)
            ax.text(0.01, 0.03, "axis limited to the converged runs", transform=ax.transAxes, fontsize="x-small")


def plot_compare(result: Any, *, zoom: Any = "auto") -> Figure:
    """Every controller of a comparison on one figure: x, y, theta and gamma against time.

    Parameters
    ----------
    result : analysis.compare.CompareResult
        Its ``responses`` (label -> PVTOLResponse), ``rows`` (outcome of each), ``scenario``
        and ``actuator``.
    zoom : "auto", None or float, optional
        A zoomed column of the first `ZOOM_SPAN` s when the runs are longer than
        `ZOOM_AFTER` (default), of the first `zoom` s, or none.

    Returns
    -------
    matplotlib.figure.Figure
        Four rows (x [m], y [m], theta [rad], gamma [deg]), one line per controller in its
        colour and style; the legend names each controller with its parameters and its
        outcome ("converged", "not converged", "diverged at t = 3.27 s"), and a cross marks
        where a run stopped early. The set-point y_d and the gimbal limit are drawn dashed
        and dotted. A diverging run does not squash the others: the axes keep the range of
        the converged runs (noted in the axes).

    Examples
    --------
    >>> from pvtol_design import compare, plot_compare
    >>> result = compare(t_final=5, accelerator="numpy")
    >>> fig = plot_compare(result)
    >>> len(fig.axes) > 0
    True
    """
    responses = dict(result.responses)
    rows = {row.label: row for row in result.rows}
    if not responses:
        raise ValueError("the comparison has no responses")
    first = max(responses.values(), key=lambda r: float(r.t[-1] - r.t[0]) if len(r.t) else 0.0)  # the longest run
    span = _zoom_span(first, zoom)
    names = ("x", "y", "theta", "gamma")
    ylabels = (AXIS_LABELS["x"], AXIS_LABELS["y"], AXIS_LABELS["theta"], r"$\gamma$ [deg]")
    fig = Figure(figsize=(9.0 if span is None else 13.0, 10.0), layout="constrained")
    main, zoom_axes = _axes_for(None, len(names), fig, span)
    columns = [main] + ([zoom_axes] if zoom_axes else [])
    handles: list[tuple[Any, str]] = []
    for index, (label, response) in enumerate(responses.items()):
        name_of = controller_name(response)
        color, style = controller_color(name_of, index), controller_style(name_of)
        row = rows.get(label)
        status = getattr(response, "status", "ok")
        if status != "ok":
            outcome = f"{status} at t = {_num(response.t_end)} s"
        elif row is not None:
            outcome = "converged" if row.converged else "not converged"
        else:
            outcome = "completed"
        for column in columns:
            for k, (ax, name) in enumerate(zip(column, names, strict=False)):
                values = response.signal(name)
                values = np.degrees(values) if name == "gamma" else values
                (ln,) = ax.plot(response.t, values, color=color, ls=style, lw=1.4, label=label)
                stopped = getattr(response, "status", "ok") != "ok" and len(values)
                if stopped:
                    ax.plot([response.t[-1]], [values[-1]], "x", color=color, ms=8, mew=2)
                if column is main and k == 0:
                    text = f"{controller_label(response)}: {outcome}"
                    handles.append((ln, text))
    good = [responses[label] for label, row in rows.items() if row.converged and label in responses]
    bad = [responses[label] for label, row in rows.items() if not row.converged and label in responses]
    for column in columns:
        _clip_to_converged(column[:3], names[:3], good, bad)
        ref = column[1].axhline(result.scenario.y_d, color=REFERENCE_COLOR, ls="--", lw=0.9, label="y_d")
        limit = getattr(result.actuator, "gimbal_max", None)
        lim_line = None
        if limit is not None:
            for sign in (1, -1):
                lim_line = column[3].axhline(sign * math.degrees(limit), color="k", ls=":", lw=0.9)
        for ax in column:
            ax.grid(True, alpha=0.3)
    handles.append((ref, f"$y_d$ = {_num(result.scenario.y_d)} m (set-point)"))
    if limit is not None:
        handles.append((lim_line, f"gimbal limit ({_num(math.degrees(limit))} deg)"))
    if any(getattr(r, "status", "ok") != "ok" for r in responses.values()):
        from matplotlib.lines import Line2D

        handles.append((Line2D([], [], ls="", marker="x", color="k", ms=8, mew=2), "run stopped early (diverged)"))
    for ax, text in zip(main, ylabels, strict=False):
        ax.set_ylabel(text)
    main[-1].set_xlabel("time [s]")
    if zoom_axes:
        t0 = float(first.t[0])
        for ax, zax in zip(main, zoom_axes, strict=False):
            ax.axvspan(t0, t0 + span, color="0.85", alpha=0.5, lw=0)
            zax.set_xlim(t0, t0 + span)
            if not zax.get_autoscaley_on():
                continue  # limited to the converged runs above
            _fit_y_to_window(zax, t0, t0 + span)
        zoom_axes[0].set_title(f"first {_num(span)} s (shaded)", fontsize="small")
        zoom_axes[-1].set_xlabel("time [s]")
    fig.legend(*zip(*handles, strict=False), loc="outside lower center", ncols=2, fontsize="small")
    s = result.scenario
    actuator = _actuator_text(result.actuator) or "ideal actuator (no limits)"
    fig.suptitle(
        f"All controllers from x0 = ({', '.join(_num(v) for v in s.x0)}), y_d = {_num(s.y_d)} m, "
        f"{_num(s.t_final)} s\nactuator: {actuator}"
    )
    return fig


# ---------------------------------------------------------------------------------------
# region of attraction


def _basin_outcomes(result: Any) -> tuple[np.ndarray, dict[str, int]]:
    """Outcome codes (index into OUTCOME_COLORS) and counts of a BasinResult or a BasinMap.

    A `compare.BasinMap` has a converged flag and a `simulate` status per point: converged
    -> "converged", status "diverged" / "singular" -> those, anything else ("ok" without
    converging, or a solver that gave up) -> "undecided".
    """
    names = tuple(OUTCOME_COLORS)
    if hasattr(result, "outcome"):
        codes = np.asarray(result.outcome, dtype=int)
    else:
        status = np.asarray(result.status, dtype=object)
        converged = np.asarray(result.converged, dtype=bool)
        codes = np.full(converged.shape, names.index("undecided"), dtype=int)
        codes[status == "diverged"] = names.index("diverged")
        codes[status == "singular"] = names.index("singular")
        codes[converged] = names.index("converged")
    counts = {name: int(np.count_nonzero(codes == k)) for k, name in enumerate(names)}
    return codes, counts


def _initial_label(name: str) -> str:
    symbol = SIGNAL_LABELS.get(name, name).strip("$")
    return f"${symbol}(0)$ [{UNITS.get(name, '?')}]"


def plot_basin(result: Any, *, ax: Axes | None = None) -> Figure:
    """A region-of-attraction map: the outcome of every initial state of the grid, in colour.

    Parameters
    ----------
    result : analysis.sweeps.BasinResult or analysis.compare.BasinMap
        The map (``names``, ``values`` and the outcome of each grid point).
    ax : matplotlib Axes, optional
        Draw on it instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        ``names[0]`` horizontal, ``names[1]`` vertical, labelled with units ("$x(0)$ [m]",
        r"$\\theta(0)$ [rad]"); outcome colours `OUTCOME_COLORS` (converged green, diverged
        red, singular purple, undecided grey) with a legend of the counts beside the map;
        the title names the controller, the actuator, the duration and the grid.

    Examples
    --------
    >>> from pvtol_design import basin, plot_basin
    >>> fig = plot_basin(basin(1, grid=(5, 5), accelerator="numpy"))
    >>> fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()
    ('$x(0)$ [m]', '$\\\\theta(0)$ [rad]')
    """
    codes, counts = _basin_outcomes(result)
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    if ax is None:
        fig = Figure(figsize=(7.5, 5.0), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = _figure_of([ax])
    colors = list(OUTCOME_COLORS.values())
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(len(colors) + 1) - 0.5, cmap.N)
    (n1, n2), (v1, v2) = result.names, result.values
    ax.pcolormesh(np.asarray(v1), np.asarray(v2), codes.T, cmap=cmap, norm=norm, shading="nearest")
    ax.set_xlabel(_initial_label(n1))
    ax.set_ylabel(_initial_label(n2))
    algorithm = getattr(result, "algorithm", None)
    if algorithm in (1, 2, 3):
        who = f"Algorithm {algorithm}"
    elif algorithm in ("lqr", "mpc", "nmpc"):
        who = algorithm.upper()
    else:
        who = "controller"
    actuator = _actuator_text(getattr(result, "actuator", None)) or "ideal actuator"
    total = max(1, codes.size)
    ax.set_title(
        f"{who}, {actuator}: {100 * counts['converged'] / total:.0f} % converge\n"
        f"after {_num(result.t_final)} s, y_d = {_num(result.y_d)} m, {np.size(v1)}x{np.size(v2)} grid",
        fontsize="small",
    )
    handles = [Patch(color=OUTCOME_COLORS[name], label=f"{name} ({count})") for name, count in counts.items() if count]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small",
              title="outcome (points)", title_fontsize="small", borderaxespad=0.0)
    return fig


# ---------------------------------------------------------------------------------------
# Monte Carlo

#: Title and unit of each Monte Carlo metric (`analysis.sweeps.METRIC_NAMES`).
MONTECARLO_TITLES: dict[str, tuple[str, str]] = {
    "y.rise_time": ("y: rise time (10-90 %)", "s"),
    "y.settling_time": ("y: settling time (2 %)", "s"),
    "y.overshoot": ("y: overshoot", "%"),
    "y.steady_state_error": ("y: steady-state error", "m"),
    "x.peak_deviation": ("x: peak |x|", "m"),
    "x.settling_time": ("x: settling time (2 % of peak)", "s"),
    "x.iae": (r"x: IAE $\int |x|\,dt$", "m s"),
    "theta.peak_deviation": (r"$\theta$: peak $|\theta|$", "rad"),
    "theta.settling_time": (r"$\theta$: settling time (2 % of peak)", "s"),
    "theta.iae": (r"$\theta$: IAE $\int |\theta|\,dt$", "rad s"),
}


def plot_montecarlo(result: Any) -> Figure:
    """Histograms of the metrics of a parameter Monte Carlo, over the runs that converged.

    Parameters
    ----------
    result : analysis.sweeps.MonteCarloResult

    Returns
    -------
    matplotlib.figure.Figure
        One histogram per metric (``result.metrics``), titled in words with its unit on
        the x axis (`MONTECARLO_TITLES`), the number of runs on the y axis (integer
        ticks), the median as a black line and the 5-95 % range shaded, both in the
        legend; a metric with no finite value says so.

    Examples
    --------
    >>> from pvtol_design import montecarlo, plot_montecarlo
    >>> result = montecarlo(1, n=4, t_final=5, seed=0, accelerator="numpy")
    >>> fig = plot_montecarlo(result)
    >>> len(fig.axes) > 0
    True
    """
    from matplotlib.ticker import MaxNLocator

    names = list(result.metrics)
    columns = 5 if len(names) > 4 else max(1, len(names))
    n_rows = max(1, math.ceil(len(names) / columns))
    fig = Figure(figsize=(3.1 * columns, 3.0 * n_rows + 0.8), layout="constrained")
    axes = np.ravel(fig.subplots(n_rows, columns, squeeze=False))
    outcome = np.asarray(result.outcome)
    converged = outcome == 0  # analysis.sweeps.CONVERGED
    who = f"Algorithm {result.algorithm}" if result.algorithm in (1, 2, 3) else (
        result.algorithm.upper() if result.algorithm in ("lqr", "mpc", "nmpc") else "controller")
    color = controller_color(who)
    for ax, name in zip(axes, names, strict=False):
        values = np.asarray(result.metrics[name], dtype=float)[converged]
        values = values[np.isfinite(values)]
        title, unit = MONTECARLO_TITLES.get(name, (name, ""))
        if values.size:
            ax.hist(values, bins=min(30, max(5, values.size // 5)), color=color, alpha=0.85)
            p5, median, p95 = np.percentile(values, [5, 50, 95])
            band = ax.axvspan(p5, p95, color="0.6", alpha=0.25, lw=0)
            line = ax.axvline(float(median), color="k", lw=1.2)
            ax.legend([line, band], [f"median {median:.3g} {unit}".rstrip(), "5-95 %"], fontsize="x-small")
        else:
            ax.text(0.5, 0.5, "no finite value\n(no converged run, or never settled)", ha="center",
                    va="center", transform=ax.transAxes, fontsize="small")
        ax.set_title(title, fontsize="small")
        ax.set_xlabel(f"[{unit}]" if unit else "")
        ax.set_ylabel("runs")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    spread = ", ".join(f"{k} {v:g}" for k, v in result.spread.items() if v)
    fig.suptitle(
        f"{who}: {result.n} plants ({result.distribution}, relative spread {spread or 'none'}, seed "
        f"{result.seed}); {100 * result.fraction_converged:.1f} % converged, histograms over those "
        f"{int(np.count_nonzero(converged))} runs"
    )
    return fig


# ---------------------------------------------------------------------------------------
# files


def save_figure(fig: Figure, path: str | os.PathLike) -> Path:
    """Write `fig` to `path` as PNG or PDF (by extension), atomically.

    The figure is rendered into a temporary file in the destination directory, which is
    then renamed over `path` (``os.replace``): a failed save leaves no file behind and never
    replaces an existing file with a partial one.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        Destination; its extension (``.png`` or ``.pdf``, any case) picks the format.

    Returns
    -------
    pathlib.Path
        `path`.

    Raises
    ------
    ValueError
        For another extension.
    TypeError
        If `fig` is not a matplotlib Figure.
    FileNotFoundError
        If the destination directory does not exist.
    """
    if not isinstance(fig, Figure):
        raise TypeError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    path = Path(path)
    fmt = _SAVE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(
            f"cannot save a figure as {path.suffix or 'a file without extension'!r}: "
            "use .png or .pdf"
        )
    directory = path.parent
    if not directory.is_dir():
        raise FileNotFoundError(f"directory {str(directory)!r} does not exist")
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format=fmt)
    return path
