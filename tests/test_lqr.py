"""The LQR controller on the hover linearization (issue 5, item 3)."""

from __future__ import annotations

import doctest

import control as ct
import numpy as np
import pytest
import scipy.linalg

from pvtol_design.controllers import lqr as lqr_module
from pvtol_design.controllers.algorithms import controller_info, make_controller
from pvtol_design.controllers.lqr import bryson_weights, check_weights, lqr_design, make_lqr_controller
from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation.closed_loop import closed_loop
from pvtol_design.simulation.scenarios import CONTROLLERS, Scenario, paper_scenario, parse_algorithm
from pvtol_design.simulation.simulate import simulate

ODD = PVTOLParams(mass=1.7, gravity=9.81, inertia=0.3, arm_length=0.45)
Q_ODD = np.diag([1.0, 0.5, 4.0, 1.0, 10.0, 0.2])
R_ODD = np.array([[0.5, 0.1], [0.1, 2.0]])


def hover_matrices_by_hand(p: PVTOLParams):
    """Eqs 1-3 linearized at theta = 0, f = m g, tau = 0, typed by hand.

    m x'' = f sin(theta) - (tau / l) cos(theta) -> x'' = g theta - tau / (m l);
    m y'' = f cos(theta) + (tau / l) sin(theta) - m g -> y'' = df / m;  I theta'' = tau.
    """
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    a[1, 4] = p.gravity
    b = np.zeros((6, 2))
    b[1, 1] = -1.0 / (p.mass * p.arm_length)
    b[3, 0] = 1.0 / p.mass
    b[5, 1] = 1.0 / p.inertia
    return a, b


@pytest.mark.parametrize(
    "params, q, r", [(PVTOLParams(), None, None), (ODD, Q_ODD, R_ODD)], ids=["paper-identity", "odd"]
)
def test_gain_solves_the_riccati_equation_of_the_hand_linearization(params, q, r):
    """K = R^-1 B' S with S the stabilizing solution of A'S + SA - SBR^-1B'S + Q = 0."""
    design = lqr_design(params, state_weight=q, input_weight=r)
    a, b = hover_matrices_by_hand(params)
    q = np.eye(6) if q is None else q
    r = np.eye(2) if r is None else r
    s = scipy.linalg.solve_continuous_are(a, b, q, r)
    np.testing.assert_allclose(design.gain, np.linalg.solve(r, b.T @ s), atol=1e-9)
    np.testing.assert_allclose(design.a_matrix, a, atol=1e-15)
    np.testing.assert_allclose(design.b_matrix, b, atol=1e-15)


@pytest.mark.parametrize(
    "params, q, r", [(PVTOLParams(), None, None), (ODD, Q_ODD, R_ODD)], ids=["paper-identity", "odd"]
)
def test_closed_loop_linearization_has_the_poles_lqr_reports(params, q, r):
    """Issue 5 'done when': ct.linearize of plant + LQR block at hover, char. poly = prod(s - E)."""
    ctrl = make_controller("lqr", params=params, state_weight=q, input_weight=r)
    loop = closed_loop(make_plant(params), ctrl)
    y_d = 2.5
    lin = ct.linearize(loop, [0, 0, y_d, 0, 0, 0], [y_d])
    poles = ctrl.lqr_design.poles  # as ct.lqr returned them
    np.testing.assert_allclose(np.poly(lin.A), np.real(np.poly(poles)), rtol=1e-6, atol=1e-6)
    assert np.all(np.real(poles) < 0)
    _, _, reported = ct.lqr(*hover_matrices_by_hand(params), np.eye(6) if q is None else q, np.eye(2) if r is None else r)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(reported), atol=1e-9)


def test_with_an_actuator_that_does_not_saturate_at_hover_the_linearization_is_the_same():
    ctrl = make_controller("lqr")
    act = ActuatorSpec.from_degrees(gimbal_max_deg=10, thrust_max=2.0).block()
    lin = ct.linearize(closed_loop(make_plant(), ctrl, actuator=act), [0, 0, 1, 0, 0, 0], [1.0])
    np.testing.assert_allclose(np.poly(lin.A), np.real(np.poly(ctrl.lqr_design.poles)), atol=1e-6)


def test_the_law_is_u_hover_minus_K_times_the_state_error():
    """f = m g - K[0] e, tau = -K[1] e, e = (x, xdot, y - y_d, ydot, theta, thetadot)."""
    ctrl = make_controller("lqr", params=ODD, state_weight=Q_ODD, input_weight=R_ODD)
    k = ctrl.lqr_design.gain
    rng = np.random.default_rng(3)
    for state in rng.normal(size=(20, 6)):
        y_d = 3.0
        e = state - np.array([0, 0, y_d, 0, 0, 0])
        want = np.array([ODD.mass * ODD.gravity, 0.0]) - k @ e
        np.testing.assert_allclose(ctrl.output(0, [], list(state) + [y_d]), want, rtol=1e-13, atol=1e-13)
    many = rng.normal(size=(7, 5))
    together = ctrl.outfcn(0.0, None, many, ctrl.params)  # N states side by side (fast path)
    for j in range(5):
        np.testing.assert_allclose(together[:, j], ctrl.output(0, [], many[:, j]), rtol=1e-14)


