"""Flat outputs of the coupled PVTOL and point-to-point planning (issue 6, items 1, 2, 5).

The paper (Lozano et al. 2024, section 5) names trajectory tracking as future work; the
flat point xbar = x + eps sin(theta), ybar = y + eps cos(theta), eps = I / (m l), is the
construction of the issue's background, checked here against eqs 1-3 as the package
derives them.
"""

from __future__ import annotations

import math

import control.flatsys as fs
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from pvtol_design.model import flat, numeric, symbolic
from pvtol_design.model.params import INPUTS, STATES, PVTOLParams

UNIT = PVTOLParams()
# A vehicle with every parameter different, so that a swapped m / I / l shows up.
OTHER = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)


def eps_of(params: PVTOLParams) -> float:
    """eps = I / (m l), typed from the issue."""
    return params.inertia / (params.mass * params.arm_length)


# ------------------------------------------------------------------ symbolic identities


def test_flat_offset_solves_to_inertia_over_mass_times_arm():
    """Solving d xbar''/d tau = d ybar''/d tau = 0 gives eps = +I / (m l) (issue 6)."""
    out = flat.flat_output_expressions()
    m, _, inertia, arm = out.model.params
    assert sp.simplify(out.offset - inertia / (m * arm)) == 0


def test_point_below_the_centre_of_mass_is_not_flat():
    """With the opposite sign, xbar = x - eps sin(theta), tau stays in xbar'' (eq 2)."""
    model = symbolic.derive_model()
    x, _, y, _, theta, _ = model.states
    _, tau = model.inputs
    m, _, inertia, arm = model.params
    eps = inertia / (m * arm)
    for z in (x - eps * sp.sin(theta), y - eps * sp.cos(theta)):
        accel = flat.time_derivative(flat.time_derivative(z, model), model)
        assert sp.simplify(sp.diff(accel, tau)) != 0


def test_flat_point_accelerations_are_tau_free_residuals_simplify_to_zero():
    """xbar'' = fbar sin(theta), ybar'' = fbar cos(theta) - g, no tau (issue 6 background)."""
    residuals = flat.flat_identity_residuals()
    assert residuals.shape == (4, 1)
    assert sp.simplify(residuals) == sp.zeros(4, 1)


def test_flat_point_accelerations_typed_from_the_issue():
    """The derived xbar'', ybar'' equal the issue's formulas, typed here (eqs 1-3)."""
    out = flat.flat_output_expressions()
    _, _, _, _, theta, thetadot = out.model.states
    f, _ = out.model.inputs
    m, g, inertia, arm = out.model.params
    fbar = f / m - inertia / (m * arm) * thetadot**2
    assert sp.simplify(out.flag[0, 2] - fbar * sp.sin(theta)) == 0
    assert sp.simplify(out.flag[1, 2] - (fbar * sp.cos(theta) - g)) == 0
    assert sp.simplify(out.fbar - fbar) == 0


def test_flag_uses_only_declared_symbols():
    """Every free symbol of the flag is a state, input, input rate or parameter."""
    out = flat.flat_output_expressions()
    declared = set(out.model.states) | set(out.model.inputs) | set(out.model.params)
    declared |= set(out.input_rates)
    assert out.flag.free_symbols <= declared
    # the 4th derivative needs all three input rates, the 2nd none of them
    assert set(out.input_rates) <= out.flag[:, 4].free_symbols
    assert not (set(out.input_rates) & out.flag[:, 2].free_symbols)


def test_reverse_of_forward_is_the_identity_symbolically():
    """reverse(forward(x, u)) = (x, u) on the branch fbar > 0, as sympy identities."""
    residuals = flat.flag_round_trip_residuals()
    assert set(residuals) == {*STATES, *INPUTS, "fbar", "sin_theta", "cos_theta"} - {"theta"}
    for name, residual in residuals.items():
        assert sp.simplify(residual) == 0, name


def test_time_derivative_refuses_unmodelled_rates():
    with pytest.raises(ValueError, match="not modelled"):
        flat.time_derivative(sp.Symbol("tau_dot", real=True))


# ------------------------------------------------------------------ numeric maps


def random_states(rng, n, params):
    """States with theta in (-3, 3) and inputs with fbar > 0, plus random input rates."""
    state = rng.uniform(-2, 2, size=(6, n))
    state[4] = rng.uniform(-3.0, 3.0, size=n)
    eps = eps_of(params)
    fbar = rng.uniform(0.05, 3.0, size=n) * params.gravity
    f = params.mass * (fbar + eps * state[5] ** 2)
    tau = rng.uniform(-2, 2, size=n) * params.weight * params.arm_length
    rates = rng.normal(size=(3, n))
    return state, np.vstack([f, tau]), rates


