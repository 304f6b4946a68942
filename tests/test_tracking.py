"""Tracking controller and trajectory source (issue 6, items 3 and 5).

The paper (Lozano et al. 2024, sec 5) leaves trajectory tracking as future work; the issue
asks for feedforward from the flat trajectory plus feedback, with the hover-to-hover
manoeuvre (0, 1) -> (5, 3) in 10 s tracked to 1e-2 on the nominal plant and a bounded
error with a 10 % mass mismatch.
"""

from __future__ import annotations

import dataclasses
import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_design.controllers import tracking
from pvtol_design.model import flat, numeric
from pvtol_design.model.params import INPUTS, STATES, PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation import fast
from pvtol_design.simulation.closed_loop import closed_loop

UNIT = PVTOLParams()
OTHER = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)


def smootherstep9(s):
    """The C4 smoothstep 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9 (known formula)."""
    return 126 * s**5 - 420 * s**6 + 540 * s**7 - 315 * s**8 + 70 * s**9


def position_error(result, states=None):
    """|(x, y) - (x_ref, y_ref)| recomputed from the response and Trajectory.eval."""
    ref, _ = result.trajectory.eval(result.time)
    resp = result.response
    return np.hypot(resp.signal("x") - ref[0], resp.signal("y") - ref[2])


@pytest.fixture(scope="module")
def maneuver():
    """The issue's manoeuvre: hover at (0, 1) to hover at (5, 3) in 10 s."""
    return flat.plan_point_to_point((0, 1), (5, 3), 10.0)


@pytest.fixture(scope="module")
def limited():
    """A trajectory of 14 Bezier functions optimized under F and gamma limits."""
    traj = flat.plan_point_to_point(
        (1, 2), (-2, 3), 8.0, params=OTHER, basis="bezier", gimbal_max=math.radians(25),
        thrust_max=1.4 * OTHER.weight, n_points=201,
    )
    assert traj.n_basis == 14
    return traj


# ------------------------------------------------------------------ reference in the kernels


def test_monomial_coefficients_of_the_minimal_plan_are_the_smoothstep(maneuver):
    """xbar = 5 S(t / T), ybar = 1 + eps + 2 S(t / T), S the degree-9 smoothstep (eps = 1)."""
    coeffs = tracking.monomial_coefficients(maneuver)
    step = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float)
    np.testing.assert_allclose(coeffs[0], 5 * step, atol=1e-9)
    np.testing.assert_allclose(coeffs[1], 2 * step + np.eye(10)[0] * 2.0, atol=1e-9)


def test_monomial_coefficients_reproduce_the_bezier_flat_outputs(limited):
    t = np.linspace(0, limited.duration, 33)
    coeffs = tracking.monomial_coefficients(limited)
    values = np.polynomial.polynomial.polyval(t / limited.duration, coeffs.T)
    np.testing.assert_allclose(values, limited.flag(t)[:, 0], atol=1e-10)


@pytest.mark.parametrize("which", ["minimal", "limited"])
def test_trajectory_source_reproduces_trajectory_eval(which, maneuver, limited):
    """The source block's outputs equal Trajectory.eval (states, f, tau), also outside [0, T]."""
    traj = maneuver if which == "minimal" else limited
    src = tracking.make_trajectory_source(traj)
    assert src.ninputs == 0 and src.nstates == 0
    assert src.output_labels == [f"{s}_ref" for s in STATES + INPUTS]
    t = np.linspace(-1.0, traj.duration + 1.0, 41)
    got = np.column_stack([src.output(tk, [], []) for tk in t])
    states, inputs = traj.eval(t)
    scale = 1 + np.abs(np.vstack([states, inputs]))
    assert np.max(np.abs(got - np.vstack([states, inputs])) / scale) < 1e-9


