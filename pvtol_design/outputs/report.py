"""A one-file design report: one self-contained HTML page per design and scenario.

`write_report` designs (or builds) the controller, simulates the scenario and writes one
HTML file with, in order:

1. the design: for Algorithm 1 the poles, the gains k1..k4 (eq 23), the feedback law, the
   desired and achieved characteristic polynomials (eq 25) and the closed-loop poles; for
   the other controllers their tuning; for every controller the poles of the loop
   linearized about hover;
2. the simulated response (`plotting.plot_response`) with its outcome and metrics
   (`analysis.metrics.response_metrics`: y as a step, x and theta regulated to 0);
3. the control effort, and the actuator's limits and saturation when there is one;
4. the region of attraction on a grid of x(0), theta(0) (`analysis.sweeps.basin`,
   `plotting.plot_basin`), with the actuator in the loop;
5. the stability margins about hover (`analysis.margins.hover_margins`: gain, phase and
   delay margins, sensitivity peak and disk margin at each plant input and measured state,
   and its Bode/Nyquist figure), or why there are none (a loop unstable at hover);
6. an animation of the run (`animation.animate_response`, a GIF);
7. how it was made: the command (or Python call), the package versions, the platform and
   the time.

For the MPCs (``algorithm="mpc"`` or ``"nmpc"``, sampled at their Ts) the design section
states the limits, horizon and weights, the unconstrained gain (the discrete LQR at Ts) and
the z-plane poles of that loop; the actuator table says how close the commands came to the
limits; the basin map and the margins are left out, and a section says why.

Self-contained: every image is embedded as a base64 ``data:`` URI (PNG figures, the GIF),
the style sheet is inline, there is no script and no reference to any other file or
network resource (even the favicon is an empty ``data:`` URI), so the page opens offline
as it is. The file is written atomically (`outputs.files.atomic_write_text`). A report of
Algorithm 1 on its paper scenario with every section is about 1-1.5 MB.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pvtol_design.model.params import STATES, PVTOLParams

__all__ = ["ReportResult", "REPORT_PACKAGES", "package_versions", "polynomial_text", "write_report"]

#: Distributions whose versions the report lists (those not installed are listed as such).
REPORT_PACKAGES: tuple[str, ...] = (
    "pvtol_design", "control", "numpy", "scipy", "sympy", "matplotlib", "numba", "pillow", "platformdirs",
)
#: Default grid of the basin map (x(0), theta(0)).
BASIN_GRID: tuple[int, int] = (41, 41)
#: Default frame cap of the report's animation (keeps the page small).
ANIMATION_FRAMES = 120
#: Resolution of the embedded figures [dpi].
FIGURE_DPI = 80

_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 1180px; padding: 1em 2em 3em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; border-bottom: 2px solid #1f77b4; padding-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f2f4f7; }
td.num { text-align: right; font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; }
code, pre { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.9em; }
pre { background: #f6f8fa; padding: 0.6em 0.8em; overflow-x: auto; white-space: pre-wrap; }
img { max-width: 100%; height: auto; border: 1px solid #eee; }
.note { color: #555; font-size: 0.92em; }
.bad { color: #b00020; font-weight: bold; }
.good { color: #1b7a1b; font-weight: bold; }
nav a { margin-right: 1em; }
"""


@dataclass(frozen=True)
class ReportResult:
    """What `write_report` wrote.

    Attributes
    ----------
    path : pathlib.Path
    size_bytes : int
    sections : tuple of str
        The section ids, in order (``design``, ``response``, ``effort``, ``basin``,
        ``margins``, ``animation``, ``provenance``; absent ones left out).
    images : int
        Number of embedded images.
    elapsed : float
        Seconds it took.
    status : str
        The simulated run's status.
    """

    path: Path
    size_bytes: int
    sections: tuple[str, ...]
    images: int
    elapsed: float
    status: str


# ---------------------------------------------------------------------------------------
# small formatting helpers


