"""Nonlinear MPC on the full model, within the exact thrust and gimbal limits (issue 18, item 2).

The prediction model is the sympy derivation itself (`symbolic.derive_open_air_model`),
turned into CasADi expressions by `casadi_rhs` (sympy's `lambdify` onto CasADi's functions),
so it cannot drift from the plant the toolkit simulates. Each step solves, by IPOPT
(shipped in CasADi's wheel), a multiple-shooting problem over N periods of Ts:

    minimize    sum_{k<N} z_k' Q z_k + v_k' R v_k + z_N' P z_N + sum(rho s + c s^2) over the slacks
    subject to  s_{k+1} = RK4(s_k, u_k) over Ts (`substeps` RK4 steps), s_0 = the state,
                f_k^2 + (tau_k / l)^2 <= thrust_max^2            (F <= thrust_max, exact)
                |tau_k / l| <= f_k tan(gimbal_max)                 (|gamma| <= gimbal_max, exact)
                f_k >= f_min,  |f_k - f_{k-1}| <= thrust_rate Ts,
                |gamma_k - gamma_{k-1}| <= gimbal_rate Ts          (gamma = atan(tau / (l f)), f > 0)
                soft |theta_k| <= theta_max, y_k >= y_min

with z the deviation from hover at y_d, v = (f - m g, tau), Q, R and the Riccati P of the
linear MPC (`mpc.mpc_design`), so that the two costs compare. Warm-started from the shifted
previous solution (primal and dual).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from pvtol_design.controllers.mpc import LIMIT_MARGIN, SLACK_CURVATURE, MPCDesign, MPCSolveError, clip_to_limits

__all__ = ["NMPC", "NMPC_IPOPT_OPTIONS", "casadi_rhs"]

#: IPOPT options of the controller (quiet; tolerances far below the limits' 1e-9 relative).
NMPC_IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
    "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 500, "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-5, "ipopt.bound_relax_factor": 0.0,
}


@functools.lru_cache(maxsize=1)
def _open_air_model():
    from pvtol_design.model.symbolic import derive_open_air_model

    return derive_open_air_model()


def casadi_rhs(params, drag: float = 0.0):
    """A CasADi Function ``rhs(state (6), input (2)) -> state derivative`` of the sympy model.

    The right-hand side of `symbolic.derive_open_air_model` with the disturbances at zero and
    the parameters (m, g, I, l, c) of `params` and `drag`, each component lambdified onto
    CasADi's sin and cos.
    """
    import casadi as ca
    import sympy as sp

    model = _open_air_model()
    state, control = ca.SX.sym("s", 6), ca.SX.sym("u", 2)
    values = {**dict(zip(model.params, (params.mass, params.gravity, params.inertia, params.arm_length, drag), strict=False)),
              **{d: 0.0 for d in model.inputs[2:]}}
    args = (*model.states, *model.inputs[:2])
    functions = [{"sin": ca.sin, "cos": ca.cos, "sqrt": ca.sqrt}, "math"]
    parts = [sp.lambdify(args, expr.subs(values), modules=functions)(*[state[i] for i in range(6)], control[0], control[1])
             for expr in model.rhs]
    return ca.Function("pvtol_rhs", [state, control], [ca.vertcat(*parts)], ["s", "u"], ["sdot"])


def _rk4(rhs, s, u, h: float, substeps: int):
    step = h / substeps
    for _ in range(substeps):
        k1 = rhs(s, u)
        k2 = rhs(s + step / 2 * k1, u)
        k3 = rhs(s + step / 2 * k2, u)
        k4 = rhs(s + step * k3, u)
        s = s + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


class NMPC:
    """Nonlinear MPC of `design` (its weights, horizon, Ts, limits and terminal cost).

    ``command(state, y_d, previous=None)`` returns the first optimal move (f, tau) [N, N m];
    `previous` is the last applied (f, tau) for the rate limits (default hover). `last` holds
    the solver's status, iterations, time and optimal cost of the last step.

    Parameters
    ----------
    design : MPCDesign
        From `mpc.mpc_design` (``limits.gimbal_rate``: here exact on every predicted move).
    substeps : int
        RK4 steps per period of the prediction model.
    options : dict
        CasADi/IPOPT options that replace `NMPC_IPOPT_OPTIONS`.

    Examples
    --------
    At hover the optimal move is the hover command, to IPOPT's tolerance:

    >>> from pvtol_design.controllers.mpc import mpc_design
    >>> nmpc = NMPC(mpc_design(horizon=10))
    >>> [round(float(v), 6) + 0.0 for v in nmpc.command([0, 0, 1, 0, 0, 0], y_d=1.0)]
    [1.0, 0.0]
    """

    def __init__(self, design: MPCDesign, *, substeps: int = 2, options: dict[str, Any] | None = None) -> None:
        import casadi as ca

        if not isinstance(design, MPCDesign):
            raise TypeError(f"design must be an MPCDesign, got {type(design).__name__}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        lim = design.limits
        if lim.gimbal_rate is not None and lim.f_min <= 0:
            raise ValueError("a gimbal rate limit needs f_min > 0 (the gimbal angle is undefined at zero thrust)")
        self.design, self.substeps = design, substeps
        self._build(ca, casadi_rhs(design.params, design.drag))
        self._solver = ca.nlpsol("nmpc", "ipopt", self._nlp, {**NMPC_IPOPT_OPTIONS, **(options or {})})
        self._guess: dict[str, np.ndarray] | None = None
        self.last: dict[str, Any] = {}

    def _build(self, ca, rhs) -> None:
        d, horizon, lim = self.design, self.design.horizon, self.design.limits
        weight, arm = d.params.mass * d.params.gravity, d.params.arm_length
        soft = [name for name, value in (("theta", lim.theta_max), ("y", lim.y_min)) if value is not None]
        s = ca.SX.sym("s", 6, horizon + 1)
        u = ca.SX.sym("u", 2, horizon)
        slack = ca.SX.sym("e", max(len(soft), 1), horizon)
        par = ca.SX.sym("p", 6 + 1 + 2)  # the state, y_d, the previous (f, tau)
        s0, y_d, previous = par[:6], par[6], par[7:9]
        hover = ca.vertcat(0, 0, y_d, 0, 0, 0)
        g, lbg, ubg, cost = [s[:, 0] - s0], [0.0] * 6, [0.0] * 6, 0
        for k in range(horizon):
            z, v = s[:, k] - hover, u[:, k] - ca.vertcat(weight, 0)
            cost += ca.mtimes([z.T, d.q, z]) + ca.mtimes([v.T, d.r, v])
            g.append(s[:, k + 1] - _rk4(rhs, s[:, k], u[:, k], d.sample_time, self.substeps))
            lbg += [0.0] * 6
            ubg += [0.0] * 6
            f, t = u[0, k], u[1, k] / arm
            rows, low, high = self._input_rows(ca, f, t, u, k, previous)
            g += rows
            lbg += low
            ubg += high
            for j, name in enumerate(soft):
                e = slack[j, k]
                cost += d.soft_penalty * e + SLACK_CURVATURE * e * e
                if name == "theta":
                    g += [s[4, k + 1] + e, s[4, k + 1] - e]
                    lbg += [-lim.theta_max, -math.inf]
                    ubg += [math.inf, lim.theta_max]
                else:
                    g.append(s[2, k + 1] + e)
                    lbg.append(lim.y_min)
                    ubg.append(math.inf)
        z = s[:, horizon] - hover
        cost += ca.mtimes([z.T, d.p, z])
        variables = ca.vertcat(ca.vec(s), ca.vec(u), ca.vec(slack))
        self._nlp = {"x": variables, "p": par, "f": cost, "g": ca.vertcat(*g)}
        self._lbg, self._ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        n_s, n_u, n_e = 6 * (horizon + 1), 2 * horizon, slack.numel()
        lbx = np.full(n_s + n_u + n_e, -np.inf)
        ubx = np.full(n_s + n_u + n_e, np.inf)
        lbx[n_s:n_s + n_u:2] = lim.f_min  # f >= f_min
        lbx[n_s + n_u:] = 0.0  # slacks >= 0
        if not soft:
            ubx[n_s + n_u:] = 0.0
        self._lbx, self._ubx = lbx, ubx
        self._sizes = (n_s, n_u, n_e)

    def _input_rows(self, ca, f, t, u, k: int, previous):
        """Thrust disc, gimbal cone and the rate limits of move k (rows, lower, upper)."""
        d, lim = self.design, self.design.limits
        rows, low, high = [], [], []
        if lim.thrust_max is not None:
            rows.append(f * f + t * t)
            low.append(-math.inf)
            high.append((lim.thrust_max * (1.0 - LIMIT_MARGIN)) ** 2)
        if lim.gimbal_max is not None:
            tg = math.tan(lim.gimbal_max * (1.0 - LIMIT_MARGIN))
            rows += [t - tg * f, -t - tg * f]
            low += [-math.inf, -math.inf]
            high += [0.0, 0.0]
        f_prev = previous[0] if k == 0 else u[0, k - 1]
        t_prev = previous[1] / d.params.arm_length if k == 0 else u[1, k - 1] / d.params.arm_length
        if lim.thrust_rate is not None:
            step = lim.thrust_rate * d.sample_time
            rows.append(f - f_prev)
            low.append(-step)
            high.append(step)
        if lim.gimbal_rate is not None:
            step = lim.gimbal_rate * d.sample_time
            rows.append(ca.atan(t / f) - ca.atan(t_prev / f_prev))
            low.append(-step)
            high.append(step)
        return rows, low, high

    def _initial_guess(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The shifted previous solution, or (first step) the state held, hover thrust."""
        n_s, n_u, n_e = self._sizes
        horizon, weight = self.design.horizon, self.design.params.mass * self.design.params.gravity
        if self._guess is None:
            x = np.concatenate([np.tile(state, horizon + 1), np.tile([weight, 0.0], horizon), np.zeros(n_e)])
            return {"x0": x}
        x = self._guess["x"].copy()
        states = x[:n_s].reshape(horizon + 1, 6)
        moves = x[n_s:n_s + n_u].reshape(horizon, 2)
        x[:n_s] = np.vstack([state, states[2:], states[-1:]]).ravel()
        x[n_s:n_s + n_u] = np.vstack([moves[1:], moves[-1:]]).ravel()
        return {"x0": x, "lam_x0": self._guess["lam_x"], "lam_g0": self._guess["lam_g"]}

    def reset(self) -> None:
        """Forget the warm start (a new run starts from the state held, hover thrust)."""
        self._guess = None

    def command(self, state, y_d: float, previous=None) -> np.ndarray:
        """(f, tau) [N, N m] of the first optimal move; raises `MPCSolveError` on failure."""
        import time

        lim, weight = self.design.limits, self.design.params.mass * self.design.params.gravity
        if lim.y_min is not None and float(y_d) < lim.y_min:
            raise ValueError(f"the target y_d = {float(y_d):g} m is below the floor y_min = {lim.y_min:g} m")
        state = np.asarray(state, dtype=float).reshape(6)
        if not np.all(np.isfinite(state)):
            raise MPCSolveError(f"NMPC: the state is not finite: {state}")
        prev = np.array([weight, 0.0]) if previous is None else np.asarray(previous, dtype=float).reshape(2)
        par = np.concatenate([state, [float(y_d)], prev])
        start = time.perf_counter()
        sol = self._solver(p=par, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg,
                           **self._initial_guess(state))
        stats = self._solver.stats()
        self.last = {"status": stats["return_status"], "iterations": int(stats.get("iter_count", -1)),
                     "solve_time": time.perf_counter() - start, "objective": float(sol["f"])}
        if not stats["success"]:
            self._guess = None
            raise MPCSolveError(f"NMPC: IPOPT did not solve the step ({stats['return_status']}) at the state "
                                f"{np.array2string(state, precision=6)}")
        self._guess = {key: np.asarray(sol[key], dtype=float).ravel() for key in ("x", "lam_x", "lam_g")}
        n_s = self._sizes[0]
        return clip_to_limits(self.design, self._guess["x"][n_s:n_s + 2])

    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """(N+1, 6) predicted states and (N, 2) moves (f, tau) of the last solved step."""
        if self._guess is None:
            raise RuntimeError("no solved step yet")
        n_s, n_u, _ = self._sizes
        horizon = self.design.horizon
        x = self._guess["x"]
        return x[:n_s].reshape(horizon + 1, 6), x[n_s:n_s + n_u].reshape(horizon, 2)
