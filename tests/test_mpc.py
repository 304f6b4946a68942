"""Linear MPC within the thrust and gimbal limits (issue 18 items 1, 5, 8), checked against
independent references: python-control's discrete LQR on a model written out here, a second
formulation of the same QP in cvxpy solved by Clarabel, and the limits themselves on the
nonlinear plant."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_design.controllers.mpc import (
    SLACK_CURVATURE,
    LinearMPC,
    MPCLimits,
    MPCSolveError,
    input_halfplanes,
    mpc_design,
)
from pvtol_design.model.params import PVTOLParams

SOLVERS = ["daqp", "osqp"]
PARAMS = [PVTOLParams(), PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)]


def written_out_model(params: PVTOLParams, drag: float = 0.0):
    """The hover linearization typed in from the equations of motion (eqs 1-3 with viscous
    drag -c v): xddot = g theta - tau/(m l) - c/m xdot, yddot = (f - m g)/m - c/m ydot,
    thetaddot = tau / I."""
    m, g, inertia, arm = params.mass, params.gravity, params.inertia, params.arm_length
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    a[1, 4], a[1, 1], a[3, 3] = g, -drag / m, -drag / m
    b = np.zeros((6, 2))
    b[1, 1], b[3, 0], b[5, 1] = -1.0 / (m * arm), 1.0 / m, 1.0 / inertia
    return a, b


def hover(params, y_d):
    return np.array([params.mass * params.gravity, 0.0]), np.array([0.0, 0.0, y_d, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("params", PARAMS, ids=["paper", "general"])
@pytest.mark.parametrize("drag", [0.0, 0.3])
def test_without_an_active_constraint_the_mpc_is_the_discrete_lqr(solver, params, drag):
    """Item 1: terminal cost from the Riccati equation, so the first move is -K z to 1e-8.
    K from control.dlqr on control.c2d of the written-out model (not the package's)."""
    ts, q, r = 0.05, np.diag([1.0, 2.0, 3.0, 0.5, 4.0, 1.0]), np.diag([0.7, 1.3])
    a, b = written_out_model(params, drag)
    disc = ct.c2d(ct.ss(a, b, np.eye(6), np.zeros((6, 2))), ts, method="zoh")
    k, _, _ = ct.dlqr(disc.A, disc.B, q, r)
    design = mpc_design(params, sample_time=ts, horizon=12, state_weight=q, input_weight=r, drag=drag)
    mpc = LinearMPC(design, solver=solver)
    np.testing.assert_allclose(design.k, k, rtol=1e-9, atol=1e-12)  # the design's own LQR gain
    rng = np.random.default_rng(7)
    u_eq, s_eq = hover(params, 1.0)
    for z in rng.uniform(-0.05, 0.05, (5, 6)):  # small: far from every limit (there are none)
        u = mpc.command(s_eq + z, 1.0)
        # |K| is O(10): 1e-8 absolute is the bound, far above the QP's rounding
        np.testing.assert_allclose(u, u_eq - k @ z, rtol=0, atol=1e-8)


def _cvxpy_first_move(params, ts, horizon, q, r, limits, z0, y_d, previous, penalty):
    """The same MPC written a second way: states and moves as cvxpy variables, the thrust
    polygon's chords built here from their angles, solved by Clarabel (an interior point
    method; DAQP and OSQP are an active-set method and ADMM)."""
    import cvxpy as cp

    a_c, b_c = written_out_model(params)
    disc = ct.c2d(ct.ss(a_c, b_c, np.eye(6), np.zeros((6, 2))), ts, method="zoh")
    a, b = disc.A, disc.B
    p = ct.dlqr(a, b, q, r)[1]
    mg, arm = params.mass * params.gravity, params.arm_length
    z = cp.Variable((horizon + 1, 6))
    v = cp.Variable((horizon, 2))
    slack = cp.Variable(horizon, nonneg=True)
    cost = cp.quad_form(z[horizon], p) + penalty * cp.sum(slack) + SLACK_CURVATURE * cp.sum_squares(slack)
    cons = [z[0] == z0]
    gm = limits.gimbal_max
    angles = np.linspace(-gm, gm, limits.sides + 1)
    mid, half = (angles[1:] + angles[:-1]) / 2, (angles[1] - angles[0]) / 2
    for k in range(horizon):
        cost += cp.quad_form(z[k], q) + cp.quad_form(v[k], r)
        cons.append(z[k + 1] == a @ z[k] + b @ v[k])
        f, t = v[k, 0] + mg, v[k, 1] / arm
        cons += [math.cos(c) * f + math.sin(c) * t <= limits.thrust_max * math.cos(half) for c in mid]
        cons += [cp.abs(t) <= math.tan(gm) * f, f >= limits.f_min]
        step = limits.thrust_rate * ts
        cons.append(cp.abs(v[k, 0] - (v[k - 1, 0] if k else previous[0] - mg)) <= step)
        cons.append(cp.abs(z[k + 1, 4]) <= limits.theta_max + slack[k])
    cp.Problem(cp.Minimize(cost), cons).solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                                              tol_feas=1e-10)
    return np.array([v.value[0, 0] + mg, v.value[0, 1]])


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("params", PARAMS, ids=["paper", "general"])
def test_the_first_move_equals_an_independent_formulation_of_the_same_qp(solver, params):
    """Item 5: with the thrust polygon, the gimbal cone, the rate limit and the soft theta
    limit all active somewhere, the first move equals cvxpy + Clarabel's to solver tolerance."""
    ts, horizon = 0.05, 15
    q, r = np.diag([1.0, 1.0, 1.0, 1.0, 5.0, 1.0]), np.diag([1.0, 1.0])
    mg = params.mass * params.gravity
    limits = MPCLimits(thrust_max=1.5 * mg, gimbal_max=math.radians(10), thrust_rate=4 * mg, theta_max=0.3,
                       f_min=0.2 * mg, sides=12)
    design = mpc_design(params, sample_time=ts, horizon=horizon, state_weight=q, input_weight=r, limits=limits,
                        soft_penalty=50.0)
    mpc = LinearMPC(design, solver=solver, settings=dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)
                    if solver == "osqp" else None)
    rng = np.random.default_rng(3)
    active = 0
    for _ in range(4):
        s = np.array([3.0, 0.5, 0.0, 0.3, 0.2, 0.4]) * rng.uniform(0.5, 1.5, 6)
        previous = np.array([mg * rng.uniform(0.9, 1.1), 0.0])
        u = mpc.command(s, 1.0, previous)
        ref = _cvxpy_first_move(params, ts, horizon, q, r, limits, mpc.deviation(s, 1.0), 1.0, previous, 50.0)
        # Clarabel stops at 1e-10 gaps; the moves are O(m g): 1e-6 relative leaves room for
        # the active set's conditioning (the rate and cone rows meet at a vertex)
        np.testing.assert_allclose(u, ref, rtol=0, atol=1e-6 * mg)
        g, h = input_halfplanes(design)
        active += int(np.any(np.abs(g @ (u - [mg, 0.0]) - h) < 1e-7 * mg))
    assert active >= 2  # the comparison was made with limits active, not only in the interior


