"""Closed loop, scenarios and `simulate`: wiring, hover poles, API, early stops."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import reference_equations

from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.model import numeric
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation.closed_loop import COMMAND_SIGNALS, closed_loop
from pvtol_design.simulation.scenarios import PAPER_SCENARIOS, Scenario, get_scenario, paper_scenario
from pvtol_design.simulation.simulate import RESPONSE_OUTPUTS, PVTOLResponse, simulate

PAPER_GAINS = (8.0, 8.0, 1.0, 4.0)
ODD = PVTOLParams(mass=1.7, gravity=9.81, inertia=0.3, arm_length=0.45)


def alg1(params=PVTOLParams(), gains=PAPER_GAINS):
    return make_controller(1, params=params, gains=gains)


# --- closed loop ---------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", [1, 2, 3])
def test_closed_loop_uses_every_signal_and_exposes_y_d_states_f_tau(algorithm):
    ctrl = alg1() if algorithm == 1 else make_controller(algorithm)
    loop = closed_loop(make_plant(), ctrl)
    unused_inputs, unused_outputs = loop.unused_signals()  # python-control 0.10.2: two dicts
    assert unused_inputs == {} and unused_outputs == {}
    assert loop.input_labels == ["y_d"]
    assert loop.output_labels == list(STATES) + ["f", "tau"]
    assert loop.nstates == 6
    assert loop.name == "pvtol_closed_loop"


def _paper_eq25_gains(poles, mg=1.0):
    """Gains from eq 25 solved by hand: s^4 + (k2 - k4) s^3 + (k1 - k3 - mg) s^2 + mg k4 s + mg k3."""
    c3, c2, c1, c0 = np.real(np.poly(poles))[1:]
    k4, k3 = c1 / mg, c0 / mg
    return (c2 + k3 + mg, c3 + k4, k3, k4)


@pytest.mark.parametrize(
    "poles", [(-1, -1, -1, -1), (-1, -2, -3, -4), (-0.5 + 1j, -0.5 - 1j, -2, -3)], ids=str
)
def test_closed_loop_linearization_at_hover_has_the_placed_poles_algorithm_1(poles):
    """Sec 2.1: theta-x part has det A_CL = prod(s - p) (eq 25), altitude (s + 1)^2 (eq 18)."""
    gains = _paper_eq25_gains(poles)
    loop = closed_loop(make_plant(), alg1(gains=gains))
    y_d = 3.0
    lin = ct.linearize(loop, [0, 0, y_d, 0, 0, 0], [y_d])
    tx = [STATES.index(s) for s in ("theta", "thetadot", "x", "xdot")]
    yy = [STATES.index(s) for s in ("y", "ydot")]
    a_tx = lin.A[np.ix_(tx, tx)]
    np.testing.assert_allclose(np.poly(a_tx), np.real(np.poly(poles)), atol=1e-6)
    np.testing.assert_allclose(np.poly(lin.A[np.ix_(yy, yy)]), [1, 2, 1], atol=1e-6)
    np.testing.assert_allclose(lin.A[np.ix_(tx, yy)], 0, atol=1e-6)  # decoupled at hover
    np.testing.assert_allclose(lin.A[np.ix_(yy, tx)], 0, atol=1e-6)


def test_closed_loop_poles_for_general_parameters_algorithm_1():
    """With m, g, I, l != 1 the gains of eq 25's general form place the same poles."""
    poles = (-1.0, -1.5, -2.0, -2.5)
    m_map, c_vec = numeric.char_poly_map(ODD)
    gains = np.linalg.solve(m_map, np.poly(poles)[1:] - c_vec)
    loop = closed_loop(make_plant(ODD), alg1(ODD, gains))
    lin = ct.linearize(loop, [0, 0, 1.0, 0, 0, 0], [1.0])
    np.testing.assert_allclose(np.poly(lin.A), np.polymul(np.poly(poles), [1, 2, 1]), rtol=1e-5, atol=1e-5)


