"""Flying an optimized transfer on the nonlinear plant, within the actuator (issue 18, item 3).

`trajopt.optimize_transfer` plans a hover-to-hover transfer whose thrust F and gimbal angle
gamma respect the limits; this module flies that plan (`Transfer.reference`: its states
and inputs as a function of time) on the nonlinear plant of eqs 1-3 with the
thrust-vectoring actuator in the loop (`model.actuator`, F <= thrust_max, |gamma| <=
gimbal_max, |dgamma/dt| <= gimbal_rate), by one of two controllers:

- ``"tracking"``: the flat trajectory-tracking law of `controllers.tracking` (feedforward
  plus the hover LQR in flat-point coordinates, with integral action, the same gains
  `tracking.tracking_gains`), with the plan's states and inputs as its reference
  (`make_reference_tracking_controller`). Continuous; it knows no limit.
- ``"mpc"``: a tracking MPC (`TrackingMPC`), sampled every Ts: in the error coordinates
  e = s - s_ref(t), du = u - u_ref(t) it predicts with the ZOH hover model of the linear MPC
  (`mpc.mpc_design`: the same A_d, B_d, Q, R and Riccati P), minimizes
  sum e' Q e + du' R du + e_N' P e_N over N periods, and holds the linear MPC's input
  constraints on the absolute command u = u_ref + du: the inner polygon of the thrust disc,
  the gimbal cone and f >= 0 (`mpc.input_halfplanes`), and |f_k - f_(k-1)| <= thrust_rate Ts
  on successive moves. u_ref over a period is the plan's mean input over it (Simpson's rule).
  With no constraint active its first move is u_ref - K e, K the discrete LQR gain. The
  gimbal rate is a nonlinear constraint the QP does not hold: the actuator applies it.

`fly_transfer` runs either and returns a `TransferFlight`: the tracking error, the final
error, the time to within `SETTLE_RADIUS` of the end, the commands' peaks against the limits
(F_cmd and gamma_cmd before the actuator, and their rates) and the time in saturation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from pvtol_design.controllers.mpc import LIMIT_MARGIN, SLACK_CURVATURE
from pvtol_design.controllers.trajopt import Transfer
from pvtol_design.model.params import INPUTS, PVTOLParams

__all__ = ["FLY_CONTROLLERS", "TrackingMPC", "TransferFlight", "fly_transfer", "make_reference_tracking_controller",
           "make_tracking_mpc", "SETTLE_RADIUS"]

#: The controllers `fly_transfer` flies a plan with.
FLY_CONTROLLERS: tuple[str, ...] = ("tracking", "mpc")
#: Period [s] at which `fly_transfer` runs the tracking controller (a 100 Hz flight
#: computer; the continuous law with the actuator's 1 ms rate loop is stiff, and python-control
#: integrates it at ~2.5 ms per right-hand side: minutes per flight, measured).
TRACKING_PERIOD = 0.01
#: Distance [m] from the end hover within which the vehicle counts as arrived.
SETTLE_RADIUS = 0.01
#: Relative excess of a command over a limit that counts as exceeding it (the MPC holds its
#: limits with `mpc.LIMIT_MARGIN` = 1e-9 inside).
EXCESS_TOLERANCE = 1e-9
#: With a gimbal-rate limit the tracking MPC keeps f >= this fraction of m g (`MPCLimits.f_min`,
#: as the CLI's NMPC does): gamma = atan2(tau / l, f) is undefined at F = 0 (the coast of a
#: minimum-time plan), where the actuator would slew it on rounding noise, and its
#: linearization, with 1 / F, meaningless near it.
GIMBAL_RATE_MIN_THRUST = 0.05
#: `TransferFlight.thrusting_ratios` count the gimbal angle of commands of at least this
#: fraction of m g only: the direction of a near-zero thrust (the coast of a minimum-time
#: plan, where the tracking law may even ask for f < 0, gamma = 180 deg) moves the vehicle
#: by next to nothing.
THRUSTING = 0.1
#: Default tracking-MPC weights: Bryson's rule on the tracking controller's scales
#: (`tracking.DEFAULT_STATE_SCALES`, `DEFAULT_INPUT_SCALES`, in units of m g and m g l).
_STATE_SCALES = (0.05, 0.1, 0.05, 0.1, 0.05, 0.2)
_INPUT_SCALES = (0.1, 0.3)


def _check_transfer(transfer: object) -> Transfer:
    if not isinstance(transfer, Transfer):
        raise TypeError(f"transfer must be a trajopt.Transfer, got {type(transfer).__name__}")
    if not transfer.success:
        raise ValueError(f"the transfer was not solved (IPOPT: {transfer.status}): there is no plan to fly")
    return transfer


# ---------------------------------------------------------------------------------------
# the tracking controller on a sampled reference


def _flat_errors(state, ref, eps):
    """Flat-point errors (xbar, xbar', ybar, ybar', theta, thetadot) of `state` against `ref`."""
    def flat(s):
        sin, cos = math.sin(s[4]), math.cos(s[4])
        return np.array([s[0] + eps * sin, s[1] + eps * cos * s[5], s[2] + eps * cos, s[3] - eps * sin * s[5]])

    return np.concatenate([flat(state) - flat(ref), [state[4] - ref[4], state[5] - ref[5]]])


def make_reference_tracking_controller(reference: Callable, params: PVTOLParams = PVTOLParams(), *,
                                       gains=None, sample_time: float | None = None,
                                       name: str = "reference_tracking_controller"):
    """The tracking law of `controllers.tracking` with any reference: a python-control block.

    Parameters
    ----------
    reference : callable
        reference(t) -> (states (6, 1), inputs (2, 1)) of the plan at time t
        (`trajopt.Transfer.reference`).
    params : PVTOLParams
        The controller's nominal model (eps = I / (m l) of the flat point).
    gains : array_like, optional
        K (2, 8), columns `tracking.GAIN_COLUMNS`; default `tracking.tracking_gains(params)`.
    sample_time : float, optional
        Ts [s] of a sampled-data version (a flight computer): a static block, to be sampled
        every Ts by `simulate.simulate`, whose integrals q advance by the last sample's error
        times the period (forward Euler); default None, continuous.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x .. thetadot, y_d`` (y_d unused), outputs ``f, tau``, states
        ``xbar_err_int, ybar_err_int`` (start at 0; none when sampled): (f, tau) =
        u_ref - K (e, q), q' = the flat-point position errors, as
        `tracking.make_tracking_controller`.
    """
    import control as ct

    from pvtol_design.controllers.tracking import CONTROLLER_INPUTS, INTEGRAL_STATES, tracking_gains

    gain = tracking_gains(params) if gains is None else np.asarray(gains, dtype=float)
    if gain.shape != (2, 8):
        raise ValueError(f"gains must be 2 x 8 (columns xbar .. thetadot, two integrals), got {gain.shape}")
    eps = params.inertia / (params.mass * params.arm_length)

    def errors(t, u):
        states, inputs = reference(t)
        return _flat_errors(np.asarray(u, dtype=float)[:6], np.asarray(states, dtype=float)[:, 0], eps), inputs[:, 0]

    def update(t, x, u, p):
        e, _ = errors(t, u)
        return np.array([e[0], e[2]])

    def output(t, x, u, p):
        e, u_ref = errors(t, u)
        return u_ref - gain @ np.concatenate([e, x])

    if sample_time is None:
        return ct.nlsys(update, output, inputs=list(CONTROLLER_INPUTS), outputs=list(INPUTS),
                        states=list(INTEGRAL_STATES), name=name)
    memo: dict[str, Any] = {"t": None, "u": None, "q": np.zeros(2), "e": np.zeros(2), "value": None}

    def sampled(t, x, u, p):
        t, key = float(t), tuple(np.asarray(u, dtype=float).ravel())
        if memo["t"] == t and memo["u"] == key:
            return memo["value"].copy()
        if memo["t"] is None or t < memo["t"]:  # a new run
            memo["q"] = np.zeros(2)
        elif t > memo["t"]:  # the next sample: the integrals advance over the last period
            memo["q"] = memo["q"] + memo["e"] * (t - memo["t"])
        e, u_ref = errors(t, key)
        value = u_ref - gain @ np.concatenate([e, memo["q"]])
        memo.update(t=t, u=key, e=np.array([e[0], e[2]]), value=value)
        return value.copy()

    return ct.nlsys(None, sampled, inputs=list(CONTROLLER_INPUTS), outputs=list(INPUTS), name=name)


# ---------------------------------------------------------------------------------------
# the tracking MPC


class TrackingMPC:
    """The linear MPC of `design` about a moving reference (module docstring), by DAQP.

    ``command(t, state, previous=None)`` returns (f, tau) [N, N m] at a sample time t for the
    six states; `previous` is the last applied (f, tau) (for the thrust-rate limit; default
    the plan's input at t). Set up once; each step changes only the linear cost and the bounds.
    """

    INF = 1e30

    def __init__(self, design, reference: Callable) -> None:
        import daqp

        from pvtol_design.controllers.mpc import input_halfplanes, prediction_matrices

        self.design, self.reference = design, reference
        n_h = design.horizon
        self.phi, self.gamma = prediction_matrices(design)
        q_bar = np.kron(np.eye(n_h), design.q)
        q_bar[-6:, -6:] = design.p
        self.hessian = 2.0 * (self.gamma.T @ q_bar @ self.gamma + np.kron(np.eye(n_h), design.r))
        self.linear = 2.0 * self.gamma.T @ q_bar @ self.phi
        self.g, self.h = input_halfplanes(design)
        rows = [np.kron(np.eye(n_h), self.g)]
        rate = design.limits.thrust_rate
        self.step = None if rate is None else rate * design.sample_time
        if self.step is not None:
            diff = np.eye(n_h) - np.eye(n_h, k=-1)  # f_j - f_(j-1)
            rows.append(np.kron(diff, [[1.0, 0.0]]))
        gimbal_rate = design.limits.gimbal_rate
        self.gimbal_step = None if gimbal_rate is None else gimbal_rate * design.sample_time * (1.0 - LIMIT_MARGIN)
        self.n_s = 0 if gimbal_rate is None else n_h  # slacks of the soft gimbal-rate rows
        self.a = np.hstack([np.vstack(rows), np.zeros((sum(r.shape[0] for r in rows), self.n_s))])
        hessian = np.zeros((2 * n_h + self.n_s,) * 2)
        hessian[:2 * n_h, :2 * n_h] = self.hessian
        hessian[2 * n_h:, 2 * n_h:] = 2.0 * SLACK_CURVATURE * np.eye(self.n_s)
        self.hessian = hessian
        self.model = daqp.Model()
        self.started = False
        self.last: dict[str, Any] = {}

    def reset(self) -> None:
        self.started = False

    def __deepcopy__(self, memo) -> "TrackingMPC":
        # `closed_loop` copies the block, whose solver workspace cannot be copied: the copy
        # runs the same solver (as `mpc_block.MPCInfo`)
        return self

    def _reference_moves(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(state at t (6,), the plan's mean inputs over each predicted period about hover (N, 2))."""
        d = self.design
        ts, n_h = d.sample_time, d.horizon
        starts = t + ts * np.arange(n_h)
        u = [self.reference(starts + frac * ts)[1] for frac in (0.0, 0.5, 1.0)]
        mean = (u[0] + 4.0 * u[1] + u[2]) / 6.0  # Simpson's rule (2, N)
        mean[0] -= d.params.mass * d.params.gravity
        return np.asarray(self.reference(t)[0], dtype=float)[:, 0], mean.T

    def _gimbal_rate_rows(self, v_ref: np.ndarray, previous) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """|gamma_j - gamma_(j-1)| <= gimbal_rate Ts, gamma linearized about the reference:
        gamma_j ~ gamma_ref_j + (cos(gamma_ref_j) dtau_j / l - sin(gamma_ref_j) df_j) / F_ref_j,
        gamma_(-1) the last applied command's (the plan's gamma at t without one)."""
        d = self.design
        n_h, arm = d.horizon, d.params.arm_length
        # about the plan's input with f >= f_min (the plan may coast at F = 0, the MPC may not)
        f_ref = np.maximum(v_ref[:, 0] + d.params.mass * d.params.gravity, d.limits.f_min)
        t_ref = v_ref[:, 1] / arm
        thrust, gamma = np.hypot(f_ref, t_ref), np.arctan2(t_ref, f_ref)
        lin = np.zeros((n_h, 2 * n_h))  # gamma_j - gamma_ref_j = lin_j . du
        lin[np.arange(n_h), 2 * np.arange(n_h)] = -np.sin(gamma) / thrust
        lin[np.arange(n_h), 2 * np.arange(n_h) + 1] = np.cos(gamma) / (thrust * arm)
        last, last_thrust = gamma[0], thrust[0]
        if previous is not None:
            last = math.atan2(float(previous[1]) / arm, float(previous[0]))
            last_thrust = math.hypot(float(previous[0]), float(previous[1]) / arm)
        rows = lin - np.vstack([np.zeros(2 * n_h), lin[:-1]])
        shift = np.diff(np.concatenate([[last], gamma]))
        low, high = -self.gimbal_step - shift, self.gimbal_step - shift
        if last_thrust < 0.5 * d.limits.f_min:  # no thrust before (a first step at F = 0): no gamma to rate-limit
            low[0], high[0] = -self.INF, self.INF
        return rows, low, high

    def command(self, t: float, state, previous=None) -> np.ndarray:
        from pvtol_design.controllers.mpc import DAQP_SETTINGS, MPCSolveError, clip_to_limits

        d = self.design
        s_ref, v_ref = self._reference_moves(float(t))
        e0 = np.asarray(state, dtype=float).reshape(6) - s_ref
        upper = [(self.h - self.g @ v).ravel() for v in v_ref]
        upper, lower = np.concatenate(upper), np.full(sum(u.size for u in upper), -self.INF)
        if self.step is not None:
            f_ref = v_ref[:, 0] + d.params.mass * d.params.gravity
            last = f_ref[0] if previous is None else float(np.asarray(previous, dtype=float)[0])
            shift = np.diff(np.concatenate([[last], f_ref]))  # f_j - f_(j-1) = df_j - df_(j-1) + shift_j
            upper, lower = np.concatenate([upper, self.step - shift]), np.concatenate([lower, -self.step - shift])
        a = self.a
        if self.gimbal_step is not None:  # rows du - s <= high, rows du + s >= low, s >= 0
            rows, low, high = self._gimbal_rate_rows(v_ref, previous)
            eye, inf = np.eye(self.n_s), np.full(self.n_s, self.INF)
            a = np.vstack([a, np.hstack([rows, -eye]), np.hstack([rows, eye])])
            upper, lower = np.concatenate([upper, high, inf]), np.concatenate([lower, -inf, low])
        n_v = 2 * d.horizon
        bu = np.concatenate([np.full(n_v + self.n_s, self.INF), upper])
        bl = np.concatenate([np.full(n_v, -self.INF), np.zeros(self.n_s), lower])
        f = np.concatenate([self.linear @ e0, np.full(self.n_s, d.soft_penalty)])
        if not self.started or self.gimbal_step is not None:  # new rows: a fresh setup
            self.model = type(self.model)()
            self.model.setup(self.hessian, f, a, bu, bl)
            self.model.settings = {**self.model.settings, **DAQP_SETTINGS}
            self.started = True
        else:
            self.model.update(f=f, bupper=bu, blower=bl)
        w, _, flag, info = self.model.solve()
        self.last = {"flag": int(flag), "iterations": int(info["iterations"])}
        if int(flag) not in (1, 2):
            text = np.array2string(np.asarray(state, dtype=float), precision=6)
            raise MPCSolveError(f"tracking MPC: the QP was not solved (DAQP exit flag {int(flag)}) at t = {t:.6g} s, "
                                f"state {text}")
        move = v_ref[0] + np.asarray(w, dtype=float)[:2]
        return clip_to_limits(d, (move[0] + d.params.mass * d.params.gravity, move[1]))


def make_tracking_mpc(transfer: Transfer, *, sample_time: float = 0.05, horizon: int = 20, state_weight=None,
                      input_weight=None, name: str = "tracking_mpc"):
    """The tracking MPC of `transfer` as a static python-control block, to be sampled every Ts.

    The limits are the transfer's thrust_max, gimbal_max and thrust_rate (the latter on the
    vertical component f, as the linear MPC's `MPCLimits.thrust_rate`); default weights
    Bryson's rule on the tracking controller's scales. The block carries the `TrackingMPC`
    as ``block.tracking_mpc``. Each evaluation at a later time is one sample (the previous
    command is the last move); a time earlier than the last starts a new run.
    """
    import control as ct

    from pvtol_design.controllers.algorithms import CONTROLLER_INPUTS
    from pvtol_design.controllers.mpc import MPCLimits, mpc_design

    transfer = _check_transfer(transfer)
    prm, lim = transfer.params, transfer.limits
    weight = prm.mass * prm.gravity
    q = np.diag([1.0 / s**2 for s in _STATE_SCALES]) if state_weight is None else state_weight
    r = (np.diag([1.0 / (_INPUT_SCALES[0] * weight) ** 2, 1.0 / (_INPUT_SCALES[1] * weight * prm.arm_length) ** 2])
         if input_weight is None else input_weight)
    limits = MPCLimits(thrust_max=lim.thrust_max, gimbal_max=lim.gimbal_max, thrust_rate=lim.thrust_rate,
                       gimbal_rate=lim.gimbal_rate,
                       f_min=0.0 if lim.gimbal_rate is None else GIMBAL_RATE_MIN_THRUST * weight)
    design = mpc_design(prm, sample_time=sample_time, horizon=horizon, state_weight=q, input_weight=r, limits=limits)
    mpc = TrackingMPC(design, transfer.reference)
    memo: dict[str, Any] = {"t": None, "u": None, "value": None, "previous": None}

    def output(t, x, u, p):
        t, key = float(t), tuple(np.asarray(u, dtype=float).ravel())
        if memo["t"] == t and memo["u"] == key:
            return memo["value"].copy()
        if memo["t"] is None or t < memo["t"]:
            memo["previous"] = None
            mpc.reset()
        elif t > memo["t"]:
            memo["previous"] = memo["value"]
        value = mpc.command(t, key[:6], previous=memo["previous"])
        memo.update(t=t, u=key, value=value)
        return value.copy()

    block = ct.nlsys(None, output, inputs=list(CONTROLLER_INPUTS), outputs=list(INPUTS), name=name)
    block.tracking_mpc = mpc
    return block


# ---------------------------------------------------------------------------------------
# the flight and its report


@dataclass(frozen=True, eq=False)
class TransferFlight:
    """A flown transfer (`fly_transfer`).

    Attributes
    ----------
    controller : "tracking" or "mpc"
    status : the run's status ("ok", "diverged", ...; `simulate.simulate`)
    max_position_error : max over the run of |(x, y) - (x_ref, y_ref)| [m]
    final_error : |(x, y) - end| at the last sample [m]
    settle_time : first time after which |(x, y) - end| <= `SETTLE_RADIUS` to the end of the
        run [s] (None: not reached)
    command_ratios : peak / limit of the commands before the actuator: ``thrust_max`` (F_cmd),
        ``gimbal_max`` (|gamma_cmd|), ``thrust_rate`` and ``gimbal_rate`` (their rates: the
        change between successive commands over the controller's period)
    thrusting_ratios : the same, the gimbal angle and rate counted only for commands of
        F_cmd >= `THRUSTING` m g
    exceeded : the limits some command exceeded by more than `EXCESS_TOLERANCE` relative
        (`command_ratios`)
    saturation_time : time [s] during which the actuator clipped (any of its flags)
    response : the `simulate.PVTOLResponse`
    """

    controller: str
    status: str
    max_position_error: float
    final_error: float
    settle_time: float | None
    command_ratios: dict
    thrusting_ratios: dict
    exceeded: tuple
    saturation_time: float
    response: Any

    def to_dict(self) -> dict:
        return {"controller": self.controller, "status": self.status,
                "max_position_error": self.max_position_error, "final_error": self.final_error,
                "settle_time": self.settle_time, "command_ratios": dict(self.command_ratios),
                "thrusting_ratios": dict(self.thrusting_ratios),
                "exceeded": list(self.exceeded), "saturation_time": self.saturation_time}


def settle_time(t: np.ndarray, distance: np.ndarray, radius: float = SETTLE_RADIUS) -> float | None:
    """First time after which `distance` stays <= `radius` to the end (None: it does not end there)."""
    outside = np.flatnonzero(np.asarray(distance) > radius)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == t.size - 1:
        return None
    return float(t[outside[-1] + 1])


def _command_ratios(response, transfer: Transfer, period: float, *, thrusting: bool = False) -> dict:
    """Peak / limit of the commands; `thrusting`: the gimbal angle and its rate only where
    F_cmd (and, for a rate, the sample before) is at least `THRUSTING` m g."""
    lim = transfer.limits
    thrust, gamma = response.signal("F_cmd"), response.signal("gamma_cmd")
    step = max(1, int(round(period / (response.time[1] - response.time[0])))) if response.time.size > 1 else 1
    thrust, gamma = thrust[::step], gamma[::step]  # one value per command (held over its period)
    keep = thrust >= THRUSTING * transfer.params.mass * transfer.params.gravity if thrusting else np.ones(thrust.size, bool)
    pair = keep[1:] & keep[:-1]

    def peak(values):
        return float(np.max(values)) if values.size else 0.0

    peaks = {"thrust_max": peak(thrust), "gimbal_max": peak(np.abs(gamma[keep])),
             "thrust_rate": peak(np.abs(np.diff(thrust))) / period,
             "gimbal_rate": peak(np.abs(np.diff(gamma))[pair]) / period}
    return {name: value / getattr(lim, name) for name, value in peaks.items() if getattr(lim, name) is not None}


def fly_transfer(transfer: Transfer, controller: str = "tracking", *, hold: float = 5.0, dt: float = 0.01,
                 sample_time: float = 0.05, horizon: int = 20, plant_params: PVTOLParams | None = None,
                 rtol: float = 1e-8, atol: float = 1e-10) -> TransferFlight:
    """Fly `transfer` on the nonlinear plant with the actuator's limits in the loop.

    Parameters
    ----------
    transfer : trajopt.Transfer
        A solved plan (its ``limits`` are the actuator's F, gamma and gimbal-rate limits).
    controller : {"tracking", "mpc"}
        Module docstring.
    hold : float
        Time [s] flown after the plan's end, holding the end hover.
    dt : float
        Output spacing [s].
    sample_time, horizon
        The tracking MPC's Ts [s] and N.
    plant_params : PVTOLParams, optional
        The simulated vehicle (default the plan's).
    rtol, atol
        Integration tolerances (`simulate.simulate`).
    """
    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.simulate import simulate

    transfer = _check_transfer(transfer)
    if controller not in FLY_CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(FLY_CONTROLLERS)}, got {controller!r}")
    if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not math.isfinite(hold) or hold < 0:
        raise ValueError(f"hold must be a finite number >= 0, got {hold!r}")
    period = TRACKING_PERIOD if controller == "tracking" else sample_time
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0) or abs(period / dt - round(period / dt)) > 1e-9:
        raise ValueError(f"dt must be a finite number > 0 that divides the controller's period {period:g} s, got {dt!r}")
    lim = transfer.limits
    spec = ActuatorSpec(thrust_max=lim.thrust_max, gimbal_max=lim.gimbal_max, gimbal_rate=lim.gimbal_rate)
    start = transfer.states[:, 0]
    common = dict(plant=make_plant(transfer.params if plant_params is None else plant_params),
                  x0=tuple(float(v) for v in start), y_d=float(transfer.states[2, -1]),
                  t_final=transfer.duration + float(hold), dt=dt, rtol=rtol, atol=atol, actuator=spec,
                  theta_bound=math.pi)
    if controller == "tracking":
        block = make_reference_tracking_controller(transfer.reference, transfer.params, sample_time=period)
    else:
        block = make_tracking_mpc(transfer, sample_time=sample_time, horizon=horizon)
    response = simulate(block, sample_time=period, **common)
    return _flight_report(controller, transfer, response, period, dt)


def _flight_report(controller: str, transfer: Transfer, response, period: float, dt: float) -> TransferFlight:
    t = np.asarray(response.time, dtype=float)
    ref, _ = transfer.reference(t)
    x, y = response.signal("x"), response.signal("y")
    end = transfer.states[[0, 2], -1]
    to_end = np.hypot(x - end[0], y - end[1])
    ratios = _command_ratios(response, transfer, period)
    flags = [response.signal(name) for name in ("F_saturated", "gamma_saturated", "rate_saturated")
             if name in response.extra_outputs]
    clipped = np.any(np.vstack(flags) > 0.5, axis=0) if flags else np.zeros(t.size, bool)
    return TransferFlight(
        controller=controller, status=response.status,
        max_position_error=float(np.max(np.hypot(x - ref[0], y - ref[2]))), final_error=float(to_end[-1]),
        settle_time=settle_time(t, to_end), command_ratios=ratios,
        thrusting_ratios=_command_ratios(response, transfer, period, thrusting=True),
        exceeded=tuple(name for name, r in ratios.items() if r > 1.0 + EXCESS_TOLERANCE),
        saturation_time=float(np.count_nonzero(clipped) * dt), response=response,
    )
