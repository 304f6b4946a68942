"""Nonlinear MPC (issue 18 items 2 and 5): its model against the simulated plant, its limits
on the nonlinear plant, its cost against the linear MPC's plan flown on the same model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

pytest.importorskip("casadi")

from pvtol_design.controllers.mpc import SLACK_CURVATURE, LinearMPC, MPCLimits, mpc_design  # noqa: E402
from pvtol_design.controllers.nmpc import NMPC, casadi_rhs  # noqa: E402
from pvtol_design.model import generated, numeric  # noqa: E402
from pvtol_design.model.params import PVTOLParams  # noqa: E402

GENERAL = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)


def plant(params, drag=0.0):
    p = numeric.open_air_param_vector(params, drag)
    return lambda s, u: np.asarray(generated.open_air_rhs(0.0, s, (u[0], u[1], 0.0, 0.0, 0.0), p), dtype=float)


@pytest.mark.parametrize("params, drag", [(PVTOLParams(), 0.0), (GENERAL, 0.3)])
def test_the_casadi_model_is_the_simulated_plant(params, drag):
    """One source of truth: the CasADi expressions lambdified from the sympy model equal the
    generated right-hand side the simulations integrate, to rounding (terms are O(10))."""
    rhs, ref = casadi_rhs(params, drag), plant(params, drag)
    rng = np.random.default_rng(11)
    for _ in range(50):
        s, u = rng.uniform(-3, 3, 6), rng.uniform(-5, 25, 2)
        np.testing.assert_allclose(np.asarray(rhs(s, u)).ravel(), ref(s, u), rtol=1e-13, atol=1e-13)


def _rk4_cost(design, rhs, state, y_d, moves, substeps=2):
    """The NMPC's objective of a move sequence, by a plain loop: RK4 on the plant's own
    right-hand side, the quadratic cost of the deviations and moves, the Riccati end cost and
    the penalty rho s + c s^2 on the tilt s beyond theta_max."""
    h, weight = design.sample_time / substeps, design.params.mass * design.params.gravity
    s, cost = np.array(state, dtype=float), 0.0
    hover = np.array([0.0, 0.0, y_d, 0.0, 0.0, 0.0])
    for u in moves:
        z, v = s - hover, u - [weight, 0.0]
        cost += z @ design.q @ z + v @ design.r @ v
        for _ in range(substeps):
            k1 = rhs(s, u)
            k2 = rhs(s + h / 2 * k1, u)
            k3 = rhs(s + h / 2 * k2, u)
            k4 = rhs(s + h * k3, u)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if design.limits.theta_max is not None:
            slack = max(0.0, abs(s[4]) - design.limits.theta_max)
            cost += design.soft_penalty * slack + SLACK_CURVATURE * slack**2
    z = s - hover
    return cost + z @ design.p @ z


def test_the_nmpc_optimum_is_no_worse_than_the_linear_mpc_plan_on_the_nonlinear_model():
    """Item 5: the linear MPC's moves meet the NMPC's constraints (an inner polygon of the
    thrust disc, the same cone and rate rows), so flown on the nonlinear model they cost at
    least the NMPC's optimum."""
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), thrust_rate=2.0, theta_max=0.4)
    design = mpc_design(sample_time=0.05, horizon=20, limits=limits)
    linear, nonlinear = LinearMPC(design), NMPC(design)
    rhs = plant(PVTOLParams())
    gaps = []
    for state in ([0.4, 0.1, 0.3, 0.2, 0.1, 0.5], [-2.0, 0.5, 0.5, -0.3, 0.3, 0.0], [0.05, 0.0, 0.98, 0.0, -0.02, 0.0]):
        y_d = 20.0 if state[0] == 0.4 else 1.0
        moves = linear.moves(state, y_d) + [1.0, 0.0]
        linear_cost = _rk4_cost(design, rhs, state, y_d, moves)
        nonlinear.command(state, y_d)
        nonlinear_cost = nonlinear.last["objective"]
        # and the NMPC's own plan, costed by the plain loop, is its objective: the plan's
        # shooting defects (IPOPT's scaled tolerance 1e-10) move the cost by up to 1.5e-7
        # relative (measured); a wrong model or cost term moves it by orders more
        assert _rk4_cost(design, rhs, state, y_d, nonlinear.plan()[1]) == pytest.approx(nonlinear_cost, rel=1e-6)
        assert nonlinear_cost <= linear_cost * (1 + 1e-9)
        gaps.append(linear_cost / nonlinear_cost)
        nonlinear._guess = None  # each state from a cold start
    assert max(gaps) > 1.01  # far from hover the nonlinear model pays off: not equal by accident