def test_closed_loop_linearization_algorithm_3_matches_hand_derived_matrix():
    """Eqs 42-45 linearized by hand (unsaturated, I = l = m = g = 1):
    theta'' = -theta - 10 thetadot - (0.01 x + xdot), x'' = theta - tau, y'' = -2 ydot - (y - y_d)."""
    loop = closed_loop(make_plant(), make_controller(3))
    lin = ct.linearize(loop, [0, 0, 2.0, 0, 0, 0], [2.0], eps=1e-7)
    tau_row = np.array([-0.01, -1, 0, 0, -1, -10])  # x, xdot, y, ydot, theta, thetadot
    expected = np.zeros((6, 6))
    expected[0, 1] = expected[2, 3] = expected[4, 5] = 1
    expected[5] = tau_row
    expected[1] = -tau_row
    expected[1, 4] += 1  # f sin(theta) ~ m g theta
    expected[3, 2], expected[3, 3] = -1, -2
    np.testing.assert_allclose(lin.A, expected, atol=1e-6)


def test_closed_loop_rejects_blocks_missing_signals_and_shared_parameter_keys():
    with pytest.raises(ValueError, match="lacks the signals: inputs y_d"):
        closed_loop(make_plant(), ct.nlsys(None, lambda t, x, u, p: u[:2], inputs=list(STATES), outputs=["f", "tau"]))
    clash = ct.nlsys(
        None, lambda t, x, u, p: [1.0, 0.0], inputs=list(STATES) + ["y_d"], outputs=["f", "tau"],
        params={"mass": 3.0}, name="clash",
    )
    with pytest.raises(ValueError, match="'mass' is in both"):
        closed_loop(make_plant(), clash)
    with pytest.raises(TypeError, match="plant"):
        closed_loop("pvtol", alg1())


def test_an_actuator_block_goes_between_controller_and_plant_by_names():
    """The place for the actuator of the next issue: a pass-through gives the same loop."""
    passthrough = ct.nlsys(
        None, lambda t, x, u, p: u, inputs=list(COMMAND_SIGNALS), outputs=["f", "tau"], name="actuator"
    )
    ctrl = alg1()
    loop = closed_loop(make_plant(), ctrl, actuator=passthrough)
    assert loop.unused_signals() == ({}, {})
    assert loop.output_labels == list(STATES) + ["f", "tau", "f_cmd", "tau_cmd"]
    assert ctrl.output_labels == ["f", "tau"]  # the caller's block is not renamed
    plain = closed_loop(make_plant(), ctrl)
    x = [0.3, -0.1, 1.2, 0.2, 0.1, -0.2]
    np.testing.assert_allclose(loop.dynamics(0, x, [1.0]), plain.dynamics(0, x, [1.0]), rtol=1e-15)


# --- scenarios -------------------------------------------------------------------------------


def test_paper_scenarios_are_those_of_sections_2_1_1_2_2_1_2_3_1():
    """Initial conditions typed from the text of secs 2.1.1, 2.2.1, 2.3.1."""
    s1, s2, s3 = (paper_scenario(k) for k in (1, 2, 3))
    assert s1.initial_state() == {"x": 0.1, "xdot": 0.2, "y": 0.1, "ydot": 0.2, "theta": 0.1, "thetadot": 0.12}
    assert (s1.y_d, s1.t_final, s1.name, s1.algorithm) == (1.0, 30.0, "paper-alg1", 1)
    assert s2.initial_state() == {"x": 0.4, "xdot": 0.1, "y": 0.03, "ydot": 0.02, "theta": 0.1, "thetadot": 0.5}
    assert (s2.y_d, s2.t_final, s2.name) == (20.0, 1000.0, "paper-alg2")
    assert s3.initial_state() == {"x": 0.4, "xdot": 0.1, "y": 0.3, "ydot": 0.2, "theta": 0.1, "thetadot": 0.5}
    assert (s3.y_d, s3.t_final, s3.name) == (20.0, 1500.0, "paper-alg3")
    assert set(PAPER_SCENARIOS) == {"paper-alg1", "paper-alg2", "paper-alg3"}
    assert get_scenario("paper-alg2") is s2 and paper_scenario("3") is s3


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"x0": (0, 0, 0)}, ValueError, "6 entries"),
        ({"x0": (0, 0, 0, 0, 0, float("nan"))}, ValueError, r"x0\[thetadot\] must be finite"),
        ({"t_final": 0}, ValueError, "t_final must be positive"),
        ({"y_d": "1"}, TypeError, "y_d must be a real number"),
        ({"algorithm": 5}, ValueError, "algorithm must be one of"),
        ({"name": ""}, TypeError, "name"),
    ],
)
def test_bad_scenarios_are_rejected(kwargs, error, message):
    fields = {"name": "s", "algorithm": 1, "x0": (0,) * 6, "y_d": 1.0, "t_final": 1.0} | kwargs
    with pytest.raises(error, match=message):
        Scenario(**fields)
    with pytest.raises(ValueError, match="unknown scenario 'paper-alg4'; choose one of paper-alg1"):
        get_scenario("paper-alg4")


