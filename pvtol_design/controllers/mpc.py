"""Linear model predictive control within the thrust and gimbal limits (issue 18, item 1).

Every Ts the controller solves one quadratic program, set up once and warm-started; only
the initial state and a few bounds change from one step to the next. Two solvers: DAQP
(default; the QP condensed to the moves, a dual active-set method that is exact at each
step, so the limits hold to rounding) and OSQP (the sparse QP in states and moves, ADMM to
its tolerances). `benchmarks/mpc.py` measures both against python-control's
`create_mpc_iosystem`.

Model
    The hover linearization of the sympy model (`numeric.open_air_linearization`, with the
    plant's viscous drag c), discretized by a zero-order hold at Ts. States are deviations
    from hover at y_d, z = s - (0, 0, y_d, 0, 0, 0); inputs are v = (f - m g, tau).
Cost
    sum_{k<N} z_k' Q z_k + v_k' R v_k + z_N' P z_N with P from the discrete Riccati equation,
    so that with no active constraint the first move is the discrete LQR's, -K z_0; plus
    rho s + c s^2 on the slack s of each soft state limit (`SLACK_CURVATURE`).
Constraints (on every predicted move; inputs hard, states soft)
    - thrust magnitude F = hypot(f, tau / l) <= thrust_max, as the inner polygon of the
      thrust disc: the arc of the feasible sector is replaced by `sides` chords (whole circle
      when the gimbal is free), so a command satisfying it never exceeds thrust_max;
    - gimbal |gamma| <= gimbal_max, exactly, as |tau / l| <= f tan(gimbal_max);
    - f >= f_min >= 0 (the thruster pushes, never pulls);
    - thrust rate: |f_k - f_{k-1}| <= thrust_rate Ts, f_{-1} the last applied command;
    - gimbal rate |gamma_k - gamma_{k-1}| <= gimbal_rate Ts (DAQP only): on the move that is
      applied, exactly, since gamma_{-1} is known and gamma_0 in [a, b] is the pair of
      half-planes f tan(a) <= tau / l <= f tan(b); on the later, predicted moves by the hover
      linearization of the angle, |tau_k - tau_{k-1}| <= l m g gimbal_rate Ts;
    - optional soft state limits |theta| <= theta_max and y >= y_min (a floor), with slack
      variables under an exact (L1) penalty, so that a disturbed state never leaves the QP
      infeasible while the constraints hold whenever they can.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from pvtol_design.controllers.names import mpc_info  # noqa: F401 (re-exported)
from pvtol_design.model import numeric
from pvtol_design.model.params import PVTOLParams, check_drag

__all__ = [
    "MPCLimits",
    "MPCDesign",
    "LinearMPC",
    "MPCSolveError",
    "MPC_SOLVERS",
    "MPC_SOLVER_SETTINGS",
    "clip_to_limits",
    "gimbal_rate_rows",
    "input_halfplanes",
    "positive_or_none",
    "mpc_design",
    "mpc_info",
    "prediction_matrices",
]

#: OSQP settings of the controller: tight enough that the unconstrained first move equals
#: the discrete LQR's to 1e-8 (polishing makes an inactive-set solution exact to rounding).
MPC_SOLVER_SETTINGS: dict[str, Any] = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=20000, polishing=True,
                                           verbose=False, warm_starting=True)

_THETA, _Y = 4, 2
#: Curvature c of the soft limits' penalty rho s + c s^2 on each slack s >= 0: the
#: quadratic term keeps the condensed QP's Hessian positive definite (DAQP needs it) and its
#: active set non-degenerate where a soft limit is just active (at c = 1e-2 DAQP cycled there
#: with a horizon of 40: measured); it changes nothing while the limits can hold (s = 0).
SLACK_CURVATURE = 1.0
#: Relative margin by which the MPCs hold F and gamma inside their limits, so that a command
#: at a limit (the solvers' feasibility tolerances are 1e-10) never trips the actuator's
#: strict saturation test: the actuator never clips an MPC's command.
LIMIT_MARGIN = 1e-9
#: DAQP settings of the condensed QP: constraints added to the working set once violated by
#: 1e-9 (DAQP's default 1e-6 let the thrust exceed its limit by 2e-7 relative: measured; at
#: 1e-10 it cycled on a degenerate vertex of the climb). `clip_to_limits` takes care of the rest.
DAQP_SETTINGS: dict[str, Any] = {"primal_tol": 1e-9}
#: Settings of the cold restarts after DAQP cycles: first the same, then a coarser pivot
#: tolerance (a horizon of 40 on the limited climb cycled twice at the defaults: measured).
DAQP_RETRIES: tuple[dict[str, Any], ...] = ({}, {"primal_tol": 1e-8, "pivot_tol": 1e-6})


def positive_or_none(name: str, value: object, *, allow_none: bool = True) -> float | None:
    """`value` as a float if it is a finite number > 0 (None passes when `allow_none`);
    TypeError for a non-number, ValueError otherwise, naming `name` (the limits' check)."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value:g}")
    return value


_positive = positive_or_none


@dataclass(frozen=True)
class MPCLimits:
    """The limits the MPC respects by construction.

    Attributes
    ----------
    thrust_max : float or None
        Largest thrust magnitude F [N]; None: unlimited.
    gimbal_max : float or None
        Largest |gamma| [rad], below pi/2; None: unlimited.
    f_min : float
        Smallest vertical thrust component f [N], >= 0 (default 0: the thruster only pushes).
    thrust_rate : float or None
        Largest |df/dt| [N/s] as a limit on successive moves (|f_k - f_{k-1}| <= rate Ts).
    gimbal_rate : float or None
        Largest |dgamma/dt| [rad/s] as a limit on successive moves: exact in the nonlinear MPC
        (`nmpc.NMPC`); in `LinearMPC` (DAQP) exact on the applied move, linearized about hover
        on the predicted ones (module docstring). Both need f_min > 0: at zero thrust the
        angle is undefined, and the next move could start from any.
    theta_max : float or None
        Soft limit on |theta| [rad] over the horizon.
    y_min : float or None
        Soft floor on y [m] over the horizon.
    sides : int
        Chords of the inner polygon of the thrust disc (>= 4).

    Examples
    --------
    >>> import math
    >>> limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10))
    >>> normals, bounds = limits.polygon()
    >>> len(bounds)  # one chord per side of the arc within the gimbal cone
    16
    >>> bool(bounds.max() < 1.5)  # an inner polygon: a command on it never exceeds F_max
    True
    """

    thrust_max: float | None = None
    gimbal_max: float | None = None
    f_min: float = 0.0
    thrust_rate: float | None = None
    gimbal_rate: float | None = None
    theta_max: float | None = None
    y_min: float | None = None
    sides: int = 16

    def __post_init__(self) -> None:
        for name in ("thrust_max", "gimbal_max", "thrust_rate", "gimbal_rate", "theta_max"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.gimbal_max is not None and self.gimbal_max >= math.pi / 2:
            raise ValueError(f"gimbal_max must be below pi/2 rad, got {self.gimbal_max:g}")
        f_min = self.f_min
        if isinstance(f_min, bool) or not isinstance(f_min, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(f_min)) or f_min < 0:
            raise ValueError(f"f_min must be a finite number >= 0, got {f_min!r}")
        object.__setattr__(self, "f_min", float(f_min))
        if self.y_min is not None:
            if isinstance(self.y_min, bool) or not math.isfinite(float(self.y_min)):
                raise ValueError(f"y_min must be a finite number, got {self.y_min!r}")
            object.__setattr__(self, "y_min", float(self.y_min))
        if isinstance(self.sides, bool) or not isinstance(self.sides, int) or self.sides < 4:
            raise ValueError(f"sides must be an integer >= 4, got {self.sides!r}")
        if self.thrust_max is not None and self.f_min >= self.thrust_max:
            raise ValueError(f"f_min ({self.f_min:g} N) must be below thrust_max ({self.thrust_max:g} N)")

    def polygon(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows (a, b) of a [f, tau/l] <= b: the inner polygon of the thrust disc (its chords),
        cut by the gimbal cone when `gimbal_max` is set; empty without a thrust limit."""
        if self.thrust_max is None:
            return np.zeros((0, 2)), np.zeros(0)
        half = self.gimbal_max if self.gimbal_max is not None else math.pi
        edges = np.linspace(-half, half, self.sides + 1)
        mid, width = 0.5 * (edges[1:] + edges[:-1]), edges[1] - edges[0]
        normals = np.column_stack([np.cos(mid), np.sin(mid)])
        return normals, np.full(mid.size, self.thrust_max * math.cos(width / 2))


@dataclass(frozen=True)
class MPCDesign:
    """The QP's data: the ZOH hover model at Ts, the weights, the Riccati terminal cost."""

    params: PVTOLParams
    sample_time: float
    horizon: int
    a: np.ndarray
    b: np.ndarray
    q: np.ndarray
    r: np.ndarray
    p: np.ndarray
    k: np.ndarray
    drag: float = 0.0
    limits: MPCLimits = field(default_factory=MPCLimits)
    soft_penalty: float = 1e4


def _zoh(a: np.ndarray, b: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a * ts, b * ts
    e = scipy.linalg.expm(block)
    return e[:n, :n], e[:n, n:]


def mpc_design(params: PVTOLParams = PVTOLParams(), *, sample_time: float = 0.05, horizon: int = 20,
               state_weight=None, input_weight=None, limits: MPCLimits | None = None, drag: float = 0.0,
               soft_penalty: float = 1e4) -> MPCDesign:
    """The linear MPC's problem data (see the module docstring).

    Parameters
    ----------
    params : PVTOLParams
        The vehicle (the controller's nominal model).
    sample_time : float
        Ts [s], > 0.
    horizon : int
        N >= 1 predicted moves.
    state_weight, input_weight
        Q (6x6) and R (2x2), or their diagonals, symmetric, Q >= 0, R > 0 (as the LQR's;
        default the LQR's defaults, `lqr.check_weights`).
    limits : MPCLimits
        The constraints (default none: the MPC is then the discrete LQR).
    drag : float
        Viscous drag c of the prediction model [N s/m].
    soft_penalty : float
        Weight of the L1 penalty on the state-limit slacks (an exact penalty when it exceeds
        the constraints' multipliers).

    Examples
    --------
    Without limits the MPC is the discrete LQR of the zero-order-hold model:

    >>> import control as ct
    >>> import numpy as np
    >>> design = mpc_design(sample_time=0.05, horizon=20)
    >>> design.a.shape, design.b.shape
    ((6, 6), (6, 2))
    >>> bool(np.allclose(design.k, ct.dlqr(design.a, design.b, design.q, design.r)[0]))
    True
    """
    from pvtol_design.controllers.lqr import check_weights

    ts = _positive("sample_time", sample_time, allow_none=False)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
    q, r = check_weights(state_weight, input_weight)
    limits = MPCLimits() if limits is None else limits
    if not isinstance(limits, MPCLimits):
        raise TypeError(f"limits must be an MPCLimits, got {type(limits).__name__}")
    weight = params.mass * params.gravity
    if limits.thrust_max is not None and limits.thrust_max <= weight:
        raise ValueError(f"thrust_max ({limits.thrust_max:g} N) cannot hold the vehicle: it must exceed m g = {weight:g} N")
    if limits.f_min >= weight:
        raise ValueError(f"f_min ({limits.f_min:g} N) must be below m g = {weight:g} N (hover)")
    drag = check_drag(drag)
    a_c, b_c = numeric.open_air_linearization(params, drag)
    a, b = _zoh(a_c, b_c[:, :2], ts)
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return MPCDesign(params, ts, int(horizon), a, b, q, r, p, k, drag, limits,
                     float(_positive("soft_penalty", soft_penalty, allow_none=False)))


class MPCSolveError(RuntimeError):
    """The QP of one MPC step failed (its status, the state and the time are in the message)."""


def input_halfplanes(design: MPCDesign) -> tuple[np.ndarray, np.ndarray]:
    """Rows (G, h) of G v <= h on one move v = (f - m g, tau): the inner polygon of the thrust
    disc, the gimbal cone |tau / l| <= f tan(gimbal_max) and f >= f_min."""
    lim, weight, arm = design.limits, design.params.mass * design.params.gravity, design.params.arm_length
    normals, bounds = lim.polygon()
    bounds = bounds * (1.0 - LIMIT_MARGIN)
    if lim.gimbal_max is not None:
        tg = math.tan(lim.gimbal_max * (1.0 - LIMIT_MARGIN))
        normals = np.vstack([normals, [[-tg, 1.0], [-tg, -1.0]]])
        bounds = np.concatenate([bounds, [0.0, 0.0]])
    normals = np.vstack([normals, [[-1.0, 0.0]]])  # -f <= -f_min
    bounds = np.concatenate([bounds, [-lim.f_min]])
    # a . (v_f + m g, v_tau / l) <= b  <=>  (a_f, a_t / l) . v <= b - a_f m g
    return np.column_stack([normals[:, 0], normals[:, 1] / arm]), bounds - normals[:, 0] * weight


def clip_to_limits(design: MPCDesign, command) -> np.ndarray:
    """(f, tau) moved onto the MPC's limits where the solver left it outside by its
    feasibility tolerance (1e-10): f >= f_min, then |tau/l| <= f tan(gimbal_max), then
    F <= thrust_max (both with `LIMIT_MARGIN`). With the thruster off (f = f_min = 0) the
    torque is then exactly 0, not rounding noise at a 90-degree gimbal angle."""
    lim, arm = design.limits, design.params.arm_length
    f, t = max(float(command[0]), lim.f_min), float(command[1]) / arm
    if lim.gimbal_max is not None:
        reach = f * math.tan(lim.gimbal_max * (1.0 - LIMIT_MARGIN))
        t = min(max(t, -reach), reach)
    if lim.thrust_max is not None:
        scale = lim.thrust_max * (1.0 - LIMIT_MARGIN) / max(math.hypot(f, t), 1e-300)
        if scale < 1.0:
            f, t = f * scale, t * scale
    return np.array([f, t * arm])


def prediction_matrices(design: MPCDesign) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the stacked predictions z_1..z_N = Phi z_0 + Gamma v (v = v_0..v_{N-1})."""
    a, b, horizon = design.a, design.b, design.horizon
    phi = np.zeros((6 * horizon, 6))
    gamma = np.zeros((6 * horizon, 2 * horizon))
    power = np.eye(6)
    for k in range(horizon):
        impulse = power @ b  # A^k B: from move j to state j + k + 1
        for j in range(horizon - k):
            gamma[6 * (j + k):6 * (j + k + 1), 2 * j:2 * j + 2] = impulse
        power = a @ power
        phi[6 * k:6 * (k + 1)] = power
    return phi, gamma


def _rate_step(design: MPCDesign) -> float | None:
    rate = design.limits.thrust_rate
    return None if rate is None else rate * design.sample_time


def _last_move(design: MPCDesign, previous) -> float:
    return 0.0 if previous is None else float(np.asarray(previous, dtype=float)[0]) - design.params.mass * design.params.gravity


def gimbal_rate_rows(design: MPCDesign, previous) -> tuple[np.ndarray, np.ndarray]:
    """Rows (G, h) of G v_0 <= h on the first move v_0 = (f - m g, tau): its gimbal angle within
    gimbal_rate Ts (less `LIMIT_MARGIN`) of the last applied command's (`previous`; hover when
    None), exactly: gamma in [a, b] <=> f tan(a) <= tau / l <= f tan(b) for f >= 0. A bound
    beyond +-pi/2 holds for every f >= 0: its row is 0 <= 1."""
    p = design.params
    weight, arm = p.mass * p.gravity, p.arm_length
    f_prev, tau_prev = (weight, 0.0) if previous is None else (float(previous[0]), float(previous[1]))
    gamma = math.atan2(tau_prev / arm, f_prev)
    step = design.limits.gimbal_rate * design.sample_time * (1.0 - LIMIT_MARGIN)
    rows, bounds = np.zeros((2, 2)), np.ones(2)
    for i, (edge, sign) in enumerate(((gamma + step, 1.0), (gamma - step, -1.0))):
        if abs(edge) < math.pi / 2:  # sign (tau / l - f tan(edge)) <= 0
            tg = math.tan(edge)
            rows[i] = sign * np.array([-tg, 1.0 / arm])
            bounds[i] = sign * tg * weight
    return rows, bounds


class _CondensedQP:
    """The QP in the moves (and slacks) only, solved by DAQP's dual active-set method.

    Variables w = (v_0 .. v_{N-1}, slacks); the slacks of the soft state limits carry the
    exact L1 penalty plus the quadratic term of `SLACK_CURVATURE`.
    """

    INF = 1e30

    def __init__(self, design: MPCDesign, settings: dict[str, Any] | None) -> None:
        import daqp

        d, horizon = design, design.horizon
        self.design = d
        self.phi, self.gamma = prediction_matrices(d)
        q_bar = np.kron(np.eye(horizon), d.q)
        q_bar[-6:, -6:] = d.p
        self.soft = [(name, value) for name, value in (("theta", d.limits.theta_max), ("y", d.limits.y_min))
                     if value is not None]
        n_v, n_s = 2 * horizon, len(self.soft) * horizon
        self.n_v, self.n_s = n_v, n_s
        hessian = np.zeros((n_v + n_s, n_v + n_s))
        hessian[:n_v, :n_v] = 2.0 * (self.gamma.T @ q_bar @ self.gamma + np.kron(np.eye(horizon), d.r))
        hessian[n_v:, n_v:] = 2.0 * SLACK_CURVATURE * np.eye(n_s)
        self.linear = 2.0 * self.gamma.T @ q_bar @ self.phi
        self.cost = np.concatenate([np.zeros(n_v), np.full(n_s, d.soft_penalty)])
        self._rows(d)
        self.model = daqp.Model()
        self.settings = {**DAQP_SETTINGS, **(settings or {})}
        self.hessian = hessian
        self.started = False

    def _rows(self, d: MPCDesign) -> None:
        horizon, n_v, n_s = d.horizon, self.n_v, self.n_s
        g, h = input_halfplanes(d)
        rows, upper, lower = [], [], []
        for k in range(horizon):
            block = np.zeros((g.shape[0], n_v + n_s))
            block[:, 2 * k:2 * k + 2] = g
            rows.append(block)
            upper.append(h)
            lower.append(np.full(h.size, -self.INF))
        step = _rate_step(d)
        self.rate_row = None
        if step is not None:
            block = np.zeros((horizon, n_v + n_s))
            for k in range(horizon):
                block[k, 2 * k] = 1.0
                if k:
                    block[k, 2 * (k - 1)] = -1.0
            self.rate_row = sum(r.shape[0] for r in rows)
            rows.append(block)
            upper.append(np.full(horizon, step))
            lower.append(np.full(horizon, -step))
        self.gimbal_row = None
        if d.limits.gimbal_rate is not None:  # two rows on v_0 (set each step), then |dtau| on the rest
            self.gimbal_row = sum(r.shape[0] for r in rows)
            block = np.zeros((2 + 2 * (horizon - 1), n_v + n_s))
            bound = d.params.arm_length * d.params.mass * d.params.gravity * d.limits.gimbal_rate * d.sample_time
            for k in range(1, horizon):
                block[2 * k, 2 * k + 1], block[2 * k, 2 * k - 1] = 1.0, -1.0
                block[2 * k + 1] = -block[2 * k]
            rows.append(block)
            upper.append(np.concatenate([np.ones(2), np.full(2 * (horizon - 1), bound)]))
            lower.append(np.full(2 + 2 * (horizon - 1), -self.INF))
        self.soft_rows = []
        for j, (name, value) in enumerate(self.soft):
            index = _THETA if name == "theta" else _Y
            block = np.zeros((horizon, n_v + n_s))
            block[:, :n_v] = self.gamma[index::6]
            block[:, n_v + j * horizon:n_v + (j + 1) * horizon] = np.eye(horizon)
            self.soft_rows.append((sum(r.shape[0] for r in rows), index, name, value))
            rows.append(block)  # z + s >= -theta_max (theta) or y_dev + s >= y_min - y_d (floor)
            upper.append(np.full(horizon, self.INF))
            lower.append(np.full(horizon, -value if name == "theta" else 0.0))
            if name == "theta":
                block = block.copy()
                block[:, n_v + j * horizon:n_v + (j + 1) * horizon] = -np.eye(horizon)
                rows.append(block)  # theta - s <= theta_max
                upper.append(np.full(horizon, value))
                lower.append(np.full(horizon, -self.INF))
        self.a = np.vstack(rows) if rows else np.zeros((0, n_v + n_s))
        self.upper0, self.lower0 = np.concatenate(upper), np.concatenate(lower)

    def reset(self) -> None:
        self.started = False  # the next solve sets the workspace up afresh: no working set kept

    def solve(self, z0: np.ndarray, y_d: float, previous) -> tuple[np.ndarray, dict[str, Any]]:
        upper, lower = self.upper0.copy(), self.lower0.copy()
        if self.rate_row is not None:
            last = _last_move(self.design, previous)
            upper[self.rate_row] += last
            lower[self.rate_row] += last
        if self.gimbal_row is not None:
            g, h = gimbal_rate_rows(self.design, previous)
            self.a[self.gimbal_row:self.gimbal_row + 2, :2] = g
            upper[self.gimbal_row:self.gimbal_row + 2] = h
        horizon = self.design.horizon
        for start, index, name, value in self.soft_rows:
            free = self.phi[index::6] @ z0
            if name == "theta":
                lower[start:start + horizon] = -value - free
                upper[start + horizon:start + 2 * horizon] = value - free
            else:
                lower[start:start + horizon] = value - float(y_d) - free
        simple_upper = np.concatenate([np.full(self.n_v, self.INF), np.full(self.n_s, self.INF)])
        simple_lower = np.concatenate([np.full(self.n_v, -self.INF), np.zeros(self.n_s)])
        f = self.cost.copy()
        f[:self.n_v] = self.linear @ z0
        bu, bl = np.concatenate([simple_upper, upper]), np.concatenate([simple_lower, lower])
        if not self.started:
            self.model.setup(self.hessian, f, self.a, bu, bl)
            self.model.settings = {**self.model.settings, **self.settings}  # a property: assign the whole dict
            self.started = True
        elif self.gimbal_row is not None:  # the first move's rows changed with the last command
            self.model.update(f=f, A=self.a, bupper=bu, blower=bl)
        else:
            self.model.update(f=f, bupper=bu, blower=bl)
        w, fval, flag, info = self.model.solve()
        for retry in DAQP_RETRIES:  # cycling on a degenerate vertex: again from a cold start
            if int(flag) != -2:
                break
            self.model = type(self.model)()
            self.model.setup(self.hessian, f, self.a, bu, bl)
            self.model.settings = {**self.model.settings, **self.settings, **retry}
            w, fval, flag, info = self.model.solve()
        status = {
            1: "solved",
            2: "solved (soft)",
            -1: "infeasible",
            -2: "cycling",
            -3: "unbounded",
            -4: "iteration limit",
            -5: "nonconvex",
            -6: "overdetermined initial active set",
        }.get(int(flag), f"exit flag {flag}")
        ok = int(flag) in (1, 2)
        v = np.asarray(w, dtype=float)[:self.n_v] if ok else None
        predicted = None if v is None else (self.phi @ z0 + self.gamma @ v).reshape(horizon, 6)
        return v, {"status": status, "ok": ok, "iterations": int(info["iterations"]),
                   "solve_time": float(info["solve_time"]), "predicted": predicted}


@dataclass
class _Rows:
    """Constraint rows under construction: sparse triplets and their bounds."""

    n_vars: int
    rows: list = field(default_factory=list)
    cols: list = field(default_factory=list)
    vals: list = field(default_factory=list)
    lower: list = field(default_factory=list)
    upper: list = field(default_factory=list)

    def add(self, entries: list[tuple[int, float]], low: float, high: float) -> int:
        """One row sum(value * z[col]) in [low, high]; returns its index."""
        index = len(self.lower)
        for col, value in entries:
            self.rows.append(index)
            self.cols.append(col)
            self.vals.append(value)
        self.lower.append(low)
        self.upper.append(high)
        return index

    def matrix(self) -> sp.csc_matrix:
        return sp.csc_matrix((self.vals, (self.rows, self.cols)), shape=(len(self.lower), self.n_vars))


class _SparseQP:
    """The QP in states and moves (and slacks), solved by OSQP (ADMM), set up once and
    warm-started from the shifted previous solution; only bounds change between steps."""

    def __init__(self, design: MPCDesign, settings: dict[str, Any] | None) -> None:
        import osqp

        d, n, horizon = design, 6, design.horizon
        self.design = d
        self.n_soft = (1 if d.limits.theta_max is not None else 0) + (1 if d.limits.y_min is not None else 0)
        self.iu0 = n * (horizon + 1)
        self.is0 = self.iu0 + 2 * horizon
        self.n_vars = self.is0 + self.n_soft * horizon
        self.rows = _Rows(self.n_vars)
        self._build()
        cost = sp.block_diag([d.q] * horizon + [d.p] + [d.r] * horizon
                             + ([SLACK_CURVATURE * np.eye(self.n_soft * horizon)] if self.n_soft else []), format="csc")
        q = np.zeros(self.n_vars)
        q[self.is0:] = d.soft_penalty
        self.lower, self.upper = np.array(self.rows.lower), np.array(self.rows.upper)
        self.solver = osqp.OSQP()
        # OSQP minimizes 0.5 w' P w + q' w: P = 2 blockdiag(Q.., P, R..), the cost of the module docstring
        self.solver.setup(sp.triu(2.0 * cost, format="csc"), q, self.rows.matrix(), self.lower, self.upper,
                          **{**MPC_SOLVER_SETTINGS, **(settings or {})})
        self.previous: np.ndarray | None = None

    def _build(self) -> None:
        d, rows, n, horizon = self.design, self.rows, 6, self.design.horizon
        ix, iu = (lambda k: n * k), (lambda k: self.iu0 + 2 * k)
        self.x0_rows = [rows.add([(i, 1.0)], 0.0, 0.0) for i in range(n)]
        for k in range(horizon):
            for i in range(n):
                entries = [(ix(k) + j, d.a[i, j]) for j in range(n) if d.a[i, j] != 0.0]
                entries += [(iu(k) + j, d.b[i, j]) for j in range(2) if d.b[i, j] != 0.0]
                rows.add(entries + [(ix(k + 1) + i, -1.0)], 0.0, 0.0)
        g, h = input_halfplanes(d)
        step = _rate_step(d)
        self.rate_rows = []
        for k in range(horizon):
            for (g_f, g_t), bound in zip(g, h, strict=False):
                rows.add([(iu(k), g_f), (iu(k) + 1, g_t)], -np.inf, bound)
            if step is not None:
                entries = [(iu(k), 1.0)] + ([(iu(k - 1), -1.0)] if k else [])
                row = rows.add(entries, -step, step)
                if k == 0:
                    self.rate_rows.append(row)
        self.floor_rows = []
        lim = d.limits
        for k in range(1, horizon + 1):
            j, slack = 0, lambda j, k=k: self.is0 + self.n_soft * (k - 1) + j
            if lim.theta_max is not None:
                rows.add([(ix(k) + _THETA, 1.0), (slack(0), 1.0)], -lim.theta_max, np.inf)
                rows.add([(ix(k) + _THETA, 1.0), (slack(0), -1.0)], -np.inf, lim.theta_max)
                j = 1
            if lim.y_min is not None:
                self.floor_rows.append(rows.add([(ix(k) + _Y, 1.0), (slack(j), 1.0)], 0.0, np.inf))
        for col in range(self.is0, self.n_vars):
            rows.add([(col, 1.0)], 0.0, np.inf)

    def reset(self) -> None:
        self.previous = None
        self.solver.warm_start(x=np.zeros(self.n_vars), y=np.zeros(self.lower.size))

    def solve(self, z0: np.ndarray, y_d: float, previous) -> tuple[np.ndarray | None, dict[str, Any]]:
        d, horizon = self.design, self.design.horizon
        self.lower[self.x0_rows] = self.upper[self.x0_rows] = z0
        if self.rate_rows:
            last, step = _last_move(d, previous), _rate_step(d)
            self.lower[self.rate_rows], self.upper[self.rate_rows] = last - step, last + step
        if self.floor_rows:
            self.lower[self.floor_rows] = d.limits.y_min - float(y_d)
        self.solver.update(l=self.lower, u=self.upper)
        if self.previous is not None:  # warm start: the previous plan shifted by one step
            x = self.previous.copy()
            states = x[:self.iu0].reshape(horizon + 1, 6)
            moves = x[self.iu0:self.is0].reshape(horizon, 2)
            x[:self.iu0] = np.vstack([states[1:], states[-1:]]).ravel()
            x[self.iu0:self.is0] = np.vstack([moves[1:], moves[-1:]]).ravel()
            self.solver.warm_start(x=x)
        result = self.solver.solve(raise_error=False)
        info = result.info
        ok = info.status_val == 1
        self.previous = np.asarray(result.x, dtype=float) if ok else None
        v = None if not ok else self.previous[self.iu0:self.is0]
        predicted = None if not ok else self.previous[6:self.iu0].reshape(horizon, 6)
        return v, {"status": info.status, "ok": ok, "iterations": int(info.iter),
                   "solve_time": float(info.run_time), "predicted": predicted}


#: The QP solvers `LinearMPC` offers (see `benchmarks/mpc.py` for their costs).
MPC_SOLVERS = {"daqp": _CondensedQP, "osqp": _SparseQP}


class LinearMPC:
    """The linear MPC of `design`: one QP per step, set up once and warm-started.

    ``command(state, y_d, previous=None)`` returns the first move (f, tau) [N, N m] for the
    six states (x, xdot, y, ydot, theta, thetadot); `previous` is the last applied (f, tau)
    (for the thrust-rate limit; default hover). The last step's solver status, iterations,
    solve time and predicted deviations are in `last`.

    Parameters
    ----------
    design : MPCDesign
    solver : {"daqp", "osqp"}
        "daqp" (default): the condensed QP by DAQP's dual active-set method: exact at each
        step, so the limits hold to rounding. "osqp": the sparse QP by OSQP (ADMM), to its
        tolerances (`MPC_SOLVER_SETTINGS`); its constraints hold only to eps_abs.
    settings : dict
        Solver settings that replace the defaults.

    Examples
    --------
    At hover at y_d the optimal move is the hover command f = m g, tau = 0:

    >>> mpc = LinearMPC(mpc_design())
    >>> [round(float(v), 9) + 0.0 for v in mpc.command([0, 0, 1, 0, 0, 0], y_d=1.0)]
    [1.0, 0.0]
    """

    def __init__(self, design: MPCDesign, *, solver: str = "daqp", settings: dict[str, Any] | None = None) -> None:
        if not isinstance(design, MPCDesign):
            raise TypeError(f"design must be an MPCDesign, got {type(design).__name__}")
        if solver not in MPC_SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(MPC_SOLVERS)}, got {solver!r}")
        if design.limits.gimbal_rate is not None and design.limits.f_min <= 0:
            raise ValueError("a gimbal rate limit needs f_min > 0 (the gimbal angle is undefined at zero thrust)")
        if design.limits.gimbal_rate is not None and solver != "daqp":
            raise ValueError("a gimbal rate limit needs the solver daqp (its first-move rows change with the "
                             "last command) or the nonlinear MPC (nmpc.NMPC)")
        self.design, self.solver = design, solver
        self._qp = MPC_SOLVERS[solver](design, settings)
        self.last: dict[str, Any] = {}

    def reset(self) -> None:
        """Forget the warm start (a new run starts from a cold solve)."""
        self._qp.reset()

    def deviation(self, state, y_d: float) -> np.ndarray:
        """The state's deviation from hover at y_d."""
        z = np.array(state, dtype=float).reshape(6)
        z[_Y] -= float(y_d)
        return z

    def moves(self, state, y_d: float, previous=None) -> np.ndarray:
        """(N, 2) optimal moves v = (f - m g, tau) for this state; raises `MPCSolveError`."""
        floor = self.design.limits.y_min
        if floor is not None and float(y_d) < floor:
            raise ValueError(f"the target y_d = {float(y_d):g} m is below the floor y_min = {floor:g} m")
        z0 = self.deviation(state, y_d)
        if not np.all(np.isfinite(z0)):
            raise MPCSolveError(f"MPC: the state is not finite: {z0}")
        v, self.last = self._qp.solve(z0, y_d, previous)
        if v is None:
            state_text = np.array2string(np.asarray(state, dtype=float), precision=6)
            raise MPCSolveError(f"MPC: the QP was not solved ({self.last['status']}) at the state {state_text}")
        return v.reshape(-1, 2)

    def command(self, state, y_d: float, previous=None) -> np.ndarray:
        """(f, tau) [N, N m] of the first optimal move."""
        v = self.moves(state, y_d, previous)[0]
        return clip_to_limits(self.design, (v[0] + self.design.params.mass * self.design.params.gravity, v[1]))
