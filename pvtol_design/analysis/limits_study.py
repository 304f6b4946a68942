"""Which controllers fly within thrust and gimbal limits (issue 18, item 7).

Every controller flies the same manoeuvre (by default Algorithm 3's climb: x0 = (0.4, 0.1,
0.3, 0.2, 0.1, 0.5), y_d = 20, sec 2.3.1) through the same actuator block (F <= thrust_max,
|gamma| <= gimbal_max): the paper's three algorithms and the LQR, designed without the limits
and clipped by the actuator, and the linear and nonlinear MPC, which know them (`mpc`,
`nmpc`, the same actuator in the loop, which then never clips). For each: the outcome, when
it settled, the final position error, peak |theta|, the thrust integral, the share of the
time the actuator clipped the command and the share spent at a limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from pvtol_design.analysis.compare import STUDY_MPC, at_limit_fraction, settled_at  # noqa: F401 (re-exported)
from pvtol_design.model.params import PVTOLParams

__all__ = ["LimitedRun", "settled_at", "at_limit_fraction", "limited_runs", "limits_grid", "format_runs", "CLIMB",
           "STUDY_CONTROLLERS", "STUDY_MPC", "basin_comparison", "format_basins", "BASIN_CONTROLLERS"]

#: Algorithm 3's climb (sec 2.3.1): x0, y_d.
CLIMB = ((0.4, 0.1, 0.3, 0.2, 0.1, 0.5), 20.0)
#: The controllers of the study, by id.
STUDY_CONTROLLERS: tuple[Any, ...] = (1, 2, 3, "lqr", "mpc", "nmpc")


@dataclass(frozen=True)
class LimitedRun:
    """One controller's run within the limits (see the module docstring)."""

    controller: str
    status: str
    t_end: float
    settled_at: float  # [s] after which every state stays within tol of hover at y_d; nan: never
    final_position_error: float  # [m]
    theta_peak: float  # [rad]
    thrust_integral: float  # [N s]
    clipped_fraction: float  # share of the samples where the actuator changed the command
    at_limit_fraction: float  # share of the samples with F or |gamma| within 1e-6 of a limit

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in vars(self).items()}


def _block(controller, params, thrust_max, gimbal_max, mpc):
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.controllers.mpc import MPCLimits

    if controller in ("mpc", "nmpc"):
        options = dict(STUDY_MPC if mpc is None else mpc)
        theta_max = options.pop("theta_max", None)
        weights = {key: options.pop(key) for key in ("state_weight", "input_weight") if key in options}
        limits = MPCLimits(thrust_max=thrust_max, gimbal_max=gimbal_max, theta_max=theta_max)
        return make_controller(controller, params=params, mpc=dict(limits=limits, **options), **weights)
    return make_controller(controller, params=params)


def _row(label, response, thrust_max, gimbal_max, tol) -> LimitedRun:
    from pvtol_design.analysis.compare import control_effort

    extra = response.extra_outputs
    clipped = np.maximum(extra["F_saturated"], np.maximum(extra["gamma_saturated"], extra["rate_saturated"]))
    end = response.states[:, -1]
    return LimitedRun(
        controller=label, status=response.status, t_end=float(response.t_end),
        settled_at=settled_at(response, tol), final_position_error=float(math.hypot(end[0], end[2] - response.y_d)),
        theta_peak=float(np.max(np.abs(response.signal("theta")))),
        thrust_integral=control_effort(response)["thrust_integral"],
        clipped_fraction=float(np.mean(clipped)), at_limit_fraction=at_limit_fraction(response, thrust_max, gimbal_max),
    )


def limited_runs(*, thrust_max: float = 1.5, gimbal_deg: float = 10.0, t_final: float = 300.0,
                 controllers: Sequence = STUDY_CONTROLLERS, x0=CLIMB[0], y_d: float = CLIMB[1],
                 params: PVTOLParams = PVTOLParams(), mpc: dict | None = None, tol: float = 1e-3,
                 dt: float = 0.05) -> list[LimitedRun]:
    """Every controller of `controllers` on the manoeuvre within the limits (module docstring)."""
    from pvtol_design.analysis.compare import controller_label
    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.simulation.simulate import simulate

    spec = ActuatorSpec.from_degrees(thrust_max=thrust_max, gimbal_max_deg=gimbal_deg)
    gimbal_max = math.radians(gimbal_deg)
    rows = []
    for controller in controllers:
        label = {"mpc": "MPC", "nmpc": "NMPC"}.get(controller) or controller_label(controller)
        block = _block(controller, params, thrust_max, gimbal_max, mpc)
        response = simulate(block, x0=x0, y_d=y_d, t_final=t_final, params=params, actuator=spec, dt=dt)
        rows.append(_row(label, response, thrust_max, gimbal_max, tol))
    return rows