# --- simulate --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_alg1():
    return simulate(alg1(), t_final=5.0)


def test_simulate_returns_a_time_response_with_named_outputs(short_alg1):
    resp = short_alg1
    assert isinstance(resp, PVTOLResponse) and isinstance(resp, ct.TimeResponseData)
    assert resp.output_labels == list(RESPONSE_OUTPUTS)
    assert list(RESPONSE_OUTPUTS) == ["x", "xdot", "y", "ydot", "theta", "thetadot", "f", "tau", "F", "gamma"]
    assert resp.input_labels == ["y_d"]
    assert resp.outputs.shape == (10, 501)
    np.testing.assert_allclose(np.diff(resp.t), 0.01, atol=1e-12)
    assert (resp.status, resp.t_end, resp.message, resp.success) == ("ok", 5.0, None, True)
    assert (resp.algorithm, resp.y_d, resp.scenario.name, resp.backend) == (1, 1.0, "paper-alg1-custom", "fast")
    np.testing.assert_array_equal(resp.signal("theta"), resp.outputs[4])
    np.testing.assert_array_equal(resp.signal("t"), resp.time)
    assert resp.final_state()["y"] == resp.signal("y")[-1]
    np.testing.assert_allclose(resp.outputs[:6, 0], paper_scenario(1).x0, atol=0)
    with pytest.raises(ValueError, match="unknown signal 'z'"):
        resp.signal("z")


def test_f_and_tau_are_the_controllers_and_F_gamma_follow_eqs_4_to_6(short_alg1):
    resp = short_alg1
    ctrl = alg1()
    for i in (0, 137, 500):
        state = resp.outputs[:6, i]
        np.testing.assert_allclose(resp.outputs[6:8, i], ctrl.output(0, [], list(state) + [1.0]), rtol=1e-12)
    f, tau, thrust, gamma = (resp.signal(s) for s in ("f", "tau", "F", "gamma"))
    arm = 1.0
    np.testing.assert_allclose(thrust * np.cos(gamma), f, atol=1e-12)  # eq 6
    np.testing.assert_allclose(arm * thrust * np.sin(gamma), tau, atol=1e-12)  # eqs 4-5


def test_f_tau_F_gamma_with_a_non_unit_arm_length():
    resp = simulate(make_controller(3, params=ODD), params=ODD, x0=(0.2, 0, 0, 0, 0.05, 0), y_d=1.0, t_final=1.0)
    f, tau, thrust, gamma = (resp.signal(s) for s in ("f", "tau", "F", "gamma"))
    np.testing.assert_allclose(thrust, np.hypot(f, tau / ODD.arm_length), rtol=1e-12)
    np.testing.assert_allclose(np.tan(gamma), tau / ODD.arm_length / f, rtol=1e-9, atol=1e-15)


def test_default_tolerances_agree_with_a_tight_reference_algorithm_1():
    """Default rtol 1e-9, atol 1e-11 against DOP853 at 1e-12/1e-14 (sec 2.1.1 scenario)."""
    ctrl = alg1()
    default = simulate(ctrl)
    reference = simulate(ctrl, method="DOP853", rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(default.outputs[:6] - reference.outputs[:6])) < 1e-9


def test_options_override_the_scenario_and_a_custom_controller_needs_them():
    resp = simulate(make_controller(2, a=0.05), x0=(1, 0, 0, 0, 0, 0), y_d=5, t_final=2, dt=0.05)
    assert (resp.algorithm, resp.y_d, resp.t[-1], resp.outputs.shape) == (2, 5.0, 2.0, (10, 41))
    assert resp.scenario.x0 == (1.0, 0, 0, 0, 0, 0)
    assert resp.signal("x")[0] == 1.0
    custom = ct.nlsys(
        None, lambda t, x, u, p: [1.0 + (u[6] - u[2]) - 2 * u[3], -u[4] - 2 * u[5]],
        inputs=list(STATES) + ["y_d"], outputs=["f", "tau"], name="custom",
    )
    with pytest.raises(ValueError, match="give x0, y_d, t_final"):
        simulate(custom)
    resp = simulate(custom, x0=(0,) * 6, y_d=1.0, t_final=1.0)
    assert resp.algorithm is None and resp.status == "ok"
    resp = simulate(custom, scenario="paper-alg1", t_final=1.0)
    assert resp.scenario.x0 == paper_scenario(1).x0