def test_trajectory_source_runs_in_python_control_and_in_the_fused_loop(maneuver):
    """input_output_response of the input-less block, and the fused numpy outputs, equal eval."""
    src = tracking.make_trajectory_source(maneuver)
    t = np.linspace(0, 12, 25)
    resp = ct.input_output_response(src, t, 0)
    states, inputs = maneuver.eval(t)
    np.testing.assert_allclose(resp.outputs, np.vstack([states, inputs]), atol=1e-9)
    # next to a plant and a tracking controller in one interconnection (no key collision)
    plant, ctrl = make_plant(), tracking.make_tracking_controller(maneuver)
    loop = ct.interconnect(
        [plant, ctrl, src], inputs=["y_d"], outputs=list(tracking.REFERENCE_SIGNALS)
    )
    fused = fast.fuse(loop)
    assert fused.native
    x = np.zeros((loop.nstates, t.size))
    out = fused.outputs(t, x, np.zeros((1, 1)), fused.param_vector()[:, None])
    np.testing.assert_allclose(out, np.vstack([states, inputs]), atol=1e-9)


def test_controller_on_the_reference_commands_the_feedforward(maneuver):
    """On the reference (e = q = 0) the output is (f_ref, tau_ref) = Trajectory.eval."""
    ctrl = tracking.make_tracking_controller(maneuver)
    for tk in (0.0, 2.5, 5.0, 6.9, 10.0, 14.0):
        state, inputs = maneuver.eval(tk)
        out = ctrl.output(tk, [0.0, 0.0], np.append(state, 123.0))  # y_d is not used
        np.testing.assert_allclose(out, inputs, atol=1e-10)
        np.testing.assert_allclose(ctrl.dynamics(tk, [0, 0], np.append(state, 0.0)), 0, atol=1e-10)


def test_controller_feedback_is_minus_k_times_the_flat_point_error(maneuver):
    """Off the reference, (f, tau) - (f_ref, tau_ref) = -K e with e computed from the issue's
    xbar = x + eps sin(theta), ybar = y + eps cos(theta) and their derivatives."""
    gains = np.arange(16.0).reshape(2, 8) / 10 - 0.7
    ctrl = tracking.make_tracking_controller(maneuver, gains=gains)
    np.testing.assert_array_equal(tracking.controller_gains(ctrl), gains)
    tk, q = 4.0, np.array([0.3, -0.2])
    ref, u_ref = maneuver.eval(tk)
    state = ref + np.array([0.1, -0.2, 0.05, 0.3, -0.04, 0.2])
    eps = 1.0

    def flat_coords(s):
        x, xd, y, yd, th, thd = s
        return np.array([x + eps * np.sin(th), xd + eps * np.cos(th) * thd,
                         y + eps * np.cos(th), yd - eps * np.sin(th) * thd, th, thd])

    e = flat_coords(state) - flat_coords(ref)
    expected = u_ref - gains @ np.concatenate([e, q])
    np.testing.assert_allclose(ctrl.output(tk, q, np.append(state, 0.0)), expected, atol=1e-12)
    np.testing.assert_allclose(ctrl.dynamics(tk, q, np.append(state, 0.0)), e[[0, 2]], atol=1e-12)


def test_flat_coordinates_remove_tau_from_the_translation_at_hover():
    """J A J^-1, J B at hover: xbar'' = g theta with no tau, ybar'' = (f - m g) / m (issue 6)."""
    for params in (UNIT, OTHER):
        a_mat, b_mat = numeric.hover_linearization(params)
        jac = tracking.flat_error_jacobian(params)
        a_bar = jac @ a_mat @ np.linalg.inv(jac)
        b_bar = jac @ b_mat
        expected_a = np.zeros((6, 6))
        expected_a[0, 1] = expected_a[2, 3] = expected_a[4, 5] = 1.0
        expected_a[1, 4] = params.gravity
        expected_b = np.zeros((6, 2))
        expected_b[3, 0] = 1 / params.mass
        expected_b[5, 1] = 1 / params.inertia
        np.testing.assert_allclose(a_bar, expected_a, atol=1e-12)
        np.testing.assert_allclose(b_bar, expected_b, atol=1e-12)