def _num(value: Any, digits: int = 6) -> str:
    if value is None:
        return "-"
    value = float(value)
    if math.isnan(value):
        return "-"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    text = f"{value:.{digits}g}"
    return "0" if text in ("-0", "0") else text


def _complex(z: complex, digits: int = 6) -> str:
    z = complex(z)
    if abs(z.imag) <= 1e-12 * max(1.0, abs(z)):
        return _num(z.real, digits)
    return f"{_num(z.real, digits)} {'+' if z.imag > 0 else '-'} {_num(abs(z.imag), digits)}j"


def polynomial_text(coeffs: Sequence[float], var: str = "s") -> str:
    """Coefficients, highest power first, as ``s^4 + 4 s^3 + 6 s^2 + 4 s + 1``.

    Coefficients below 1e-12 of the largest are round-off and left out.
    """
    coeffs = [float(c) for c in coeffs]
    degree = len(coeffs) - 1
    tiny = 1e-12 * max((abs(c) for c in coeffs), default=0.0)
    terms = []
    for power, coeff in zip(range(degree, -1, -1), coeffs, strict=False):
        if abs(coeff) <= tiny:
            continue
        magnitude = _num(abs(coeff))
        monomial = {0: "", 1: var}.get(power, f"{var}^{power}")
        body = monomial if monomial and magnitude == "1" else f"{magnitude} {monomial}".strip()
        terms.append(("-" if coeff < 0 else "+", body))
    if not terms:
        return "0"
    text = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, body in terms[1:]:
        text += f" {sign} {body}"
    return text


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], numeric_from: int = 1) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = []
    for row in rows:
        cells = []
        for i, cell in enumerate(row):
            cls = ' class="num"' if i >= numeric_from else ""
            cells.append(f"<td{cls}>{_e(cell)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _png(fig, dpi: float = FIGURE_DPI) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def _img(data: bytes, mime: str, alt: str) -> str:
    encoded = base64.b64encode(data).decode("ascii")
    return f'<img alt="{_e(alt)}" src="data:{mime};base64,{encoded}">'


def package_versions(names: Sequence[str] = REPORT_PACKAGES) -> dict[str, str]:
    """Installed version of each distribution (``"not installed"`` when missing), and Python's."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _python_call(path, options: dict) -> str:
    shown = ", ".join(f"{key}={value!r}" for key, value in options.items())
    return f"pvtol_design.outputs.report.write_report({str(path)!r}, {shown})"


# ---------------------------------------------------------------------------------------
# sections


def _controller(algorithm, poles, params, controller_options, allow_unstable=False, actuator=None):
    """(controller block, Design or None) for the report's options."""
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.simulation.scenarios import parse_algorithm

    algorithm = parse_algorithm(algorithm)
    options = dict(controller_options or {})
    if algorithm in _MPC_KINDS:
        from pvtol_design.analysis.compare import mpc_controller

        if poles is not None:
            raise ValueError(f"poles apply to Algorithm 1 only, not the {algorithm.upper()}")
        return algorithm, mpc_controller(algorithm, params=params, options=options, actuator=actuator), None
    if algorithm == 1:
        from pvtol_design.controllers.design import design

        if "gains" in options or "poles" in options:
            raise ValueError("give Algorithm 1's poles as poles=..., not in controller_options")
        result = design((-1.0, -1.0, -1.0, -1.0) if poles is None else poles, params, allow_unstable=allow_unstable)
        return algorithm, make_controller(1, gains=result.gains, params=params, **options), result
    if poles is not None:
        raise ValueError(f"poles apply to Algorithm 1 only, not {algorithm}")
    return algorithm, make_controller(algorithm, params=params, **options), None


#: The model predictive controllers (`controllers.mpc`, `controllers.nmpc`).
_MPC_KINDS: tuple[str, ...] = ("mpc", "nmpc")
_LABELS = {"lqr": "LQR on the hover linearization", "mpc": "linear MPC (a QP every sample)",
           "nmpc": "nonlinear MPC (an NLP every sample)"}


def _label(algorithm) -> str:
    return _LABELS.get(algorithm, f"Algorithm {algorithm}")


#: The MPCs' prediction models.
_PREDICTION = {"mpc": "the sympy hover linearization, zero-order hold at Ts",
               "mpc-ltv": "the sympy model relinearized about the predicted trajectory every sample, ZOH at Ts",
               "nmpc": "the sympy nonlinear model, multiple shooting"}


def _mpc_design_section(controller, params) -> str:
    """The MPC's settings, its unconstrained gain (the discrete LQR at Ts) and that loop's poles."""
    from pvtol_design.analysis.compare import mpc_settings, mpc_settings_text
    from pvtol_design.controllers.names import mpc_info

    settings, design = mpc_settings(controller), mpc_info(controller).design
    poles = np.linalg.eigvals(design.a - design.b @ design.k)
    weights = [(name, "; ".join(" ".join(_num(v, 4) for v in row) for row in m))
               for name, m in (("state weight Q", settings["q"]), ("input weight R", settings["r"]))]
    rows = [("controller", _label(settings["kind"])), ("sample time Ts [s]", _num(settings["sample_time"])),
            ("horizon N [samples]", f"{settings['horizon']} ({_num(settings['horizon'] * settings['sample_time'])} s)"),
            *weights,
            ("terminal cost", "x_N' P x_N, P of the discrete Riccati equation at Ts"),
            ("prediction model", _PREDICTION[settings["kind"] + ("-ltv" if settings["relinearize"] else "")])]
    k = np.asarray(settings["lqr_gain"], dtype=float)
    k = np.where(np.abs(k) <= 1e-12 * np.abs(k).max(), 0.0, k)  # round-off of the decoupled channels
    gain = _table(
        ("input", *STATES), [(name, *(_num(v, 5) for v in row)) for name, row in zip(("f - m g", "tau"), k, strict=False)]
    )
    z = ", ".join(_complex(p, 4) for p in sorted(poles, key=lambda p: (abs(p), p.imag)))
    return (f"<p>{_e(_label(settings['kind']))}; model mass {_num(params.mass)} kg, gravity {_num(params.gravity)} "
            f"m/s<sup>2</sup>, inertia {_num(params.inertia)} kg m<sup>2</sup>, arm length {_num(params.arm_length)} m "
            f"(m g = {_num(params.weight)} N).</p>" + _table(("quantity", "value"), rows)
            + f"<p><b>Limits, horizon, weights:</b> {_e(mpc_settings_text(settings))}.</p>"
            + "<p>Without an active limit the MPC is the discrete LQR u = -K x on the deviation from hover "
            "(u = (f - m g, tau)), gain K:</p>" + gain
            + f"<p>Poles of that unconstrained loop about hover, eig(A<sub>d</sub> - B<sub>d</sub> K) in z at Ts: "
            f"{_e(z)}.</p>")


def _design_section(algorithm, controller, result, params, loop_poles) -> str:
    from pvtol_design.controllers.algorithms import controller_info

    parts = [f"<p>{_e(_label(algorithm))}; plant and controller model: mass {_num(params.mass)} kg, gravity "
             f"{_num(params.gravity)} m/s<sup>2</sup>, inertia {_num(params.inertia)} kg m<sup>2</sup>, arm length "
             f"{_num(params.arm_length)} m (m g = {_num(params.weight)} N).</p>"]
    if result is not None:
        k = result.gains.as_dict()
        law = " ".join(
            f"{'+' if (i and v >= 0) else ('-' if v < 0 else '')} {_num(abs(v))} {s}".strip()
            for i, (v, s) in enumerate(zip(k.values(), ("theta", "thetadot", "x", "xdot"), strict=False))
        )
        parts.append(_table(("quantity", "value"), [
            ("requested poles (theta-x loop, eqs 21-25)", ", ".join(_complex(p) for p in result.poles)),
            *((f"gain {name} (eq 23)", _num(value)) for name, value in k.items()),
            ("feedback law (eq 23)", f"u1 = {law}"),
            ("desired polynomial prod(s - p)", polynomial_text(result.desired_char_poly)),
            ("achieved polynomial det(sI - (A + B k))", polynomial_text(result.achieved_char_poly)),
            ("achieved poles eig(A + B k)", ", ".join(_complex(p) for p in result.closed_loop_poles)),
            ("placement method", result.method),
        ]))
        if result.has_repeated_poles:
            parts.append('<p class="note">Repeated poles: their eigenvalues are ill-conditioned and scatter; '
                         "compare the polynomials.</p>")
    else:
        info = controller_info(controller)
        names = info.param_names if info is not None else ()
        shown = [(name, _num(controller.params.get(f"ctrl_{name}"))) for name in names
                 if name not in ("mass", "gravity", "inertia", "arm_length")]
        parts.append(_table(("parameter", "value"), shown))
    if loop_poles is not None:
        parts.append("<p>Poles of the whole loop linearized about hover (plant and controller, "
                     f"<code>analysis.margins.hover_loop</code>): {_e(', '.join(_complex(p, 4) for p in loop_poles))}.</p>")
    return "".join(parts)


def _metrics_section(response) -> str:
    from pvtol_design.analysis.metrics import response_metrics

    try:
        found = response_metrics(response)
    except ValueError as exc:
        return f'<p class="note">No metrics: {_e(exc)}</p>'
    y, x, theta = found["y"], found["x"], found["theta"]
    rows = [
        ("y (step 0 -> y_d)", "rise time (10-90 %) [s]", _num(y.rise_time)),
        ("", "settling time (2 %) [s]", _num(y.settling_time)),
        ("", "overshoot [%]", _num(y.overshoot)),
        ("", "steady-state error [m]", _num(y.steady_state_error)),
    ]
    for name, m, unit in (("x", x, "m"), ("theta", theta, "rad")):
        rows += [
            (f"{name} (regulated to 0)", f"peak |{name}| [{unit}]", f"{_num(m.peak_deviation)} at {_num(m.peak_time)} s"),
            ("", "decay time (10 % of peak) [s]", _num(m.decay_time)),
            ("", "settling time (2 % of peak) [s]", _num(m.settling_time)),
            ("", f"steady-state error [{unit}]", _num(m.steady_state_error)),
            ("", f"IAE [{unit} s]", _num(m.iae)),
        ]
    return _table(("signal", "metric", "value"), rows, numeric_from=2) + (
        '<p class="note">Definitions: <code>pydoc pvtol_design.analysis.metrics</code> (MATLAB stepinfo '
        "conventions for y; regulation metrics for x and theta).</p>")


def _effort_section(response) -> str:
    from pvtol_design.analysis.compare import control_effort

    effort = control_effort(response)
    rows = [
        ("peak thrust F [N]", _num(effort["peak_thrust"])),
        ("peak gimbal |gamma| [deg]", _num(effort["peak_gamma_deg"])),
        ("thrust integral int F dt [N s]", _num(effort["thrust_integral"])),
        ("gimbal integral int |gamma| dt [rad s]", _num(effort["gimbal_integral"])),
    ]
    spec = getattr(response, "actuator", None)
    parts = []
    if spec is not None:
        extra = response.extra_outputs
        share = {name: float(np.mean(extra[name])) if name in extra and len(extra[name]) else math.nan
                 for name in ("F_saturated", "gamma_saturated", "rate_saturated")}
        parts.append("<h3>Actuator</h3>" + _table(("limit", "value"), [
            ("thrust limit F_max [N]", _num(spec.thrust_max)),
            ("gimbal limit |gamma| [deg]", _num(None if spec.gimbal_max is None else math.degrees(spec.gimbal_max))),
            ("gimbal rate limit [deg/s]", _num(None if spec.gimbal_rate is None else math.degrees(spec.gimbal_rate))),
            ("servo lag [s]", _num(spec.servo_tau)),
            ("share of samples at the thrust limit", _num(share["F_saturated"], 3)),
            ("share of samples at the gimbal limit", _num(share["gamma_saturated"], 3)),
            ("share of samples at the gimbal rate limit", _num(share["rate_saturated"], 3)),
            *_saturation_rows(response, spec),
        ]))
    else:
        parts.append('<p class="note">Ideal actuator (no thrust or gimbal limits): the actuator table applies '
                     "to runs with <code>--gimbal-limit</code>, <code>--thrust-max</code>, "
                     "<code>--gimbal-rate</code> or <code>--servo-tau</code>.</p>")
    return "<h3>Control effort</h3>" + _table(("quantity", "value"), rows) + "".join(parts)


def _saturation_rows(response, spec) -> list[tuple[str, str]]:
    """Seconds the actuator changed the command; for a controller with its own limits (an MPC)
    how close its commands came to them (above 1 the actuator clipped them)."""
    from pvtol_design.analysis.compare import saturation_time

    seconds = saturation_time(response)
    rows = [("time the actuator changed the command [s]", _num(seconds["any"]["seconds"] if seconds else None))]
    extra = response.extra_outputs
    if "F_cmd" in extra and spec.thrust_max is not None:
        rows.append(("largest commanded F / F_max", _num(float(np.max(extra["F_cmd"])) / spec.thrust_max, 12)))
    if "gamma_cmd" in extra and spec.gimbal_max is not None:
        thrusting = np.asarray(extra["F_cmd"]) > 1e-6
        peak = float(np.max(np.abs(np.asarray(extra["gamma_cmd"])[thrusting]))) if thrusting.any() else 0.0
        rows.append(("largest commanded |gamma| / gimbal limit (while thrusting)", _num(peak / spec.gimbal_max, 12)))
    return rows


def _margins_table(found) -> str:
    rows = []
    for group, items in (("input", found.inputs), ("state", found.outputs)):
        for m in items:
            rows.append((
                f"{group} {m.channel}", f"[{_num(m.gain_low, 4)}, {_num(m.gain_high, 4)}]",
                f"{_num(m.phase, 4)} at {_num(m.crossover_frequency, 4)} rad/s", _num(m.delay, 4),
                _num(m.sensitivity_peak, 4),
                f"{_num(m.disk.alpha, 4)} (gain [{_num(m.disk.gain_low, 3)}, {_num(m.disk.gain_high, 3)}], "
                f"+-{_num(m.disk.phase, 3)} deg)",
            ))
    table = _table(("loop broken at", "gain margin (range)", "phase margin [deg]", "delay margin [s]",
                    "sensitivity peak Ms", "disk margin alpha"), rows)
    disk = found.input_disk
    if disk is not None:
        table += (f"<p>Both inputs perturbed together (multi-loop disk margin): alpha = {_num(disk.alpha, 4)}, "
                  f"gain [{_num(disk.gain_low, 3)}, {_num(disk.gain_high, 3)}], +-{_num(disk.phase, 3)} deg.</p>")
    return table


def _loop_poles(controller, params, y_d):
    from pvtol_design.analysis.margins import hover_loop

    try:
        return hover_loop(controller, params=params, y_d=y_d).closed_loop_poles()
    except ValueError:  # a law that cannot be linearized at hover
        return None


def _basin_section(controller, grid, t_final, y_d, params, actuator, accelerator):
    from pvtol_design.analysis.sweeps import basin
    from pvtol_design.controllers.names import mpc_info
    from pvtol_design.outputs.plotting import plot_basin

    if mpc_info(controller) is not None:  # a QP or NLP every sample: the MPC sweep (analysis.mpc_sweeps)
        from pvtol_design.analysis.mpc_sweeps import MPCSpec, mpc_basin

        region = mpc_basin(MPCSpec.of_block(controller), grid=grid, t_final=t_final, y_d=y_d, params=params,
                           actuator=actuator, progress=False)
    else:
        region = basin(controller, grid=grid, t_final=t_final, y_d=y_d, params=params, actuator=actuator,
                       accelerator=accelerator, progress=False)
    fig = plot_basin(region)
    if actuator is not None:
        fig.axes[0].set_title(fig.axes[0].get_title().replace("ideal actuator", actuator.describe()),
                              fontsize="small")
    counts = ", ".join(f"{name} {count}" for name, count in region.counts.items())
    body = (f"<p>Every initial state of a {grid[0]} x {grid[1]} grid of x(0) and theta(0), the "
            f"others at hover at y = y_d, run for {_num(region.t_final)} s: {_e(counts)}.</p>"
            + _img(_png(fig), "image/png", "region of attraction over x(0), theta(0)")
            + f'<p class="note">{_e(region.criterion)}</p>')
    return ("basin", "Region of attraction", body)


def _margins_section(controller, params, y_d):
    """(section, images) of the stability margins about hover."""
    from pvtol_design.analysis.margins import hover_margins, mpc_hover_margins
    from pvtol_design.controllers.names import mpc_info

    info = mpc_info(controller)
    try:  # an MPC: its unconstrained loop about hover, the discrete LQR sampled at Ts
        found = (hover_margins(controller, params=params, y_d=y_d) if info is None
                 else mpc_hover_margins(info.design, y_d=y_d, kind=info.kind))
    except ValueError as exc:
        return ("margins", "Stability margins about hover", f'<p class="note">No margins: {_e(exc)}</p>'), 0
    if not found.stable:
        return ("margins", "Stability margins about hover", f'<p class="bad">No margins: {_e(found.note)}.</p>'), 0
    body = ("" if info is None else "<p>The MPC's unconstrained loop about hover (no limit active): its first "
            f"move is the discrete LQR's, -K z, held for Ts = {_num(info.design.sample_time)} s by a zero-order "
            "hold; the margins are those of that sampled loop, on the unit circle up to the Nyquist frequency, "
            "and say nothing about a manoeuvre that meets a limit.</p>")
    body += ("<p>The loop linearized about hover, broken at one channel at a time (the others "
            "closed); L = -K P at the plant inputs, -P K at the measured states, S = (I + L)<sup>-1</sup>. "
            "Definitions: <code>pydoc pvtol_design.analysis.margins</code>.</p>" + _margins_table(found))
    body += _img(_png(found.figure()), "image/png", "Bode and Nyquist plots of the loops at f and tau")
    return ("margins", "Stability margins about hover", body), 1


def _provenance_section(command: str, started: float) -> str:
    versions = package_versions()
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    return (f"<pre>{_e(command)}</pre>"
            + _table(("package", "version"), sorted(versions.items()), numeric_from=1)
            + f"<p class=\"note\">Platform {_e(platform.platform())}; Python {_e(sys.version.split()[0])} "
            f"({_e(sys.executable)}); generated {_e(now)} in {_num(time.perf_counter() - started, 3)} s.</p>")


def _page(title: str, sections) -> str:
    """The whole HTML page of the sections (id, heading, body)."""
    nav = "".join(f'<a href="#{sid}">{_e(name)}</a>' for sid, name, _ in sections)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        "<link rel=\"icon\" href=\"data:,\">\n"
        f"<title>{_e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{_e(title)}</h1>\n"
        "<p class=\"note\">Control design for the planar VTOL with a vectored thruster (Lozano, Eulopa-Hernandez and "
        "Salazar-Cruz, <i>Control of the PVTOL with Strong Input Coupling</i>, J. Intell. Robot. Syst. 2024), "
        "made by <code>pvtol_design</code>. Self-contained: no network needed to view it.</p>\n"
        f"<nav>{nav}</nav>\n"
        + "".join(f'<section id="{sid}">\n<h2>{_e(name)}</h2>\n{body}\n</section>\n' for sid, name, body in sections)
        + "</body>\n</html>\n"
    )