def test_a_time_grid_that_does_not_divide_t_final_ends_at_t_final():
    resp = simulate(alg1(), t_final=0.125, dt=0.05)
    np.testing.assert_allclose(resp.t, [0, 0.05, 0.1, 0.125])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"backend": "fastest"}, "unknown backend 'fastest'; choose one of fast, python-control"),
        ({"method": "Euler"}, "unknown method 'Euler'"),
        ({"dt": 0}, "dt must be positive"),
        ({"rtol": -1e-9}, "rtol must be positive"),
        ({"state_bound": float("inf")}, "state_bound must be finite"),
        ({"x0": (1, 2)}, "6 entries"),
        ({"algorithm": 2}, "algorithm=2 conflicts with the controller"),
        ({"scenario": "nope"}, "unknown scenario"),
        ({"x0": (0, 0, 0, 0, 2.0, 0)}, r"\|theta\(0\)\| = 2 >= pi/2"),
        ({"x0": (2e6, 0, 0, 0, 0, 0)}, "beyond state_bound"),
    ],
)
def test_bad_simulate_options_are_one_line_value_errors(kwargs, message):
    ctrl = make_controller(3)
    with pytest.raises(ValueError, match=message) as err:
        simulate(ctrl, **kwargs)
    assert "\n" not in str(err.value)


def test_simulate_without_controller_algorithm_or_scenario_is_an_error():
    with pytest.raises(ValueError, match="give a controller, an algorithm or a scenario"):
        simulate()


@pytest.mark.parametrize("algorithm", [2, 3])
def test_theta_reaching_half_pi_stops_as_singular_with_the_time_and_no_nans(algorithm):
    """Algorithms 2 and 3 divide by cos theta (eqs 32, 42): a spin-up to pi/2 must stop the run."""
    resp = simulate(algorithm=algorithm, x0=(0, 0, 0, 0, 0, 30.0), y_d=0.0, t_final=5.0)
    assert resp.status == "singular" and not resp.success
    # where |theta| reaches pi/2 - 1e-6 (the stop, 1e-6 rad short of the singularity, where
    # the law's 1 / cos(theta) is finite) on the equations and the law written out (DOP853,
    # rtol 1e-12). Allowed 1e-6 s: the located stop's error is the state error there
    # (~1e2-1e3 rtol) over the spin rate (~30 rad/s) (measured: 8e-9 s)
    law = (reference_equations.algorithm2 if algorithm == 2 else reference_equations.algorithm3)(PVTOLParams())
    t_ref, _ = reference_equations.event_time(law, PVTOLParams(), (0, 0, 0, 0, 0, 30.0), 0.0, 5.0,
                                              lambda z: (math.pi / 2 - 1e-6) - abs(z[4]))
    assert abs(resp.t_end - t_ref) <= 1e3 * 1e-9, (resp.t_end, t_ref)
    assert f"t = {resp.t_end:.6g} s" in resp.message and "pi/2" in resp.message
    assert resp.t[-1] <= resp.t_end
    assert np.all(np.isfinite(resp.outputs))
    assert np.max(np.abs(resp.signal("theta"))) < math.pi / 2


def test_algorithm_1_is_not_singular_at_half_pi_and_diverges_from_far_away():
    """Algorithm 1 divides by nothing; from x(0) = 10 (sec 3: "fails if x(0) is far") it diverges."""
    resp = simulate(alg1(), x0=(10, 0, 1, 0, 0, 0), y_d=1.0, t_final=30.0, state_bound=1e3)
    assert resp.status == "diverged"
    assert np.max(np.abs(resp.signal("theta"))) > math.pi / 2  # it tumbled past pi/2 first
    assert f"t = {resp.t_end:.6g} s" in resp.message
    # it stops where it turns past |theta| = pi (the default theta_bound), before the state
    # bound: the crossing on the equations and the law written out (DOP853 at rtol 1e-12),
    # to 1e3 rtol max(1, t) (as the singular stop above; measured 2.5e-10 s)
    params = PVTOLParams()
    law = reference_equations.algorithm1(reference_equations.gains_of(params), params)
    t_ref, _ = reference_equations.event_time(law, params, (10, 0, 1, 0, 0, 0), 1.0, 30.0,
                                              lambda z: math.pi - abs(z[4]))
    assert abs(resp.t_end - t_ref) <= 1e3 * 1e-9 * t_ref, (resp.t_end, t_ref)
    assert np.max(np.abs(resp.outputs[:6])) <= 1e3
    assert np.all(np.isfinite(resp.outputs))