@pytest.mark.parametrize("integral", [True, False])
def test_gains_are_the_lqr_of_the_hover_model_with_transformed_weights(integral):
    """LQR is coordinate-free: K J equals the LQR gain of the CM-coordinate hover model with
    weights J^T Q J (python-control's lqr on the unchanged A, B)."""
    params = OTHER
    n = 8 if integral else 6
    state_scales = np.linspace(0.05, 0.4, n)
    input_scales = (0.2, 0.5)
    gain = tracking.tracking_gains(params, integral=integral, state_scales=state_scales,
                                   input_scales=input_scales)
    assert gain.shape == (2, n)
    a_mat, b_mat = numeric.hover_linearization(params)
    jac = np.eye(n)
    jac[:6, :6] = tracking.flat_error_jacobian(params)
    if integral:
        rows = np.zeros((2, 6))
        rows[0] = jac[0, :6]
        rows[1] = jac[2, :6]
        a_mat = np.block([[a_mat, np.zeros((6, 2))], [rows, np.zeros((2, 2))]])
        b_mat = np.vstack([b_mat, np.zeros((2, 2))])
    q_mat = jac.T @ np.diag(1 / state_scales**2) @ jac
    r_mat = np.diag(1 / (np.array(input_scales) * [params.weight, params.weight * params.arm_length]) ** 2)
    expected, _, poles = ct.lqr(a_mat, b_mat, q_mat, r_mat)
    np.testing.assert_allclose(gain @ jac, expected, rtol=1e-6, atol=1e-9)
    assert np.all(np.real(poles) < 0)


# ------------------------------------------------------------------ closed loop, nominal


def test_tracking_controller_closes_the_loop_with_closed_loop_unchanged(maneuver):
    loop = closed_loop(make_plant(), tracking.make_tracking_controller(maneuver))
    assert loop.input_labels == ["y_d"]
    assert loop.nstates == 8
    assert loop.state_labels[6:] == [
        "tracking_controller_xbar_err_int", "tracking_controller_ybar_err_int"
    ]


@pytest.fixture(scope="module")
def nominal(maneuver):
    return tracking.track(maneuver, hold=5.0)


def test_nominal_tracking_error_of_the_issue_maneuver_is_below_1e_2(nominal):
    """Issue 6 item 5: (0, 1) -> (5, 3) in 10 s, nominal plant, error below 1e-2 over the run.

    The feedforward is exact, so the measured error is the integration error (~1e-10).
    """
    assert nominal.response.status == "ok"
    assert nominal.time[-1] == pytest.approx(15.0)
    err = position_error(nominal)
    assert np.max(err) < 1e-2
    ref, _ = nominal.trajectory.eval(nominal.time)
    states = np.vstack([nominal.response.signal(s) for s in STATES])
    assert np.max(np.abs(states - ref)) < 1e-2
    # the measured values, and the metrics agree with the recomputation
    assert np.max(err) < 1e-8
    assert nominal.metrics.max_position_error == pytest.approx(np.max(err))
    assert nominal.metrics.rms_position_error == pytest.approx(np.sqrt(np.mean(err**2)))
    assert nominal.metrics.final_position_error == pytest.approx(err[-1])
    assert nominal.metrics.max_state_error == pytest.approx(np.max(np.abs(states - ref)))
    # the vehicle really flew: commands match the plan's F and gamma
    assert nominal.metrics.thrust_peak == pytest.approx(nominal.trajectory.feasibility.thrust_peak, rel=1e-6)
    assert nominal.metrics.gimbal_peak == pytest.approx(nominal.trajectory.feasibility.gimbal_peak, rel=1e-6)