def test_lqr_is_a_fourth_controller_with_the_interface_of_the_others():
    ctrl = make_controller("LQR")
    ref = make_controller(1)
    assert ctrl.input_labels == ref.input_labels and ctrl.output_labels == ref.output_labels
    info = controller_info(ctrl)
    assert info.algorithm == "lqr" and not info.divides_by_cos
    assert parse_algorithm(" lqr ") == "lqr" and CONTROLLERS == (1, 2, 3, "lqr", "mpc", "nmpc")
    assert all(key.startswith("ctrl_") for key in ctrl.params)
    assert make_lqr_controller(design=ctrl.lqr_design).params == ctrl.params


def test_lqr_scenario_reuses_algorithm_1s_initial_state_and_reference():
    scenario = paper_scenario("lqr")
    alg1 = paper_scenario(1)
    assert (scenario.x0, scenario.y_d, scenario.t_final) == (alg1.x0, alg1.y_d, alg1.t_final)
    assert scenario.algorithm == "lqr"
    assert Scenario("s", "lqr", (0,) * 6, 1.0, 1.0).algorithm == "lqr"


def test_simulate_algorithm_lqr_converges_and_both_backends_agree():
    resp = simulate(algorithm="lqr")
    assert resp.status == "ok" and resp.algorithm == "lqr" and resp.scenario.name == "lqr-paper-alg1"
    final = resp.final_state()
    assert max(abs(final[s] - (1.0 if s == "y" else 0.0)) for s in STATES) < 1e-6
    short = simulate(algorithm="lqr", t_final=3.0)
    reference = simulate(algorithm="lqr", t_final=3.0, backend="python-control")
    assert np.max(np.abs(short.states - reference.states)) < 1e-7


def test_lqr_works_with_actuator_limits():
    """With |gamma| <= 20 deg (it asks for 56 deg at t = 0) the paper scenario still converges."""
    spec = ActuatorSpec.from_degrees(gimbal_max_deg=20, thrust_max=3.0)
    resp = simulate(algorithm="lqr", actuator=spec)
    assert resp.status == "ok"
    assert np.max(resp.signal("gamma_saturated")) == 1.0
    assert np.max(np.abs(resp.signal("actuator.gamma"))) <= spec.gimbal_max
    final = resp.final_state()
    assert max(abs(final[s] - (1.0 if s == "y" else 0.0)) for s in STATES) < 1e-3


def test_bryson_weights_are_inverse_squares():
    q, r = bryson_weights((2, 1, 0.5, 1, 0.1, 1), (4, 0.5))
    np.testing.assert_allclose(np.diag(q), [0.25, 1, 4, 1, 100, 1])
    np.testing.assert_allclose(np.diag(r), [1 / 16, 4])
    with pytest.raises(ValueError, match="max_state entries must be positive"):
        bryson_weights((0, 1, 1, 1, 1, 1), (1, 1))
    with pytest.raises(ValueError, match="max_input"):
        bryson_weights((1,) * 6, (1, 1, 1))


@pytest.mark.parametrize(
    "q, r, error, message",
    [
        (np.ones((6, 6)) + np.triu(np.ones((6, 6)), 1), None, ValueError, "state_weight Q must be symmetric"),
        (-np.eye(6), None, ValueError, "Q must be positive semidefinite"),
        (None, [1.0, 0.0], ValueError, "R must be positive definite"),
        (None, [[1.0, 2.0], [2.0, 1.0]], ValueError, "R must be positive definite"),
        (np.eye(5), None, ValueError, r"Q must be 6x6 \(or 6 diagonal entries\), got shape \(5, 5\)"),
        (None, np.eye(3), ValueError, "R must be 2x2"),
        ([1, 1, 1, 1, 1, np.nan], None, ValueError, "Q must be finite"),
        ("identity", None, TypeError, "state_weight Q must be a 6x6 matrix"),
        (1.0, None, TypeError, "state_weight Q must be a 6x6 matrix"),
        (None, [["a", 1], [1, 1]], TypeError, "input_weight R must be a 2x2 matrix of numbers"),
        (np.zeros((6, 6)), None, ValueError, "LQR has no stabilizing solution"),
    ],
)
def test_bad_weights_are_one_line_errors(q, r, error, message):
    with pytest.raises(error, match=message) as info:
        lqr_design(state_weight=q, input_weight=r)
    assert "\n" not in str(info.value)


def test_semidefinite_q_that_still_detects_every_mode_is_accepted():
    q = np.diag([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])  # positions only: (A, Q) still detectable
    design = lqr_design(state_weight=q)
    assert np.all(design.poles.real < 0)
    check_weights(q, None)


def test_lqr_options_do_not_mix_with_the_papers():
    with pytest.raises(ValueError, match="option gains does not apply to the LQR controller"):
        make_controller("lqr", gains=(8, 8, 1, 4))
    with pytest.raises(ValueError, match="option c does not apply to the LQR controller"):
        make_controller("lqr", c=0.2)
    with pytest.raises(ValueError, match="state_weight and input_weight apply to the LQR controller only"):
        make_controller(1, state_weight=np.eye(6))
    with pytest.raises(ValueError, match="give either a design or weights"):
        make_lqr_controller(design=lqr_design(), state_weight=np.eye(6))


def test_docstring_examples_run():
    failures, tried = doctest.testmod(lqr_module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert tried > 0 and failures == 0
