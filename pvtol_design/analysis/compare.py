"""Every controller on the same ground, and the paper's scenarios under gimbal limits.

- `compare`: the paper's three algorithms, the LQR controller (`pvtol_design.controllers.lqr`) and
  the MPCs (`controllers.mpc`, `controllers.nmpc`: sampled at their Ts, the actuator's limits
  as their hard limits) from one initial state, with or without an actuator
  (`pvtol_design.model.actuator`): one table of metrics, control effort, peak gimbal angle,
  time in saturation and share at a limit, and one figure of all responses.
- `gimbal_study`: one algorithm on its paper scenario as the gimbal limit shrinks.
- `smallest_gimbal_limit`: the smallest gimbal limit at which the paper scenario still
  converges, by a grid scan and bisection.

Convergence (`converged`), stated once for all of them:

- Algorithms 1 and 3 and the LQR: the run reached t_final (status "ok") and every state is
  within `tol` (default 1e-3, in the units of the states) of the target
  (x, xdot, y - y_d, ydot, theta, thetadot) = 0 at t_final. Unlimited, the paper's
  scenarios end far inside it (Algorithm 3 at 1500 s: |x| = 1.3e-5; Algorithm 1 at 30 s:
  1e-9).
- Algorithm 2 never converges in x: it ends on a limit cycle (sec 2.2, Fig 5; x
  oscillates with an amplitude of about 1.25 in the paper's scenario). Its criterion is
  "the same limit cycle as without limits": over the last `tail_fraction` (25 %) of the
  run, the half peak-to-peak amplitude of x and the peak |theta| are within
  `cycle_tolerance` (10 %) of those of the unlimited run, x oscillates about 0 (the mid
  value of its range within 10 % of the unlimited amplitude) and max |y - y_d| is no
  more than 1.1 times the unlimited run's (or `tol`). Without a reference run (as in
  `compare`) Algorithm 2 is judged by the final-state criterion, and fails it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from pvtol_design.analysis.metrics import metrics_to_dict, response_metrics
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.simulation.scenarios import LQR, Scenario, paper_scenario, parse_algorithm

__all__ = [
    "COMMON_SCENARIO",
    "DEFAULT_CONTROLLERS",
    "CompareResult",
    "CompareRow",
    "GimbalStudy",
    "GimbalRun",
    "LimitSearch",
    "BasinMap",
    "basin_map",
    "compare",
    "control_effort",
    "converged",
    "mpc_controller",
    "mpc_limits_from_actuator",
    "mpc_settings",
    "mpc_settings_text",
    "saturation_time",
    "gimbal_study",
    "smallest_gimbal_limit",
]

#: The controllers `compare` runs by default: the paper's three and the LQR.
DEFAULT_CONTROLLERS: tuple[int | str, ...] = (1, 2, 3, LQR)
#: `compare`'s default common ground: Algorithm 1's initial state and set-point (sec
#: 2.1.1), run for 1000 s so that Algorithm 3's slow x mode (root -0.0101 of eq 47, a time
#: constant of about 100 s) converges too. (From Algorithm 3's scenario, y_d = 20,
#: Algorithm 1 and the LQR diverge: they are local designs.)
COMMON_SCENARIO = Scenario(
    "common-alg1-initial", None, paper_scenario(1).x0, y_d=paper_scenario(1).y_d, t_final=1000.0
)
#: Default gimbal limits [deg] of `gimbal_study`.
DEFAULT_LIMITS_DEG: tuple[float, ...] = (60.0, 45.0, 30.0, 20.0, 15.0, 10.0, 5.0, 2.0)
#: Default scan of `smallest_gimbal_limit` [deg]: 1, 2, ..., 89.
DEFAULT_GRID_DEG: tuple[float, ...] = tuple(float(d) for d in range(1, 90))


#: The MPCs' design in `limits_study` and compare's default MPC rows: Ts [s], horizon, a soft tilt limit [rad] (without it the
#: linear MPC tumbles under a 10-degree gimbal: its 1 s horizon does not see how slowly a
#: small torque stops a rotation; measured).
STUDY_MPC: dict[str, Any] = {"sample_time": 0.05, "horizon": 20, "theta_max": 0.3}


def settled_at(response, tol: float) -> float:
    """Time [s] after which every state stays within `tol` of hover at y_d; nan when it never
    settles (or the run stopped early)."""
    error = np.abs(response.states - np.array([0, 0, response.y_d, 0, 0, 0])[:, None]).max(axis=0)
    outside = np.flatnonzero(error > tol)
    if response.status != "ok" or (outside.size and outside[-1] == error.size - 1):
        return math.nan
    return float(response.t[outside[-1] + 1]) if outside.size else 0.0


def at_limit_fraction(response, thrust_max: float | None, gimbal_max: float | None) -> float:
    """Share of the samples with F within 1e-6 relative of `thrust_max` or |gamma| of
    `gimbal_max` [rad] (while thrusting); a limit that is None is never reached."""
    thrust, gamma = response.signal("F"), np.abs(response.signal("gamma"))
    at_limit = np.zeros(thrust.shape, dtype=bool)
    if thrust_max is not None:
        at_limit |= thrust >= thrust_max * (1 - 1e-6)
    if gimbal_max is not None:
        at_limit |= (gamma >= gimbal_max * (1 - 1e-6)) & (thrust > 1e-6)
    return float(np.mean(at_limit))



#: Row labels of the controllers given by a name rather than a number.
_NAMED_LABELS: dict[str, str] = {LQR: "LQR", "mpc": "MPC", "nmpc": "NMPC"}


def controller_label(controller) -> str:
    """The row label of a controller id or block: "Algorithm 1" .. "Algorithm 3", "LQR",
    "MPC", "NMPC", or the block's name."""
    if isinstance(controller, (int, str)):
        algorithm = parse_algorithm(controller)
        return _NAMED_LABELS.get(algorithm, f"Algorithm {algorithm}")
    return str(getattr(controller, "name", controller))


_label = controller_label


