"""The three controller blocks: interface, laws typed from the paper, validation, mismatch."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from pvtol_design.controllers.algorithms import (
    LAW_PARAMETERS,
    algorithm2_law,
    algorithm3_law,
    controller_info,
    controller_law,
    make_controller,
)
from pvtol_design.model import numeric
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation.closed_loop import closed_loop

PAPER_GAINS = (8.0, 8.0, 1.0, 4.0)  # sec 2.1: four poles at -1, m g = 1
ODD = PVTOLParams(mass=1.7, gravity=9.81, inertia=0.3, arm_length=0.45)


def sat(value, limit):
    """Eq 35, typed: limit if value > limit, value inside, -limit below."""
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


def paper_law(algorithm, state, y_d, mg=1.0):
    """(f, tau) of eqs 12-17/23 (alg 1), 32/34 (alg 2), 42/43 (alg 3), typed with I = l = m = 1."""
    x, xdot, y, ydot, theta, thetadot = state
    if algorithm == 1:
        u1 = 8 * theta + 8 * thetadot + x + 4 * xdot  # eq 23 with k = (8, 8, 1, 4)
        u2 = -2 * ydot - (y - y_d) + mg  # eq 17
        # eq 16: [f, tau] = [[sin, cos], [-cos, sin]] [u1, u2]
        return (math.sin(theta) * u1 + math.cos(theta) * u2, -math.cos(theta) * u1 + math.sin(theta) * u2)
    f = (-2 * ydot - y + y_d + mg) / math.cos(theta)  # eqs 32, 42
    if algorithm == 2:
        tau = -theta - 10 * thetadot - (sat(xdot + x, 0.1) + sat(xdot, 1.0)) / mg  # eq 34
    else:
        tau = -theta - 10 * thetadot - sat(0.01 * x + xdot, 0.1) / mg  # eq 43
    return f, tau


def unit_controller(algorithm):
    return make_controller(algorithm, gains=PAPER_GAINS) if algorithm == 1 else make_controller(algorithm)


def random_states(rng, n, scale=1.0):
    return rng.uniform(-scale, scale, (n, 6)) * np.array([3, 2, 3, 1, 0.5, 1])


@pytest.mark.parametrize("algorithm", [1, 2, 3])
def test_controller_is_a_static_block_reading_states_and_y_d_commanding_f_tau(algorithm):
    ctrl = unit_controller(algorithm)
    assert ctrl.nstates == 0
    assert ctrl.input_labels == list(STATES) + ["y_d"]
    assert ctrl.output_labels == ["f", "tau"]
    assert all(key.startswith("ctrl_") for key in ctrl.params)
    assert not set(ctrl.params) & set(make_plant().params)
    assert controller_info(ctrl).algorithm == algorithm
    assert ctrl.name == f"alg{algorithm}_controller"


@pytest.mark.parametrize("algorithm", [1, 2, 3])
def test_laws_match_the_paper_equations_typed_by_hand(algorithm):
    """Eqs 16-17, 23 (sec 2.1), 32, 34-35 (sec 2.2), 42-43 (sec 2.3) at I = l = m = g = 1."""
    ctrl = unit_controller(algorithm)
    rng = np.random.default_rng(algorithm)
    for state in random_states(rng, 40):
        y_d = rng.uniform(-5, 20)
        got = ctrl.output(0.0, [], list(state) + [y_d])
        np.testing.assert_allclose(got, paper_law(algorithm, state, y_d), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("algorithm", [2, 3])
def test_saturations_bind_for_large_x_and_xdot(algorithm):
    """Far from the origin the torque's x-part is the saturation limit (eq 35)."""
    ctrl = unit_controller(algorithm)
    far = [500.0, 30.0, 0.0, 0.0, 0.0, 0.0]
    tau = ctrl.output(0, [], far + [0.0])[1]
    assert tau == pytest.approx(-(0.1 + 1.0) if algorithm == 2 else -0.1, abs=1e-15)


@pytest.mark.parametrize("algorithm", [1, 2, 3])
def test_output_function_accepts_columns_of_inputs(algorithm):
    """Shape (7,) -> (2,), (7, N) -> (2, N), for the fused path of the performance issue."""
    ctrl = unit_controller(algorithm)
    rng = np.random.default_rng(10 + algorithm)
    states = random_states(rng, 9).T
    u = np.vstack([states, rng.uniform(0, 20, (1, 9))])
    together = ctrl.outfcn(0.0, None, u, ctrl.params)
    assert together.shape == (2, 9)
    for j in range(9):
        np.testing.assert_allclose(together[:, j], ctrl.outfcn(0.0, None, u[:, j], ctrl.params), rtol=1e-14)
    law, p = controller_law(ctrl)
    np.testing.assert_allclose(law(states, u[6], p), together, rtol=0, atol=0)
    # one reference for many states, and many references for one state, broadcast too
    np.testing.assert_allclose(law(states, 3.0, p), law(states, np.full(9, 3.0), p), rtol=0, atol=0)
    many_refs = law(states[:, 0], u[6], p)
    assert many_refs.shape == (2, 9)
    for j in range(9):
        np.testing.assert_allclose(many_refs[:, j], law(states[:, 0], u[6, j], p), rtol=1e-15)


