"""Interactive gain design for Algorithm 1: sliders for the poles and the vehicle, live figures.

`evaluate_design` is the computation behind every update, a plain function (no widgets):
for four poles and the plant parameters it places the gains (`controllers.design.design`,
eqs 21-25), linearizes the loop about hover (`analysis.margins.hover_loop`), and simulates
the paper's Algorithm 1 scenario (sec 2.1.1: x0 = (0.1, 0.2, 0.1, 0.2, 0.1, 0.12), y_d = 1,
30 s) both on the linearized loop and on the nonlinear plant (`simulation.simulate`); with
``extras=True`` it also maps the basin of attraction on a coarse grid
(`analysis.sweeps.basin`, x(0) in [-10, 10] m, theta(0) in [-1.5, 1.5] rad) and computes the
stability margins about hover (`analysis.margins.hover_margins`). Results are cached by
(poles, parameters, options): going back to an earlier slider position is free.

`DesignFigure` draws a `DesignView` on one figure (pole map, x, theta, y against time,
linear dashed and nonlinear solid, the basin map and a text panel of gains and margins) and
updates it in place; `design_figure` is the static version.

`InteractiveDesign` puts sliders (ipywidgets) on it: the four poles as natural frequency
and damping of two pole pairs, or as four real poles (a toggle switches, converting the
current poles where it can), and the mass, gravity, inertia and arm length. Every change
re-runs the design in two stages: first the gains and the responses, drawn at once (the
fast stage: about 20-30 ms of computation with numba and 10-150 ms of drawing, see
``benchmarks/interactive.py``), then the basin map and the margins (a few hundred ms),
drawn when ready. The widgets can be driven without a browser: set
``ui.widgets[name].value`` and read ``ui.view``.

`interactive_design` returns the widgets when ipywidgets can be imported in an IPython
kernel, and otherwise a static `design_figure` with a note saying why (plain python,
``PVTOL_WIDGETS=0``, no ipywidgets). Displayed where no widget manager runs (nbconvert,
GitHub, nbclient), the widgets fall back to a PNG of the current figure.

Speed: the nonlinear runs use the numba-compiled loop (`accelerator="numba"`; the first use
in a process loads it from the compile cache, or compiles it once, about 6 s for the run
and 10 s for the basin's batch integrator); ``fast=True`` (the default under
``PVTOL_FAST=1``) uses numpy and scipy instead, with no compile and a coarser basin grid.
"""

from __future__ import annotations

import base64
import functools
import io
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.outputs.plotting import CONTROLLER_COLORS, OUTCOME_COLORS, REFERENCE_COLOR

__all__ = [
    "DesignFigure",
    "DesignView",
    "InteractiveDesign",
    "PAPER_POLES",
    "design_figure",
    "evaluate_design",
    "interactive_design",
    "pair_poles",
    "widgets_available",
]

#: The paper's poles (sec 2.1): four at -1.
PAPER_POLES: tuple[complex, ...] = (-1.0, -1.0, -1.0, -1.0)
#: The scenario every update simulates: Algorithm 1's (sec 2.1.1).
X0: tuple[float, ...] = (0.1, 0.2, 0.1, 0.2, 0.1, 0.12)
Y_D = 1.0
T_FINAL = 30.0
#: Output spacing of the responses [s] (the integration is adaptive).
DT = 0.05
#: Basin grid and ranges: coarse, for a live view (numpy / fast mode gets `FAST_BASIN_GRID`).
BASIN_GRID: tuple[int, int] = (21, 21)
FAST_BASIN_GRID: tuple[int, int] = (9, 9)
BASIN_VARY: dict[str, tuple[float, float]] = {"x": (-10.0, 10.0), "theta": (-1.5, 1.5)}
#: Slider ranges: natural frequency [rad/s], damping [-], real poles [1/s], plant parameters.
WN_RANGE = (0.2, 5.0)
ZETA_RANGE = (0.1, 4.0)
REAL_RANGE = (-6.0, -0.1)
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "mass": (0.1, 5.0),
    "gravity": (0.5, 15.0),
    "inertia": (0.05, 5.0),
    "arm_length": (0.05, 3.0),
}
PARAM_UNITS = {"mass": "kg", "gravity": "m/s^2", "inertia": "kg m^2", "arm_length": "m"}
#: Panels of the widget view (one image each), and those the fast stage redraws.
PANELS: tuple[str, ...] = ("poles", "x", "theta", "y", "basin")
RESPONSE_PANELS: tuple[str, ...] = ("poles", "x", "theta", "y")
#: Environment variable that turns the widgets off (``PVTOL_WIDGETS=0``).
WIDGETS_ENV = "PVTOL_WIDGETS"
_CACHE_SIZE = 256
#: Axis labels of the live figure: plain text with units (mathtext costs time at every redraw).
_PLAIN_LABELS = {"x": "x [m]", "y": "y [m]", "theta": "\u03b8 [rad]"}


# ---------------------------------------------------------------------------------------
# poles


def pair_poles(wn1: float, zeta1: float, wn2: float, zeta2: float) -> tuple[complex, ...]:
    """The four poles of two second-order factors s^2 + 2 zeta wn s + wn^2.

    zeta < 1 gives the pair -zeta wn +- j wn sqrt(1 - zeta^2); zeta >= 1 two real poles
    -wn (zeta -+ sqrt(zeta^2 - 1)) (a double pole -wn at zeta = 1). wn [rad/s] > 0, zeta > 0.
    """
    poles: list[complex] = []
    for wn, zeta in ((wn1, zeta1), (wn2, zeta2)):
        wn, zeta = float(wn), float(zeta)
        if not (math.isfinite(wn) and wn > 0 and math.isfinite(zeta) and zeta > 0):
            raise ValueError(f"natural frequency and damping must be > 0, got wn = {wn:g}, zeta = {zeta:g}")
        if zeta < 1:
            re, im = -zeta * wn, wn * math.sqrt(1 - zeta * zeta)
            poles += [complex(re, im), complex(re, -im)]
        else:
            root = math.sqrt(zeta * zeta - 1)
            poles += [complex(-wn * (zeta - root)), complex(-wn * (zeta + root))]
    return tuple(poles)