@pytest.mark.parametrize("params", [UNIT, OTHER], ids=["unit", "other"])
def test_reverse_map_inverts_forward_map_at_random_states(params):
    """state_from_flag(flag_from_state(x, u)) = (x, u) to 1e-10 (issue 6, item 5)."""
    rng = np.random.default_rng(6)
    state, inputs, rates = random_states(rng, 500, params)
    zflag = flat.flag_from_state(state, inputs, params, input_rates=rates)
    assert zflag.shape == (2, 5, 500)
    state_back, inputs_back = flat.state_from_flag(zflag, params)
    scale = 1 + np.abs(state)
    np.testing.assert_array_less(np.abs(state_back - state) / scale, 1e-10)
    np.testing.assert_array_less(np.abs(inputs_back - inputs) / (1 + np.abs(inputs)), 1e-10)


@pytest.mark.parametrize("params", [UNIT, OTHER], ids=["unit", "other"])
def test_forward_map_inverts_reverse_map_at_random_flags(params):
    """flag_from_state(state_from_flag(z)) = z, with the input rates the flag implies.

    The 3rd and 4th derivatives need f', f'' and tau'. The flag fixes
    fbar' = b . z''' and fbar'' = b . z'''' + fbar theta'^2 (b = (sin, cos) theta), and,
    with tau' = 0, f' = m (fbar' + 2 eps theta' theta''), f'' = m (fbar'' + 2 eps theta''^2)
    (differentiating fbar = f / m - eps theta'^2 by hand).
    """
    rng = np.random.default_rng(7)
    n, g, m, eps = 400, params.gravity, params.mass, eps_of(params)
    zflag = rng.normal(size=(2, 5, n)) * np.array([3, 1, 0.5 * g, 0.5 * g, 0.5 * g])[None, :, None]
    state, inputs = flat.state_from_flag(zflag, params)
    theta, thetadot = state[4], state[5]
    thetaddot = inputs[1] / params.inertia
    b = np.array([np.sin(theta), np.cos(theta)])
    fbar = np.hypot(zflag[0, 2], zflag[1, 2] + g)
    fbar_dot = np.sum(b * zflag[:, 3], axis=0)
    fbar_ddot = np.sum(b * zflag[:, 4], axis=0) + fbar * thetadot**2
    rates = np.array(
        [
            m * (fbar_dot + 2 * eps * thetadot * thetaddot),
            m * (fbar_ddot + 2 * eps * thetaddot**2),
            np.zeros(n),
        ]
    )
    again = flat.flag_from_state(state, inputs, params, input_rates=rates)
    np.testing.assert_allclose(again, zflag, rtol=1e-10, atol=1e-10)


def test_flag_entries_are_time_derivatives_along_a_simulated_flight():
    """Along an integrated flight with smooth f(t), tau(t), flag[k+1] = d flag[k] / dt.

    xbar, ybar are recomputed here from x, y, theta (issue formula), and the derivatives
    are central differences of the flag, independent of the symbolic differentiation.
    """
    params = OTHER
    p = numeric.param_vector(params)
    rhs = numeric.plant_rhs()

    def inputs_at(t):
        f = params.weight * (1.1 + 0.2 * np.sin(0.7 * t))
        tau = 0.05 * np.cos(1.3 * t)
        rates = np.array(
            [params.weight * 0.14 * np.cos(0.7 * t), -params.weight * 0.098 * np.sin(0.7 * t),
             -0.065 * np.sin(1.3 * t)]
        )
        return np.array([f, tau]), rates

    x0 = np.array([0.0, 0.1, 1.0, -0.2, 0.3, 0.1])
    sol = solve_ivp(lambda t, s: rhs(s, inputs_at(t)[0], p), (0, 2), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13, dense_output=True)
    h = 1e-3
    for t in (0.5, 1.0, 1.5):
        flags = []
        for tk in (t - h, t, t + h):
            u, rates = inputs_at(tk)
            flags.append(flat.flag_from_state(sol.sol(tk), u, params, input_rates=rates))
        state = sol.sol(t)
        eps = eps_of(params)
        np.testing.assert_allclose(
            flags[1][:, 0], [state[0] + eps * np.sin(state[4]), state[2] + eps * np.cos(state[4])],
            rtol=1e-12,
        )
        central = (flags[2][:, :4] - flags[0][:, :4]) / (2 * h)
        np.testing.assert_allclose(central, flags[1][:, 1:], rtol=0, atol=1e-5)


