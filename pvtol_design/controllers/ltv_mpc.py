"""The MPC relinearized about its own predicted trajectory: one QP per step (issue 18, item 2).

Each sample the nonlinear model (the sympy-generated right-hand side, RK4 with `substeps`
steps per period) is rolled out from the measured state along the previous plan shifted by one
period (hover on the first step); the model is linearized about every point of that predicted
trajectory (the generated Jacobian; the input matrix by central differences, exact because the
dynamics are affine in (f, tau)) and discretized by a zero-order hold (`estimators.expm`); one
QP in the corrections of the moves, with the cost, terminal cost, limits and soft state limits
of the linear MPC (`mpc` module docstring), is solved by DAQP. The prediction at zero correction
is the nonlinear rollout itself, so the QP sees the tilt's effect on the thrust direction that
the hover model misses.

Measured on Algorithm 3's climb within F <= 1.5 N, |gamma| <= 10 deg (`benchmarks/ltv_mpc_probe.py`
and `benchmarks/mpc.py`): it settles when the NMPC does (40 s against the hover MPC's 52 s) at
a fraction of the NMPC's time per step, with core dependencies only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pvtol_design.controllers.mpc import (
    DAQP_SETTINGS,
    MPCDesign,
    MPCSolveError,
    clip_to_limits,
    gimbal_rate_rows,
    input_halfplanes,
)
from pvtol_design.model import generated, numeric

__all__ = ["LTVMPC"]

_INF = 1e30


class LTVMPC:
    """The relinearizing MPC of `design` (module docstring), the interface of `mpc.LinearMPC`.

    ``command(state, y_d, previous=None)`` returns the first move (f, tau); `previous` is the
    last applied command (for the rate limits; default hover). `last` holds the solver's status,
    iterations and the predicted states (absolute, (N, 6)).

    Parameters
    ----------
    design : mpc.MPCDesign
        Weights, horizon, Ts, limits and the prediction model's drag; its hover model and
        Riccati P are used for the terminal cost only.
    substeps : int
        RK4 steps per period of the rollout.

    Examples
    --------
    At hover its prediction is the hover itself, and the move the hover command:

    >>> from pvtol_design.controllers.mpc import mpc_design
    >>> mpc = LTVMPC(mpc_design())
    >>> [round(float(v), 9) + 0.0 for v in mpc.command([0, 0, 1, 0, 0, 0], y_d=1.0)]
    [1.0, 0.0]
    """

    def __init__(self, design: MPCDesign, *, substeps: int = 2, settings: dict[str, Any] | None = None) -> None:
        if not isinstance(design, MPCDesign):
            raise TypeError(f"design must be an MPCDesign, got {type(design).__name__}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        if design.limits.gimbal_rate is not None and design.limits.f_min <= 0:
            raise ValueError("a gimbal rate limit needs f_min > 0 (the gimbal angle is undefined at zero thrust)")
        self.design, self.substeps = design, substeps
        self.settings = {**DAQP_SETTINGS, **(settings or {})}
        self._p = numeric.open_air_param_vector(design.params, design.drag)
        self._g, self._h = input_halfplanes(design)
        n = design.horizon
        self._q_bar = np.kron(np.eye(n), design.q)
        self._q_bar[-6:, -6:] = design.p
        self._r_bar = np.kron(np.eye(n), design.r)
        self._plan: np.ndarray | None = None
        self._model = None  # DAQP's workspace, kept between steps
        self.last: dict[str, Any] = {}

    def reset(self) -> None:
        """Forget the previous plan and working set (a new run starts from hover moves)."""
        self._plan, self._model = None, None

    # --- the predicted trajectory and its linearization ---------------------------------

    def _rhs(self, s, u):
        inputs = (u[..., 0], u[..., 1], 0.0, 0.0, 0.0)
        return np.stack(np.broadcast_arrays(*generated.open_air_rhs(0.0, s, inputs, self._p)))

    def _rollout(self, state: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """(N + 1, 6) states of the nonlinear model under `moves`, RK4 (on Python floats: a
        numpy call per stage of one state costs more than the arithmetic)."""
        h = self.design.sample_time / self.substeps
        rhs, p = generated.open_air_rhs, tuple(float(v) for v in self._p)
        s = tuple(float(v) for v in state)
        out = [s]
        for f, tau in moves.tolist():
            u = (f, tau, 0.0, 0.0, 0.0)
            for _ in range(self.substeps):
                k1 = rhs(0.0, s, u, p)
                k2 = rhs(0.0, tuple(a + h / 2 * b for a, b in zip(s, k1, strict=False)), u, p)
                k3 = rhs(0.0, tuple(a + h / 2 * b for a, b in zip(s, k2, strict=False)), u, p)
                k4 = rhs(0.0, tuple(a + h * b for a, b in zip(s, k3, strict=False)), u, p)
                s = tuple(a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=False))
            out.append(s)
        return np.array(out, dtype=float)

    def _discretized(self, states: np.ndarray, moves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 6, 6) and (N, 6, 2): the ZOH discretization about each (state, move)."""
        from pvtol_design.controllers.estimators import expm

        n, ts = moves.shape[0], self.design.sample_time
        inputs = np.vstack([moves.T, np.zeros((3, n))])
        jac = numeric.open_air_jacobian(states.T, inputs, self._p).reshape(n, 6, 6)
        scale = max(1.0, float(np.abs(moves).max()))
        b = np.empty((n, 6, 2))
        for j in range(2):  # affine in (f, tau): the central difference is exact to rounding
            step = np.zeros(2)
            step[j] = 1e-3 * scale
            b[:, :, j] = ((self._rhs(states.T, moves + step) - self._rhs(states.T, moves - step)) / (2 * step[j])).T
        block = np.zeros((n, 8, 8))
        block[:, :6, :6], block[:, :6, 6:] = jac * ts, b * ts
        e = expm(block)
        return e[:, :6, :6], e[:, :6, 6:]

    def _prediction(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Gamma (6N, 2N): state corrections dz_1..dz_N from move corrections (dz_0 = 0)."""
        n = a.shape[0]
        gamma = np.zeros((6 * n, 2 * n))
        for k in range(n):
            if k:
                gamma[6 * k:6 * k + 6] = a[k] @ gamma[6 * (k - 1):6 * k]
            gamma[6 * k:6 * k + 6, 2 * k:2 * k + 2] = b[k]
        return gamma

    # --- the QP -------------------------------------------------------------------------

    def _constraints(self, gamma, states, moves, previous) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Rows A w in [lower, upper] on w = (dv, slacks), and the number of slacks."""
        d, n = self.design, self.design.horizon
        lim, mg = d.limits, d.params.mass * d.params.gravity
        soft = [(name, value) for name, value in (("theta", lim.theta_max), ("y", lim.y_min)) if value is not None]
        n_v, n_s = 2 * n, len(soft) * n
        v_bar = moves - [mg, 0.0]
        rows, low, high = [], [], []

        def add(block_v, lower, upper, slack=None):
            block = np.zeros((block_v.shape[0], n_v + n_s))
            block[:, :n_v] = block_v
            if slack is not None:
                block[:, n_v + slack[0] * n:n_v + (slack[0] + 1) * n] = slack[1] * np.eye(n)
            rows.append(block)
            low.append(np.broadcast_to(lower, block.shape[:1]))
            high.append(np.broadcast_to(upper, block.shape[:1]))

        for k in range(n):  # the thrust polygon, the gimbal cone, f >= f_min on v = v_bar + dv
            block = np.zeros((self._g.shape[0], n_v))
            block[:, 2 * k:2 * k + 2] = self._g
            add(block, -_INF, self._h - self._g @ v_bar[k])
        last = np.array([mg, 0.0]) if previous is None else np.asarray(previous, dtype=float)
        if lim.thrust_rate is not None:
            block = np.zeros((n, n_v))
            block[np.arange(n), 2 * np.arange(n)] = 1.0
            block[np.arange(1, n), 2 * np.arange(n - 1)] = -1.0
            base = np.diff(np.concatenate([[last[0]], moves[:, 0]]))
            step = lim.thrust_rate * d.sample_time
            add(block, -step - base, step - base)
        if lim.gimbal_rate is not None:
            g, h = gimbal_rate_rows(d, last)
            block = np.zeros((2, n_v))
            block[:, :2] = g
            add(block, -_INF, h - g @ v_bar[0])
            if n > 1:  # the predicted moves: |dtau| <= l m g rate Ts (hover linearization)
                block = np.zeros((n - 1, n_v))
                block[np.arange(n - 1), 2 * np.arange(1, n) + 1] = 1.0
                block[np.arange(n - 1), 2 * np.arange(n - 1) + 1] = -1.0
                bound = d.params.arm_length * mg * lim.gimbal_rate * d.sample_time
                base = np.diff(moves[:, 1])
                add(block, -bound - base, bound - base)
        for j, (name, value) in enumerate(soft):
            index = 4 if name == "theta" else 2
            free = states[1:, index]
            if name == "theta":
                add(gamma[index::6], -value - free, _INF, (j, 1.0))
                add(gamma[index::6], -_INF, value - free, (j, -1.0))
            else:
                add(gamma[index::6], value - free, _INF, (j, 1.0))
        return np.vstack(rows), np.concatenate(low), np.concatenate(high), n_s

    def command(self, state, y_d: float, previous=None) -> np.ndarray:
        """(f, tau) [N, N m] of the first optimal move; raises `MPCSolveError`."""
        import daqp

        d, n = self.design, self.design.horizon
        mg = d.params.mass * d.params.gravity
        floor = d.limits.y_min
        if floor is not None and float(y_d) < floor:
            raise ValueError(f"the target y_d = {float(y_d):g} m is below the floor y_min = {floor:g} m")
        state = np.array(state, dtype=float).reshape(6)
        if not np.all(np.isfinite(state)):
            raise MPCSolveError(f"MPC: the state is not finite: {state}")
        moves = np.tile([mg, 0.0], (n, 1)) if self._plan is None else np.vstack([self._plan[1:], self._plan[-1:]])
        states = self._rollout(state, moves)
        gamma = self._prediction(*self._discretized(states[:-1], moves))
        a, lower, upper, n_s = self._constraints(gamma, states, moves, previous)
        z_bar = (states[1:] - [0.0, 0.0, float(y_d), 0.0, 0.0, 0.0]).ravel()
        v_bar = (moves - [mg, 0.0]).ravel()
        hessian = np.zeros((2 * n + n_s, 2 * n + n_s))
        hessian[:2 * n, :2 * n] = 2.0 * (gamma.T @ self._q_bar @ gamma + self._r_bar)
        hessian[2 * n:, 2 * n:] = 2.0 * np.eye(n_s)  # the linear MPC's SLACK_CURVATURE = 1
        linear = np.concatenate([2.0 * (gamma.T @ self._q_bar @ z_bar + self._r_bar @ v_bar),
                                 np.full(n_s, d.soft_penalty)])
        simple_upper = np.full(2 * n + n_s, _INF)
        simple_lower = np.concatenate([np.full(2 * n, -_INF), np.zeros(n_s)])
        bu, bl = np.concatenate([simple_upper, upper]), np.concatenate([simple_lower, lower])
        if self._model is None:
            self._model = daqp.Model()
            self._model.setup(hessian, linear, a, bu, bl)
            self._model.settings = {**self._model.settings, **self.settings}
        else:  # the working set of the last step is the warm start
            self._model.update(H=hessian, f=linear, A=a, bupper=bu, blower=bl)
        w, _, flag, info = self._model.solve()
        if int(flag) == -2:  # cycling: again from a cold start
            self._model = daqp.Model()
            self._model.setup(hessian, linear, a, bu, bl)
            self._model.settings = {**self._model.settings, **self.settings}
            w, _, flag, info = self._model.solve()
        if int(flag) not in (1, 2):
            self._plan, self._model = None, None
            text = np.array2string(state, precision=6)
            raise MPCSolveError(f"MPC (relinearized): the QP was not solved (DAQP exit flag {flag}) at the state {text}")
        self._plan = moves + np.asarray(w, dtype=float)[:2 * n].reshape(n, 2)
        predicted = states[1:] + (gamma @ np.asarray(w)[:2 * n]).reshape(n, 6)
        self.last = {"status": "solved", "ok": True, "iterations": int(info["iterations"]),
                     "solve_time": float(info["solve_time"]), "predicted": predicted}
        return clip_to_limits(d, self._plan[0])