def limits_grid(thrusts: Sequence[float] = (1.2, 1.5, 2.0), gimbals_deg: Sequence[float] = (5.0, 10.0, 20.0),
                **kwargs) -> dict[tuple[float, float], list[LimitedRun]]:
    """`limited_runs` on every (thrust_max, gimbal_deg) of the grid."""
    return {(t, g): limited_runs(thrust_max=t, gimbal_deg=g, **kwargs) for t in thrusts for g in gimbals_deg}


def format_runs(rows: Sequence[LimitedRun]) -> str:
    """A Markdown table of `limited_runs`."""
    lines = ["| controller | outcome | settled at [s] | final position error [m] | peak abs theta [rad] "
             "| int F dt [N s] | clipped | at a limit |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        outcome = r.status if r.status != "ok" else ("converged" if math.isfinite(r.settled_at) else "not settled")
        if r.status != "ok":
            outcome += f" at {r.t_end:.4g} s"
        settled = "-" if not math.isfinite(r.settled_at) else f"{r.settled_at:.4g}"
        lines.append(f"| {r.controller} | {outcome} | {settled} | {r.final_position_error:.3g} | {r.theta_peak:.3g} "
                     f"| {r.thrust_integral:.4g} | {100 * r.clipped_fraction:.1f} % | {100 * r.at_limit_fraction:.1f} % |")
    return "\n".join(lines)


#: The controllers of `basin_comparison` (the NMPC costs ~0.25 s per run-second: a map of it
#: takes hours; `analysis.mpc_sweeps.mpc_basin("nmpc", ...)` maps it on a small grid).
BASIN_CONTROLLERS: tuple[Any, ...] = (1, 2, 3, "lqr", "mpc")


def basin_comparison(*, thrust_max: float | None = 1.5, gimbal_deg: float | None = 10.0,
                     controllers: Sequence = BASIN_CONTROLLERS, grid: tuple[int, int] = (21, 21),
                     vary: dict | None = None, t_final: float = 300.0, y_d: float = CLIMB[1],
                     params: PVTOLParams = PVTOLParams(), mpc: dict | None = None, progress: bool = False) -> dict:
    """Region-of-attraction maps of every controller on the same grid, the same limits, the same
    duration: `sweeps.basin` for the paper's algorithms and the LQR (the actuator clips their
    commands), `mpc_sweeps.mpc_basin` for the MPCs (the limits are theirs; the same actuator in the
    loop). ``thrust_max = gimbal_deg = None``: no limits (the MPCs keep `STUDY_MPC`'s soft tilt limit).

    Returns ``{label: sweeps.BasinResult}``; `format_basins` tabulates the shares.
    """
    from pvtol_design.analysis import mpc_sweeps, sweeps
    from pvtol_design.analysis.compare import controller_label
    from pvtol_design.controllers.mpc import MPCLimits
    from pvtol_design.model.actuator import ActuatorSpec

    vary = {"x": (-10.0, 10.0), "theta": (-1.5, 1.5)} if vary is None else vary
    limited = thrust_max is not None or gimbal_deg is not None
    spec = ActuatorSpec.from_degrees(thrust_max=thrust_max, gimbal_max_deg=gimbal_deg) if limited else None
    out = {}
    for controller in controllers:
        common = dict(vary=vary, grid=grid, t_final=t_final, y_d=y_d, params=params, actuator=spec, progress=progress)
        if controller in ("mpc", "nmpc"):
            options = dict(STUDY_MPC if mpc is None else mpc)
            theta_max = options.pop("theta_max", None)
            weights = {key: options.pop(key) for key in ("state_weight", "input_weight") if key in options}
            limits = MPCLimits(thrust_max=thrust_max, gimbal_max=None if gimbal_deg is None else math.radians(gimbal_deg),
                               theta_max=theta_max)
            result = mpc_sweeps.mpc_basin(controller, controller_options={"mpc": dict(limits=limits, **options), **weights},
                                          **common)
            out[{"mpc": "MPC", "nmpc": "NMPC"}[controller]] = result
        else:
            out[controller_label(controller)] = sweeps.basin(controller, **common)
    return out


def format_basins(results: dict) -> str:
    """A Markdown table of `basin_comparison`: the share of each outcome per controller."""
    lines = ["| controller | converged | diverged | singular | undecided | runs | time [s] |", "|---|---|---|---|---|---|---|"]
    for label, r in results.items():
        shares = " | ".join(f"{100 * r.counts[k] / r.n_runs:.1f} %" for k in ("converged", "diverged", "singular", "undecided"))
        lines.append(f"| {label} | {shares} | {r.n_runs} | {r.elapsed + r.compile_time:.3g} |")
    return "\n".join(lines)