def _pairs_of(poles: Sequence[complex]) -> tuple[float, float, float, float] | None:
    """(wn1, zeta1, wn2, zeta2) of four poles that form two conjugate or real pairs, else None."""
    poles = sorted((complex(p) for p in poles), key=lambda z: (z.real, abs(z.imag)))
    complex_ = [p for p in poles if abs(p.imag) > 1e-12]
    real = sorted(p.real for p in poles if abs(p.imag) <= 1e-12)
    pairs = []
    for p in complex_:
        if p.imag > 0:
            pairs.append((abs(p), -p.real / abs(p)))
    for a, b in zip(real[::2], real[1::2], strict=False):
        if a >= 0 or b >= 0:
            return None
        wn = math.sqrt(a * b)
        pairs.append((wn, -(a + b) / (2 * wn)))
    if len(pairs) != 2:
        return None
    return pairs[0][0], pairs[0][1], pairs[1][0], pairs[1][1]


def _key(poles: Sequence[complex]) -> tuple[tuple[float, float], ...]:
    return tuple((round(complex(p).real, 12), round(complex(p).imag, 12)) for p in poles)


# ---------------------------------------------------------------------------------------
# the computation


@dataclass(frozen=True)
class DesignView:
    """Everything one update shows (`evaluate_design`).

    Attributes
    ----------
    poles : tuple of complex
        The requested poles of the theta-x loop.
    params : PVTOLParams
        The vehicle (also the controller's nominal model).
    design : controllers.design.Design or None
        Gains, polynomials, achieved poles; None when the design failed (`error`).
    error : str or None
        Why there is no design (a ValueError of `design`), else None.
    notes : tuple of str
        Warnings of the design (e.g. an ill-conditioned placement).
    loop_poles : ndarray of complex
        Poles of the whole linearized loop (the four placed ones and the altitude loop's).
    t : ndarray
        Sample times [s] of both responses.
    linear : ndarray, shape (6, len(t))
        States of the linearized loop (hover plus exp(A t) times the initial deviation).
    nonlinear : PVTOLResponse or None
        The simulation on the nonlinear plant.
    basin : analysis.sweeps.BasinResult or None
        With ``extras``: the coarse basin map.
    margins : analysis.margins.HoverMargins or None
        With ``extras``: the margins about hover.
    timings : dict of str to float
        Seconds spent: ``design``, ``linear``, ``nonlinear``, ``responses`` (their sum
        and overhead: the fast stage), ``basin``, ``margins``.
    """

    poles: tuple[complex, ...]
    params: PVTOLParams
    design: Any
    error: str | None
    notes: tuple[str, ...]
    loop_poles: np.ndarray
    t: np.ndarray
    linear: np.ndarray
    nonlinear: Any
    basin: Any = None
    margins: Any = None
    timings: dict = field(default_factory=dict, compare=False)

    @property
    def gains(self) -> tuple[float, ...] | None:
        """(k1, k2, k3, k4), or None without a design."""
        return None if self.design is None else tuple(self.design.gains.as_tuple())


def _default_accelerator(fast: bool) -> str:
    from pvtol_design.model.blocks import HAVE_NUMBA

    return "numba" if HAVE_NUMBA and not fast else "numpy"