@pytest.mark.parametrize(
    "params",
    [OTHER, PVTOLParams(mass=0.7, gravity=3.0, inertia=2.5, arm_length=1.7)],
    ids=["m2-g9.81-I0.3-l0.5", "m0.7-g3-I2.5-l1.7"],
)
def test_nominal_tracking_with_general_parameters_is_exact_to_1e_6(params):
    """With m, I, l != 1 the flat point is eps = I / (m l) above the CM: the feedforward and
    the error coordinates must use that eps for the nominal error to vanish (issue 10 item 2:
    eps = I / l passed every test, all of which flew unit parameters). Measured ~1e-10."""
    traj = flat.plan_point_to_point((0, 1), (3, 2), 8.0, params=params)
    result = tracking.track(traj, hold=2.0, accelerator="numpy")
    assert result.response.status == "ok"
    err = position_error(result)
    assert np.max(err) < 1e-6
    assert result.metrics.max_position_error < 1e-6 and result.metrics.max_flat_error < 1e-6
    assert result.metrics.max_state_error < 1e-6
    np.testing.assert_allclose(
        tracking.flat_point(result.trajectory.states, params),
        result.trajectory.flag(result.trajectory.time)[:, 0, :], atol=1e-9,
    )


def test_feedback_removes_an_initial_error_that_feedforward_alone_keeps(maneuver):
    """From 0.1 m, -0.1 m and 0.05 rad off the start the loop converges; with K = 0 it does not."""
    x0 = maneuver.states[:, 0] + np.array([0.1, 0.0, -0.1, 0.0, 0.05, 0.0])
    closed = tracking.track(maneuver, x0=x0, hold=10.0)
    err = position_error(closed)
    assert closed.response.status == "ok"
    assert err[0] == pytest.approx(math.hypot(0.1, 0.1))
    assert err[-1] < 0.05 * err[0]
    open_loop = tracking.make_tracking_controller(maneuver, gains=np.zeros((2, 8)))
    drift = tracking.track(maneuver, x0=x0, hold=10.0, controller=open_loop)
    assert position_error(drift)[-1] > err[0]


def test_python_control_backend_agrees_with_the_fast_backend():
    """Same blocks, two integrators: control.input_output_response and the fused loop."""
    traj = flat.plan_point_to_point((0, 1), (0.5, 1.2), 5.0, n_points=101)
    heavy = dataclasses.replace(traj.params, mass=1.1)
    ref = tracking.track(traj, plant_params=heavy, hold=1.0, backend="python-control", rtol=1e-8, atol=1e-10)
    got = tracking.track(traj, plant_params=heavy, hold=1.0, rtol=1e-8, atol=1e-10)
    assert ref.response.status == got.response.status == "ok"
    assert ref.metrics.max_position_error > 1e-2  # the feedback is at work
    np.testing.assert_allclose(got.response.outputs, ref.response.outputs, atol=1e-7)


# ------------------------------------------------------------------ mass mismatch


def linearized_error(traj, plant_params, gain, t_eval):
    """Position error predicted by the loop linearized along the reference.

    e = s - s_ref obeys e' = A(t) e + B(t) (u - u_ref) + d(t), with A, B the plant's Jacobians
    (central differences of numeric.plant_rhs) at the reference and d = rhs_plant(s_ref, u_ref)
    - rhs_nominal(s_ref, u_ref) the feedforward's model error; u - u_ref = -K (J(t) e, q) with
    J(t) the Jacobian of the issue's flat-point coordinates at s_ref(t), q' = rows xbar, ybar
    of J(t) e. Nothing of pvtol_design.controllers.tracking but the gain K is used. The reference is
    interpolated linearly on a 5 ms grid (error ~ (5 ms)^2 |s_ref''| / 8 < 1e-5).
    """
    rhs = numeric.plant_rhs()
    p_plant, p_nom = numeric.param_vector(plant_params), numeric.param_vector(traj.params)
    eps = traj.params.inertia / (traj.params.mass * traj.params.arm_length)
    h = 1e-6

    def jac_flat(s):
        th, thd = s[4], s[5]
        j = np.eye(6)
        j[0, 4] = eps * np.cos(th)
        j[1, 4], j[1, 5] = -eps * np.sin(th) * thd, eps * np.cos(th)
        j[2, 4] = -eps * np.sin(th)
        j[3, 4], j[3, 5] = -eps * np.cos(th) * thd, -eps * np.sin(th)
        return j

    grid = np.linspace(t_eval[0], t_eval[-1], 3001)  # the reference, linearly interpolated
    ref_s, ref_u = traj.eval(grid)

    def f(t, z):
        e, q = z[:6], z[6:]
        s = np.array([np.interp(t, grid, row) for row in ref_s])
        u = np.array([np.interp(t, grid, row) for row in ref_u])
        a = np.column_stack([(rhs(s + h * d, u, p_plant) - rhs(s - h * d, u, p_plant)) / (2 * h) for d in np.eye(6)])
        b = np.column_stack([(rhs(s, u + h * d, p_plant) - rhs(s, u - h * d, p_plant)) / (2 * h) for d in np.eye(2)])
        d = rhs(s, u, p_plant) - rhs(s, u, p_nom)
        e_flat = jac_flat(s) @ e
        return np.concatenate([a @ e + b @ (-gain @ np.concatenate([e_flat, q])) + d, e_flat[[0, 2]]])

    sol = solve_ivp(f, (t_eval[0], t_eval[-1]), np.zeros(8), t_eval=t_eval, rtol=1e-7, atol=1e-9)
    assert sol.success
    return np.hypot(sol.y[0], sol.y[2])