# ---------------------------------------------------------------------------------------
# the report


def _check_report_args(path, params, basin_grid):
    """(path, basin_grid) checked: an .html file in an existing folder, a PVTOLParams, a grid of two ints >= 2."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"the report is an HTML file: use .html, got {path.suffix or 'no extension'!r}")
    if not path.parent.is_dir():
        raise ValueError(f"directory {str(path.parent)!r} does not exist")
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    if basin_grid is not None:
        basin_grid = tuple(int(n) for n in basin_grid)
        if len(basin_grid) != 2 or min(basin_grid) < 2:
            raise ValueError(f"basin_grid must be two integers >= 2, got {basin_grid!r}")
    return path, basin_grid


def _response_section(response) -> str:
    """The simulated response: the scenario, the outcome, the figure (one image) and the metrics."""
    from pvtol_design.outputs.plotting import plot_response

    scenario, status = response.scenario, response.status
    outcome = (f'<span class="good">completed</span> (t = {_num(response.t_end)} s)' if status == "ok"
               else f'<span class="bad">{_e(status)}</span>: {_e(response.message)}')
    x0_text = ", ".join(f"{name} {_num(v)}" for name, v in zip(STATES, scenario.x0, strict=False))
    sampled = getattr(response, "sample_time", None)
    body = (f"<p>Scenario <code>{_e(scenario.name)}</code>: x0 = ({_e(x0_text)}) [m, m/s, rad, rad/s], "
            f"y_d = {_num(scenario.y_d)} m, {_num(scenario.t_final)} s"
            + ("" if sampled is None else f", the controller sampled every {_num(sampled)} s (zero-order hold)")
            + f"; outcome: {outcome}.</p>")
    body += _img(_png(plot_response(response)), "image/png", "states x, y, theta and inputs tau, f against time")
    return body + _metrics_section(response)


def write_report(
    path: str | os.PathLike,
    *,
    poles: Sequence[complex] | None = None,
    params: PVTOLParams = PVTOLParams(),
    algorithm: int | str = 1,
    controller_options: dict | None = None,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    t_final: float | None = None,
    actuator: Any = None,
    basin_grid: tuple[int, int] | None = BASIN_GRID,
    basin_t_final: float | None = None,
    margins: bool = True,
    animation: bool = True,
    animation_frames: int = ANIMATION_FRAMES,
    accelerator: str = "auto",
    allow_unstable: bool = False,
    command: str | None = None,
) -> ReportResult:
    """Write the one-file HTML report of a design and its scenario (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The HTML file (written atomically; its directory must exist).
    poles : sequence of 4 complex, optional
        Algorithm 1: the poles of the theta-x loop (eqs 21-25; default four at -1).
    params : PVTOLParams, optional
        The vehicle, also the controller's nominal model.
    algorithm : {1, 2, 3, "lqr", "mpc", "nmpc"}, optional
        The controller (default 1). An MPC is sampled at its Ts; its report states its
        limits, horizon and weights, its unconstrained gain (the discrete LQR at Ts) and how
        close its commands came to the limits, and leaves out the basin map and the margins
        (a section says why: the sweep and the margins machinery handle continuous loops).
    controller_options : dict, optional
        Other keyword arguments of `controllers.algorithms.make_controller` (``a``, ``b``,
        ``kp``, ``damping``, ``c``, ``x_weight``; ``state_weight``, ``input_weight`` for
        the LQR and the MPCs; ``mpc`` for the MPCs, whose ``limits`` default to the
        actuator's thrust and gimbal limits with a soft |theta| <= 0.3 rad,
        `analysis.compare.mpc_controller`).
    x0, y_d, t_final : optional
        Override the algorithm's paper scenario (`simulation.scenarios.paper_scenario`).
    actuator : model.actuator.ActuatorSpec, optional
        Limits in the loop (the simulation and the basin map).
    basin_grid : (int, int) or None, optional
        Grid of the basin map over x(0) in [-10, 10] m, theta(0) in [-1.5, 1.5] rad
        (default 41 x 41); None leaves the map out.
    basin_t_final : float, optional
        Duration of each basin run [s]; default the scenario's.
    margins : bool, optional
        Include the stability margins about hover (default True).
    animation : bool, optional
        Include the animation (default True).
    animation_frames : int, optional
        Frame cap of the animation (default `ANIMATION_FRAMES`, 120).
    accelerator : {"auto", "numba", "numpy"}, optional
        Of the simulations and the basin sweep.
    allow_unstable : bool, optional
        Algorithm 1: accept poles with a non-negative real part (with a `UserWarning`).
    command : str, optional
        The command line that produced the report, shown in it (the CLI passes its own);
        default: the equivalent Python call.

    Returns
    -------
    ReportResult

    Raises
    ------
    ValueError, TypeError
        Bad options (from here or the core functions), checked before any file is written.
    """
    started = time.perf_counter()
    from pvtol_design.outputs.files import atomic_write_text
    from pvtol_design.simulation.simulate import simulate

    path, basin_grid = _check_report_args(path, params, basin_grid)
    options = {"poles": None if poles is None else tuple(poles), "params": params, "algorithm": algorithm,
               "controller_options": controller_options, "x0": x0, "y_d": y_d, "t_final": t_final,
               "actuator": actuator, "basin_grid": basin_grid, "margins": margins, "animation": animation}
    if command is None:
        command = _python_call(path, {k: v for k, v in options.items() if v is not None})

    algorithm, controller, result = _controller(algorithm, poles, params, controller_options, allow_unstable,
                                                actuator)
    is_mpc = algorithm in _MPC_KINDS
    response = simulate(controller, x0=x0, y_d=y_d, t_final=t_final, params=params, actuator=actuator,
                        accelerator=accelerator)
    scenario = response.scenario
    sections: list[tuple[str, str, str]] = []
    images = 0

    # 1. design, with the poles of the loop linearized about hover
    if is_mpc:
        sections.append(("design", "Design", _mpc_design_section(controller, params)))
    else:
        sections.append(("design", "Design", _design_section(algorithm, controller, result, params,
                                                             _loop_poles(controller, params, scenario.y_d))))

    # 2. response and metrics
    status = response.status
    sections.append(("response", "Simulated response", _response_section(response)))
    images += 1

    # 3. effort and actuator
    sections.append(("effort", "Control effort and actuator", _effort_section(response)))

    # 4. basin, 5. margins (an MPC's: its own sweep, its unconstrained sampled loop)
    if basin_grid is not None:
        sections.append(_basin_section(controller, basin_grid, basin_t_final or scenario.t_final, scenario.y_d,
                                       params, actuator, accelerator))
        images += 1
    if margins:
        section, shown = _margins_section(controller, params, scenario.y_d)
        sections.append(section)
        images += shown

    # 6. animation
    if animation:
        from pvtol_design.outputs.animation import animate_response

        with tempfile.TemporaryDirectory(prefix="pvtol-report-") as folder:
            movie = animate_response(response, Path(folder) / "run.gif", max_frames=animation_frames)
            data = (Path(folder) / "run.gif").read_bytes()
        body = (f"<p>{movie.n_frames} frames at {_num(movie.fps)} frames/s, {_num(movie.speedup, 3)} x real time "
                "(simulated seconds per second). The body is drawn to scale (length 2 l, thruster a distance l "
                "below the centre of mass); the orange arrow is the thrust force, ending at the thruster, length "
                "l at F = m g.</p>" + _img(data, "image/gif", "animation of the run"))
        images += 1
        sections.append(("animation", "Animation", body))

    # 7. provenance
    sections.append(("provenance", "How this report was made", _provenance_section(command, started)))
    page = _page(f"PVTOL design report: {_label(algorithm)}, scenario {scenario.name}", sections)
    atomic_write_text(path, page)
    return ReportResult(path=path, size_bytes=path.stat().st_size, sections=tuple(s[0] for s in sections),
                        images=images, elapsed=time.perf_counter() - started, status=status)