def _json(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# ---------------------------------------------------------------------------------------
# convergence and effort


def _tail(response, fraction: float) -> slice:
    t = np.asarray(response.t, dtype=float)
    start = t[0] + (1.0 - fraction) * (t[-1] - t[0])
    return slice(int(np.searchsorted(t, start)), None)


def _cycle(response, fraction: float) -> dict[str, float]:
    """Amplitude, mid value of x, peak |theta|, max |y - y_d| over the tail."""
    tail = _tail(response, fraction)
    x = response.signal("x")[tail]
    return {
        "x_amplitude": float((x.max() - x.min()) / 2),
        "x_mid": float((x.max() + x.min()) / 2),
        "theta_peak": float(np.max(np.abs(response.signal("theta")[tail]))),
        "y_error": float(np.max(np.abs(response.signal("y")[tail] - response.y_d))),
    }


def final_error(response) -> float:
    """max over the states of |state - target| at the last sample (target: x = 0, y = y_d, rest 0)."""
    final = response.final_state()
    return float(max(abs(final[s] - (response.y_d if s == "y" else 0.0)) for s in STATES))


def converged(
    response,
    reference=None,
    *,
    tol: float = 1e-3,
    tail_fraction: float = 0.25,
    cycle_tolerance: float = 0.1,
) -> bool:
    """Whether a run converged, by the module's criterion (see the module docstring).

    Parameters
    ----------
    response : PVTOLResponse
        The run.
    reference : PVTOLResponse, optional
        For Algorithm 2: the run without limits whose limit cycle `response` must repeat.
        Ignored for the other controllers; without it Algorithm 2 is judged by the final
        state.
    tol : float
        Tolerance on every state error at t_final (default 1e-3).
    tail_fraction, cycle_tolerance : float
        Algorithm 2: share of the run over which the cycle is measured, and the relative
        tolerance on its amplitudes.
    """
    if response.status != "ok":
        return False
    if response.algorithm == 2 and reference is not None:
        if reference.status != "ok":
            return False
        got, ref = _cycle(response, tail_fraction), _cycle(reference, tail_fraction)
        amp = ref["x_amplitude"]
        return bool(
            abs(got["x_amplitude"] - amp) <= cycle_tolerance * amp
            and abs(got["x_mid"]) <= cycle_tolerance * amp
            and abs(got["theta_peak"] - ref["theta_peak"]) <= cycle_tolerance * ref["theta_peak"]
            and got["y_error"] <= max(tol, (1.0 + cycle_tolerance) * ref["y_error"])
        )
    return final_error(response) <= tol


def _trapezoid(t: np.ndarray, v: np.ndarray) -> float:
    if t.size < 2:
        return 0.0
    return float(np.sum((v[1:] + v[:-1]) * np.diff(t)) / 2)


def control_effort(response) -> dict[str, float]:
    """Control effort of a run, from the F, gamma the plant receives.

    Returns
    -------
    dict
        ``thrust_integral``: int F dt [N s]; ``gimbal_integral``: int |gamma| dt [rad s]
        (both by the trapezoid rule on the samples); ``peak_gamma_deg``: max |gamma|
        [deg]; ``peak_thrust``: max F [N]; ``gamma_saturated_fraction``: share of the
        samples with the gimbal at its limit (nan without an actuator).
    """
    t = np.asarray(response.t, dtype=float)
    thrust = np.asarray(response.signal("F"), dtype=float)
    gamma = np.asarray(response.signal("gamma"), dtype=float)
    flags = getattr(response, "extra_outputs", {}).get("gamma_saturated")
    return {
        "thrust_integral": _trapezoid(t, thrust),
        "gimbal_integral": _trapezoid(t, np.abs(gamma)),
        "peak_gamma_deg": float(np.degrees(np.max(np.abs(gamma)))) if gamma.size else math.nan,
        "peak_thrust": float(np.max(thrust)) if thrust.size else math.nan,
        "gamma_saturated_fraction": float(np.mean(flags)) if flags is not None and len(flags) else math.nan,
    }


def saturation_time(response) -> dict | None:
    """Time the actuator spent changing the command; None without an actuator in the loop.

    For each flag of the actuator block (``thrust`` F, ``gimbal`` gamma, gimbal ``rate``) and
    ``any`` of them: ``seconds`` (a flag holds from its sample to the next) and ``fraction``
    (share of the samples).
    """
    extra = getattr(response, "extra_outputs", {}) or {}
    if "F_saturated" not in extra:
        return None
    t = np.asarray(response.t, dtype=float)
    names = {"thrust": "F_saturated", "gimbal": "gamma_saturated", "rate": "rate_saturated"}
    flags = {k: np.asarray(extra[v], dtype=float) > 0.5 for k, v in names.items()}
    flags["any"] = flags["thrust"] | flags["gimbal"] | flags["rate"]
    steps = np.diff(t)
    return {k: {"seconds": float(np.sum(steps[flag[:-1]])), "fraction": float(np.mean(flag)) if flag.size else 0.0}
            for k, flag in flags.items()}


def mpc_limits_from_actuator(actuator, kind: str = "mpc", theta_max: float | None = None):
    """The `controllers.mpc.MPCLimits` of an actuator's thrust and gimbal limits (none without
    one) and a soft tilt limit `theta_max` [rad].

    The rates, the floor f_min and the floor y_min are left out: give `MPCLimits` yourself
    for them (the CLI's `cli.mpc_options.mpc_kwargs` does).
    """
    from pvtol_design.controllers.mpc import MPCLimits

    if kind not in ("mpc", "nmpc"):
        raise ValueError(f"kind must be 'mpc' or 'nmpc', got {kind!r}")
    if actuator is None:
        return MPCLimits(theta_max=theta_max)
    return MPCLimits(thrust_max=actuator.thrust_max, gimbal_max=actuator.gimbal_max, theta_max=theta_max)


def _deg(value):
    return None if value is None else math.degrees(value)


def mpc_settings(block) -> dict | None:
    """What an MPC block (`controllers.mpc_block.make_mpc_controller`) optimizes, as plain values;
    None for another controller.

    Keys: ``kind`` ("mpc": a QP per sample, "nmpc": an NLP), ``relinearize`` (the mpc
    relinearized about its prediction every sample, `controllers.ltv_mpc`), ``sample_time`` Ts [s],
    ``horizon`` N, ``q``, ``r`` (the weight matrices), ``lqr_gain`` (the discrete LQR gain K
    at Ts, which the MPC is without an active limit), ``thrust_max`` [N] and
    ``thrust_polygon_sides`` (the linear MPC's inner polygon of the thrust disc; None: exact),
    ``gimbal_max_deg``, ``f_min`` [N], ``thrust_rate`` [N/s], ``gimbal_rate_deg`` [deg/s]
    (hard), ``theta_max`` [rad], ``y_min`` [m] (soft, L1 penalty ``soft_penalty``), ``drag``.
    """
    from pvtol_design.controllers.names import mpc_info

    info = mpc_info(block)
    if info is None:
        return None
    d, lim = info.design, info.design.limits
    polygon = info.kind == "mpc" and lim.thrust_max is not None
    return {
        "kind": info.kind, "relinearize": _relinearized(info), "sample_time": d.sample_time, "horizon": d.horizon,
        "q": d.q.tolist(), "r": d.r.tolist(), "lqr_gain": d.k.tolist(),
        "thrust_max": lim.thrust_max, "thrust_polygon_sides": lim.sides if polygon else None,
        "gimbal_max_deg": _deg(lim.gimbal_max), "f_min": lim.f_min, "thrust_rate": lim.thrust_rate,
        "gimbal_rate_deg": _deg(lim.gimbal_rate), "theta_max": lim.theta_max, "y_min": lim.y_min,
        "soft_penalty": d.soft_penalty, "drag": d.drag,
    }


def _relinearized(info) -> bool:
    """Whether a linear MPC is the LTV one, relinearized about its prediction (`controllers.ltv_mpc`)."""
    if info.kind != "mpc":
        return False
    from pvtol_design.controllers.ltv_mpc import LTVMPC

    return isinstance(info.solver, LTVMPC)


def _matrix_text(rows) -> str:
    m = np.asarray(rows, dtype=float)
    if np.array_equal(m, np.diag(np.diag(m))):
        return "diag(" + ", ".join(f"{v:g}" for v in np.diag(m)) + ")"
    return "[" + "; ".join(" ".join(f"{v:g}" for v in row) for row in m) + "]"


def mpc_settings_text(settings: dict) -> str:
    """One line of `mpc_settings`: period, horizon, weights, hard and soft limits."""
    s = settings
    what = ("nonlinear MPC, an NLP per sample" if s["kind"] == "nmpc" else
            "LTV MPC relinearized about its prediction, a QP per sample" if s["relinearize"] else
            "linear MPC, a QP per sample")
    hard = []
    if s["thrust_max"] is not None:
        shape = (f"inner {s['thrust_polygon_sides']}-sided polygon of the disc" if s["thrust_polygon_sides"]
                 else "exact disc")
        hard.append(f"F <= {s['thrust_max']:g} N ({shape})")
    if s["gimbal_max_deg"] is not None:
        hard.append(f"|gamma| <= {s['gimbal_max_deg']:g} deg")
    hard.append(f"f >= {s['f_min']:g} N")
    if s["thrust_rate"] is not None:
        hard.append(f"|df/dt| <= {s['thrust_rate']:g} N/s")
    if s["gimbal_rate_deg"] is not None:
        hard.append(f"|dgamma/dt| <= {s['gimbal_rate_deg']:g} deg/s")
    soft = ([] if s["theta_max"] is None else [f"|theta| <= {s['theta_max']:g} rad"]) + (
        [] if s["y_min"] is None else [f"y >= {s['y_min']:g} m"])
    text = (f"{what}: Ts = {s['sample_time']:g} s, N = {s['horizon']}, Q = {_matrix_text(s['q'])}, "
            f"R = {_matrix_text(s['r'])}, terminal cost the discrete Riccati P; hard: {', '.join(hard)}")
    if soft:
        text += f"; soft (L1 penalty {s['soft_penalty']:g}): {', '.join(soft)}"
    return text + (f"; drag {s['drag']:g} N s/m in the model" if s["drag"] else "")


def _outcome(response, is_converged: bool) -> str:
    if response.status != "ok":
        return f"{response.status} at t = {response.t_end:.4g}"
    return "converged" if is_converged else "not converged"


# ---------------------------------------------------------------------------------------
# compare


@dataclass(frozen=True)
class CompareRow:
    """One controller's line of the comparison table.

    Attributes
    ----------
    label : str
        ``"Algorithm 1"`` ... ``"LQR"`` (or the block's name).
    status : str
        The run's status (`simulate.STATUSES`).
    converged : bool
        By `converged` (final state within tol; Algorithm 2 fails it: limit cycle).
    outcome : str
        ``"converged"``, ``"not converged"`` or the early stop and its time.
    metrics : dict
        `metrics.response_metrics` (y: step metrics; x, theta: regulation metrics).
    effort : dict
        `control_effort`.
    final_error : float
        Largest state error at the last sample.
    sample_time : float or None
        The period [s] of a sampled-data controller (an MPC always: its Ts); None: continuous.
    settled_at : float
        Time [s] after which every state stays within tol of hover at y_d
        (`settled_at`); nan: never.
    saturation : dict or None
        `saturation_time` (None without an actuator).
    at_limit_fraction : float
        Share of the samples with F or |gamma| at the actuator's limit
        (`at_limit_fraction`; nan without an actuator).
    mpc : dict or None
        `mpc_settings` of an MPC row.
    """

    label: str
    status: str
    converged: bool
    outcome: str
    metrics: dict
    effort: dict
    final_error: float
    sample_time: float | None = None
    settled_at: float = math.nan
    saturation: dict | None = None
    at_limit_fraction: float = math.nan
    mpc: dict | None = None

    def to_dict(self) -> dict:
        """Plain values, nan as None."""
        return {
            "label": self.label,
            "status": self.status,
            "converged": self.converged,
            "outcome": self.outcome,
            "final_error": _json(self.final_error),
            "sample_time": self.sample_time,
            "settled_at": _json(self.settled_at),
            "saturation": self.saturation,
            "at_limit_fraction": _json(self.at_limit_fraction),
            "metrics": metrics_to_dict(self.metrics),
            "effort": {k: _json(v) for k, v in self.effort.items()},
            "mpc": self.mpc,
        }


def _num(value: float, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    text = f"{value:.{digits}g}"
    return "0" if text in ("-0", "0") else text


def _format_row(row: CompareRow) -> tuple[str, ...]:
    m, e, sat = row.metrics, row.effort, row.saturation
    return (
        row.label, row.outcome, "-" if row.sample_time is None else _num(row.sample_time),
        _num(row.settled_at), _num(m["y"].rise_time), _num(m["y"].settling_time),
        _num(m["y"].overshoot), _num(m["x"].settling_time), _num(m["x"].peak_deviation),
        _num(m["theta"].settling_time), _num(m["theta"].peak_deviation),
        _num(e["thrust_integral"], 5), _num(e["gimbal_integral"]), _num(e["peak_gamma_deg"]),
        "-" if sat is None else _num(sat["any"]["seconds"]), _num(100 * row.at_limit_fraction, 3),
    )


@dataclass(frozen=True)
class CompareResult:
    """The result of `compare`: rows, responses, and how they were obtained."""

    rows: tuple[CompareRow, ...]
    responses: dict = field(repr=False)
    scenario: Scenario
    actuator: Any
    params: PVTOLParams

    def row(self, label: str) -> CompareRow:
        """The row of one controller by label (``"Algorithm 2"``, ``"LQR"``)."""
        for row in self.rows:
            if row.label == label:
                return row
        raise ValueError(f"no controller {label!r}; rows: {', '.join(r.label for r in self.rows)}")

    def _actuator_text(self) -> str:
        if self.actuator is None:
            return "ideal (no limits)"
        describe = getattr(self.actuator, "describe", None)
        return describe() if callable(describe) else str(getattr(self.actuator, "name", self.actuator))

    def format(self) -> str:
        """A text table: one line per controller, then which rows are sampled and the MPCs' settings."""
        s = self.scenario
        header = (
            f"All controllers from x0 = ({', '.join(_num(v) for v in s.x0)}) "
            f"[x, xdot, y, ydot, theta, thetadot], y_d = {_num(s.y_d)}, t_final = {_num(s.t_final)} s\n"
            f"actuator: {self._actuator_text()}\n"
            "times in s; settled: every state within tol of hover at y_d from then on; y: rise 10-90 % and "
            "2 % settling; x, theta: 2 %-of-peak settling, peak |.|; effort: int F dt [N s], int |gamma| dt "
            "[rad s]; clipped: seconds the actuator changed the command; at limit: share of the samples "
            "with F or |gamma| at its limit"
        )
        columns = (
            "controller", "outcome", "Ts", "settled", "y rise", "y settle", "y overshoot %", "x settle", "x peak",
            "theta settle", "theta peak", "int F dt", "int |gamma| dt", "peak |gamma| deg", "clipped s",
            "at limit %",
        )
        lines = [_format_row(row) for row in self.rows]
        widths = [max(len(c), *(len(line[i]) for line in lines)) for i, c in enumerate(columns)]

        def fmt(cells):
            return "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=False)))

        table = [fmt(columns), fmt(tuple("-" * w for w in widths))] + [fmt(line) for line in lines]
        return header + "\n\n" + "\n".join(table) + self._notes()

    def _notes(self) -> str:
        sampled = [f"{r.label} at Ts = {r.sample_time:g} s" for r in self.rows if r.sample_time is not None]
        notes = []
        if sampled:
            continuous = [r.label for r in self.rows if r.sample_time is None]
            notes.append("sampled-data rows (zero-order hold): " + ", ".join(sampled)
                         + ("; continuous: " + ", ".join(continuous) if continuous else ""))
        notes += [f"{r.label}: {mpc_settings_text(r.mpc)}" for r in self.rows if r.mpc is not None]
        return "\n\n" + "\n".join(notes) if notes else ""

    def to_dict(self) -> dict:
        """JSON-friendly: scenario, actuator, params and one entry per controller."""
        spec = self.actuator
        actuator = spec.to_dict() if hasattr(spec, "to_dict") else (None if spec is None else str(spec))
        return {
            "scenario": {
                "name": self.scenario.name, "x0": list(self.scenario.x0), "y_d": self.scenario.y_d,
                "t_final": self.scenario.t_final,
            },
            "actuator": {k: _json(v) for k, v in actuator.items()} if isinstance(actuator, dict) else actuator,
            "params": self.params.as_dict(),
            "controllers": [row.to_dict() for row in self.rows],
        }

    def figure(self):
        """x, y, theta and gamma against time, one line per controller (`outputs.plotting.plot_compare`)."""
        from pvtol_design.outputs.plotting import plot_compare

        return plot_compare(self)


def _block(controller, *, params, state_weight, input_weight, mpc, actuator, sample_time):
    """The controller block of a row: a given block as it is, an id built here (the MPCs with
    `mpc`'s options, by default the actuator's thrust and gimbal limits, at `sample_time`)."""
    from pvtol_design.controllers.algorithms import make_controller

    if not isinstance(controller, (int, str)) or isinstance(controller, bool):
        return controller
    algorithm = parse_algorithm(controller)
    if algorithm == LQR:
        return make_controller(LQR, params=params, state_weight=state_weight, input_weight=input_weight)
    if algorithm not in ("mpc", "nmpc"):
        return make_controller(algorithm, params=params)
    return mpc_controller(algorithm, params=params, options=(mpc or {}).get(algorithm), actuator=actuator,
                          sample_time=sample_time)


def mpc_controller(kind: str, *, params: PVTOLParams = PVTOLParams(), options=None, actuator=None,
                   sample_time: float | None = None):
    """The MPC block of a comparison or a report: ``make_controller(kind, **options)`` whose
    inner ``mpc`` options default to the actuator's thrust and gimbal limits with the soft
    |theta| <= 0.3 rad of `STUDY_MPC` (`mpc_limits_from_actuator`) and to Ts =
    `sample_time` when that is given."""
    from pvtol_design.controllers.algorithms import make_controller

    options = dict(options or {})
    design = dict(options.pop("mpc", None) or {})
    if "limits" not in design:

        design["limits"] = mpc_limits_from_actuator(actuator, kind, STUDY_MPC["theta_max"])
    if sample_time is not None:
        design.setdefault("sample_time", sample_time)
    return make_controller(kind, params=params, mpc=design, **options)


def _check_mpc_options(mpc, controllers) -> None:
    if mpc is None:
        return
    if not hasattr(mpc, "items"):
        raise TypeError(f"mpc must be a mapping of 'mpc' and 'nmpc' to options, got {type(mpc).__name__}")
    ids = {parse_algorithm(c) for c in controllers if isinstance(c, (int, str)) and not isinstance(c, bool)}
    for kind in mpc:
        if kind not in ("mpc", "nmpc"):
            raise ValueError(f"mpc takes the options of 'mpc' and 'nmpc', got {kind!r}")
        if kind not in ids:
            raise ValueError(f"mpc options for {kind!r} but no {kind} among the controllers")


def _compare_row(label, response, block, *, tol, actuator) -> CompareRow:

    ok = converged(response, tol=tol)
    at_limit = math.nan if actuator is None else at_limit_fraction(response, actuator.thrust_max, actuator.gimbal_max)
    return CompareRow(
        label=label, status=response.status, converged=ok, outcome=_outcome(response, ok),
        metrics=response_metrics(response), effort=control_effort(response), final_error=final_error(response),
        sample_time=getattr(response, "sample_time", None), settled_at=settled_at(response, tol),
        saturation=saturation_time(response), at_limit_fraction=at_limit, mpc=mpc_settings(block),
    )


def compare(
    *,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    t_final: float | None = None,
    controllers: Sequence = DEFAULT_CONTROLLERS,
    actuator=None,
    params: PVTOLParams = PVTOLParams(),
    state_weight=None,
    input_weight=None,
    tol: float = 1e-3,
    dt: float = 0.01,
    backend: str = "fast",
    max_step: float | None = None,
    accelerator: str = "auto",
    sample_time: float | None = None,
    delay: float = 0.0,
    drag: float = 0.0,
    wind=None,
    mpc=None,
) -> CompareResult:
    """Run several controllers from the same initial state and compare them.

    Parameters
    ----------
    x0, y_d, t_final : optional
        Initial state (6 values, `params.STATES` order), set-point [m] and duration [s];
        each defaults to `COMMON_SCENARIO` (Algorithm 1's initial state and y_d = 1 of sec
        2.1.1, 1000 s).
    controllers : sequence
        Controller ids (1, 2, 3, ``"lqr"``, ``"mpc"``, ``"nmpc"``, or their strings) or
        controller blocks; default the paper's three and the LQR.
    actuator : actuator.ActuatorSpec or block, optional
        The same actuator for every controller (see `simulate.simulate`); default none.
    params : PVTOLParams
        Plant, and nominal model of every controller built here.
    state_weight, input_weight : array_like, optional
        The LQR's Q and R (`lqr.lqr_design`).
    tol : float
        Convergence tolerance (`converged`).
    dt : float
        Sample spacing [s].
    backend : str
        `simulate` back end.
    max_step : float, optional
        Largest solver step (`simulate.simulate`; default there: 1 s with a limiting actuator).
    sample_time, delay : float, optional
        Run every controller as a sampled-data law (`simulate.simulate`'s ``sample_time``,
        ``delay``).
    accelerator : {"auto", "numba", "numpy"}
        For the fast back end (`simulate.simulate`).
    drag, wind : optional
        The same drag and deterministic wind for every controller (`simulate.simulate`).
    mpc : mapping, optional
        The MPC rows' `make_controller` keywords by kind: ``{"mpc": {"mpc": {...},
        "state_weight": Q, "input_weight": R}, "nmpc": {...}}``, the inner ``mpc`` those of
        `controllers.mpc_block.make_mpc_controller` (``sample_time``, ``horizon``, ``limits``...).
        Default: the MPC's defaults (Ts = 0.05 s, N = 20, Q = I, R = I) with the actuator's
        thrust and gimbal limits as hard limits and the soft |theta| <= 0.3 rad of the CLI
        and `STUDY_MPC` (`mpc_limits_from_actuator`), and Ts = `sample_time`
        when that is given. An MPC row is always sampled, at its Ts (with
        `sample_time` given the two must agree); the same actuator block is in every loop.

    Returns
    -------
    CompareResult
        With `CompareResult.format`, `CompareResult.to_dict`, `CompareResult.figure`.

    Raises
    ------
    ValueError, TypeError
        A bad option (as `simulate` reports it), no controllers, or a label given twice.
    """
    if isinstance(controllers, (str, int)) or not isinstance(controllers, Sequence):
        raise TypeError(f"controllers must be a sequence of controller ids or blocks, got {controllers!r}")
    if not controllers:
        raise ValueError("controllers must not be empty")
    given = {k: v for k, v in {"x0": x0, "y_d": y_d, "t_final": t_final}.items() if v is not None}
    scenario = replace(COMMON_SCENARIO, name="common-custom", **given) if given else COMMON_SCENARIO
    labels = [_label(c) for c in controllers]
    if len(set(labels)) != len(labels):
        raise ValueError(f"controllers given twice: {', '.join(labels)}")
    _check_mpc_options(mpc, controllers)
    if "LQR" in labels:
        from pvtol_design.controllers.lqr import check_weights

        check_weights(state_weight, input_weight)  # fail before any run
    spec = actuator
    if actuator is not None and not hasattr(actuator, "describe"):
        from pvtol_design.model.actuator import actuator_spec

        spec = actuator_spec(actuator) or actuator
    rows, responses = [], {}
    options = {"dt": dt, "backend": backend, "max_step": max_step, "accelerator": accelerator,
               "sample_time": sample_time, "delay": delay,  # sampled-data: every controller alike
               "drag": drag, "wind": wind}
    from pvtol_design.simulation.simulate import simulate

    blocks = [_block(c, params=params, state_weight=state_weight, input_weight=input_weight, mpc=mpc,
                     actuator=spec, sample_time=sample_time) for c in controllers]  # every design before any run
    for label, block in zip(labels, blocks, strict=False):
        response = simulate(block, x0=scenario.x0, y_d=scenario.y_d, t_final=scenario.t_final, params=params,
                            actuator=actuator, **options)
        rows.append(_compare_row(label, response, block, tol=tol, actuator=spec))
        responses[label] = response
    return CompareResult(rows=tuple(rows), responses=responses, scenario=scenario, actuator=spec, params=params)


# ---------------------------------------------------------------------------------------
# gimbal limits on the paper's scenarios


@dataclass(frozen=True)
class GimbalRun:
    """One run of `gimbal_study`: the gimbal limit and what became of the scenario."""

    limit_deg: float | None  # None: no limit (the reference run)
    status: str
    converged: bool
    outcome: str
    metrics: dict
    effort: dict
    final_error: float

    def to_dict(self) -> dict:
        return {
            "limit_deg": self.limit_deg, "status": self.status, "converged": self.converged,
            "outcome": self.outcome, "final_error": _json(self.final_error),
            "metrics": metrics_to_dict(self.metrics), "effort": {k: _json(v) for k, v in self.effort.items()},
        }


@dataclass(frozen=True)
class GimbalStudy:
    """`gimbal_study` result: the unlimited reference and one run per gimbal limit."""

    algorithm: int | str
    scenario: Scenario
    reference: GimbalRun
    runs: tuple[GimbalRun, ...]
    actuator: Any  # the ActuatorSpec of the other limits (gimbal limit left out)

    def format(self) -> str:
        """A text table: one line per limit, the reference first."""
        lines = [
            f"{_label(self.algorithm)} on scenario {self.scenario.name} "
            f"(t_final = {_num(self.scenario.t_final)} s), other limits: {self.actuator.describe()}",
            f"{'gimbal limit':>12}  {'outcome':<24} {'y settle':>9} {'x settle':>9} {'theta settle':>12} "
            f"{'peak |gamma|':>12} {'saturated':>9} {'final error':>11}",
        ]
        for run in (self.reference,) + self.runs:
            e, m = run.effort, run.metrics
            limit = "none" if run.limit_deg is None else f"{run.limit_deg:g} deg"
            lines.append(
                f"{limit:>12}  {run.outcome:<24} {_num(m['y'].settling_time):>9} {_num(m['x'].settling_time):>9} "
                f"{_num(m['theta'].settling_time):>12} {_num(e['peak_gamma_deg']):>12} "
                f"{_num(100 * e['gamma_saturated_fraction'], 3) + ' %' if math.isfinite(e['gamma_saturated_fraction']) else '-':>9} "  # noqa: E501
                f"{_num(run.final_error, 3):>11}"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "algorithm": self.algorithm, "scenario": self.scenario.name,
            "actuator": {k: _json(v) for k, v in self.actuator.to_dict().items()},
            "reference": self.reference.to_dict(), "runs": [r.to_dict() for r in self.runs],
        }


def _study_scenario(algorithm, scenario, t_final):
    base = scenario if scenario is not None else paper_scenario(algorithm)
    if isinstance(base, str):
        from pvtol_design.simulation.scenarios import get_scenario

        base = get_scenario(base)
    if t_final is not None:
        base = replace(base, name=f"{base.name}-{t_final:g}s", t_final=t_final)
    return base


def _gimbal_run(algorithm, scenario, spec, params, reference, tol, sim, limit_deg):
    from pvtol_design.simulation.simulate import simulate

    response = simulate(
        algorithm=algorithm, x0=scenario.x0, y_d=scenario.y_d, t_final=scenario.t_final,
        params=params, actuator=spec, **sim,
    )
    if algorithm == 2:  # judged against the limit cycle of the reference (itself, for the reference)
        ok = converged(response, response if reference is None else reference, tol=tol)
        outcome = _outcome(response, ok)
        if response.status == "ok":
            outcome = "reference limit cycle" if reference is None else (
                "same limit cycle" if ok else "not the same limit cycle"
            )
    else:
        ok = converged(response, tol=tol)
        outcome = _outcome(response, ok)
    run = GimbalRun(
        limit_deg=limit_deg, status=response.status, converged=ok, outcome=outcome,
        metrics=response_metrics(response), effort=control_effort(response), final_error=final_error(response),
    )
    return run, response


def _base_spec(thrust_max, gimbal_rate_deg, servo_tau):
    from pvtol_design.model.actuator import ActuatorSpec

    return ActuatorSpec.from_degrees(thrust_max=thrust_max, gimbal_rate_deg=gimbal_rate_deg, servo_tau=servo_tau)


def _with_limit(spec, limit_deg: float):
    if isinstance(limit_deg, bool) or not isinstance(limit_deg, (int, float, np.floating, np.integer)):
        raise TypeError(f"gimbal limits must be numbers [deg], got {limit_deg!r}")
    limit = float(limit_deg)
    if not math.isfinite(limit) or not 0 < limit < 90:
        raise ValueError(f"gimbal limits must be in (0, 90) degrees, got {limit:g}")
    return replace(spec, gimbal_max=math.radians(limit))


def gimbal_study(
    algorithm,
    limits_deg: Sequence[float] = DEFAULT_LIMITS_DEG,
    *,
    scenario: Scenario | str | None = None,
    t_final: float | None = None,
    thrust_max: float | None = None,
    gimbal_rate_deg: float | None = None,
    servo_tau: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    tol: float = 1e-3,
    dt: float = 0.01,
    backend: str = "fast",
    max_step: float | None = None,
    accelerator: str = "auto",
) -> GimbalStudy:
    """One controller on its paper scenario as the gimbal limit shrinks.

    Parameters
    ----------
    algorithm : {1, 2, 3, "lqr"}
        The controller (paper tuning; the LQR with default weights).
    limits_deg : sequence of float
        Gimbal limits [deg], each in (0, 90).
    scenario : Scenario or str, optional
        Default: the algorithm's paper scenario (`scenarios.paper_scenario`; for the LQR,
        Algorithm 1's).
    t_final : float, optional
        Override the scenario's duration (e.g. to shorten a notebook run).
    thrust_max, gimbal_rate_deg, servo_tau : optional
        Other actuator limits held fixed (`actuator.ActuatorSpec.from_degrees`); default none.
    params, tol, dt, backend, max_step, accelerator
        Plant, convergence tolerance (`converged`), sample spacing, `simulate` back end,
        largest solver step (default: `simulate`'s, 1 s with an actuator that limits) and
        accelerator of the fast back end.

    Returns
    -------
    GimbalStudy
        The run without gimbal limit (``reference``; the other limits still apply) and one
        `GimbalRun` per limit: outcome, `converged`, metrics, `control_effort` (peak |gamma|,
        share of time at the gimbal stop).
    """
    algorithm = parse_algorithm(algorithm)
    base = _study_scenario(algorithm, scenario, t_final)
    spec = _base_spec(thrust_max, gimbal_rate_deg, servo_tau)
    limits = [float(v) for v in limits_deg] if not isinstance(limits_deg, (str, bytes)) else None
    if limits is None:
        raise TypeError("limits_deg must be a sequence of numbers [deg]")
    specs = [_with_limit(spec, v) for v in limits]
    sim = {"dt": dt, "backend": backend, "max_step": max_step, "accelerator": accelerator}
    reference, ref_response = _gimbal_run(algorithm, base, spec, params, None, tol, sim, None)
    runs = tuple(
        _gimbal_run(algorithm, base, s, params, ref_response, tol, sim, v)[0]
        for s, v in zip(specs, limits, strict=False)
    )
    return GimbalStudy(algorithm=algorithm, scenario=base, reference=reference, runs=runs, actuator=spec)


@dataclass(frozen=True)
class LimitSearch:
    """`smallest_gimbal_limit` result.

    Attributes
    ----------
    algorithm : int or str
    scenario : Scenario
    limit_deg : float or None
        The smallest gimbal limit [deg] found to converge: the upper end of the final
        bisection bracket. None when the scenario does not converge even at the largest
        limit of the grid (or without any limit).
    bracket : (float, float) or None
        (fails, converges) [deg] after bisection, width <= resolution.
    grid : tuple of (float, bool)
        The scan: each grid limit and whether it converged.
    monotone : bool
        False when some grid limit below the bracket converged too (the threshold is then
        "the smallest limit above which every scanned limit converges").
    reference_converged : bool
        Whether the run without gimbal limit converges.
    evaluations : int
        Number of simulations.
    criterion : str
        The convergence criterion used, in words.
    """

    algorithm: int | str
    scenario: Scenario
    limit_deg: float | None
    bracket: tuple[float, float] | None
    grid: tuple[tuple[float, bool], ...]
    monotone: bool
    reference_converged: bool
    evaluations: int
    criterion: str

    def format(self) -> str:
        """One line."""
        name = _label(self.algorithm)
        if self.limit_deg is None:
            why = "does not converge without gimbal limit" if not self.reference_converged else (
                f"does not converge at the largest scanned limit {self.grid[-1][0]:g} deg"
            )
            return f"{name} ({self.scenario.name}): n/a, {why} [{self.criterion}]"
        lo, hi = self.bracket
        note = "" if self.monotone else "; some smaller scanned limits converge too (not monotone)"
        return (
            f"{name} ({self.scenario.name}): smallest converging gimbal limit {hi:.2f} deg "
            f"(fails at {lo:.2f} deg){note} [{self.criterion}; {self.evaluations} runs]"
        )

    def to_dict(self) -> dict:
        return {
            "algorithm": self.algorithm, "scenario": self.scenario.name, "limit_deg": self.limit_deg,
            "bracket": None if self.bracket is None else list(self.bracket),
            "grid": [[d, ok] for d, ok in self.grid], "monotone": self.monotone,
            "reference_converged": self.reference_converged, "evaluations": self.evaluations,
            "criterion": self.criterion,
        }


def smallest_gimbal_limit(
    algorithm,
    *,
    grid_deg: Sequence[float] = DEFAULT_GRID_DEG,
    resolution_deg: float = 0.01,
    scenario: Scenario | str | None = None,
    t_final: float | None = None,
    thrust_max: float | None = None,
    gimbal_rate_deg: float | None = None,
    servo_tau: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    tol: float = 1e-3,
    dt: float = 0.01,
    backend: str = "fast",
    max_step: float | None = None,
    accelerator: str = "auto",
) -> LimitSearch:
    """The smallest gimbal limit at which the paper scenario still converges.

    Method: scan `grid_deg` (default 1, 2, ..., 89 deg), take the smallest grid limit from
    which every larger grid limit converges (by `converged`; Algorithm 2 against its
    unlimited limit cycle), then bisect between it and the grid limit below (0 deg, which
    cannot converge, below the first) down to `resolution_deg`. The answer is the upper end
    of the final bracket. Convergence need not be monotone in the limit (Algorithm 2's is
    not): `LimitSearch.monotone` says whether a smaller grid limit converged too.

    Parameters are those of `gimbal_study`; `resolution_deg` > 0 is the bracket width.
    """
    algorithm = parse_algorithm(algorithm)
    from pvtol_design.model.params import check_positive

    resolution = check_positive("resolution_deg", resolution_deg)
    base = _study_scenario(algorithm, scenario, t_final)
    spec = _base_spec(thrust_max, gimbal_rate_deg, servo_tau)
    grid = sorted(float(v) for v in grid_deg)
    if not grid:
        raise ValueError("grid_deg must not be empty")
    specs = {v: _with_limit(spec, v) for v in grid}
    criterion = (
        "same limit cycle as unlimited within 10 % (Algorithm 2)" if algorithm == 2
        else f"all states within {tol:g} of the target at t_final"
    )
    count = 0

    def ok(limit: float) -> bool:
        nonlocal count
        count += 1
        s = specs.get(limit) or _with_limit(spec, limit)
        return _gimbal_run(algorithm, base, s, params, reference, tol, sim, limit)[0].converged

    sim = {"dt": dt, "backend": backend, "max_step": max_step, "accelerator": accelerator}
    ref_run, reference = _gimbal_run(algorithm, base, spec, params, None, tol, sim, None)
    count += 1
    ref_ok = ref_run.converged
    results = [(v, ok(v)) for v in grid]
    if not results[-1][1]:
        return LimitSearch(algorithm, base, None, None, tuple(results), True, ref_ok, count, criterion)
    k = len(results) - 1
    while k > 0 and results[k - 1][1]:
        k -= 1
    hi = results[k][0]
    lo = results[k - 1][0] if k > 0 else 0.0
    monotone = not any(flag for _, flag in results[: max(k - 1, 0)])
    while hi - lo > resolution:
        mid = (lo + hi) / 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return LimitSearch(algorithm, base, hi, (lo, hi), tuple(results), monotone, ref_ok, count, criterion)


# ---------------------------------------------------------------------------------------
# a small region-of-attraction map with an actuator in the loop


@dataclass(frozen=True)
class BasinMap:
    """`basin_map` result: which initial states of a grid converge.

    Attributes
    ----------
    algorithm : int or str
    names : (str, str)
        The two varied states (first: rows of `converged`).
    values : (ndarray, ndarray)
        Their grid values.
    converged : ndarray of bool, shape (n1, n2)
        By `converged` (final state within `tol` of hover at y_d at t_final).
    status : ndarray of str, shape (n1, n2)
        Each run's `simulate` status.
    actuator : ActuatorSpec or None
    y_d, t_final, tol : float
    """

    algorithm: int | str
    names: tuple[str, str]
    values: tuple[np.ndarray, np.ndarray]
    converged: np.ndarray
    status: np.ndarray
    actuator: Any
    y_d: float
    t_final: float
    tol: float

    @property
    def fraction(self) -> float:
        """Share of the grid that converges."""
        return float(np.mean(self.converged))

    def figure(self, ax=None):
        """The map of outcomes (`outputs.plotting.plot_basin`); returns the figure."""
        from pvtol_design.outputs.plotting import plot_basin

        return plot_basin(self, ax=ax)


def basin_map(
    algorithm,
    *,
    actuator=None,
    vary: dict | None = None,
    grid: tuple[int, int] = (11, 11),
    t_final: float = 30.0,
    y_d: float = 1.0,
    params: PVTOLParams = PVTOLParams(),
    tol: float = 1e-3,
    backend: str = "fast",
    accelerator: str = "auto",
) -> BasinMap:
    """Which initial states converge, on a small grid of two states, with an actuator in the loop.

    One `simulate.simulate` per grid point (so it honours the actuator and its solver step
    cap); the other states start at hover at y_d. For large maps without an actuator use
    `pvtol_design.analysis.sweeps.basin` (batch integration), which has no actuator option yet.

    Parameters
    ----------
    algorithm : {1, 2, 3, "lqr"}
    actuator : actuator.ActuatorSpec, optional
    vary : dict, optional
        ``{state: (low, high)}`` for two states (default x in [-3, 3], theta in [-1, 1]).
    grid : (int, int)
        Points per axis, each >= 2.
    t_final, y_d, params, tol, backend, accelerator
        Duration [s], set-point, plant, `converged` tolerance, back end and its accelerator.
    """
    from pvtol_design.simulation.simulate import simulate

    algorithm = parse_algorithm(algorithm)
    vary = {"x": (-3.0, 3.0), "theta": (-1.0, 1.0)} if vary is None else dict(vary)
    if len(vary) != 2 or any(k not in STATES for k in vary):
        raise ValueError(f"vary must name two states of {', '.join(STATES)}, got {list(vary)}")
    (n1, (lo1, hi1)), (n2, (lo2, hi2)) = vary.items()
    if not (lo1 < hi1 and lo2 < hi2):
        raise ValueError("each range of vary must have low < high")
    if len(grid) != 2 or any(isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 2 for g in grid):
        raise ValueError(f"grid must be two integers >= 2, got {grid!r}")
    v1, v2 = np.linspace(lo1, hi1, grid[0]), np.linspace(lo2, hi2, grid[1])
    ok = np.zeros((v1.size, v2.size), dtype=bool)
    status = np.empty((v1.size, v2.size), dtype=object)
    base = dict.fromkeys(STATES, 0.0)
    base["y"] = y_d
    for i, a in enumerate(v1):
        for j, b in enumerate(v2):
            state = dict(base, **{n1: float(a), n2: float(b)})
            x0 = tuple(state[s] for s in STATES)
            if algorithm in (2, 3) and abs(state["theta"]) >= math.pi / 2 - 1e-6:
                status[i, j] = "singular"
                continue
            response = simulate(
                algorithm=algorithm, x0=x0, y_d=y_d, t_final=t_final, params=params,
                actuator=actuator, dt=max(t_final / 100, 0.01), backend=backend, accelerator=accelerator,
            )
            status[i, j] = response.status
            ok[i, j] = converged(response, tol=tol)
    return BasinMap(algorithm, (n1, n2), (v1, v2), ok, status, actuator, float(y_d), float(t_final), tol)