@pytest.fixture(scope="module", params=[1.1, 0.9], ids=["mass+10%", "mass-10%"])
def mismatched(request, maneuver):
    """The manoeuvre flown by a plant 10 % heavier or lighter than the controller's model,
    then 20 s of hover at the end point."""
    plant = dataclasses.replace(maneuver.params, mass=request.param * maneuver.params.mass)
    return tracking.track(maneuver, plant_params=plant, hold=20.0, dt=0.02)


def test_mass_mismatch_error_is_bounded_as_the_linearized_loop_predicts(mismatched):
    """+-10 % mass: the peak error follows the loop linearized along the reference.

    The bound: the linearization predicts the error from the feedforward's model error alone;
    what it neglects is quadratic in the error (|e| <~ 0.12 in m and rad, the model's
    second derivatives are O(1) in these units), so the nonlinear error stays within 0.03 of
    the prediction at every sample, and below the predicted peak + 0.03 <= 0.15 m (3 % of
    the 5 m travel). Measured: peaks 0.104 m (+10 %) and 0.111 m (-10 %), predictions
    0.114 m and 0.095 m, largest pointwise difference 0.021 m.
    """
    result = mismatched
    assert result.response.status == "ok"
    err = position_error(result)
    t = result.time
    window = t <= 15.0
    predicted = linearized_error(result.trajectory, result.plant_params,
                                 tracking.tracking_gains(result.trajectory.params), t[window])
    assert np.max(np.abs(err[window] - predicted)) < 0.03
    assert np.max(err) <= np.max(predicted) + 0.03
    assert np.max(err) < 0.15
    assert np.max(err) > 0.05  # the mismatch is felt: this is not the nominal run
    assert result.metrics.max_position_error == pytest.approx(np.max(err))


def test_mass_mismatch_error_settles_to_zero_in_the_end_hover(mismatched):
    """After the manoeuvre the error decays (2 s window maxima fall monotonically) and the
    ybar integrator settles where the missing weight is supplied: at hover
    f = m_nom g - K[f, ybar_int] q_y must equal m_plant g, so q_y = -(m_plant - m_nom) g / K.
    """
    result = mismatched
    err = position_error(result)
    t = result.time
    duration = result.trajectory.duration
    windows = [np.max(err[(t >= a) & (t < a + 2.0)]) for a in np.arange(duration + 2.0, t[-1] - 1e-9, 2.0)]
    assert len(windows) == 9
    assert all(later < earlier for earlier, later in zip(windows, windows[1:], strict=False))
    assert err[-1] < 1e-3
    gain = tracking.tracking_gains(result.trajectory.params)
    k_q = gain[0, tracking.GAIN_COLUMNS.index("ybar_err_int")]
    nominal, plant = result.trajectory.params, result.plant_params
    expected_q = -(plant.mass - nominal.mass) * plant.gravity / k_q
    labels = list(result.response.state_labels)
    q_y = result.response.states[labels.index("tracking_controller_ybar_err_int")][-1]
    assert q_y == pytest.approx(expected_q, rel=1e-2)