def test_reverse_map_raises_at_free_fall():
    """fbar = |(xbar'', ybar'' + g)| = 0: the flat point falls freely, theta is undefined."""
    for params in (UNIT, OTHER):
        zflag = np.zeros((2, 5))
        zflag[1, 2] = -params.gravity
        with pytest.raises(ValueError, match="fbar"):
            flat.state_from_flag(zflag, params)
    batch = np.zeros((2, 5, 3))
    batch[1, 2, 1] = -UNIT.gravity  # one singular column among regular ones
    with pytest.raises(ValueError, match="free fall"):
        flat.state_from_flag(batch, UNIT)


def test_inverted_thrust_state_comes_back_as_its_twin_with_theta_plus_pi():
    """fbar < 0 is not in the chart: the flag of such a state reverses to theta + pi, fbar > 0."""
    state = np.array([0.5, 0.1, 2.0, -0.3, 0.2, 0.4])
    inputs = np.array([-0.5, 0.1])  # fbar = -0.5 - 0.16 < 0
    zflag = flat.flag_from_state(state, inputs, UNIT)
    twin, twin_inputs = flat.state_from_flag(zflag, UNIT)
    assert math.isclose(twin[4], state[4] - math.pi, rel_tol=1e-12)
    eps, m = eps_of(UNIT), UNIT.mass
    assert twin_inputs[0] / m - eps * twin[5] ** 2 > 0
    # Same theta', theta'' and opposite fbar; with f' = f'' = tau' = 0 for the original,
    # fbar' = -2 eps theta' theta'' and fbar'' = -2 eps theta''^2, so the twin's
    # f' = m (-fbar' + 2 eps theta' theta'') and f'' = m (-fbar'' + 2 eps theta''^2):
    thetadot, thetaddot = state[5], inputs[1] / UNIT.inertia
    twin_rates = [4 * m * eps * thetadot * thetaddot, 4 * m * eps * thetaddot**2, 0.0]
    np.testing.assert_allclose(
        flat.flag_from_state(twin, twin_inputs, UNIT, input_rates=twin_rates), zflag, atol=1e-12
    )


@pytest.mark.parametrize(
    "call, error",
    [
        (lambda: flat.state_from_flag(np.zeros((2, 4))), ValueError),
        (lambda: flat.state_from_flag(np.full((2, 5), np.nan)), ValueError),
        (lambda: flat.state_from_flag(np.zeros((2, 5)), params={"mass": 1}), TypeError),
        (lambda: flat.flag_from_state(np.zeros(5), [1, 0]), ValueError),
        (lambda: flat.flag_from_state(np.zeros(6), [1, 0], input_rates=[0, 0]), ValueError),
        (lambda: flat.flag_from_state("state", [1, 0]), TypeError),
    ],
)
def test_flag_maps_reject_bad_arguments(call, error):
    with pytest.raises(error):
        call()


# ------------------------------------------------------------------ FlatSystem


def test_flat_system_has_the_plant_signals_and_inverts_its_maps():
    sys = flat.make_flat_system(OTHER)
    assert isinstance(sys, fs.FlatSystem)
    assert sys.state_labels == list(STATES)
    assert sys.input_labels == list(INPUTS)
    assert sys.output_labels == ["xbar", "ybar"]
    assert sys.params == {}  # adds no key to an interconnection
    state = np.array([1.0, 0.2, 3.0, -0.1, 0.3, -0.2])
    inputs = np.array([1.2 * OTHER.weight, 0.4])
    zflag = sys.forward(state, inputs, {"unrelated_gain": 3.0})
    assert len(zflag) == 2 and all(z.shape == (5,) for z in zflag)
    state_back, inputs_back = sys.reverse(zflag, {})
    np.testing.assert_allclose(state_back, state, atol=1e-12)
    np.testing.assert_allclose(inputs_back, inputs, atol=1e-12)
    expected_rhs = numeric.plant_rhs()(state, inputs, numeric.param_vector(OTHER))
    np.testing.assert_allclose(sys.dynamics(0, state, inputs), expected_rhs)
    eps = eps_of(OTHER)
    np.testing.assert_allclose(
        sys.output(0, state, inputs), [1.0 + eps * np.sin(0.3), 3.0 + eps * np.cos(0.3)]
    )


# ------------------------------------------------------------------ planning


