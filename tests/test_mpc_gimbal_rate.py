"""The linear MPC's gimbal-rate limit (issue 18 item 1: "gimbal and thrust rate limits as limits
on successive moves"), checked against the angle itself and a second formulation.

The applied move is limited exactly: gamma_0 within gimbal_rate Ts of the last command's angle,
as two half-planes in (f, tau / l); the predicted moves after it by the hover linearization.
References: atan2 of random commands (the rows' membership against the angle), a cvxpy +
Clarabel formulation of the same QP with the rate constraint written from its angles, and the
climb on the nonlinear plant (DOP853 between samples, `test_mpc._climb`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvtol_design.controllers.mpc import (
    LIMIT_MARGIN,
    LinearMPC,
    MPCLimits,
    gimbal_rate_rows,
    mpc_design,
)
from pvtol_design.model.params import PVTOLParams

PARAMS = [PVTOLParams(), PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)]


@pytest.mark.parametrize("params", PARAMS, ids=["paper", "general"])
def test_the_first_move_rows_are_the_angle_window_exactly(params):
    """A command (f, tau) with f > 0 satisfies the two rows exactly when its angle atan2(tau / l, f)
    lies within gimbal_rate Ts (1 - LIMIT_MARGIN) of the previous command's, for previous angles
    near 0 and near +-90 degrees (where one edge passes pi / 2 and its row must hold for all f)."""
    mg, arm = params.mass * params.gravity, params.arm_length
    rate, ts = math.radians(40), 0.05
    design = mpc_design(params, sample_time=ts, limits=MPCLimits(gimbal_rate=rate, f_min=0.05 * mg))
    step = rate * ts * (1 - LIMIT_MARGIN)
    rng = np.random.default_rng(11)
    for gp in [0.0, 0.3, -1.2, math.pi / 2 - 0.01, -(math.pi / 2 - 0.02)]:
        previous = 1.3 * mg * np.array([math.cos(gp), arm * math.sin(gp)])
        g, h = gimbal_rate_rows(design, previous)
        f = rng.uniform(1e-3, 3.0, 4000) * mg
        angle = gp + rng.uniform(-3, 3, f.size) * step  # a third inside the window
        angle = np.clip(angle, -math.pi / 2 + 1e-9, math.pi / 2 - 1e-9)
        t = f * np.tan(angle)
        v = np.column_stack([f - mg, t * arm])
        inside = np.all(v @ g.T <= h + 1e-12 * mg * (1 + np.abs(np.tan(angle)))[:, None], axis=1)
        expected = np.abs(np.arctan2(t, f) - gp) <= step
        # the membership agrees except within rounding of the window's edge
        edge = np.abs(np.abs(np.arctan2(t, f) - gp) - step) < 1e-9
        assert np.array_equal(inside[~edge], expected[~edge]), gp
        assert expected.any() and (~expected).any()


def _cvxpy_first_move_with_gimbal_rate(params, design, z0, previous):
    """The QP again: cvxpy variables, the gimbal cone and the thrust polygon from their angles,
    the first move's angle window from atan2 of `previous`, the later moves' |dtau| at hover;
    Clarabel (interior point) instead of DAQP (active set)."""
    import cvxpy as cp

    lim, ts, horizon = design.limits, design.sample_time, design.horizon
    mg, arm = params.mass * params.gravity, params.arm_length
    z = cp.Variable((horizon + 1, 6))
    v = cp.Variable((horizon, 2))
    cost = cp.quad_form(z[horizon], design.p)
    gp = math.atan2(previous[1] / arm, previous[0])
    lo, hi = math.tan(gp - lim.gimbal_rate * ts), math.tan(gp + lim.gimbal_rate * ts)
    angles = np.linspace(-lim.gimbal_max, lim.gimbal_max, lim.sides + 1)
    mid, half = (angles[1:] + angles[:-1]) / 2, (angles[1] - angles[0]) / 2
    cons = [z[0] == z0]
    for k in range(horizon):
        cost += cp.quad_form(z[k], design.q) + cp.quad_form(v[k], design.r)
        cons.append(z[k + 1] == design.a @ z[k] + design.b @ v[k])
        f, t = v[k, 0] + mg, v[k, 1] / arm
        cons += [math.cos(c) * f + math.sin(c) * t <= lim.thrust_max * math.cos(half) for c in mid]
        cons += [cp.abs(t) <= math.tan(lim.gimbal_max) * f, f >= lim.f_min]
        if k == 0:
            cons += [t <= hi * f, t >= lo * f]
        else:
            cons.append(cp.abs(v[k, 1] - v[k - 1, 1]) <= arm * mg * lim.gimbal_rate * ts)
    cp.Problem(cp.Minimize(cost), cons).solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                                              tol_feas=1e-10)
    return np.array([v.value[0, 0] + mg, v.value[0, 1]])


@pytest.mark.parametrize("params", PARAMS, ids=["paper", "general"])
def test_the_first_move_equals_an_independent_formulation_with_the_rate(params):
    """With the rate window active (a tilted state asks for more gimbal than one period allows),
    the first move equals cvxpy + Clarabel's to solver tolerance, and its angle moved by exactly
    the window."""
    mg, arm = params.mass * params.gravity, params.arm_length
    limits = MPCLimits(thrust_max=1.5 * mg, gimbal_max=math.radians(15), gimbal_rate=math.radians(20), sides=12,
                       f_min=0.05 * mg)
    design = mpc_design(params, sample_time=0.05, horizon=12, limits=limits)
    mpc = LinearMPC(design)
    rng = np.random.default_rng(5)
    moved = []
    for _ in range(4):
        s = np.array([1.0, 0.3, 0.5, 0.2, 0.15, 0.4]) * rng.uniform(0.5, 1.5, 6)
        gp = rng.uniform(-0.1, 0.1)
        previous = 1.05 * mg * np.array([math.cos(gp), arm * math.sin(gp)])
        u = mpc.command(s, 1.0, previous)
        ref = _cvxpy_first_move_with_gimbal_rate(params, design, mpc.deviation(s, 1.0), previous)
        # Clarabel at 1e-10 gaps, moves O(m g); the window's vertex with the polygon is a
        # degenerate corner: 1e-6 relative as in test_mpc's comparison
        np.testing.assert_allclose(u, ref, rtol=0, atol=1e-6 * mg)
        moved.append(abs(math.atan2(u[1] / arm, u[0]) - gp))
    step = limits.gimbal_rate * 0.05
    assert max(moved) <= step * (1 + 1e-9)
    assert sum(m > step * (1 - 1e-6) for m in moved) >= 2  # the window was active


def test_on_the_climb_successive_commands_stay_within_the_gimbal_rate():
    """Algorithm 3's climb with F <= 1.5 N, |gamma| <= 10 deg and 20 deg/s: every applied
    command's angle moves by at most gimbal_rate Ts from the one before (1e-9 relative), the
    rate is reached, the other limits hold, and the vehicle climbs without tumbling."""
    from tests.test_mpc import _climb

    params = PVTOLParams()
    rate = math.radians(20)
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), gimbal_rate=rate, theta_max=0.3, f_min=0.05)
    mpc = LinearMPC(mpc_design(params, sample_time=0.05, horizon=20, limits=limits))
    commands, states = _climb(mpc, params, [0.4, 0.1, 0.3, 0.2, 0.1, 0.5], 20.0, 30.0)
    gamma = np.arctan2(commands[:, 1] / params.arm_length, commands[:, 0])
    jumps = np.abs(np.diff(np.concatenate([[0.0], gamma])))  # from hover, the assumed last command
    assert jumps.max() <= rate * 0.05 * (1 + 1e-9)
    assert jumps.max() > rate * 0.05 * (1 - 1e-6)
    assert np.hypot(commands[:, 0], commands[:, 1] / params.arm_length).max() <= 1.5 * (1 + 1e-9)
    assert np.abs(gamma).max() <= math.radians(10) * (1 + 1e-9)
    assert states[:, 2].max() > 20.0 and np.abs(states[:, 4]).max() < math.pi / 2


def test_osqp_and_a_thruster_that_can_stop_refuse_the_gimbal_rate():
    design = mpc_design(limits=MPCLimits(gimbal_rate=0.5, f_min=0.05))
    with pytest.raises(ValueError, match="gimbal rate limit needs the solver daqp"):
        LinearMPC(design, solver="osqp")
    with pytest.raises(ValueError, match="gimbal rate limit needs f_min > 0"):
        LinearMPC(mpc_design(limits=MPCLimits(gimbal_rate=0.5)))