def test_without_integral_action_the_altitude_keeps_a_constant_offset(maneuver):
    """K without integrators: at hover f = m_nom g - K[f, ybar] e_y = m_plant g, so the
    vehicle settles (m_nom - m_plant) g / K[f, ybar] from the end point (here -0.1 / 2.2 m)."""
    heavy = dataclasses.replace(maneuver.params, mass=1.1)
    ctrl = tracking.make_tracking_controller(maneuver, integral=False)
    assert ctrl.nstates == 0
    result = tracking.track(maneuver, plant_params=heavy, controller=ctrl, hold=30.0, dt=0.05,
                            accelerator="numpy", rtol=1e-8, atol=1e-10)
    k_y = tracking.tracking_gains(maneuver.params, integral=False)[0, tracking.GAIN_COLUMNS.index("ybar")]
    expected = (maneuver.params.mass - heavy.mass) * heavy.gravity / k_y
    y_err = result.response.signal("y")[-1] - maneuver.end[1]
    assert y_err == pytest.approx(expected, rel=1e-3)
    assert abs(result.response.signal("x")[-1] - maneuver.end[0]) < 1e-3


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda tr: tracking.make_tracking_controller("trajectory"), TypeError, "flat.Trajectory"),
        (lambda tr: tracking.make_tracking_controller(tr, gains=np.zeros((2, 6))), ValueError, "shape"),
        (lambda tr: tracking.make_tracking_controller(tr, integral=False, gains=np.zeros((2, 8))), ValueError, "shape"),
        (lambda tr: tracking.make_tracking_controller(tr, gains=np.full((2, 8), np.nan)), ValueError, "finite"),
        (lambda tr: tracking.make_tracking_controller(tr, gains=np.zeros((2, 8)), state_scales=[1] * 8), ValueError, "not both"),
        (lambda tr: tracking.make_tracking_controller(tr, integral=1), TypeError, "bool"),
        (lambda tr: tracking.tracking_gains(state_scales=[1, 2, 3]), ValueError, "8 entries"),
        (lambda tr: tracking.tracking_gains(input_scales=[1, -2]), ValueError, "positive"),
        (lambda tr: tracking.tracking_gains({"mass": 1}), TypeError, "PVTOLParams"),
        (lambda tr: tracking.make_trajectory_source(dataclasses.replace(tr, n_basis=25)), ValueError, "at most 24"),
        (lambda tr: tracking.track(tr, hold=-1.0), ValueError, "hold"),
        (lambda tr: tracking.track(tr, plant_params={"mass": 1.1}), TypeError, "plant_params"),
        (lambda tr: tracking.plot_tracking(tr), TypeError, "TrackingResult"),
    ],
)
def test_bad_arguments_raise_one_clear_error(maneuver, call, error, match):
    with pytest.raises(error, match=match):
        call(maneuver)


def test_plot_tracking_draws_path_error_gimbal_and_thrust(nominal):
    fig = tracking.plot_tracking(nominal)
    axes = fig.axes
    assert len(axes) == 4
    path = axes[0]
    labels = [line.get_label() for line in path.get_lines()]
    assert "CM" in labels and any("flat point" in lab for lab in labels)
    np.testing.assert_allclose(axes[1].get_lines()[0].get_ydata(), nominal.position_error)
    np.testing.assert_allclose(axes[2].get_lines()[0].get_ydata(),
                               np.degrees(nominal.response.signal("gamma")))
    names, data = nominal.table()
    assert data.shape == (nominal.time.size, len(names))
    np.testing.assert_allclose(data[:, names.index("position_error")], nominal.position_error)
