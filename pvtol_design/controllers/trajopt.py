"""Trajectory optimization between hovers within the thrust and gimbal limits (issue 18, item 3).

A transfer from hover at (x0, y0) to hover at (x1, y1) is planned by direct multiple shooting
with CasADi and IPOPT on the sympy model (`nmpc.casadi_rhs`), the thrust magnitude F and the
gimbal angle gamma as states driven by their rates:

    s' = rhs(s, (F cos gamma, l F sin gamma)),   F' = a,   gamma' = b,

with (a, b) constant over each of the N intervals. F and gamma are then piecewise linear in
time, so the limits 0 <= F <= thrust_max and |gamma| <= gimbal_max imposed at the nodes hold
at every instant, and the rate limits |a| <= thrust_rate, |b| <= gimbal_rate hold exactly.
Two problems:

- ``"min-time"``: the shortest duration T;
- ``"min-effort"``: a fixed T, minimizing the integral of ((F - m g) / (m g))^2 + gamma^2
  (the flat planner's effort, `model.flat.plan_point_to_point`).

Both start from the flat planner's unconstrained plan (the C4 smoothstep in the flat
outputs), which ignores the limits; `flat_limit_excess` says by how much it breaks them and
`fastest_flat_plan` finds, by bisection on T, the quickest such plan that respects them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from pvtol_design.controllers.mpc import positive_or_none as _limit
from pvtol_design.model.params import PVTOLParams

__all__ = ["TransferLimits", "Transfer", "optimize_transfer", "flat_limit_excess", "fastest_flat_plan"]


@dataclass(frozen=True)
class TransferLimits:
    """Limits of a transfer: F <= thrust_max [N], |gamma| <= gimbal_max [rad], |dF/dt| <=
    thrust_rate [N/s], |dgamma/dt| <= gimbal_rate [rad/s]; None: unlimited.

    Examples
    --------
    >>> import math
    >>> TransferLimits(thrust_max=1.5, gimbal_max=math.radians(10)).thrust_rate is None
    True
    """

    thrust_max: float | None = None
    gimbal_max: float | None = None
    thrust_rate: float | None = None
    gimbal_rate: float | None = None

    def __post_init__(self) -> None:
        for name in ("thrust_max", "gimbal_max", "thrust_rate", "gimbal_rate"):
            object.__setattr__(self, name, _limit(name, getattr(self, name)))
        if self.gimbal_max is not None and self.gimbal_max >= math.pi / 2:
            raise ValueError(f"gimbal_max must be below pi/2 rad, got {self.gimbal_max:g}")

    def excess(self, time: np.ndarray, thrust: np.ndarray, gamma: np.ndarray) -> dict[str, float]:
        """By how much sampled F(t), gamma(t) exceed each limit (ratio peak / limit; <= 1: held)."""
        out = {}
        rates = {"thrust_rate": np.abs(np.diff(thrust) / np.diff(time)),
                 "gimbal_rate": np.abs(np.diff(gamma) / np.diff(time))}
        for name, peak in (("thrust_max", np.max(thrust)), ("gimbal_max", np.max(np.abs(gamma))),
                           ("thrust_rate", np.max(rates["thrust_rate"])),
                           ("gimbal_rate", np.max(rates["gimbal_rate"]))):
            limit = getattr(self, name)
            if limit is not None:
                out[name] = float(peak / limit)
        return out


@dataclass(frozen=True, eq=False)
class Transfer:
    """An optimized hover-to-hover transfer.

    Attributes
    ----------
    time : (N+1,) node times [s]; states : (6, N+1) at the nodes;
    thrust, gamma : (N+1,) F [N] and gamma [rad] at the nodes (linear in between);
    duration : T [s]; effort : the integral of ((F - m g)/(m g))^2 + gamma^2 [s];
    mode : "min-time" or "min-effort"; status : IPOPT's return status; success : bool;
    solve_time : [s]; end_error : |state(T) - hover at the end| of the plan's inputs flown on
    the model by an accurate integrator (DOP853, rtol 1e-10), a check of the discretization.
    """

    time: np.ndarray
    states: np.ndarray
    thrust: np.ndarray
    gamma: np.ndarray
    duration: float
    effort: float
    mode: str
    status: str
    success: bool
    solve_time: float
    end_error: float
    params: PVTOLParams
    limits: TransferLimits

    def inputs(self, t) -> np.ndarray:
        """(f, tau) at time(s) t: F and gamma interpolated linearly between the nodes (hover
        thrust outside [0, T])."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        thrust = np.interp(tt, self.time, self.thrust)
        gamma = np.interp(tt, self.time, self.gamma)
        return np.array([thrust * np.cos(gamma), self.params.arm_length * thrust * np.sin(gamma)])

    @functools.cached_property
    def node_derivatives(self) -> np.ndarray:
        """(6, N+1) state derivatives at the nodes: the model's right-hand side (eqs 1-3, the
        generated sympy model) at each node's state and inputs (computed once)."""
        from pvtol_design.model import generated, numeric

        p = numeric.open_air_param_vector(self.params, 0.0)
        f, tau = self.inputs(self.time)
        zero = np.zeros_like(f)
        return np.array([np.broadcast_to(v, f.shape) for v in
                         generated.open_air_rhs(0.0, self.states, (f, tau, zero, zero, zero), p)], dtype=float)

    def reference(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The plan as a reference to track: (states (6, n), inputs (2, n)) at times t.

        The states are the cubic Hermite interpolant of the nodes with the model's derivatives
        there (`node_derivatives`): through every node, continuously differentiable, within
        O(h^4) of the plan flown on the model (h = T / N); the inputs are `inputs`. Outside
        [0, T] both hold the end hovers.
        """
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        h = self.duration / (self.time.size - 1)
        k = np.minimum((tt / h).astype(int), self.time.size - 2)
        s = (tt - self.time[k]) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d = self.node_derivatives
        states = (h00 * self.states[:, k] + h10 * h * d[:, k] + h01 * self.states[:, k + 1] + h11 * h * d[:, k + 1])
        return states, self.inputs(tt)


def _point(name: str, value) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a pair of numbers (x, y), got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x, y


def _flat_guess(start, end, duration, params, nodes):
    from pvtol_design.model.flat import plan_point_to_point

    plan = plan_point_to_point(start, end, duration, params=params)
    t = np.linspace(0.0, duration, nodes)
    states, inputs = plan.eval(t)
    thrust = np.hypot(inputs[0], inputs[1] / params.arm_length)
    gamma = np.arctan2(inputs[1] / params.arm_length, inputs[0])
    return states, thrust, gamma


def _check_transfer(start, end, params, limits, mode, duration, intervals):
    start, end = _point("start", start), _point("end", end)
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    if not isinstance(limits, TransferLimits):
        raise TypeError(f"limits must be a TransferLimits, got {type(limits).__name__}")
    if mode not in ("min-time", "min-effort"):
        raise ValueError(f"mode must be 'min-time' or 'min-effort', got {mode!r}")
    weight = params.mass * params.gravity
    if limits.thrust_max is not None and limits.thrust_max <= weight:
        raise ValueError(f"thrust_max ({limits.thrust_max:g} N) cannot hold the vehicle: it must exceed m g = {weight:g} N")
    if mode == "min-time" and limits.thrust_max is None and limits.thrust_rate is None:
        raise ValueError(
            "a minimum-time transfer needs a thrust limit (thrust_max or thrust_rate): without one it has no minimum"
        )
    if isinstance(intervals, bool) or not isinstance(intervals, int) or intervals < 4:
        raise ValueError(f"intervals must be an integer >= 4, got {intervals!r}")
    if duration is None:
        duration = 2.0 + 2.0 * math.sqrt(math.dist(start, end))
    return start, end, float(_limit("duration", duration))


def optimize_transfer(start=(0.0, 1.0), end=(5.0, 3.0), *, params: PVTOLParams = PVTOLParams(),
                      limits: TransferLimits = TransferLimits(), mode: str = "min-time",
                      duration: float | None = None, intervals: int = 60, substeps: int = 2) -> Transfer:
    """Plan a hover-to-hover transfer within `limits` (see the module docstring).

    Parameters
    ----------
    start, end : (x, y) of the hovers [m].
    params : the vehicle.
    limits : TransferLimits.
    mode : "min-time" (`duration` is the first guess) or "min-effort" (`duration` is T).
    duration : [s]; default 2 + 2 sqrt(distance / 1 m).
    intervals : N shooting intervals (>= 4); substeps : RK4 steps per interval.

    Raises
    ------
    ValueError
        For bad input, limits that cannot hold the vehicle, a minimum-time problem without a
        thrust limit. An IPOPT failure is not raised: `success` is False and `status` says why.

    Examples
    --------
    The fastest climb from hover at (0, 1) to hover at (5, 3) within F <= 1.5 N and a
    10-degree gimbal never asks for more than the limits:

    >>> import math
    >>> plan = optimize_transfer((0, 1), (5, 3), limits=TransferLimits(thrust_max=1.5, gimbal_max=math.radians(10)))
    >>> plan.success, bool(plan.thrust.max() <= 1.5 * (1 + 1e-6))
    (True, True)
    >>> bool(abs(plan.gamma).max() <= math.radians(10) * (1 + 1e-6))
    True
    """
    import time as clock

    import casadi as ca

    from pvtol_design.controllers.nmpc import casadi_rhs

    start, end, duration = _check_transfer(start, end, params, limits, mode, duration, intervals)
    rhs, weight, arm = casadi_rhs(params), params.mass * params.gravity, params.arm_length
    opti = ca.Opti()
    s, thrust, gamma = opti.variable(6, intervals + 1), opti.variable(intervals + 1), opti.variable(intervals + 1)
    a, b = opti.variable(intervals), opti.variable(intervals)
    total = opti.variable() if mode == "min-time" else duration
    h = total / intervals
    for k in range(intervals):
        x, dt = s[:, k], h / substeps
        for j in range(substeps):  # F, gamma linear in time over the interval
            def f_of(tau_frac, k=k, j=j, dt=dt):
                tf, gf = thrust[k] + a[k] * (j + tau_frac) * dt, gamma[k] + b[k] * (j + tau_frac) * dt
                return ca.vertcat(tf * ca.cos(gf), arm * tf * ca.sin(gf))
            k1 = rhs(x, f_of(0.0))
            k2 = rhs(x + dt / 2 * k1, f_of(0.5))
            k3 = rhs(x + dt / 2 * k2, f_of(0.5))
            k4 = rhs(x + dt * k3, f_of(1.0))
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(s[:, k + 1] == x)
        opti.subject_to(thrust[k + 1] == thrust[k] + a[k] * h)
        opti.subject_to(gamma[k + 1] == gamma[k] + b[k] * h)
    _transfer_constraints(opti, s, thrust, gamma, a, b, start, end, weight, limits)
    effort = sum(h / 2 * (((thrust[k] - weight) / weight) ** 2 + gamma[k] ** 2
                          + ((thrust[k + 1] - weight) / weight) ** 2 + gamma[k + 1] ** 2) for k in range(intervals))
    guess_states, guess_thrust, guess_gamma = _flat_guess(start, end, duration, params, intervals + 1)
    opti.set_initial(s, guess_states)
    opti.set_initial(thrust, guess_thrust)
    opti.set_initial(gamma, guess_gamma)
    if mode == "min-time":
        opti.subject_to(opti.bounded(1e-3 * duration, total, 100.0 * duration))
        opti.set_initial(total, duration)
        opti.minimize(total)
    else:
        opti.minimize(effort)
    opti.solver("ipopt", {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                          "ipopt.tol": 1e-9, "ipopt.max_iter": 3000, "ipopt.bound_relax_factor": 0.0})
    began = clock.perf_counter()
    try:
        sol, success = opti.solve(), True
    except RuntimeError:
        sol, success = opti.debug, False
    elapsed = clock.perf_counter() - began
    status = opti.stats()["return_status"]
    value = lambda e: np.asarray(sol.value(e), dtype=float)  # noqa: E731
    t_total = float(value(total)) if mode == "min-time" else duration
    result = dict(time=np.linspace(0.0, t_total, intervals + 1), states=value(s).reshape(6, -1),
                  thrust=value(thrust).ravel(), gamma=value(gamma).ravel(), duration=t_total,
                  effort=float(value(effort)), mode=mode, status=status, success=success, solve_time=elapsed,
                  params=params, limits=limits)
    return Transfer(**result, end_error=_end_error(result, end, params))


def _transfer_constraints(opti, s, thrust, gamma, a, b, start, end, weight, limits) -> None:
    hover = lambda p: [p[0], 0.0, p[1], 0.0, 0.0, 0.0]  # noqa: E731
    opti.subject_to(s[:, 0] == hover(start))
    opti.subject_to(s[:, -1] == hover(end))
    opti.subject_to(thrust[0] == weight)
    opti.subject_to(thrust[-1] == weight)
    opti.subject_to(gamma[0] == 0)
    opti.subject_to(gamma[-1] == 0)
    opti.subject_to(thrust >= 0)
    if limits.thrust_max is not None:
        opti.subject_to(thrust <= limits.thrust_max)
    if limits.gimbal_max is not None:
        opti.subject_to(opti.bounded(-limits.gimbal_max, gamma, limits.gimbal_max))
    opti.subject_to(opti.bounded(-math.pi / 2, s[4, :], math.pi / 2))  # no looping manoeuvres
    if limits.thrust_rate is not None:
        opti.subject_to(opti.bounded(-limits.thrust_rate, a, limits.thrust_rate))
    if limits.gimbal_rate is not None:
        opti.subject_to(opti.bounded(-limits.gimbal_rate, b, limits.gimbal_rate))


def _end_error(result: dict, end, params: PVTOLParams) -> float:
    """|state(T) - hover at end| with the plan's (piecewise-linear F, gamma) inputs, DOP853."""
    from scipy.integrate import solve_ivp

    from pvtol_design.model import generated, numeric

    p = numeric.open_air_param_vector(params, 0.0)
    t, thrust, gamma = result["time"], result["thrust"], result["gamma"]

    def rhs(time, x):
        F, g = np.interp(time, t, thrust), np.interp(time, t, gamma)
        u = (F * math.cos(g), params.arm_length * F * math.sin(g), 0.0, 0.0, 0.0)
        return np.asarray(generated.open_air_rhs(time, x, u, p), dtype=float)

    x = np.array(result["states"][:, 0], dtype=float)
    for k in range(t.size - 1):  # interval by interval: the inputs' kinks are not smoothed over
        x = solve_ivp(rhs, (t[k], t[k + 1]), x, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    target = np.array([end[0], 0.0, end[1], 0.0, 0.0, 0.0])
    return float(np.linalg.norm(x - target))


def flat_limit_excess(start, end, duration: float, *, params: PVTOLParams = PVTOLParams(),
                      limits: TransferLimits = TransferLimits(), points: int = 2001) -> dict[str, float]:
    """Peak / limit of F, |gamma| and their rates along the flat planner's unconstrained plan
    of this duration (the C4 smoothstep), on a dense grid: above 1 the plan breaks the limit."""
    from pvtol_design.model.flat import plan_point_to_point

    plan = plan_point_to_point(_point("start", start), _point("end", end), duration, params=params)
    t = np.linspace(0.0, duration, points)
    _, inputs = plan.eval(t)
    thrust = np.hypot(inputs[0], inputs[1] / params.arm_length)
    gamma = np.arctan2(inputs[1] / params.arm_length, inputs[0])
    return limits.excess(t, thrust, gamma)


def fastest_flat_plan(start, end, *, params: PVTOLParams = PVTOLParams(), limits: TransferLimits = TransferLimits(),
                      low: float = 0.1, high: float = 3000.0, resolution: float = 1e-3) -> float:
    """The shortest duration [s] whose flat plan respects every limit, by bisection on T
    (the plan's peaks fall as T grows), to `resolution` relative."""
    def ok(duration):
        return all(v <= 1.0 for v in flat_limit_excess(start, end, duration, params=params, limits=limits).values())

    if not ok(high):
        raise ValueError(f"no flat plan of up to {high:g} s respects the limits")
    while high - low > resolution * high:
        mid = math.sqrt(low * high)
        low, high = (low, mid) if ok(mid) else (mid, high)
    return high