def _climb(mpc: LinearMPC, params: PVTOLParams, x0, y_d, t_final):
    """The MPC on the nonlinear plant (the generated right-hand side, DOP853 between samples),
    its command held over each period Ts; returns the commands."""
    from pvtol_design.model import generated, numeric

    p = numeric.open_air_param_vector(params, 0.0)
    x, previous, commands, states = np.array(x0, dtype=float), None, [], []
    for _ in range(int(round(t_final / mpc.design.sample_time))):
        states.append(x)
        u = mpc.command(x, y_d, previous)
        commands.append(u)
        previous = u
        x = solve_ivp(lambda t, s, u=u: np.asarray(generated.open_air_rhs(t, s, (u[0], u[1], 0.0, 0.0, 0.0), p), dtype=float),
                      (0.0, mpc.design.sample_time), x, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    return np.array(commands), np.array(states)


def test_on_the_nonlinear_plant_the_commands_never_exceed_a_limit():
    """Item 5: Algorithm 3's climb (x0 = 0.4, 0.1, 0.3, 0.2, 0.1, 0.5; y_d = 20) with F <= 1.5 N
    and |gamma| <= 10 deg: the MPC's own F and gamma stay within 1e-9 relative of the limits,
    f >= f_min and the thrust moves within the rate limit; the limits are reached (active)."""
    params = PVTOLParams()
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), thrust_rate=2.0, theta_max=0.5)
    mpc = LinearMPC(mpc_design(params, sample_time=0.05, horizon=20, limits=limits))
    commands, states = _climb(mpc, params, [0.4, 0.1, 0.3, 0.2, 0.1, 0.5], 20.0, 30.0)
    thrust = np.hypot(commands[:, 0], commands[:, 1] / params.arm_length)
    gamma = np.arctan2(commands[:, 1] / params.arm_length, commands[:, 0])
    assert thrust.max() <= 1.5 * (1 + 1e-9) and thrust.max() > 1.5 * math.cos(math.pi / 16) * 0.999
    # the gimbal cone |tau/l| <= f tan(gamma_max) in the form that also holds with the thruster
    # off (f = 0, where atan2 of rounding noise is any angle); the angle where it is thrusting
    tilt = np.abs(commands[:, 1] / params.arm_length) - commands[:, 0] * math.tan(math.radians(10))
    assert tilt.max() <= 1e-9 * 1.5
    on = thrust > 1e-6
    assert np.abs(gamma[on]).max() <= math.radians(10) * (1 + 1e-9)
    assert np.abs(gamma[on]).max() > math.radians(10) * 0.999
    assert commands[:, 0].min() >= -1e-12
    assert np.abs(np.diff(commands[:, 0])).max() <= 2.0 * 0.05 * (1 + 1e-9)
    # it climbs past y_d = 20 without tumbling; the soft tilt limit (0.5 rad) is exceeded (0.65
    # rad measured): the linear prediction and the rate-limited thrust cannot hold it, and the
    # exact penalty lets it go rather than leave the QP infeasible
    assert states[:, 2].max() > 20.0 and np.abs(states[:, 4]).max() < math.pi / 2