def test_a_small_state_bound_stops_the_run_early_as_diverged():
    resp = simulate(alg1(), state_bound=1.05)  # sec 2.1.1: every state stays below 1.05
    assert resp.status == "ok"
    resp = simulate(alg1(), x0=(0.1, 0.2, 0.1, 0.2, 0.1, 0.12), y_d=3.0, state_bound=2.0)
    assert resp.status == "diverged"
    y = resp.signal("y")
    assert y[-1] < 2.0 and resp.t_end > resp.t[-1]
    assert resp.t_end - resp.t[-1] <= 0.01 + 1e-12
    # where y (the first state to leave |s| <= 2: |ydot| stays below 1.1) reaches 2, on the
    # equations and the law written out (DOP853 at rtol 1e-12), to 1e3 rtol max(1, t)
    params = PVTOLParams()
    law = reference_equations.algorithm1(reference_equations.gains_of(params), params)
    t_ref, z_ref = reference_equations.event_time(law, params, (0.1, 0.2, 0.1, 0.2, 0.1, 0.12), 3.0, 30.0,
                                                  lambda z: 2.0 - np.max(np.abs(z)))
    assert z_ref[2] == pytest.approx(2.0, abs=1e-9)
    assert abs(resp.t_end - t_ref) <= 1e3 * 1e-9 * max(1.0, t_ref), (resp.t_end, t_ref)


def test_mismatched_plant_mass_shifts_the_altitude_as_derived_by_hand():
    """Plant m = 2 under a controller with nominal m = 1 (Algorithm 1): at rest the plant needs
    f = m_p g = 2, and eq 17 gives f = m_c (-(y - y_d)) + m_c g, so y settles at
    y_d - g (m_p - m_c) / m_c = y_d - 1."""
    resp = simulate(alg1(), params=PVTOLParams(mass=2.0), t_final=60.0, dt=0.1)
    assert resp.status == "ok"
    assert resp.final_state()["y"] == pytest.approx(1.0 - 1.0, abs=1e-6)
    assert resp.signal("f")[-1] == pytest.approx(2.0, abs=1e-6)


def test_docstring_examples_run():
    import doctest
    import importlib

    for name in (
        "model.plant",
        "controllers.algorithms",
        "simulation.closed_loop",
        "simulation.scenarios",
        "simulation.simulate",
    ):
        module = importlib.import_module(f"pvtol_design.{name}")
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.failed == 0, module.__name__


def test_the_python_control_back_end_is_control_input_output_response(monkeypatch):
    """backend="python-control" is the reference: it must integrate with
    `control.input_output_response` itself (a spy counts the calls; the fast back end makes
    none) and give exactly what a direct call on the same closed loop gives (same solver
    options, bit for bit: the stop events only watch the steps)."""
    import control as ct

    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.closed_loop import closed_loop
    from pvtol_design.simulation.outcome import time_grid
    from pvtol_design.simulation.scenarios import paper_scenario

    real = ct.input_output_response
    calls = []

    def spy(*args, **kwargs):
        calls.append(args[0].name)
        return real(*args, **kwargs)

    monkeypatch.setattr(ct, "input_output_response", spy)
    response = simulate(algorithm=1, backend="python-control", t_final=5.0)
    assert calls == ["pvtol_closed_loop"]
    simulate(algorithm=1, backend="fast", accelerator="numpy", t_final=5.0)
    assert calls == ["pvtol_closed_loop"]  # the fast back end does not call it
    monkeypatch.setattr(ct, "input_output_response", real)
    loop = closed_loop(make_plant(), make_controller(1))
    direct = ct.input_output_response(loop, time_grid(5.0, 0.01), 1.0, list(paper_scenario(1).x0),
                                      solve_ivp_kwargs={"method": "RK45", "rtol": 1e-9, "atol": 1e-11})
    assert np.array_equal(np.asarray(direct.x), response.states)