@pytest.mark.parametrize("law", [algorithm2_law, algorithm3_law])
def test_laws_stay_finite_at_zero_input_and_at_theta_half_pi(law):
    """python-control evaluates blocks at zero inputs first; |theta| = pi/2 must not give inf/NaN."""
    p = np.ones(len(LAW_PARAMETERS[2]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for theta in (0.0, math.pi / 2, -math.pi / 2, 3 * math.pi / 2):
            out = law(np.array([0, 0, 0, 0, theta, 0.0]), 0.0, p)
            assert np.all(np.isfinite(out))
        out = law(np.zeros((6, 3)), np.zeros(3), p)
        assert np.all(np.isfinite(out))


def _accelerations(p, controller, state, y_d):
    """Plant accelerations (x'', y'', theta'') under the controller's (f, tau)."""
    f_tau = controller.output(0.0, [], list(state) + [y_d])
    rhs = make_plant(p).dynamics(0.0, state, f_tau)
    return rhs[1], rhs[3], rhs[5], f_tau


def test_algorithm1_generalized_gives_m_xddot_u1_and_eq_18_for_any_m_I_l():
    """Eqs 13-15 and 18: with the nominal model equal to the plant, m x'' = u1 and
    y'' + 2 ydot + (y - y_d) = 0 exactly, for non-unit m, g, I, l."""
    gains = (3.0, -2.0, 0.5, 1.5)  # arbitrary: this is about the input map, not stability
    ctrl = make_controller(1, params=ODD, gains=gains)
    rng = np.random.default_rng(5)
    for state in random_states(rng, 10):
        x, xdot, y, ydot, theta, thetadot = state
        xdd, ydd, thdd, (f, tau) = _accelerations(ODD, ctrl, state, 2.0)
        u1 = gains[0] * theta + gains[1] * thetadot + gains[2] * x + gains[3] * xdot
        assert ODD.mass * xdd == pytest.approx(u1, abs=1e-12)
        assert ydd == pytest.approx(-2 * ydot - (y - 2.0), abs=1e-12)
        assert ODD.inertia * thdd == pytest.approx(tau, abs=1e-12)


@pytest.mark.parametrize("algorithm", [2, 3])
def test_algorithms_2_3_generalized_keep_eqs_33_and_36_for_any_m_I_l(algorithm):
    """Eq 33: m (y'' + 2 ydot + (y - y_d)) = (tau / l) sin theta; eq 36:
    theta'' + damping thetadot + kp theta = -sigma / g, so theta tracks -sigma / g and
    x'' ~ g theta ~ -sigma (eq 37)."""
    ctrl = make_controller(algorithm, params=ODD)
    rng = np.random.default_rng(6)
    for state in random_states(rng, 10):
        x, xdot, y, ydot, theta, thetadot = state
        xdd, ydd, thdd, (f, tau) = _accelerations(ODD, ctrl, state, 4.0)
        assert ODD.mass * (ydd + 2 * ydot + (y - 4.0)) == pytest.approx(
            tau / ODD.arm_length * math.sin(theta), abs=1e-10
        )
        sigma = sat(xdot + x, 0.1) + sat(xdot, 1.0) if algorithm == 2 else sat(0.01 * x + xdot, 0.1)
        assert thdd + 10 * thetadot + theta == pytest.approx(-sigma / ODD.gravity, abs=1e-12)


def test_mismatch_plant_mass_2_controller_nominal_mass_1_uses_each_value():
    """interconnect merges params dicts: the keys must not collide (mass vs ctrl_mass)."""
    plant = make_plant(PVTOLParams(mass=2.0))
    ctrl = make_controller(1, params=PVTOLParams(mass=1.0), gains=PAPER_GAINS)
    loop = closed_loop(plant, ctrl)
    assert loop.params["mass"] == 2.0 and loop.params["ctrl_mass"] == 1.0
    # hover at y = y_d: the controller commands its nominal weight f = 1 * 1; the plant of
    # mass 2 then accelerates at y'' = f / m - g = 1/2 - 1
    xdot = loop.dynamics(0.0, [0, 0, 5.0, 0, 0, 0], [5.0])
    assert xdot[3] == pytest.approx(-0.5, abs=1e-15)
    matched = closed_loop(make_plant(PVTOLParams(mass=2.0)), make_controller(1, params=PVTOLParams(mass=2.0), gains=PAPER_GAINS))
    assert matched.dynamics(0.0, [0, 0, 5.0, 0, 0, 0], [5.0])[3] == pytest.approx(0.0, abs=1e-15)
    # a parameter override at evaluation time reaches only the block that owns the key
    assert loop.dynamics(0.0, [0, 0, 5.0, 0, 0, 0], [5.0], params={"ctrl_mass": 2.0})[3] == pytest.approx(0.0, abs=1e-15)


def test_every_tuning_value_is_settable_and_stored():
    ctrl = make_controller(2, a=0.05, b=0.7, kp=2.0, damping=8.0, y_gains=(4.0, 4.0), params=ODD)
    assert {k: ctrl.params[f"ctrl_{k}"] for k in ("a", "b", "kp", "damping", "y_kp", "y_kd", "mass")} == {
        "a": 0.05, "b": 0.7, "kp": 2.0, "damping": 8.0, "y_kp": 4.0, "y_kd": 4.0, "mass": 1.7,
    }
    ctrl3 = make_controller("3", c=0.2, x_weight=0.02, name="mine")
    assert (ctrl3.params["ctrl_c"], ctrl3.params["ctrl_x_weight"], ctrl3.name) == (0.2, 0.02, "mine")
    ctrl1 = make_controller(1, gains=np.array([1.0, 2.0, 3.0, 4.0]))
    assert [ctrl1.params[f"ctrl_k{i}"] for i in range(1, 5)] == [1.0, 2.0, 3.0, 4.0]


def test_gains_object_with_as_array_is_accepted():
    class FakeGains:  # the interface of design.Gains
        def as_array(self):
            return np.array([8.0, 8.0, 1.0, 4.0])

    ctrl = make_controller(1, gains=FakeGains())
    assert [ctrl.params[f"ctrl_k{i}"] for i in range(1, 5)] == list(PAPER_GAINS)


def test_default_algorithm1_gains_are_the_papers_8_8_1_4():
    """Sec 2.1: four poles at -1 and m g = 1 give k1 = 8, k2 = 8, k3 = 1, k4 = 4 (place_gains)."""
    ctrl = make_controller(1)
    np.testing.assert_allclose([ctrl.params[f"ctrl_k{i}"] for i in range(1, 5)], PAPER_GAINS, atol=1e-9)


def test_algorithm1_poles_option_reaches_place_gains():
    poles = (-1.0, -2.0, -3.0, -4.0)
    ctrl = make_controller(1, poles=poles, params=ODD)
    m_map, c_vec = numeric.char_poly_map(ODD)
    k = [ctrl.params[f"ctrl_k{i}"] for i in range(1, 5)]
    np.testing.assert_allclose(m_map @ k + c_vec, np.poly(poles)[1:], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("algorithm", ["1", "2", "3", 1, 2, 3, 2.0])
def test_algorithm_accepts_ints_and_digit_strings(algorithm):
    ctrl = make_controller(algorithm, gains=PAPER_GAINS) if int(float(algorithm)) == 1 else make_controller(algorithm)
    assert controller_info(ctrl).algorithm == int(float(algorithm))


@pytest.mark.parametrize("algorithm", [0, 4, "4", "alg1", None, True, 1.5])
def test_unknown_algorithm_is_a_value_error_listing_the_choices(algorithm):
    with pytest.raises(ValueError, match=r"algorithm must be one of 1, 2, 3"):
        make_controller(algorithm)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"algorithm": 2, "a": -0.1}, "a must be positive"),
        ({"algorithm": 2, "b": float("nan")}, "b must be finite"),
        ({"algorithm": 3, "c": 0.0}, "c must be positive"),
        ({"algorithm": 3, "damping": float("inf")}, "damping must be finite"),
        ({"algorithm": 3, "x_weight": -1}, "x_weight must be positive"),
        ({"algorithm": 2, "kp": 0}, "kp must be positive"),
        ({"algorithm": 2, "y_gains": (1.0, -2.0)}, r"y_gains\[1\]"),
        ({"algorithm": 2, "y_gains": (1.0,)}, "pair"),
        ({"algorithm": 1, "gains": (1, 2, 3)}, "4 entries"),
        ({"algorithm": 1, "gains": (1, 2, 3, float("nan"))}, "k4 must be finite"),
        ({"algorithm": 1, "gains": PAPER_GAINS, "poles": (-2, -2, -2, -2)}, "not both"),
        ({"algorithm": 1, "a": 0.2}, "option a does not apply to Algorithm 1"),
        ({"algorithm": 2, "c": 0.2}, "option c does not apply to Algorithm 2"),
        ({"algorithm": 3, "b": 2.0}, "option b does not apply to Algorithm 3"),
        ({"algorithm": 2, "gains": PAPER_GAINS}, "gains apply to Algorithm 1 only"),
        ({"algorithm": 3, "poles": (-2, -2, -2, -2)}, "poles apply to Algorithm 1 only"),
    ],
)
def test_bad_tuning_values_are_one_line_value_errors(kwargs, message):
    with pytest.raises(ValueError, match=message) as err:
        make_controller(**kwargs)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"algorithm": 2, "a": "0.1x"},
        {"algorithm": 1, "gains": "8,8,1,4"},
        {"algorithm": 2, "params": {"mass": 1.0}},
        {"algorithm": 2, "name": 3},
    ],
)
def test_wrong_types_are_type_errors(kwargs):
    with pytest.raises(TypeError):
        make_controller(**kwargs)