def smootherstep9(s):
    """The C4 smoothstep 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9 (known formula)."""
    return 126 * s**5 - 420 * s**6 + 540 * s**7 - 315 * s**8 + 70 * s**9


@pytest.fixture(scope="module")
def maneuver():
    """The issue's manoeuvre: hover at (0, 1) to hover at (5, 3) in 10 s."""
    return flat.plan_point_to_point((0, 1), (5, 3), 10.0)


def test_planned_maneuver_starts_and_ends_at_hover(maneuver):
    """Issue 6 item 2: theta = 0, all rates 0, f = m g, tau = 0 at both ends."""
    traj = maneuver
    for k, (x, y) in ((0, (0, 1)), (-1, (5, 3))):
        np.testing.assert_allclose(traj.states[:, k], [x, 0, y, 0, 0, 0], atol=1e-9)
        np.testing.assert_allclose(traj.inputs[:, k], [UNIT.weight, 0], atol=1e-9)
    assert traj.time[0] == 0 and traj.time[-1] == 10.0
    assert traj.states.shape == (6, traj.time.size) and traj.inputs.shape == (2, traj.time.size)
    assert traj.feasibility.feasible and traj.feasibility.solves == 0
    assert traj.feasibility.fbar_min > 0


def test_minimal_plan_flat_outputs_are_the_c4_smoothstep(maneuver):
    """With 10 coefficients the flag conditions fix each flat output to the degree-9 smoothstep."""
    t = np.linspace(-1.0, 11.0, 121)
    zflag = maneuver.flag(t)
    s = np.clip(t / 10.0, 0, 1)
    eps = eps_of(UNIT)
    np.testing.assert_allclose(zflag[0, 0], 0 + 5 * smootherstep9(s), atol=1e-9)
    np.testing.assert_allclose(zflag[1, 0], 1 + eps + 2 * smootherstep9(s), atol=1e-9)


def test_bezier_basis_gives_the_same_minimal_plan(maneuver):
    """Polynomial and Bezier bases of 10 functions span the same polynomials."""
    bezier = flat.plan_point_to_point((0, 1), (5, 3), 10.0, basis="bezier")
    np.testing.assert_allclose(bezier.states, maneuver.states, atol=1e-8)
    np.testing.assert_allclose(bezier.inputs, maneuver.inputs, atol=1e-8)