def test_near_hover_the_nmpc_is_the_linear_mpc_to_second_order():
    """Without active limits the NMPC's first move differs from the discrete LQR's (the linear
    MPC's) by O(|z|^2) plus the RK4 model's O(h^4) difference from the exact ZOH model:
    halving the deviation divides the difference by about 4."""
    design = mpc_design(sample_time=0.05, horizon=20)
    linear, nonlinear = LinearMPC(design), NMPC(design, substeps=8)
    direction = np.array([0.3, -0.2, 0.4, 0.1, 0.5, -0.3])
    errors = []
    for amplitude in (0.2, 0.1, 0.05):
        s = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]) + amplitude * direction
        errors.append(np.abs(nonlinear.command(s, 1.0) - linear.command(s, 1.0)).max())
    ratios = errors[0] / errors[1], errors[1] / errors[2]
    assert all(3.0 < r < 5.0 for r in ratios), (errors, ratios)


def test_on_the_nonlinear_plant_the_nmpc_meets_the_exact_limits():
    """Item 5: on Algorithm 3's climb the NMPC's own F, gamma, their rates and f_min hold to
    1e-9 relative (IPOPT's constraint tolerance 1e-10), with F and gamma at their limits."""
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), thrust_rate=2.0,
                       gimbal_rate=math.radians(30), f_min=0.05, theta_max=0.5)
    nmpc = NMPC(mpc_design(sample_time=0.05, horizon=15, limits=limits))
    rhs = plant(PVTOLParams())
    x, previous, commands = np.array([0.4, 0.1, 0.3, 0.2, 0.1, 0.5]), None, []
    for _ in range(80):
        u = nmpc.command(x, 20.0, previous)
        commands.append(u)
        previous = u
        x = solve_ivp(lambda t, s, u=u: rhs(s, u), (0.0, 0.05), x, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    c = np.array(commands)
    thrust, gamma = np.hypot(c[:, 0], c[:, 1]), np.arctan2(c[:, 1], c[:, 0])
    assert thrust.max() <= 1.5 * (1 + 1e-9) and thrust.max() > 1.5 * (1 - 1e-6)
    assert np.abs(gamma).max() <= math.radians(10) * (1 + 1e-9) and np.abs(gamma).max() > math.radians(10) * (1 - 1e-6)
    assert c[:, 0].min() >= 0.05 * (1 - 1e-9)
    assert np.abs(np.diff(c[:, 0])).max() <= 2.0 * 0.05 * (1 + 1e-9)
    assert np.abs(np.diff(gamma)).max() <= math.radians(30) * 0.05 * (1 + 1e-9)


def test_bad_nmpc_designs_are_refused():
    with pytest.raises(ValueError, match="gimbal rate limit needs f_min > 0"):
        NMPC(mpc_design(limits=MPCLimits(gimbal_rate=0.5)))
    with pytest.raises(ValueError, match="gimbal rate limit needs the solver daqp"):
        LinearMPC(mpc_design(limits=MPCLimits(gimbal_rate=0.5, f_min=0.1)), solver="osqp")
    with pytest.raises(ValueError, match="substeps must be an integer >= 1"):
        NMPC(mpc_design(), substeps=0)
    with pytest.raises(TypeError, match="design must be an MPCDesign"):
        NMPC("mpc")
