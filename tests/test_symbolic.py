"""Exact tests of the sympy model against the equations printed in the paper.

Every expected expression below is typed from Lozano, Eulopa-Hernandez and Salazar-Cruz,
"Control of the PVTOL with Strong Input Coupling" (2024), or derived by hand in the test;
none is computed with the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from pvtol_design.model import numeric, symbolic
from pvtol_design.model.params import PVTOLParams

MODEL = symbolic.derive_model()
x, xdot, y, ydot, theta, thetadot = MODEL.states
f, tau = MODEL.inputs
m, g, I, l = MODEL.params  # noqa: E741 (the paper's symbols)
k1, k2, k3, k4 = symbolic.gain_symbols()
u1, u2 = sp.symbols("u1 u2", real=True)
y_d = sp.Symbol("y_d", real=True)

PARAM_SETS = [
    PVTOLParams(),
    PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5),
    PVTOLParams(mass=0.7, gravity=3.0, inertia=2.5, arm_length=1.7),
]


def is_zero(expr) -> bool:
    """Exact: sympy simplifies `expr` (a scalar or a matrix) to zero."""
    expr = sp.simplify(expr)
    if isinstance(expr, sp.MatrixBase):
        return expr.is_zero_matrix
    return expr == 0


def on(params: PVTOLParams) -> dict:
    """Substitution of the numeric parameters (as exact rationals) for m, g, I, l."""
    values = (params.mass, params.gravity, params.inertia, params.arm_length)
    return {sym: sp.Rational(repr(v)) for sym, v in zip((m, g, I, l), values, strict=False)}


# --- eqs 1-3 and 9-11: the equations of motion ------------------------------------------


def test_derived_model_reduces_to_printed_eqs_1_3_at_unit_mass():
    """Eqs 1-3 as printed (m = 1 form keeping "m g"): I th'' = tau, x'' = f sin th - tau/l cos th,
    y'' = f cos th + tau/l sin th - m g."""
    printed_theta = tau / I
    printed_x = f * sp.sin(theta) - tau / l * sp.cos(theta)
    printed_y = f * sp.cos(theta) + tau / l * sp.sin(theta) - m * g
    x_dd, y_dd, theta_dd = MODEL.accelerations
    assert is_zero(theta_dd - printed_theta)
    assert is_zero(x_dd.subs(m, 1) - printed_x.subs(m, 1))
    assert is_zero(y_dd.subs(m, 1) - printed_y.subs(m, 1))


def test_derived_model_has_newtons_law_for_general_mass():
    """Eqs 1-3 with general m: m x'' = f sin th - (tau/l) cos th, m y'' = ... - m g."""
    x_dd, y_dd, _ = MODEL.accelerations
    assert is_zero(m * x_dd - (f * sp.sin(theta) - tau / l * sp.cos(theta)))
    assert is_zero(m * y_dd - (f * sp.cos(theta) + tau / l * sp.sin(theta) - m * g))


def test_derived_model_reduces_to_eqs_9_11_under_assumption_1():
    """Eqs 9-11 (I = l = 1, and m = 1): th'' = tau, x'' = f sin th - tau cos th,
    y'' = f cos th + tau sin th - m g."""
    unit = {I: 1, l: 1, m: 1}
    x_dd, y_dd, theta_dd = (a.subs(unit) for a in MODEL.accelerations)
    assert is_zero(theta_dd - tau)
    assert is_zero(x_dd - (f * sp.sin(theta) - tau * sp.cos(theta)))
    assert is_zero(y_dd - (f * sp.cos(theta) + tau * sp.sin(theta) - g))


def test_state_derivatives_are_the_velocities():
    assert MODEL.rhs[0] == xdot
    assert MODEL.rhs[2] == ydot
    assert MODEL.rhs[4] == thetadot


def test_model_declares_every_free_symbol_of_its_right_hand_side():
    declared = set(MODEL.states) | set(MODEL.inputs) | set(MODEL.params)
    assert MODEL.rhs.free_symbols <= declared
    symbolic.check_free_symbols(MODEL)  # does not raise


def test_check_free_symbols_rejects_a_stray_symbol():
    wind = sp.Symbol("wind")
    bad = symbolic.PVTOLModel(
        states=MODEL.states,
        inputs=MODEL.inputs,
        params=MODEL.params,
        rhs=MODEL.rhs + sp.Matrix([0, wind, 0, 0, 0, 0]),
    )
    with pytest.raises(ValueError, match="wind"):
        symbolic.check_free_symbols(bad)


# --- eqs 4-6: thrust magnitude and gimbal angle ----------------------------------------------


def test_inputs_from_thrust_match_eqs_4_6():
    """tau = l f_T (eq 4), f_T = F sin gamma (eq 5), f = F cos gamma (eq 6)."""
    thrust, gamma = sp.symbols("F gamma", real=True)
    f_out, tau_out = symbolic.inputs_from_thrust(thrust, gamma, l)
    assert is_zero(f_out - thrust * sp.cos(gamma))
    assert is_zero(tau_out - l * thrust * sp.sin(gamma))


def test_thrust_from_inputs_matches_printed_magnitude_and_tan_gamma():
    """F = sqrt(f^2 + f_T^2) and tan gamma = f_T / f, with f_T = tau / l (eqs 4-6)."""
    f_pos = sp.Symbol("f", positive=True)
    thrust, gamma = symbolic.thrust_from_inputs(f_pos, tau, l)
    f_t = tau / l
    assert is_zero(thrust - sp.sqrt(f_pos**2 + f_t**2))
    assert is_zero(sp.tan(gamma) - f_t / f_pos)


def test_thrust_round_trip_is_exact_for_positive_f():
    """(f, tau) -> (F, gamma) -> (f, tau) is the identity for f > 0 (eqs 4-6)."""
    f_pos = sp.Symbol("f", positive=True)
    thrust, gamma = symbolic.thrust_from_inputs(f_pos, tau, l)
    f_back, tau_back = symbolic.inputs_from_thrust(thrust, gamma, l)
    assert is_zero(f_back - f_pos)
    assert is_zero(tau_back - tau)


def test_thrust_round_trip_from_magnitude_and_angle():
    """(F, gamma) -> (f, tau) -> (F, gamma) for F > 0, |gamma| < pi/2 (numeric spot values)."""
    thrust, gamma = sp.Symbol("F", positive=True), sp.Symbol("gamma", real=True)
    f_t, tau_t = symbolic.inputs_from_thrust(thrust, gamma, l)
    thrust_back, gamma_back = symbolic.thrust_from_inputs(f_t, tau_t, l)
    assert is_zero(thrust_back - thrust)
    for value in (sp.Rational(-3, 2), sp.Rational(-1, 3), 0, sp.Rational(1, 5), sp.Rational(7, 5)):
        at = {gamma: value, thrust: sp.Rational(5, 2), l: sp.Rational(3, 4)}
        assert is_zero(gamma_back.subs(at) - value)


# --- hover and the full linearization --------------------------------------------------------


def test_hover_is_an_equilibrium_for_any_x_and_y():
    """theta = 0, f = m g, tau = 0, rates zero: every state derivative vanishes, x and y free."""
    at = symbolic.hover_equilibrium(MODEL)
    assert at[f] == m * g and at[tau] == 0 and at[theta] == 0
    assert x not in at and y not in at
    assert is_zero(MODEL.rhs.subs(at))


def test_hover_linearization_matches_hand_jacobians():
    """A, B of the 6-state model about hover, differentiated by hand from eqs 1-3."""
    a_expected = sp.Matrix(
        [
            [0, 1, 0, 0, 0, 0],
            [0, 0, 0, 0, g, 0],  # d/dtheta (f sin th - tau/l cos th)/m at f = m g
            [0, 0, 0, 1, 0, 0],
            [0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 1],
            [0, 0, 0, 0, 0, 0],
        ]
    )
    b_expected = sp.Matrix(
        [
            [0, 0],
            [0, -1 / (m * l)],
            [0, 0],
            [1 / m, 0],
            [0, 0],
            [0, 1 / I],
        ]
    )
    a_mat, b_mat = symbolic.linearize_hover(MODEL)
    assert is_zero(a_mat - a_expected)
    assert is_zero(b_mat - b_expected)


@pytest.mark.parametrize("params", PARAM_SETS, ids=lambda p: f"m{p.mass}-g{p.gravity}")
def test_python_control_linearization_agrees_with_symbolic_a_b(params):
    """ct.linearize of the plant block about hover equals the symbolic A, B.

    python-control 0.10.2 linearizes with a one-sided difference (f(x + eps e_i) - f(x)) / eps:
    truncation error ~ eps |f''| / 2 and round-off ~ 1e-16 |f| / eps. With eps = 1e-8 both are
    ~1e-7 here (|f''| <= g ~ 10); the default eps = 1e-6 would leave ~5e-6.
    """
    import control as ct

    from pvtol_design.model.plant import make_plant

    plant = make_plant(params)
    x_eq = np.array([0.3, 0.0, -1.2, 0.0, 0.0, 0.0])  # hover holds at any x, y
    u_eq = np.array([params.weight, 0.0])
    lin = ct.linearize(plant, x_eq, u_eq, eps=1e-8)
    a_mat, b_mat = symbolic.linearize_hover(MODEL)
    a_num = np.array(a_mat.subs(on(params)), dtype=float)
    b_num = np.array(b_mat.subs(on(params)), dtype=float)
    np.testing.assert_allclose(lin.A, a_num, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lin.B, b_num, rtol=1e-6, atol=1e-6)


# --- Algorithm 1: virtual inputs (eqs 12-19) -----------------------------------------------


def test_virtual_input_matrix_is_eq_12_and_its_inverse_eq_16():
    """Eq 12: (u1, u2) = [[sin, -cos], [cos, sin]] (f, tau); eq 16: the inverse
    [[sin, cos], [-cos, sin]], both at l = 1; eq 12 times eq 16 is the identity for any l."""
    s, c = sp.sin(theta), sp.cos(theta)
    assert is_zero(symbolic.virtual_input_matrix(theta) - sp.Matrix([[s, -c], [c, s]]))
    assert is_zero(symbolic.virtual_input_inverse(theta) - sp.Matrix([[s, c], [-c, s]]))
    product = symbolic.virtual_input_matrix(theta, l) * symbolic.virtual_input_inverse(theta, l)
    assert is_zero(product - sp.eye(2))
    product = symbolic.virtual_input_inverse(theta, l) * symbolic.virtual_input_matrix(theta, l)
    assert is_zero(product - sp.eye(2))


def _plant_in_virtual_inputs():
    f_u, tau_u = symbolic.virtual_input_inverse(theta, l) * sp.Matrix([u1, u2])
    return [a.subs({f: f_u, tau: tau_u}) for a in MODEL.accelerations]


def test_plant_in_virtual_inputs_is_eqs_13_15_and_19():
    """With (f, tau) from eq 16 and m = I = l = 1: x'' = u1 (eq 14), y'' = u2 - m g (eq 15)
    and th'' = tau = -cos th u1 + sin th u2 (eqs 13 and 19)."""
    unit = {m: 1, I: 1, l: 1}
    x_dd, y_dd, theta_dd = (a.subs(unit) for a in _plant_in_virtual_inputs())
    assert is_zero(x_dd - u1)
    assert is_zero(y_dd - (u2 - g))
    assert is_zero(theta_dd - (-sp.cos(theta) * u1 + sp.sin(theta) * u2))


def test_plant_in_virtual_inputs_for_general_parameters():
    """General m, I, l (derived by hand from eqs 1-3 and 16): m x'' = u1, m y'' = u2 - m g,
    I th'' = l (-cos th u1 + sin th u2)."""
    x_dd, y_dd, theta_dd = _plant_in_virtual_inputs()
    assert is_zero(m * x_dd - u1)
    assert is_zero(m * y_dd - (u2 - m * g))
    assert is_zero(I * theta_dd - l * (-sp.cos(theta) * u1 + sp.sin(theta) * u2))


def test_altitude_law_eq_17_gives_eq_18():
    """u2 = -2 ydot - (y - y_d) + m g (eq 17) in y'' = u2 - m g (eq 15, m = 1) gives
    y'' + 2 ydot + (y - y_d) = 0 (eq 18)."""
    _, y_dd, _ = _plant_in_virtual_inputs()
    y_dd = y_dd.subs({m: 1, u2: -2 * ydot - (y - y_d) + m * g}).subs(m, 1)
    assert is_zero(y_dd + 2 * ydot + (y - y_d))


# --- Algorithm 1: theta-x subsystem and det A_CL (eqs 21-25) ----------------------------------


def test_theta_x_subsystem_is_eqs_21_22_under_assumption_1():
    """Eqs 21-22: th'' = -u1 + th m g, x'' = u1 for z = (theta, thetadot, x, xdot), m = I = l = 1."""
    a_mat, b_mat, z = symbolic.theta_x_subsystem(MODEL)
    assert [sym.name for sym in z] == ["theta", "thetadot", "x", "xdot"]
    unit = {m: 1, I: 1, l: 1}
    a_expected = sp.Matrix([[0, 1, 0, 0], [g, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    b_expected = sp.Matrix([0, -1, 0, 1])
    assert is_zero(a_mat.subs(unit) - a_expected)
    assert is_zero(b_mat.subs(unit) - b_expected)


def test_theta_x_subsystem_for_general_parameters():
    """th'' = (l/I)(m g th - u1), x'' = u1/m (eqs 21-22 from the general eq 19 and eq 14)."""
    a_mat, b_mat, _ = symbolic.theta_x_subsystem(MODEL)
    a_expected = sp.Matrix([[0, 1, 0, 0], [l * m * g / I, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    b_expected = sp.Matrix([0, -l / I, 0, 1 / m])
    assert is_zero(a_mat - a_expected)
    assert is_zero(b_mat - b_expected)


@pytest.mark.parametrize("params", PARAM_SETS, ids=lambda p: f"m{p.mass}-g{p.gravity}")
def test_numeric_theta_x_matrices_match_the_symbolic_ones(params):
    a_num, b_num = numeric.theta_x_matrices(params)
    a_mat, b_mat, _ = symbolic.theta_x_subsystem(MODEL)
    np.testing.assert_allclose(a_num, np.array(a_mat.subs(on(params)), dtype=float), rtol=1e-14)
    np.testing.assert_allclose(b_num, np.array(b_mat.subs(on(params)), dtype=float), rtol=1e-14)


def _poly_expr():
    poly = symbolic.closed_loop_polynomial(MODEL)
    (s,) = poly.gens
    return poly, s


def test_det_of_paper_a_cl_eq_24_equals_closed_loop_polynomial():
    """det of A_CL as printed in eq 24 (m = I = l = 1, keeping "m g" = g) equals det A_CL."""
    poly, s = _poly_expr()
    mg = g  # m = 1
    a_cl = sp.Matrix(
        [
            [s**2 + k1 + k2 * s - mg, k3 + k4 * s],
            [-k1 - k2 * s, s**2 - k3 - k4 * s],
        ]
    )
    derived = poly.as_expr().subs({m: 1, I: 1, l: 1})
    assert sp.expand(a_cl.det() - derived) == 0


def test_det_a_cl_coefficients_are_eq_25_at_mg_1():
    """Eq 25: det A_CL = s^4 + (k2 - k4) s^3 + (k1 - k3 - 1) s^2 + k4 s + k3 (m g = 1)."""
    poly, s = _poly_expr()
    at = sp.Poly(poly.as_expr().subs({m: 1, g: 1, I: 1, l: 1}), s)
    assert at.degree() == 4
    expected = [1, k2 - k4, k1 - k3 - 1, k4, k3]
    for got, want in zip(at.all_coeffs(), expected, strict=False):
        assert sp.expand(got - want) == 0


def test_det_a_cl_coefficients_for_general_mg():
    """Eq 25 before setting m g = 1 (m = I = l = 1, so m g = g):
    s^4 + (k2 - k4) s^3 + (k1 - k3 - m g) s^2 + m g k4 s + m g k3."""
    poly, s = _poly_expr()
    at = sp.Poly(poly.as_expr().subs({m: 1, I: 1, l: 1}), s)
    mg = g
    expected = [1, k2 - k4, k1 - k3 - mg, mg * k4, mg * k3]
    for got, want in zip(at.all_coeffs(), expected, strict=False):
        assert sp.expand(got - want) == 0


def test_det_a_cl_coefficients_for_general_m_g_inertia_arm():
    """General parameters, derived by hand from th'' = (l/I)(m g th - u1), x'' = u1/m and
    u1 = k1 th + k2 thd + k3 x + k4 xd (the cross terms cancel):
    s^4 + (l k2/I - k4/m) s^3 + (l k1/I - l m g/I - k3/m) s^2 + (l g/I) k4 s + (l g/I) k3."""
    poly, s = _poly_expr()
    expected = [
        1,
        l * k2 / I - k4 / m,
        l * k1 / I - l * m * g / I - k3 / m,
        l * g * k4 / I,
        l * g * k3 / I,
    ]
    assert poly.degree() == 4
    for got, want in zip(poly.all_coeffs(), expected, strict=False):
        assert sp.simplify(got - want) == 0


@pytest.mark.parametrize("params", PARAM_SETS, ids=lambda p: f"m{p.mass}-g{p.gravity}")
def test_char_poly_map_matches_hand_coefficients(params):
    """numeric.char_poly_map: coeffs = M k + c with the hand-derived general coefficients."""
    mass, grav, inertia, arm = params.mass, params.gravity, params.inertia, params.arm_length
    a = arm / inertia
    m_expected = np.array(
        [
            [0, a, 0, -1 / mass],
            [a, 0, -1 / mass, 0],
            [0, 0, 0, a * grav],
            [0, 0, a * grav, 0],
        ]
    )
    c_expected = np.array([0, -a * mass * grav, 0, 0])
    m_mat, c_vec = numeric.char_poly_map(params)
    np.testing.assert_allclose(m_mat, m_expected, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(c_vec, c_expected, rtol=1e-14, atol=1e-15)