def test_the_thrust_polygon_lies_inside_the_limits_and_touches_them():
    """Item 1: an inner polygon: its vertices are on the thrust circle, every chord below it."""
    limits = MPCLimits(thrust_max=2.0, gimbal_max=math.radians(15), sides=8)
    normals, bounds = limits.polygon()
    angles = np.linspace(-math.radians(15), math.radians(15), 9)
    vertices = 2.0 * np.column_stack([np.cos(angles), np.sin(angles)])
    slack = vertices @ normals.T - bounds  # each chord passes through two vertices, below the rest
    assert np.all(slack <= 1e-12) and np.all(np.sum(np.abs(slack) < 1e-12, axis=0) == 2)
    # the arc's midpoint between two vertices is outside: the polygon is strictly inside the disc
    mid = 2.0 * np.array([math.cos(angles[0] / 2 + angles[1] / 2), math.sin(angles[0] / 2 + angles[1] / 2)])
    assert (normals @ mid - bounds).max() > 0


@pytest.mark.parametrize("kwargs, message", [
    (dict(limits=MPCLimits(thrust_max=1.0)), "cannot hold the vehicle"),
    (dict(limits=MPCLimits(thrust_max=0.9, f_min=0.5)), "cannot hold the vehicle"),
    (dict(horizon=0), "horizon must be an integer >= 1"),
    (dict(sample_time=0.0), "sample_time must be a finite number > 0"),
    (dict(sample_time=-0.1), "sample_time must be a finite number > 0"),
    (dict(state_weight=np.diag([1, 1, 1, 1, 1, -1.0])), "state_weight"),
    (dict(input_weight=[[1.0, 2.0], [0.0, 1.0]]), "input_weight"),
    (dict(limits=MPCLimits(f_min=1.5)), "f_min"),
])
def test_bad_designs_are_refused_with_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        mpc_design(PVTOLParams(), **kwargs)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kwargs, message", [
    (dict(gimbal_max=math.pi / 2), "gimbal_max must be below pi/2"),
    (dict(thrust_max=-1.0), "thrust_max must be a finite number > 0"),
    (dict(sides=3), "sides must be an integer >= 4"),
    (dict(f_min=-0.1), "f_min must be a finite number >= 0"),
    (dict(thrust_max=2.0, f_min=2.0), "f_min"),
])
def test_bad_limits_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MPCLimits(**kwargs)


def test_a_floor_above_the_target_and_a_failed_qp_are_reported():
    mpc = LinearMPC(mpc_design(limits=MPCLimits(y_min=0.5)))
    with pytest.raises(ValueError, match="below the floor"):
        mpc.command(np.zeros(6), 0.0)
    # hard input limits that no move can meet: f >= 0.9 with a rate limit from f = 0
    stuck = LinearMPC(mpc_design(limits=MPCLimits(thrust_max=1.5, f_min=0.9, thrust_rate=1.0)))
    with pytest.raises(MPCSolveError, match="not solved .* at the state"):
        stuck.command(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), 1.0, previous=np.array([0.0, 0.0]))


def test_the_first_move_equals_python_controls_own_optimal_control_on_a_small_instance():
    """Item 5: python-control's `OptimalControlProblem` (the solver behind its
    `create_mpc_iosystem`: scipy's SLSQP over the moves) on the same discrete model, weights,
    Riccati end cost and input polygon, N = 5, with SLSQP's ftol at 1e-12 (at its default
    1e-6 the moves differ by 3e-5): moves agree to 1e-6 of the hover thrust."""
    import control.optimal as obc

    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), f_min=0.3)
    design = mpc_design(sample_time=0.05, horizon=5, limits=limits)
    plant = ct.ss(design.a, design.b, np.eye(6), np.zeros((6, 2)), dt=design.sample_time)
    g, h = input_halfplanes(design)
    ocp = obc.OptimalControlProblem(
        plant, np.arange(6) * design.sample_time, obc.quadratic_cost(plant, design.q, design.r),
        trajectory_constraints=[obc.input_poly_constraint(plant, g, h)],
        terminal_cost=obc.quadratic_cost(plant, design.p, np.zeros((2, 2))),
        minimize_method="SLSQP", minimize_options={"ftol": 1e-12, "maxiter": 1000})
    mpc = LinearMPC(design)
    moves = []
    for s in ([0.4, 0.1, 0.3, 0.2, 0.1, 0.5], [-0.3, 0.0, 1.6, 0.0, -0.05, 0.0], [0.02, 0.0, 1.01, 0.0, 0.01, 0.0]):
        s = np.array(s)
        reference = ocp.compute_trajectory(mpc.deviation(s, 1.0), print_summary=False)
        assert reference.success
        v = mpc.moves(s, 1.0)[0]
        np.testing.assert_allclose(v, reference.inputs[:, 0], rtol=0, atol=1e-6)
        moves.append(v)
    assert np.ptp(np.array(moves), axis=0).min() > 0.05  # three different answers, not one corner