def test_trajectory_eval_matches_python_control_and_holds_hover_outside(maneuver):
    t = np.linspace(0, 10, 7)
    states, inputs = maneuver.eval(t)
    ref_states, ref_inputs = maneuver.flat_trajectory.eval(t)
    np.testing.assert_allclose(states, ref_states, atol=1e-12)
    np.testing.assert_allclose(inputs, ref_inputs, atol=1e-12)
    state, inputs = maneuver.eval(12.0)
    assert state.shape == (6,) and inputs.shape == (2,)
    np.testing.assert_allclose(state, [5, 0, 3, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(inputs, [1, 0], atol=1e-9)
    with pytest.raises(ValueError):
        maneuver.eval(np.nan)


def test_dense_grid_thrust_and_gimbal_follow_eqs_4_to_6(maneuver):
    """F = sqrt(f^2 + (tau / l)^2), tan gamma = (tau / l) / f (eqs 4-6), typed here."""
    f, tau = maneuver.inputs
    np.testing.assert_allclose(maneuver.thrust, np.hypot(f, tau / UNIT.arm_length))
    np.testing.assert_allclose(maneuver.gamma, np.arctan(tau / UNIT.arm_length / f))
    rep = maneuver.feasibility
    assert rep.thrust_peak == pytest.approx(np.max(maneuver.thrust))
    assert rep.gimbal_peak == pytest.approx(np.max(np.abs(maneuver.gamma)))


def test_open_loop_replay_follows_the_planned_states(maneuver):
    """Integrating eqs 1-3 with the planned f(t), tau(t) reproduces the plan over 10 s.

    Open loop the hover linearization is nilpotent (all six eigenvalues 0: x is fed by theta
    through two integrators, theta by tau through two), so integration errors grow
    polynomially, not exponentially. A local error ~ rtol |state| <= 1e-10 * 5 per unit
    time, propagated through the chain tau -> theta -> x over T = 10 s, stays below
    1e-10 * 5 * (1 + T + T^2 / 2 + T^3 / 6) ~ 1.1e-7: the bound asserted. Measured: 2.3e-10.
    """
    a_hover, _ = numeric.hover_linearization(UNIT)
    np.testing.assert_allclose(np.linalg.eigvals(a_hover), 0, atol=1e-12)
    p = numeric.param_vector(UNIT)
    rhs = numeric.plant_rhs()

    def replay(t, s):
        return rhs(s, maneuver.eval(t)[1], p)

    sol = solve_ivp(replay, (0, 10), maneuver.states[:, 0], method="DOP853",
                    rtol=1e-10, atol=1e-12, t_eval=maneuver.time)
    assert sol.success
    deviation = np.max(np.abs(sol.y - maneuver.states))
    assert deviation < 1.1e-7


def test_gimbal_and_thrust_limits_hold_on_a_dense_grid():
    """Limits 16 deg and F <= 1.5 m g: the unconstrained plan needs about 21 deg, the
    constrained one stays within both limits at 4001 points, not only at the collocation points.
    """
    gimbal_max, thrust_max = math.radians(16), 1.5 * UNIT.weight
    free = flat.plan_point_to_point((0, 1), (5, 3), 10.0)
    assert free.feasibility.gimbal_peak > gimbal_max  # the limit is active
    traj = flat.plan_point_to_point(
        (0, 1), (5, 3), 10.0, gimbal_max=gimbal_max, thrust_max=thrust_max
    )
    rep = traj.feasibility
    assert rep.feasible, rep.violations
    assert rep.solver_success is True and rep.solves >= 1
    states, inputs = traj.eval(np.linspace(0, 10, 4001))
    f, tau = inputs
    assert np.max(np.abs(np.arctan2(tau / UNIT.arm_length, f))) <= gimbal_max * (1 + 1e-9)
    assert np.max(np.hypot(f, tau / UNIT.arm_length)) <= thrust_max * (1 + 1e-9)
    np.testing.assert_allclose(states[:, 0], [0, 0, 1, 0, 0, 0], atol=1e-8)
    np.testing.assert_allclose(states[:, -1], [5, 0, 3, 0, 0, 0], atol=1e-8)


def test_too_small_gimbal_limit_is_reported_infeasible():
    """5 deg cannot move 5 m in 10 s: near hover xbar'''' ~ g theta'' = g (l / I) F sin(gamma),
    and a rest-to-rest move of D in T needs max |xbar''''| >= 384 D / T^4 (minimum-peak snap
    of four integrators, by linear programming), so F sin(gamma) >= 0.192 and with
    F <= 1.5 N, gamma >= 7.4 deg.
    """
    traj = flat.plan_point_to_point(
        (0, 1), (5, 3), 10.0, gimbal_max=math.radians(5), thrust_max=1.5, basis="bezier"
    )
    rep = traj.feasibility
    assert not rep.feasible
    assert rep.violations
    assert rep.gimbal_peak > math.radians(5)
    assert any("gimbal" in v for v in rep.violations)


def test_plan_with_other_parameters_ends_at_its_hover_thrust():
    traj = flat.plan_point_to_point((1, 0), (-2, 4), 6.0, params=OTHER, n_points=201)
    np.testing.assert_allclose(traj.inputs[:, 0], [OTHER.weight, 0], atol=1e-8)
    np.testing.assert_allclose(traj.states[:, -1], [-2, 0, 4, 0, 0, 0], atol=1e-8)
    assert traj.time.size == 201 and not traj.states.flags.writeable


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"duration": 0.0}, ValueError, "duration"),
        ({"duration": math.inf}, ValueError, "duration"),
        ({"duration": "10"}, TypeError, "duration"),
        ({"start": (0, math.nan)}, ValueError, "start"),
        ({"end": (1, 2, 3)}, TypeError, "end"),
        ({"end": 5}, TypeError, "end"),
        ({"basis": "chebyshev"}, ValueError, "basis"),
        ({"thrust_max": -1.0}, ValueError, "thrust_max"),
        ({"thrust_max": 0.9}, ValueError, "hover thrust"),
        ({"gimbal_max": math.pi / 2}, ValueError, "gimbal_max"),
        ({"gimbal_max": 0.0}, ValueError, "gimbal_max"),
        ({"gimbal_max": 0.3, "n_basis": 10}, ValueError, "n_basis"),
        ({"n_basis": 9}, ValueError, "n_basis"),
        ({"n_basis": 12.0}, TypeError, "n_basis"),
        ({"n_points": True}, TypeError, "n_points"),
        ({"params": {"mass": 1.0}}, TypeError, "params"),
    ],
)
def test_plan_rejects_bad_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        flat.plan_point_to_point(**kwargs)