def _linear_response(loop, params: PVTOLParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States of the linearized loop from X0 towards hover at Y_D, and its poles."""
    from scipy.linalg import expm

    plant, gain = loop.plant, loop.controller
    a_cl = np.asarray(plant.A) + np.asarray(plant.B) @ np.asarray(gain.D)  # u = K s (HoverLoop convention)
    hover = np.zeros(len(STATES))
    hover[STATES.index("y")] = loop.altitude
    deviation = np.asarray(X0, dtype=float) - hover
    step = expm(a_cl * (t[1] - t[0])) if t.size > 1 else np.eye(a_cl.shape[0])
    out = np.empty((a_cl.shape[0], t.size))
    state = deviation
    with np.errstate(all="ignore"):
        for k in range(t.size):
            out[:, k] = state
            state = step @ state
    return out + hover[:, None], np.linalg.eigvals(a_cl)


@functools.lru_cache(maxsize=_CACHE_SIZE)
def _responses(key, params: PVTOLParams, t_final: float, dt: float, accelerator: str) -> DesignView:
    from pvtol_design.analysis.margins import hover_loop
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.controllers.design import design
    from pvtol_design.simulation.simulate import simulate

    poles = tuple(complex(re, im) for re, im in key)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    t = np.arange(int(round(t_final / dt)) + 1) * dt
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = design(poles, params)
        except (ValueError, TypeError) as exc:
            empty = np.full((len(STATES), t.size), np.nan)
            timings["design"] = timings["responses"] = time.perf_counter() - start
            return DesignView(poles, params, None, str(exc), (), np.zeros(0, complex), t, empty, None,
                              timings=timings)
    notes = tuple(str(w.message) for w in caught)
    timings["design"] = time.perf_counter() - start
    controller = make_controller(1, gains=result.gains, params=params)
    mark = time.perf_counter()
    loop = hover_loop(controller, params=params, y_d=Y_D)
    linear, loop_poles = _linear_response(loop, params, t)
    timings["linear"] = time.perf_counter() - mark
    mark = time.perf_counter()
    nonlinear = simulate(controller, x0=X0, y_d=Y_D, t_final=t_final, dt=dt, params=params, accelerator=accelerator)
    timings["nonlinear"] = time.perf_counter() - mark
    timings["responses"] = time.perf_counter() - start
    return DesignView(poles, params, result, None, notes, np.sort_complex(loop_poles), t, linear, nonlinear,
                      timings=timings)


@functools.lru_cache(maxsize=_CACHE_SIZE)
def _extras(key, params: PVTOLParams, basin_grid: tuple[int, int], accelerator: str, margins: bool):
    from pvtol_design.analysis.sweeps import basin
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.controllers.design import place_gains

    poles = tuple(complex(re, im) for re, im in key)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # reported once by the fast stage
        gains = place_gains(poles, params)
    controller = make_controller(1, gains=gains, params=params)
    mark = time.perf_counter()
    region = None
    if basin_grid is not None:
        region = basin(controller, vary=BASIN_VARY, grid=basin_grid, t_final=T_FINAL, y_d=Y_D, params=params,
                       accelerator=accelerator, progress=False)
    basin_time = time.perf_counter() - mark
    mark = time.perf_counter()
    found = None
    if margins:
        try:
            from pvtol_design.analysis.margins import hover_margins
        except ImportError:  # pragma: no cover - the margins module is part of the package
            hover_margins = None
        if hover_margins is not None:
            found = hover_margins(controller, params=params, y_d=Y_D)
    return region, found, basin_time, time.perf_counter() - mark


def evaluate_design(
    poles: Sequence[complex] = PAPER_POLES,
    params: PVTOLParams = PVTOLParams(),
    *,
    extras: bool = True,
    fast: bool | None = None,
    basin_grid: tuple[int, int] | None = None,
    margins: bool = True,
    t_final: float = T_FINAL,
    dt: float = DT,
    accelerator: str | None = None,
) -> DesignView:
    """Gains, linear and nonlinear responses of the paper's scenario, basin and margins of one design.

    Parameters
    ----------
    poles : sequence of 4 complex
        The closed-loop poles of the linear theta-x loop (eqs 21-25), stable, real or in
        conjugate pairs.
    params : PVTOLParams, optional
        The vehicle, also the controller's nominal model.
    extras : bool, optional
        Also compute the basin map and the margins (the slow stage; default True).
    fast : bool, optional
        numpy instead of numba (no compile) and the coarser basin grid `FAST_BASIN_GRID`.
        Default: ``PVTOL_FAST=1`` in the environment.
    basin_grid : (int, int), optional
        Grid of the basin map (default `BASIN_GRID`, or `FAST_BASIN_GRID` when fast).
    margins : bool, optional
        Compute the margins (with `extras`).
    t_final, dt : float, optional
        Duration [s] and output spacing [s] of the responses (default 30 s, 0.05 s).
    accelerator : {"numba", "numpy", "auto"}, optional
        Of the simulations; default numba when installed and not fast.

    Returns
    -------
    DesignView
        A design that fails (e.g. an unstable pole) gives a view with ``error`` set and no
        responses. Results are cached: the same arguments return the same view at once.
    """
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    if fast is None:
        fast = os.environ.get("PVTOL_FAST") == "1"
    accelerator = accelerator or _default_accelerator(bool(fast))
    poles = tuple(complex(p) for p in poles)
    if len(poles) != 4:
        raise ValueError(f"need four poles, got {len(poles)}")
    key = _key(poles)
    start = time.perf_counter()
    view = _responses(key, params, float(t_final), float(dt), accelerator)
    timings = dict(view.timings)
    timings["responses_call"] = time.perf_counter() - start  # with the cache: ~0 on a hit
    if not extras or view.design is None:
        return _replace(view, timings=timings)
    grid = basin_grid or (FAST_BASIN_GRID if fast else BASIN_GRID)
    region, found, basin_time, margin_time = _extras(key, params, tuple(grid), accelerator, bool(margins))
    timings.update(basin=basin_time, margins=margin_time)
    return _replace(view, basin=region, margins=found, timings=timings)


def _replace(view: DesignView, **changes) -> DesignView:
    from dataclasses import replace

    return replace(view, **changes)


def clear_cache() -> None:
    """Forget every cached evaluation (e.g. before timing cold updates)."""
    _responses.cache_clear()
    _extras.cache_clear()


# ---------------------------------------------------------------------------------------
# the figure


def _fmt(value: float, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    text = f"{value:.{digits}g}"
    return "0" if text in ("-0", "0") else text


def _pole_text(p: complex) -> str:
    if abs(p.imag) < 1e-9:
        return _fmt(p.real)
    return f"{_fmt(p.real)}{'+' if p.imag > 0 else '-'}{_fmt(abs(p.imag))}j"


def _margin_lines(view: DesignView) -> list[str]:
    found = view.margins
    if found is None:
        return ["margins: (computing)" if view.design is not None else "margins: -"]
    if not getattr(found, "stable", True):
        return ["margins: none, the loop is unstable at hover"]
    lines = ["margins at the plant inputs (loop at a time):"]
    for m in found.inputs:
        lines.append(
            f"  {m.channel:>3}: gain [{_fmt(m.gain_low, 3)}, {_fmt(m.gain_high, 3)}], "
            f"phase {_fmt(m.phase, 3)} deg, delay {_fmt(m.delay, 3)} s"
        )
    disk = found.input_disk
    if disk is not None:
        lines.append(f"  both: disk margin alpha {_fmt(disk.alpha, 3)}")
    return lines


def _text(view: DesignView) -> str:
    from pvtol_design.outputs.report import polynomial_text

    p = view.params
    lines = [
        f"vehicle: m {_fmt(p.mass)} kg, g {_fmt(p.gravity)} m/s^2, I {_fmt(p.inertia)} kg m^2, l {_fmt(p.arm_length)} m",
        "poles: " + ", ".join(_pole_text(z) for z in view.poles),
    ]
    if view.design is None:
        return "\n".join(lines + ["", f"no design: {view.error}"])
    k = view.design.gains.as_tuple()
    lines += [
        f"gains (eq 23): k1 {_fmt(k[0])}, k2 {_fmt(k[1])}, k3 {_fmt(k[2])}, k4 {_fmt(k[3])}",
        "det A_CL: " + polynomial_text(view.design.achieved_char_poly),
    ]
    run = view.nonlinear
    if run is not None:
        lines.append(f"nonlinear run: {run.status}" + ("" if run.status == "ok" else f" at t = {_fmt(run.t_end)} s"))
    if view.basin is not None:
        share = view.basin.counts["converged"] / max(1, view.basin.n_runs)
        lines.append(f"basin: {100 * share:.0f} % of the grid converges")
    lines += _margin_lines(view)
    lines += [f"note: {note}" for note in view.notes]
    return "\n".join(lines)


def _html(view: DesignView) -> str:
    """The text panel (gains, polynomial, outcome, margins) as HTML for a widget."""
    import html as _h

    return f"<pre style='font-size: 11px; line-height: 1.25; margin: 0'>{_h.escape(_text(view))}</pre>"


class DesignFigure:
    """The figure of a design, updated in place: pole map, x, theta, y, basin map, text.

    Parameters
    ----------
    view : DesignView
        What to draw first.
    parts : {"all", "responses", "poles", "x", "theta", "y", "basin"}, optional
        ``"all"`` (default): every panel on a 2 x 3 grid (pole map, x, theta; basin, y, the
        text of gains and margins), the static figure. ``"responses"``: the pole map and the
        three responses. One panel name: that panel alone (the widgets show one image per
        panel, so that a change of one panel's axes redraws only that panel).
    figsize, dpi : optional
        Size [in] and resolution of the figure and of `png` (default by `parts`, 72 dpi).
    note : str, optional
        A line under the title (e.g. why the widgets are not shown).

    Notes
    -----
    The layout is computed once (constrained layout on the first draw) and then frozen,
    and an update only sets the data of the existing artists. `png` redraws the still parts
    (axes, ticks, labels) only when the axis limits change and otherwise draws the lines
    over a cached background: about 5 ms per panel, 20-40 ms for a panel whose axes
    changed, on a 2-core machine where an empty four-axes figure takes 70 ms to draw.
    """

    _SIZES = {"all": (12.0, 6.6), "responses": (9.6, 5.0), "basin": (4.6, 3.6), "poles": (4.6, 2.7),
              "x": (4.6, 2.7), "theta": (4.6, 2.7), "y": (4.6, 2.7)}

    def __init__(self, view: DesignView, *, parts: str = "all", figsize=None, dpi: float = 72,
                 note: str | None = None):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colors import BoundaryNorm, ListedColormap

        if parts not in self._SIZES:
            raise ValueError(f"parts must be one of {', '.join(self._SIZES)}, got {parts!r}")
        self.parts = parts
        self.fig = Figure(figsize=figsize or self._SIZES[parts], dpi=dpi, layout="constrained")
        FigureCanvasAgg(self.fig)
        self.ax_poles = self.ax_x = self.ax_theta = self.ax_y = self.ax_basin = self.ax_text = None
        if parts == "all":
            grid = self.fig.add_gridspec(2, 3, width_ratios=(1.0, 1.25, 1.25))
            self.ax_poles = self.fig.add_subplot(grid[0, 0])
            self.ax_x = self.fig.add_subplot(grid[0, 1])
            self.ax_theta = self.fig.add_subplot(grid[0, 2], sharex=self.ax_x)
            self.ax_basin = self.fig.add_subplot(grid[1, 0])
            self.ax_y = self.fig.add_subplot(grid[1, 1], sharex=self.ax_x)
            self.ax_text = self.fig.add_subplot(grid[1, 2])
            self.ax_text.set_axis_off()
        elif parts == "responses":
            grid = self.fig.add_gridspec(2, 2, width_ratios=(1.0, 1.0))
            self.ax_poles = self.fig.add_subplot(grid[0, 0])
            self.ax_x = self.fig.add_subplot(grid[0, 1])
            self.ax_y = self.fig.add_subplot(grid[1, 0])
            self.ax_theta = self.fig.add_subplot(grid[1, 1], sharex=self.ax_x)
            self.ax_y.sharex(self.ax_x)
        else:
            setattr(self, f"ax_{parts}", self.fig.add_subplot())
        self.response_axes = {name: ax for name, ax in (("x", self.ax_x), ("theta", self.ax_theta), ("y", self.ax_y))
                              if ax is not None}
        color = CONTROLLER_COLORS["Algorithm 1"]
        self.lines = {}
        for name, ax in self.response_axes.items():
            (nl,) = ax.plot([], [], color=color, lw=1.5, label="nonlinear (simulate)")
            (li,) = ax.plot([], [], color="k", ls="--", lw=1.0, label="linearized at hover")
            self.lines[name] = (nl, li)
            ax.set_ylabel(_PLAIN_LABELS[name])
            ax.set_xlabel("time [s]")
            ax.grid(True, alpha=0.3)
            ax.yaxis.set_major_locator(MaxNLocator(5))
        if self.ax_y is not None:
            self.ax_y.axhline(Y_D, color=REFERENCE_COLOR, ls=":", lw=1.0)
            self.ax_y.set_title(f"y, set-point y_d = {Y_D:g} m dotted", fontsize="x-small")
        if self.ax_theta is not None:
            self.ax_theta.set_title("\u03b8", fontsize="x-small")
        if self.ax_x is not None:
            # one legend (each legend costs ~10 ms per redraw)
            self.ax_x.legend(list(self.lines["x"]), ["nonlinear (simulate)", "linearized at hover"],
                             fontsize="x-small", loc="upper right")
            self.ax_x.set_title("paper scenario (sec 2.1.1), Algorithm 1: x", fontsize="x-small")
        if self.ax_poles is not None:
            self.ax_poles.axvline(0.0, color="0.6", lw=0.8)
            self.ax_poles.axhline(0.0, color="0.6", lw=0.8)
            self.placed = self.ax_poles.scatter([], [], marker="x", s=60, color=color, label="placed (theta-x loop)")
            self.loop = self.ax_poles.scatter([], [], marker="o", s=40, facecolors="none", edgecolors="k",
                                              label="whole linearized loop")
            self.ax_poles.set_xlabel("Re s [1/s]")
            self.ax_poles.set_ylabel("Im s [rad/s]")
            self.ax_poles.set_title("closed-loop poles: x placed (theta-x loop), o whole linearized loop",
                                    fontsize="x-small")
            self.ax_poles.grid(True, alpha=0.3)
        self.mesh = None
        if self.ax_basin is not None:
            names = list(OUTCOME_COLORS)
            cmap = ListedColormap(list(OUTCOME_COLORS.values()))
            self._basin_norm = (cmap, BoundaryNorm(np.arange(len(names) + 1) - 0.5, cmap.N))
            self.ax_basin.set_xlabel("$x(0)$ [m]")
            self.ax_basin.set_ylabel(r"$\theta(0)$ [rad]")
            self.ax_basin.set_title("basin of attraction (30 s)", fontsize="small")
        self.text = None
        if self.ax_text is not None:
            self.text = self.ax_text.text(0.0, 1.0, "", va="top", ha="left", family="monospace", fontsize=7.5,
                                          transform=self.ax_text.transAxes)
        if parts in ("all", "responses") or note:
            self.fig.suptitle(("Algorithm 1 gain design (eqs 21-25)" if parts in ("all", "responses") else "")
                              + (f"\n{note}" if note else ""), fontsize="medium")
        self._frozen = False
        self._scaled = False
        self._basin_shown = False
        self._static_version = 0
        self._background = None
        self._background_key = None
        # what changes at every update: drawn over a cached background (blitting)
        self._moving = [line for pair in self.lines.values() for line in pair]
        if self.ax_poles is not None:
            self._moving += [self.placed, self.loop]
        if self.text is not None:
            self._moving.append(self.text)
        for artist in self._moving:
            artist.set_animated(True)
        self.update(view)

    def update(self, view: DesignView) -> None:
        """Draw `view` over the previous one (the panels this figure has)."""
        t = view.t
        for name, ax in self.response_axes.items():
            nl, li = self.lines[name]
            run = view.nonlinear
            if run is not None:
                nl.set_data(run.t, run.signal(name))
            else:
                nl.set_data([], [])
            li.set_data(t, view.linear[STATES.index(name)])
            self._scale(ax)
            ax.set_xlim(float(t[0]), float(t[-1]))
        if self.ax_poles is not None:
            placed = np.asarray(view.poles, dtype=complex)
            whole = np.asarray(view.loop_poles, dtype=complex)
            self.placed.set_offsets(np.column_stack([placed.real, placed.imag]) if placed.size else np.zeros((0, 2)))
            self.loop.set_offsets(np.column_stack([whole.real, whole.imag]) if whole.size else np.zeros((0, 2)))
            every = np.concatenate([placed, whole]) if whole.size else placed
            previous = (0.0, -self.ax_poles.get_xlim()[0]) if self._scaled else None
            reach = _stable_limits(previous, 0.0, max(1.0, float(np.max(np.abs(every.real)))) * 1.1
                                   if every.size else 2.0)[1]
            previous = (0.0, self.ax_poles.get_ylim()[1]) if self._scaled else None
            height = _stable_limits(previous, 0.0, max(1.0, float(np.max(np.abs(every.imag)))) * 1.2
                                    if every.size else 1.0)[1]
            self.ax_poles.set_xlim(-reach, 0.15 * reach)
            self.ax_poles.set_ylim(-height, height)
        if self.ax_basin is not None and view.basin is not self._basin_shown:
            self._draw_basin(view.basin)
            self._basin_shown = view.basin
            self._static_version += 1  # the background must be drawn again
        if self.text is not None:
            self.text.set_text(_text(view))
        self._scaled = True

    def _scale(self, ax) -> None:
        values = [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines() if len(ln.get_ydata()) > 1]
        values = [v[np.isfinite(v)] for v in values]
        values = [v for v in values if v.size]
        if not values:
            return
        lo = min(float(v.min()) for v in values)
        hi = max(float(v.max()) for v in values)
        if ax is self.ax_y:
            lo, hi = min(lo, Y_D), max(hi, Y_D)
        ax.set_ylim(*_stable_limits(ax.get_ylim() if self._scaled else None, lo, hi))

    def _draw_basin(self, region) -> None:
        from matplotlib.patches import Patch

        legend = self.ax_basin.get_legend()
        if legend is not None:
            legend.remove()
        if region is None:
            if self.mesh is not None:
                self.mesh.set_alpha(0.25)  # stale until the slow stage has run
            return
        cmap, norm = self._basin_norm
        values = region.outcome.T
        if self.mesh is None or self.mesh.get_array().size != values.size:
            if self.mesh is not None:
                self.mesh.remove()
            self.mesh = self.ax_basin.pcolormesh(region.values[0], region.values[1], values, cmap=cmap, norm=norm,
                                                 shading="nearest")
        else:
            self.mesh.set_array(values.ravel())
        self.mesh.set_alpha(1.0)
        handles = [Patch(color=OUTCOME_COLORS[n], label=f"{n} ({c})") for n, c in region.counts.items() if c]
        self.ax_basin.legend(handles=handles, fontsize="x-small", loc="lower left", framealpha=0.85)

    def _limits_key(self) -> tuple:
        axes = [ax for ax in (self.ax_poles, self.ax_x, self.ax_theta, self.ax_y, self.ax_basin) if ax is not None]
        return tuple(v for ax in axes for v in (*ax.get_xlim(), *ax.get_ylim())) + (self._static_version,)

    def png(self) -> bytes:
        """The figure as PNG bytes (fast PNG compression).

        The still parts (axes, ticks, labels, legends, basin map) are drawn only when the
        axis limits or the basin change (the limits snap to round numbers, `_nice_limits`,
        so that small changes keep them); otherwise the cached background is restored and
        only the lines, poles and text are drawn over it. The layout is frozen after the
        first draw.
        """
        from PIL import Image

        canvas = self.fig.canvas
        key = self._limits_key()
        if self._background is None or key != self._background_key:
            canvas.draw()  # the moving artists are "animated": not drawn here
            if not self._frozen:
                self.fig.set_layout_engine("none")
                self._frozen = True
            self._background = canvas.copy_from_bbox(self.fig.bbox)
            self._background_key = key
        else:
            canvas.restore_region(self._background)
        for artist in self._moving:
            artist.axes.draw_artist(artist)
        width, height = canvas.get_width_height()
        image = Image.frombuffer("RGBA", (width, height), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
        buffer = io.BytesIO()
        image.convert("RGB").save(buffer, format="png", compress_level=1)
        return buffer.getvalue()


def _nice_limits(lo: float, hi: float) -> tuple[float, float]:
    """Axis limits around [lo, hi] on multiples of a round step (1, 2, 2.5 or 5 times a power of 10).

    About five steps span the data (with a small margin), so that a slightly different
    response usually keeps the same limits and ticks.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -1.0, 1.0
    if hi < lo:
        lo, hi = hi, lo
    span = hi - lo
    if span <= 1e-12 * max(1.0, abs(hi)):
        span = max(1.0, abs(hi)) * 0.1
        lo, hi = lo - span / 2, hi + span / 2
    raw = span * 1.06 / 5
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * power >= raw)
    low = math.floor((lo - 0.03 * span) / step) * step
    high = math.ceil((hi + 0.03 * span) / step) * step
    return low, high


def _stable_limits(current: tuple[float, float] | None, lo: float, hi: float) -> tuple[float, float]:
    """`current` axis limits if [lo, hi] still fits them and fills at least 20 % of them, else new ones.

    The hysteresis keeps the axes (and so the cached background of `DesignFigure.png`)
    through the small changes of a slider move; new limits (`_nice_limits`) leave 25 % of
    the data's span free on each side, so that the next moves fit too.
    """
    if current is not None and all(math.isfinite(v) for v in (*current, lo, hi)):
        c_lo, c_hi = min(current), max(current)
        span = c_hi - c_lo
        if span > 0 and c_lo <= lo and hi <= c_hi and (hi - lo) >= 0.2 * span:
            return float(current[0]), float(current[1])
    if current is None:
        return _nice_limits(lo, hi)
    room = 0.25 * (hi - lo)
    return _nice_limits(lo - room if lo < 0 or lo - room >= 0 else 0.0, hi + room)


def design_figure(view: DesignView | None = None, *, note: str | None = None, **options) -> Figure:
    """The figure of one design, without widgets (`DesignFigure` of `evaluate_design`).

    Parameters
    ----------
    view : DesignView, optional
        Default: ``evaluate_design(**options)`` (the paper's poles).
    note : str, optional
        A line under the title.
    """
    if view is None:
        view = evaluate_design(**options)
    return DesignFigure(view, note=note).fig


# ---------------------------------------------------------------------------------------
# widgets


def widgets_available() -> tuple[bool, str]:
    """Whether `interactive_design` can show widgets here, and why not.

    True when ``PVTOL_WIDGETS`` is not ``0``, ipywidgets can be imported and the code runs
    in an IPython kernel (a notebook); the reason is for the static figure's note.
    """
    if os.environ.get(WIDGETS_ENV) == "0":
        return False, f"widgets turned off ({WIDGETS_ENV}=0)"
    try:
        import ipywidgets  # noqa: F401
    except ImportError:
        return False, "ipywidgets is not installed (pip install 'pvtol_design[notebook]')"
    try:
        from IPython import get_ipython
    except ImportError:
        return False, "not running in IPython"
    shell = get_ipython()
    if shell is None or not hasattr(shell, "kernel"):
        return False, "not running in a Jupyter kernel"
    return True, ""


class InteractiveDesign:
    """Sliders for the poles and the vehicle, and the live figure of the design.

    Parameters
    ----------
    poles : sequence of 4 complex, optional
        Initial poles (default the paper's four at -1); shown as two (wn, zeta) pairs when
        they form two pairs, else as four real poles when they are real.
    params : PVTOLParams, optional
        Initial vehicle.
    fast, basin_grid, margins, accelerator
        As `evaluate_design`.
    dpi : float, optional
        Resolution of the figure.

    Attributes
    ----------
    widgets : dict of str to ipywidgets.Widget
        ``mode`` (ToggleButtons "pairs" / "real"), ``wn1, zeta1, wn2, zeta2``, ``p1 .. p4``,
        ``mass, gravity, inertia, arm_length``.
    view : DesignView
        The latest evaluation (after both stages of the last change).
    figures : dict of str to DesignFigure
        One figure per panel (`PANELS`: pole map, x, theta, y, basin).
    images : dict of str to ipywidgets.Image
        Their PNGs, replaced at every update (the basin's after the slow stage).
    text : ipywidgets.HTML
        Gains, characteristic polynomial, outcome and margins.
    status : ipywidgets.HTML
        A line with the update times.
    box : ipywidgets.VBox
        Everything, for display.
    history : list of dict
        Timings of every update: ``compute`` (the fast stage), ``draw`` (its figure),
        ``responses`` (their sum: what the slider feels), ``extras``, ``total``.
    """

    def __init__(
        self,
        *,
        poles: Sequence[complex] = PAPER_POLES,
        params: PVTOLParams = PVTOLParams(),
        fast: bool | None = None,
        basin_grid: tuple[int, int] | None = None,
        margins: bool = True,
        accelerator: str | None = None,
        dpi: float = 72,
    ):
        import ipywidgets as w

        if fast is None:
            fast = os.environ.get("PVTOL_FAST") == "1"
        self.options = {"fast": bool(fast), "basin_grid": basin_grid, "margins": margins, "accelerator": accelerator}
        self.history: list[dict] = []
        poles = tuple(complex(p) for p in poles)
        pairs = _pairs_of(poles)
        reals = all(abs(p.imag) < 1e-12 for p in poles)
        if pairs is None and not reals:
            raise ValueError("the initial poles must form two pairs (complex conjugate or real) or be real")
        mode = "pairs" if pairs is not None else "real"
        pairs = pairs or (1.0, 1.0, 1.0, 1.0)
        real = [p.real for p in poles] if reals else [-1.0] * 4
        slider = functools.partial(w.FloatSlider, continuous_update=False, readout_format=".3g",
                                   layout=w.Layout(width="330px"), style={"description_width": "130px"})
        self.widgets: dict[str, Any] = {
            "mode": w.ToggleButtons(options=[("pole pairs (wn, zeta)", "pairs"), ("real poles", "real")],
                                    value=mode, description="poles as"),
        }
        for i, (wn, zeta) in enumerate(((pairs[0], pairs[1]), (pairs[2], pairs[3])), start=1):
            self.widgets[f"wn{i}"] = slider(value=_clip(wn, WN_RANGE), min=WN_RANGE[0], max=WN_RANGE[1], step=0.05,
                                            description=f"wn{i} [rad/s]")
            self.widgets[f"zeta{i}"] = slider(value=_clip(zeta, ZETA_RANGE), min=ZETA_RANGE[0], max=ZETA_RANGE[1],
                                              step=0.05, description=f"zeta{i}")
        for i, value in enumerate(real, start=1):
            self.widgets[f"p{i}"] = slider(value=_clip(value, REAL_RANGE), min=REAL_RANGE[0], max=REAL_RANGE[1],
                                           step=0.05, description=f"p{i} [1/s]")
        for name, (lo, hi) in PARAM_RANGES.items():
            self.widgets[name] = slider(value=_clip(getattr(params, name), (lo, hi)), min=lo, max=hi, step=0.05,
                                        description=f"{name} [{PARAM_UNITS[name]}]")
        self._pairs_box = w.VBox([self.widgets[n] for n in ("wn1", "zeta1", "wn2", "zeta2")])
        self._real_box = w.VBox([self.widgets[n] for n in ("p1", "p2", "p3", "p4")])
        self._show_mode()
        self._busy = False
        self.view = evaluate_design(self.poles, self.params, **self.options)
        self.figures = {name: DesignFigure(self.view, parts=name, dpi=dpi) for name in PANELS}
        self.images = {name: w.Image(value=figure.png(), format="png") for name, figure in self.figures.items()}
        self.text = w.HTML(value=_html(self.view))
        self.status = w.HTML(value="")
        controls = w.VBox([
            w.HTML("<b>closed-loop poles of the theta-x loop</b>"), self.widgets["mode"], self._pairs_box,
            self._real_box, w.HTML("<b>vehicle (also the controller's model)</b>"),
            *(self.widgets[n] for n in PARAM_RANGES),
        ])
        im = self.images
        self.box = w.VBox([
            w.HBox([controls, w.VBox([self.text, im["basin"]])]),
            w.HBox([im["poles"], im["x"]]), w.HBox([im["y"], im["theta"]]), self.status,
        ])
        for widget in self.widgets.values():
            widget.observe(self._on_change, names="value")

    # -- state of the controls

    @property
    def poles(self) -> tuple[complex, ...]:
        """The poles the sliders select (in the current mode)."""
        v = {n: float(self.widgets[n].value) for n in self.widgets if n != "mode"}
        if self.widgets["mode"].value == "pairs":
            return pair_poles(v["wn1"], v["zeta1"], v["wn2"], v["zeta2"])
        return tuple(complex(v[f"p{i}"]) for i in range(1, 5))

    @property
    def params(self) -> PVTOLParams:
        """The vehicle the sliders select."""
        return PVTOLParams(**{n: float(self.widgets[n].value) for n in PARAM_RANGES})

    def set(self, **values) -> DesignView:
        """Set several widgets (by name) and update once; returns the new view."""
        unknown = [n for n in values if n not in self.widgets]
        if unknown:
            raise ValueError(f"no widget {unknown[0]!r}; widgets: {', '.join(self.widgets)}")
        self._busy = True
        try:
            for name, value in values.items():
                self.widgets[name].value = value
        finally:
            self._busy = False
        self.update()
        return self.view

    def _show_mode(self) -> None:
        pairs = self.widgets["mode"].value == "pairs"
        self._pairs_box.layout.display = None if pairs else "none"
        self._real_box.layout.display = "none" if pairs else None

    def _sync_mode(self) -> None:
        """Carry the current poles over to the other mode's sliders where they fit."""
        self._busy = True
        try:
            if self.widgets["mode"].value == "real":
                v = {n: float(self.widgets[n].value) for n in ("wn1", "zeta1", "wn2", "zeta2")}
                poles = pair_poles(v["wn1"], v["zeta1"], v["wn2"], v["zeta2"])
                if all(abs(p.imag) < 1e-12 for p in poles):
                    for i, p in enumerate(sorted(p.real for p in poles), start=1):
                        self.widgets[f"p{i}"].value = _clip(p, REAL_RANGE)
            else:
                pairs = _pairs_of([complex(self.widgets[f"p{i}"].value) for i in range(1, 5)])
                if pairs is not None:
                    for name, value in zip(("wn1", "zeta1", "wn2", "zeta2"), pairs, strict=False):
                        self.widgets[name].value = _clip(value, WN_RANGE if name.startswith("wn") else ZETA_RANGE)
        finally:
            self._busy = False

    def _on_change(self, change) -> None:
        if self._busy:
            return
        if change.get("owner") is self.widgets["mode"]:
            self._sync_mode()
            self._show_mode()
        self.update()

    # -- updates

    def update(self) -> DesignView:
        """Re-run the design for the current controls: responses first, then basin and margins.

        The fast stage (gains, pole map, linear and nonlinear responses, drawn) is what a
        slider move waits for; the basin map and the margins follow (their panels are
        greyed until then).
        """
        start = time.perf_counter()
        fast_view = evaluate_design(self.poles, self.params, extras=False, **self.options)
        computed = time.perf_counter()
        for name in RESPONSE_PANELS:
            self.figures[name].update(fast_view)
            self.images[name].value = self.figures[name].png()
        self.text.value = _html(fast_view)
        drawn = time.perf_counter()
        self.view = fast_view
        if fast_view.design is not None:
            self.view = evaluate_design(self.poles, self.params, extras=True, **self.options)
        self.figures["basin"].update(self.view)
        self.images["basin"].value = self.figures["basin"].png()
        self.text.value = _html(self.view)
        end = time.perf_counter()
        record = {"compute": computed - start, "draw": drawn - computed, "responses": drawn - start,
                  "extras": end - drawn, "total": end - start}
        self.history.append(record)
        self.status.value = (
            f"<small>responses in {1000 * record['responses']:.0f} ms (compute {1000 * record['compute']:.0f}, "
            f"draw {1000 * record['draw']:.0f}); basin and margins {1000 * record['extras']:.0f} ms more</small>"
        )
        return self.view

    # -- display

    def _repr_mimebundle_(self, **kwargs):
        bundle = self.box._repr_mimebundle_(**kwargs) or {}
        bundle = dict(bundle)
        static = DesignFigure(self.view, parts="all", note="static copy of the interactive view")
        bundle["image/png"] = base64.b64encode(static.png()).decode("ascii")
        bundle["text/plain"] = (
            "Interactive Algorithm 1 design (ipywidgets; a front end with a widget manager, such as "
            "JupyterLab, shows the sliders). Current poles: " + ", ".join(_pole_text(p) for p in self.view.poles)
        )
        return bundle


def _clip(value: float, bounds: tuple[float, float]) -> float:
    return float(min(max(value, bounds[0]), bounds[1]))


def interactive_design(*, widgets: bool | None = None, **options) -> InteractiveDesign | Figure:
    """The live design with sliders, or a static figure with a note when widgets are unavailable.

    Parameters
    ----------
    widgets : bool, optional
        Force (True) or refuse (False) the widgets; default: `widgets_available`.
    **options
        Of `InteractiveDesign` (``poles``, ``params``, ``fast``, ``basin_grid``,
        ``margins``, ``accelerator``).

    Returns
    -------
    InteractiveDesign or matplotlib.figure.Figure
        The widgets (display the object in a notebook), or the figure of the initial design
        whose title says why there are no sliders.

    Examples
    --------
    >>> from pvtol_design import interactive_design
    >>> fig = interactive_design(widgets=False, accelerator="numpy")   # a static figure without widgets
    >>> type(fig).__name__
    'Figure'
    """
    available, why = widgets_available()
    use = available if widgets is None else bool(widgets)
    if use:
        return InteractiveDesign(**options)
    poles = options.pop("poles", PAPER_POLES)
    params = options.pop("params", PVTOLParams())
    options.pop("dpi", None)
    view = evaluate_design(poles, params, **options)
    reason = why if widgets is None else "widgets not requested"
    return design_figure(view, note=f"static figure: no sliders ({reason}); see notebooks/06_interactive_design.ipynb")
